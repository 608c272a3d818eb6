//! The physics success oracle, as in the paper's sim: teleport the mug to the placed pose,
//! simulate 2 s with gravity −z (rapier3d), and call it a success when the mug still touches a
//! rack and has not fallen to the table. Stricter than the paper in two ways: a pose whose mug
//! starts more than [`PENETRATION_TOLERANCE_M`] inside a rack is a `collision` (a mug stuck in a
//! peg is not hanging), and a mug that stays on a rack but not by its handle (no peg through
//! the handle at the end) is `wrong_orientation`.
//!
//! Everything is built from the episode's meshes (world frame, observation pose), so the oracle
//! works on any episode with meshes, not only on generated ones:
//! - the mug (action meshes): its connected components; the largest by area is the body, the
//!   others are handles. Physics uses convex pieces ([`super::convex_parts`]); ray casts use
//!   the exact triangles, penetration dense samples of them ([`super::penetration`]).
//! - the racks (anchor meshes, one part per rack): each connected component's convex hull (exact
//!   for our racks). A component whose top is below [`FLOOR_LIKE_TOP_M`] (a base plate) counts
//!   as floor; an elongated one (length ≥ 2.5 × width) is a peg candidate.
//!
//! Failure reasons:
//! - `collision`: initial penetration into a rack deeper than [`PENETRATION_TOLERANCE_M`].
//! - `missed_peg`: the mug started within [`NEAR_PEG_M`] of a peg (or post) without a peg
//!   through its handle, and ended off the racks or on the table / a base plate.
//! - `fell`: any other drop that ends off the racks or on the table / a base plate (released
//!   away from the pegs, or on a peg and still fell).
//! - `wrong_orientation`: the mug rests on a rack but no peg goes through its handle.
//!
//! Deterministic: the same meshes and pose give the same outcome (single-threaded rapier).

use nalgebra::Isometry3;
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use parry3d::mass_properties::MassProperties;
use parry3d::math::{Pose, Vector};
use parry3d::query::{Ray, RayCast};
use parry3d::shape::{Shape, SharedShape, TriMesh};
use rapier3d::prelude::{ColliderBuilder, PhysicsWorld, RigidBodyBuilder};

use super::convex_parts::{convex_hull_if_convex, convex_parts};
use super::glam_convert::{iso_from_pose, pose_from_iso, vec_from_point};
use super::penetration::{max_depth, surface_samples, ConvexPlanes};
use super::surface_mesh::{connected_components, SurfaceMesh};
use super::SimError;
use crate::episode::Mesh;

/// Initial penetration (metres) above which a pose is a `collision`.
pub const PENETRATION_TOLERANCE_M: f32 = 0.003;
/// Anchor components whose top is below this height (metres) count as floor (base plates).
pub const FLOOR_LIKE_TOP_M: f32 = 0.05;
/// Simulated time, seconds.
pub const SIM_DURATION_S: f32 = 2.0;
/// Physics time step, seconds.
pub const SIM_DT_S: f32 = 1.0 / 60.0;
/// Linear and angular damping of the mug (as NDF's PyBullet eval).
pub const MUG_DAMPING: f32 = 5.0;
/// Friction coefficient of mug and racks.
pub const FRICTION: f32 = 0.5;
/// Density of the simulated mug, kg/m³ (only its inertia matters: the rack is static).
pub const MUG_DENSITY_KG_M3: f32 = 1000.0;
/// The drop ends early once the mug moves slower than this (m/s) …
const REST_SPEED_M_S: f32 = 0.004;
/// … and turns slower than this (rad/s) …
const REST_SPIN_RAD_S: f32 = 0.04;
/// … for this long (s).
const REST_TIME_S: f32 = 0.15;
/// Voxel size of the mug's convex pieces, metres (1.8 cm gave the same confusion table as
/// 1.25 cm on 30 two-rack scenes, 35% faster; the pieces' hulls bulge ≤ ~4 mm into the
/// handle's opening, penetration is measured on the exact surface).
const MUG_PIECE_CELL_M: f64 = 0.018;
/// Inward thickening of the mug's surface pieces, metres.
const MUG_PIECE_THICKNESS_M: f64 = 0.0012;
/// A mug this close to a peg (metres) that falls "missed the peg"; farther away it "fell".
pub const NEAR_PEG_M: f32 = 0.02;
/// Barycentric steps per triangle edge for the penetration samples.
pub(crate) const PENETRATION_SAMPLE_DIVISIONS: usize = 4;
/// Rays per probe point in the peg-through-handle test.
const THREAD_RAYS: usize = 12;
/// Spacing of probe points along a peg, metres.
const THREAD_STEP_M: f32 = 0.004;
/// Probe points either side that may block a ray direction.
const THREAD_WINDOW: usize = 3;
/// How far a probe ray may travel to count as blocked, metres.
const THREAD_REACH_M: f32 = 0.07;

