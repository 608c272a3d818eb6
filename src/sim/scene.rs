//! Scenes: one mug and n racks on a table at z = 0, each rack with a random yaw and xy
//! position, kept apart (their keep-out boxes, padded 10%, tested for overlap with parry3d), and
//! the mug's hanging pose on every peg, computed from the geometry.
//!
//! World frame: z up, table top at z = 0, metres.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use parry3d::bounding_volume::{Aabb, BoundingVolume};
use parry3d::math::Vector;
use rand::Rng;

use super::glam_convert::vec_from_point;
use super::mug::{Mug, MugParams};
use super::penetration::{max_depth, surface_samples, ConvexPlanes};
use super::rack::{Peg, Rack, RackParams};
use super::surface_mesh::SurfaceMesh;
use super::SimError;

/// Clearance between the peg and the inside of the handle's bow in a hanging pose, metres.
pub const HANG_GAP_M: f64 = 0.002;
/// Where along the peg (metres beyond the post's surface) a demo hangs the mug: near the post,
/// where a mug slid down a rising peg comes to rest.
pub const HANG_ALONG_M: (f64, f64) = (0.025, 0.06);
/// Keep-out boxes are padded by this fraction of their size.
pub const LAYOUT_PADDING: f64 = 0.10;
/// Most racks a scene may hold.
pub const MAX_RACKS: usize = 8;
/// Attempts at placing one rack before the layout restarts.
const PLACE_TRIES: usize = 200;
/// Layout restarts (each with a larger area) before giving up.
const LAYOUT_RESTARTS: usize = 12;
/// Penetration allowed between a mug hung on one peg and its own rack when building racks.
const BUILD_PENETRATION_M: f32 = 0.0005;

/// A rack placed in the scene.
#[derive(Clone, Debug)]
pub struct PlacedRack {
    /// The rack (rack frame geometry).
    pub rack: Rack,
    /// Pose of the rack on the table.
    pub world_from_rack: Isometry3<f64>,
    /// For each peg: where along it (metres beyond the post) the mug hangs.
    pub hang_along_m: Vec<f64>,
}

/// One valid placement: the mug hanging on one peg.
#[derive(Clone, Debug)]
pub struct Hang {
    /// `rack{i}/peg{k}`.
    pub name: String,
    /// Rack index.
    pub rack: usize,
    /// Peg index on that rack.
    pub peg: usize,
    /// Pose of the mug frame when hanging there.
    pub world_from_mug: Isometry3<f64>,
}

/// A mug and its racks.
#[derive(Clone, Debug)]
pub struct Scene {
    /// The mug (its own frame).
    pub mug: Mug,
    /// The racks on the table.
    pub racks: Vec<PlacedRack>,
}

/// The rack-frame pose of a mug hanging on `peg`: the peg runs through the handle's opening
/// along the mug's +y, resting `HANG_GAP_M` from the inside of the bow, `along_m` beyond the
/// post, with the centre of mass straight below the peg (in the plane across the peg).
pub fn rack_from_mug_hanging(mug: &Mug, peg: &Peg, along_m: f64) -> Isometry3<f64> {
    let h = mug.peg_axis_point_m(peg.radius_m, HANG_GAP_M);
    let d = peg.direction.into_inner();
    // "Down" across the peg.
    let down = -Vector3::z() + d * d.z;
    let u = if down.norm() < 1e-9 {
        Vector3::x()
    } else {
        down.normalize()
    };
    let mut v = mug.center_of_mass_m - h;
    v.y = 0.0;
    let v = v.normalize();
    let mug_axes = Matrix3::from_columns(&[Vector3::y(), v, v.cross(&Vector3::y())]);
    let rack_axes = Matrix3::from_columns(&[d, u, u.cross(&d)]);
    let rotation = Rotation3::from_matrix_unchecked(rack_axes * mug_axes.transpose());
    let rotation = UnitQuaternion::from_rotation_matrix(&rotation);
    let p = peg.axis_point_m(along_m);
    let t = p.coords - rotation * h.coords;
    Isometry3::from_parts(Translation3::from(t), rotation)
}

/// The world keep-out box of a rack with the mug hanging on each of its pegs.
fn keep_out(
    scene_mug: &Mug,
    rack: &Rack,
    hang_along_m: &[f64],
    world_from_rack: &Isometry3<f64>,
) -> Aabb {
    let mut points: Vec<Vector> = rack
        .mesh
        .vertices_m
        .iter()
        .map(|p| vec_from_point(&(world_from_rack * p)))
        .collect();
    for (peg, along) in rack.pegs.iter().zip(hang_along_m) {
        let world_from_mug = world_from_rack * rack_from_mug_hanging(scene_mug, peg, *along);
        points.extend(
            scene_mug
                .mesh
                .vertices_m
                .iter()
                .map(|p| vec_from_point(&(world_from_mug * p))),
        );
    }
    let aabb = Aabb::from_points(points.iter().copied());
    let pad = aabb.half_extents() * LAYOUT_PADDING as f32;
    Aabb::new(aabb.mins - pad, aabb.maxs + pad)
}