/// Placements whose translation exceeds this (metres, any axis) are judged `fell` without
/// simulating: no rack is within reach (scenes span metres; inputs are bounded at 1 km).
pub const FAR_PLACEMENT_M: f64 = 5000.0;

/// Why a placement failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Failure {
    /// The mug starts inside a rack by `depth_m` metres.
    Collision {
        /// Penetration depth, metres.
        depth_m: f32,
    },
    /// Ended on the table or off the racks, released away from the pegs (or on a peg and still
    /// fell).
    Fell,
    /// Released near a peg but not around it; ended on the table or off the racks.
    MissedPeg,
    /// It rests on a rack, but not by its handle.
    WrongOrientation,
}

impl Failure {
    /// `collision` | `fell` | `missed_peg` | `wrong_orientation` (contracts §2).
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Collision { .. } => "collision",
            Self::Fell => "fell",
            Self::MissedPeg => "missed_peg",
            Self::WrongOrientation => "wrong_orientation",
        }
    }
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Collision { depth_m } => {
                write!(f, "collision: {:.1} mm into a rack", depth_m * 1000.0)
            }
            Self::Fell => write!(f, "fell: the mug dropped off the racks"),
            Self::MissedPeg => write!(f, "missed_peg: near a peg but not around it, the mug fell"),
            Self::WrongOrientation => {
                write!(
                    f,
                    "wrong_orientation: rests on the rack but not by its handle"
                )
            }
        }
    }
}

/// The result of one check.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    /// Hangs on a rack after the drop.
    pub success: bool,
    /// Why not, when it failed.
    pub failure: Option<Failure>,
    /// Deepest initial penetration of the mug into any rack, metres (0 when clear).
    pub penetration_m: f32,
    /// The rack part (anchor mesh `part`, e.g. `rack1`) the mug touches at the end, or the one
    /// it penetrates for a collision.
    pub touching: Option<String>,
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (&self.failure, &self.touching) {
            (None, Some(part)) => write!(f, "success: hangs on {part}"),
            (None, None) => write!(f, "success"),
            (Some(Failure::Collision { depth_m }), Some(part)) => {
                write!(f, "collision: {:.1} mm into {part}", depth_m * 1000.0)
            }
            (Some(failure), _) => write!(f, "{failure}"),
        }
    }
}

/// One convex component of a rack.
struct AnchorHull {
    shape: SharedShape,
    /// Its mass properties at rapier's default density, computed once (rapier would compute
    /// them on every drop; the hull is static, so they do not move it).
    mass: MassProperties,
    aabb: Aabb,
    /// Index into `Oracle::rack_names`.
    rack: usize,
    floor_like: bool,
    /// For elongated components: the axis segment (world).
    axis: Option<(Vector, Vector)>,
}

/// One mug component for ray casts and penetration (exact triangles).
struct MugSurface {
    mesh: TriMesh,
    is_handle: bool,
}

/// The success check for one scene: built once from the episode's meshes, then called per pose.
pub struct Oracle {
    mug_surfaces: Vec<MugSurface>,
    mug_shape: SharedShape,
    /// The mug's mass properties at [`MUG_DENSITY_KG_M3`], computed once (rapier would compute
    /// them from the compound shape on every drop).
    mug_mass: MassProperties,
    mug_has_handle: bool,
    anchor: Vec<AnchorHull>,
    /// The anchor hulls as face planes, parallel to `anchor` (for penetration depth).
    anchor_solids: Vec<ConvexPlanes>,
    /// Dense samples of the mug's surface, observation frame (for penetration depth).
    mug_samples: Vec<Vector>,
    rack_names: Vec<String>,
}

impl std::fmt::Debug for Oracle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Oracle")
            .field("mug_components", &self.mug_surfaces.len())
            .field("anchor_components", &self.anchor.len())
            .field("racks", &self.rack_names)
            .finish()
    }
}

impl Oracle {
    /// Builds the oracle from the action meshes (the mug) and the anchor meshes (one part per
    /// rack), world frame, in the observation pose (as in an episode file).
    pub fn new(action: &[Mesh], anchor: &[Mesh]) -> Result<Self, SimError> {
        let mut mug = SurfaceMesh::default();
        for m in action {
            check_mesh(m)?;
            mug.append(&SurfaceMesh::from_episode_mesh(m));
        }
        if mug.triangles.is_empty() {
            return Err(SimError::Mesh("no action (mug) mesh".into()));
        }
        if anchor.iter().all(|m| m.triangles.is_empty()) {
            return Err(SimError::Mesh("no anchor (rack) mesh".into()));
        }
        let components = connected_components(&mug);
        let areas: Vec<f64> = components.iter().map(SurfaceMesh::area_m2).collect();
        let body = areas
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i)
            .unwrap_or(0);
        let mut mug_surfaces = Vec::new();
        for (i, c) in components.iter().enumerate() {
            let vertices: Vec<Vector> = c.vertices_m.iter().map(vec_from_point).collect();
            let mesh = TriMesh::new(vertices, c.triangles.clone())
                .map_err(|e| SimError::Mesh(format!("mug component {i}: {e:?}")))?;
            mug_surfaces.push(MugSurface {
                mesh,
                is_handle: i != body,
            });
        }
        let pieces = convex_parts(&mug, MUG_PIECE_CELL_M, MUG_PIECE_THICKNESS_M);
        if pieces.is_empty() {
            return Err(SimError::Mesh("the mug mesh has no solid piece".into()));
        }
        let mug_shape = SharedShape::compound(
            pieces
                .into_iter()
                .map(|p| (Pose::IDENTITY, p.shape))
                .collect(),
        );