/// Draws a rack whose hanging poses don't collide with the rack itself (e.g. a mug on the
/// upper peg with the lower peg), and the hang positions along its pegs.
fn draw_rack(rng: &mut impl Rng, mug: &Mug) -> Result<(Rack, Vec<f64>), SimError> {
    let samples = surface_samples(&mug.mesh, super::oracle::PENETRATION_SAMPLE_DIVISIONS);
    for _ in 0..50 {
        let mut params = RackParams::sample(rng);
        // Pegs thicker than the handle's opening allows are thinned to fit.
        let max_r = mug.max_peg_radius_m(HANG_GAP_M + 0.001);
        for peg in &mut params.pegs {
            peg.radius_m = peg.radius_m.min(max_r);
        }
        let rack = Rack::new(params)?;
        let along: Vec<f64> = rack
            .pegs
            .iter()
            .map(|peg| {
                rng.random_range(HANG_ALONG_M.0..HANG_ALONG_M.1)
                    .min(0.6 * peg.length_m)
            })
            .collect();
        let solids: Vec<ConvexPlanes> = super::surface_mesh::connected_components(&rack.mesh)
            .iter()
            .filter_map(|c| {
                let points: Vec<Vector> = c.vertices_m.iter().map(vec_from_point).collect();
                ConvexPlanes::hull_of(&points)
            })
            .collect();
        let clear = rack.pegs.iter().zip(&along).all(|(peg, a)| {
            let rack_from_mug = rack_from_mug_hanging(mug, peg, *a);
            let pose = super::glam_convert::pose_from_iso(&rack_from_mug);
            max_depth(&samples, &pose, &solids).0 <= BUILD_PENETRATION_M
                && lowest_z(mug, &rack_from_mug) > 0.03
        });
        if clear {
            return Ok((rack, along));
        }
    }
    Err(SimError::Layout(
        "no rack found whose hanging poses are clear of the rack itself".into(),
    ))
}

fn lowest_z(mug: &Mug, frame_from_mug: &Isometry3<f64>) -> f64 {
    mug.mesh
        .vertices_m
        .iter()
        .map(|p| (frame_from_mug * p).z)
        .fold(f64::MAX, f64::min)
}

/// A parry triangle mesh of `mesh` (same frame).
pub(crate) fn parry_mesh(mesh: &SurfaceMesh) -> Result<parry3d::shape::TriMesh, SimError> {
    parry3d::shape::TriMesh::new(
        mesh.vertices_m.iter().map(vec_from_point).collect(),
        mesh.triangles.clone(),
    )
    .map_err(|e| SimError::Mesh(format!("{e:?}")))
}

impl Scene {
    /// Draws a mug and `racks` racks (1 ..= [`MAX_RACKS`]) laid out on the table without
    /// overlap, then turns the whole scene by a random yaw about the world origin.
    pub fn generate(rng: &mut impl Rng, racks: usize) -> Result<Self, SimError> {
        Self::generate_with_mug(rng, racks, None)
    }