        let mut hulls = Vec::new();
        let mut anchor_solids = Vec::new();
        let mut rack_names = Vec::new();
        for m in anchor {
            check_mesh(m)?;
            let rack = rack_names.len();
            rack_names.push(m.part.clone());
            for component in connected_components(&SurfaceMesh::from_episode_mesh(m)) {
                let points: Vec<Vector> = component.vertices_m.iter().map(vec_from_point).collect();
                // Convex components exactly; others by their hull (documented approximation).
                let shape = match convex_hull_if_convex(&component) {
                    Some(part) => part.shape,
                    None => match SharedShape::convex_hull(&points) {
                        Some(s) => s,
                        None => continue,
                    },
                };
                let Some(solid) = ConvexPlanes::hull_of(&points) else {
                    continue;
                };
                anchor_solids.push(solid);
                let aabb = Aabb::from_points(points.iter().copied());
                hulls.push(AnchorHull {
                    mass: shape.mass_properties(ColliderBuilder::default_density()),
                    floor_like: aabb.maxs.z < FLOOR_LIKE_TOP_M,
                    axis: elongated_axis(&points),
                    shape,
                    aabb,
                    rack,
                });
            }
        }
        Ok(Self {
            mug_has_handle: mug_surfaces.iter().any(|s| s.is_handle),
            mug_samples: surface_samples(&mug, PENETRATION_SAMPLE_DIVISIONS),
            mug_surfaces,
            mug_mass: mug_shape.mass_properties(MUG_DENSITY_KG_M3),
            mug_shape,
            anchor: hulls,
            anchor_solids,
            rack_names,
        })
    }

    /// Deepest initial penetration of the mug (placed by `placed_from_observed`) into any rack
    /// component, metres, and that rack's index.
    fn penetration(&self, pose: &Pose) -> (f32, Option<usize>) {
        let (depth, solid) = max_depth(&self.mug_samples, pose, &self.anchor_solids);
        (depth, solid.map(|i| self.anchor[i].rack))
    }

    /// Whether the mug at `pose` is within [`NEAR_PEG_M`] of a peg (an elongated rack part).
    fn near_peg(&self, pose: &Pose) -> bool {
        self.mug_surfaces.iter().any(|s| {
            let mug_aabb = s.mesh.compute_aabb(pose).loosened(NEAR_PEG_M);
            self.anchor.iter().any(|hull| {
                hull.axis.is_some()
                    && !hull.floor_like
                    && mug_aabb.intersects(&hull.aabb)
                    && parry3d::query::distance(pose, &s.mesh, &Pose::IDENTITY, &*hull.shape)
                        .is_ok_and(|d| d.distance <= NEAR_PEG_M)
            })
        })
    }

    /// Whether some peg's axis goes through the mug's handle with the mug at `pose`: at some
    /// point along the peg, every direction across the peg hits the mug within 7 cm (within a
    /// few millimetres along the peg), and at least a third of them hit a handle component
    /// (when the mug has one).
    fn threaded(&self, pose: &Pose) -> bool {
        let mug_aabb = self
            .mug_surfaces
            .iter()
            .map(|s| s.mesh.compute_aabb(pose))
            .reduce(|a, b| a.merged(&b));
        let Some(mug_aabb) = mug_aabb else {
            return false;
        };
        let probe_box = mug_aabb.loosened(0.01);
        for hull in &self.anchor {
            let Some((a, b)) = hull.axis else { continue };
            if hull.floor_like || !probe_box.intersects(&hull.aabb) {
                continue;
            }
            let axis = b - a;
            let length = axis.length();
            let dir = axis / length;
            let helper = if dir.x.abs() < 0.9 {
                Vector::X
            } else {
                Vector::Y
            };
            let e1 = dir.cross(helper).normalize();
            let e2 = dir.cross(e1);
            let steps = (length / THREAD_STEP_M).ceil() as usize;
            // hits[j][k]: the nearest hit of ray k from probe j: (toi, is_handle).
            let mut hits: Vec<[Option<(f32, bool)>; THREAD_RAYS]> = Vec::with_capacity(steps + 1);
            for j in 0..=steps {
                let p = a + dir * (length * j as f32 / steps as f32);
                let mut row = [None; THREAD_RAYS];
                if probe_box.contains_local_point(p) {
                    for (k, slot) in row.iter_mut().enumerate() {
                        let phi = std::f32::consts::TAU * k as f32 / THREAD_RAYS as f32;
                        let ray = Ray::new(p, e1 * phi.cos() + e2 * phi.sin());
                        for s in &self.mug_surfaces {
                            if let Some(toi) = s.mesh.cast_ray(pose, &ray, THREAD_REACH_M, false) {
                                if slot.is_none_or(|(best, _)| toi < best) {
                                    *slot = Some((toi, s.is_handle));
                                }
                            }
                        }
                    }
                }
                hits.push(row);
            }
            for j0 in 0..hits.len() {
                let lo = j0.saturating_sub(THREAD_WINDOW);
                let hi = (j0 + THREAD_WINDOW).min(hits.len() - 1);
                let window = &hits[lo..=hi];
                let nearest: Vec<(f32, bool)> = (0..THREAD_RAYS)
                    .filter_map(|k| {
                        window
                            .iter()
                            .filter_map(|row| row[k])
                            .min_by(|x, y| x.0.total_cmp(&y.0))
                    })
                    .collect();
                let blocked = nearest.len();
                let handle = nearest.iter().filter(|(_, is_handle)| *is_handle).count();
                if blocked == THREAD_RAYS && (!self.mug_has_handle || 3 * handle >= THREAD_RAYS) {
                    return true;
                }
            }
        }
        false
    }

    /// Checks one placement: the observed mug moved by `placed_from_observed` (world frame).
    pub fn check(&self, placed_from_observed: &Isometry3<f64>) -> Outcome {
        self.check_with_end_pose(placed_from_observed).0
    }

    /// [`Oracle::check`], plus where the mug ended after the drop, as `settled_from_observed`
    /// (maps the observed mug onto its final pose); `None` for a `collision` (not simulated).
    pub fn check_with_end_pose(
        &self,
        placed_from_observed: &Isometry3<f64>,
    ) -> (Outcome, Option<Isometry3<f64>>) {
        // A placement that is not finite, or kilometres away (what a corrupt network can
        // predict), ends off the racks by definition: answered without touching the physics,
        // which has no bound on its time for such poses.
        let t = placed_from_observed.translation.vector;
        let finite = t
            .iter()
            .chain(placed_from_observed.rotation.coords.iter())
            .all(|c| c.is_finite());
        if !finite || t.amax() > FAR_PLACEMENT_M {
            let outcome = Outcome {
                success: false,
                failure: Some(Failure::Fell),
                penetration_m: 0.0,
                touching: None,
            };
            return (outcome, None);
        }
        let pose = pose_from_iso(placed_from_observed);
        let (penetration_m, deepest_rack) = self.penetration(&pose);
        if penetration_m > PENETRATION_TOLERANCE_M {
            let outcome = Outcome {
                success: false,
                failure: Some(Failure::Collision {
                    depth_m: penetration_m,
                }),
                penetration_m,
                touching: deepest_rack.map(|r| self.rack_names[r].clone()),
            };
            return (outcome, None);
        }
        let end = self.simulate(&pose);
        let on_rack = end.rack.is_some();
        let touching = end.rack.map(|r| self.rack_names[r].clone());
        let failure = if on_rack && !end.on_floor {
            if self.mug_has_handle && !self.threaded(&end.pose) {
                Some(Failure::WrongOrientation)
            } else {
                None
            }
        } else if !self.threaded(&pose) && self.near_peg(&pose) {
            // Whether the mug started threaded matters only here, so only here is it asked.
            Some(Failure::MissedPeg)
        } else {
            Some(Failure::Fell)
        };
        let outcome = Outcome {
            success: failure.is_none(),
            failure,
            penetration_m,
            touching,
        };
        (outcome, Some(iso_from_pose(&end.pose)))
    }

    /// Drops the mug from `pose` for up to [`SIM_DURATION_S`].
    fn simulate(&self, pose: &Pose) -> EndState {
        const TABLE: u128 = u128::MAX;
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = SIM_DT_S;
        world.insert_collider(
            ColliderBuilder::cuboid(5.0, 5.0, 0.05)
                .translation(Vector::new(0.0, 0.0, -0.05))
                .friction(FRICTION)
                .user_data(TABLE),
            None,
        );
        for (i, hull) in self.anchor.iter().enumerate() {
            world.insert_collider(
                ColliderBuilder::new(hull.shape.clone())
                    .mass_properties(hull.mass)
                    .friction(FRICTION)
                    .user_data(i as u128),
                None,
            );
        }
        let (body, collider) = world.insert(
            RigidBodyBuilder::dynamic()
                .pose(*pose)
                .linear_damping(MUG_DAMPING)
                .angular_damping(MUG_DAMPING)
                .ccd_enabled(true),
            ColliderBuilder::new(self.mug_shape.clone())
                .mass_properties(self.mug_mass)
                .friction(FRICTION),
        );
        let steps = (SIM_DURATION_S / SIM_DT_S).round() as usize;
        let contacts = |world: &PhysicsWorld| {
            let mut rack = None;
            let mut on_floor = false;
            for pair in world.narrow_phase.contact_pairs_with(collider) {
                if !pair.has_any_active_contact() {
                    continue;
                }
                let other = if pair.collider1 == collider {
                    pair.collider2
                } else {
                    pair.collider1
                };
                let Some(c) = world.colliders.get(other) else {
                    continue;
                };
                let data = c.user_data;
                if data == TABLE {
                    on_floor = true;
                } else if let Some(hull) = self.anchor.get(data as usize) {
                    if hull.floor_like {
                        on_floor = true;
                    } else {
                        rack = Some(hull.rack);
                    }
                }
            }
            (rack, on_floor)
        };
        let mut resting_steps = 0;
        for step in 0..steps {
            world.step();
            let Some(b) = world.bodies.get(body) else {
                break;
            };
            // At rest: slow enough for long enough (after the first instants of the drop).
            let slow =
                b.linvel().length() < REST_SPEED_M_S && b.angvel().length() < REST_SPIN_RAD_S;
            resting_steps = if slow { resting_steps + 1 } else { 0 };
            let rest_time_s = resting_steps as f32 * SIM_DT_S;
            if b.is_sleeping() || (step as f32 * SIM_DT_S > 0.25 && rest_time_s >= REST_TIME_S) {
                break;
            }
            if step % 10 == 9 && contacts(&world).1 {
                break;
            }
        }
        let (rack, on_floor) = contacts(&world);
        let pose = world
            .bodies
            .get(body)
            .map(|b| *b.position())
            .unwrap_or(*pose);
        EndState {
            pose,
            rack,
            on_floor,
        }
    }
}

struct EndState {
    pose: Pose,
    rack: Option<usize>,
    on_floor: bool,
}

fn check_mesh(m: &Mesh) -> Result<(), SimError> {
    let n = m.vertices_m.len() as u32;
    if m.vertices_m
        .iter()
        .any(|p| !p.coords.iter().all(|c| c.is_finite()))
    {
        return Err(SimError::Mesh(format!(
            "mesh {:?} has non-finite vertices",
            m.part
        )));
    }
    if let Some(t) = m.triangles.iter().find(|t| t.iter().any(|&i| i >= n)) {
        return Err(SimError::Mesh(format!(
            "mesh {:?}: triangle {t:?} indexes past its {n} vertices",
            m.part
        )));
    }
    Ok(())
}

/// The principal axis segment of a point set when it is elongated (longest extent ≥ 2.5 × the
/// next), else `None`.
fn elongated_axis(points: &[Vector]) -> Option<(Vector, Vector)> {
    let n = points.len() as f32;
    if n < 4.0 {
        return None;
    }
    let mean = points.iter().copied().sum::<Vector>() / n;
    let mut cov = nalgebra::Matrix3::<f32>::zeros();
    for p in points {
        let d = nalgebra::Vector3::new(p.x - mean.x, p.y - mean.y, p.z - mean.z);
        cov += d * d.transpose();
    }
    let eig = nalgebra::SymmetricEigen::new(cov / n);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let axis = eig.eigenvectors.column(order[0]);
    let axis = Vector::new(axis[0], axis[1], axis[2]);
    let second = eig.eigenvectors.column(order[1]);
    let second = Vector::new(second[0], second[1], second[2]);
    let extent = |dir: Vector| {
        let (lo, hi) = points.iter().fold((f32::MAX, f32::MIN), |(lo, hi), p| {
            let s = (*p - mean).dot(dir);
            (lo.min(s), hi.max(s))
        });
        (lo, hi)
    };
    let (lo, hi) = extent(axis);
    let (lo2, hi2) = extent(second);
    if hi - lo < 2.5 * (hi2 - lo2) {
        return None;
    }
    Some((mean + axis * lo, mean + axis * hi))
}

#[cfg(test)]
mod tests {
    #[test]
    fn oracle_is_shareable_across_threads() {
        fn assert_send_sync<T: Send + Sync>() {}
        assert_send_sync::<super::Oracle>();
        assert_send_sync::<super::Outcome>();
    }
}