    /// [`Scene::generate`] with `mug` in place of a procedural one when given (a mesh mug,
    /// [`Mug::from_mesh`]); the racks' pegs are thinned to what its handle passes.
    pub fn generate_with_mug(
        rng: &mut impl Rng,
        racks: usize,
        mug: Option<&Mug>,
    ) -> Result<Self, SimError> {
        if racks == 0 || racks > MAX_RACKS {
            return Err(SimError::InvalidParameter(format!(
                "racks must be 1..={MAX_RACKS}, got {racks}"
            )));
        }
        let mug = match mug {
            Some(m) => m.clone(),
            None => Mug::new(MugParams::sample(rng))?,
        };
        let mut drawn = Vec::with_capacity(racks);
        for _ in 0..racks {
            drawn.push(draw_rack(rng, &mug)?);
        }
        // The whole scene's yaw is drawn first so the overlap test sees the final boxes.
        let scene_yaw =
            Isometry3::rotation(Vector3::z() * rng.random_range(0.0..std::f64::consts::TAU));
        for restart in 0..LAYOUT_RESTARTS {
            let half_m = 0.2 * (racks as f64).sqrt() * (1.0 + 0.25 * restart as f64);
            let mut placed: Vec<PlacedRack> = Vec::new();
            let mut boxes: Vec<Aabb> = Vec::new();
            for (rack, along) in &drawn {
                let mut done = false;
                for _ in 0..PLACE_TRIES {
                    let yaw = rng.random_range(0.0..std::f64::consts::TAU);
                    let (x, y) = if placed.is_empty() {
                        (0.0, 0.0)
                    } else {
                        (
                            rng.random_range(-half_m..half_m),
                            rng.random_range(-half_m..half_m),
                        )
                    };
                    let world_from_rack =
                        scene_yaw * Isometry3::new(Vector3::new(x, y, 0.0), Vector3::z() * yaw);
                    let b = keep_out(&mug, rack, along, &world_from_rack);
                    if boxes.iter().all(|other| !other.intersects(&b)) {
                        boxes.push(b);
                        placed.push(PlacedRack {
                            rack: rack.clone(),
                            world_from_rack,
                            hang_along_m: along.clone(),
                        });
                        done = true;
                        break;
                    }
                }
                if !done {
                    break;
                }
            }
            if placed.len() == racks {
                // Centre the layout on the origin (a shift keeps the boxes apart).
                let centre = placed
                    .iter()
                    .map(|p| p.world_from_rack.translation.vector)
                    .sum::<Vector3<f64>>()
                    / racks as f64;
                let shift = Isometry3::translation(-centre.x, -centre.y, 0.0);
                for p in &mut placed {
                    p.world_from_rack = shift * p.world_from_rack;
                }
                return Ok(Self { mug, racks: placed });
            }
        }
        Err(SimError::Layout(format!(
            "could not lay out {racks} racks without overlap"
        )))
    }

    /// Every valid placement: the mug hanging on each peg of each rack, in rack then peg order.
    pub fn hangs(&self) -> Vec<Hang> {
        let mut out = Vec::new();
        for (i, placed) in self.racks.iter().enumerate() {
            for (k, (peg, along)) in placed
                .rack
                .pegs
                .iter()
                .zip(&placed.hang_along_m)
                .enumerate()
            {
                out.push(Hang {
                    name: format!("rack{i}/peg{k}"),
                    rack: i,
                    peg: k,
                    world_from_mug: placed.world_from_rack
                        * rack_from_mug_hanging(&self.mug, peg, *along),
                });
            }
        }
        out
    }

    /// Each rack's mesh in the world frame, named `rack{i}`.
    pub fn rack_meshes(&self) -> Vec<(String, SurfaceMesh)> {
        self.racks
            .iter()
            .enumerate()
            .map(|(i, p)| {
                (
                    format!("rack{i}"),
                    p.rack.mesh.transformed(&p.world_from_rack),
                )
            })
            .collect()
    }

    /// Keep-out boxes (padded) of all racks, world frame.
    pub fn keep_out_boxes(&self) -> Vec<Aabb> {
        self.racks
            .iter()
            .map(|p| keep_out(&self.mug, &p.rack, &p.hang_along_m, &p.world_from_rack))
            .collect()
    }

    /// Centre of the racks on the table (world frame).
    pub fn centre_m(&self) -> Point3<f64> {
        let n = self.racks.len().max(1) as f64;
        Point3::from(
            self.racks
                .iter()
                .map(|p| p.world_from_rack.translation.vector)
                .sum::<Vector3<f64>>()
                / n,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn racks_do_not_overlap_and_hangs_sit_on_their_pegs() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for n in 1..=4 {
            let scene = Scene::generate(&mut rng, n).expect("layout");
            assert_eq!(scene.racks.len(), n);
            let boxes = scene.keep_out_boxes();
            for i in 0..n {
                for j in i + 1..n {
                    assert!(!boxes[i].intersects(&boxes[j]), "racks {i} and {j} overlap");
                }
            }
            for hang in scene.hangs() {
                let placed = &scene.racks[hang.rack];
                let peg = &placed.rack.pegs[hang.peg];
                // The handle's hole axis (mug +y through the peg point) is the peg axis.
                let h = scene.mug.peg_axis_point_m(peg.radius_m, HANG_GAP_M);
                let rack_from_mug = placed.world_from_rack.inverse() * hang.world_from_mug;
                let on_axis = rack_from_mug * h;
                let off = (on_axis - peg.root_m).cross(&peg.direction);
                assert!(off.norm() < 1e-9, "{}", off.norm());
                let y = rack_from_mug * Vector3::y();
                assert!((y - peg.direction.into_inner()).norm() < 1e-9);
                // The centre of mass hangs below the peg.
                assert!((rack_from_mug * scene.mug.center_of_mass_m).z < on_axis.z);
            }
        }
    }

    #[test]
    fn zero_or_too_many_racks_are_errors() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        assert!(Scene::generate(&mut rng, 0).is_err());
        assert!(Scene::generate(&mut rng, MAX_RACKS + 1).is_err());
    }
}
