//! The procedural mug family: a cup (a closed shell with a bottom and a wall thickness) and a
//! handle that is a closed loop (a D-shaped tube whose ends are buried in the wall) you can hang
//! on a peg.
//!
//! Mug frame: origin at the centre of the bottom, +z along the body axis (opening up), the handle
//! on +x, the handle's hole axis along y. Metres.

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::Rng;

use super::handle_hole::{measure, HandleHole};
use super::surface_mesh::{connected_components, revolve, subdivide, tube, SurfaceMesh};
use super::SimError;

/// Outer body radius range (metres).
pub const BODY_RADIUS_M: (f64, f64) = (0.035, 0.05);
/// Body height range (metres).
pub const HEIGHT_M: (f64, f64) = (0.07, 0.12);
/// Wall thickness range (metres).
pub const WALL_M: (f64, f64) = (0.003, 0.006);
/// Bottom thickness range (metres).
pub const BOTTOM_M: (f64, f64) = (0.005, 0.010);
/// Handle opening width range: clear distance from the outer wall to the inside of the handle's
/// bow, metres. Wide enough for a 2.5 cm peg plus clearance.
pub const HANDLE_WIDTH_M: (f64, f64) = (0.028, 0.036);
/// Handle opening height range (clear, along z), metres; also limited by the body height.
pub const HANDLE_HEIGHT_M: (f64, f64) = (0.032, 0.060);
/// Handle tube section radius in the handle's plane (its thickness / 2), metres.
pub const HANDLE_TUBE_M: (f64, f64) = (0.0035, 0.006);
/// Handle half width across the handle's plane (along y), metres.
pub const HANDLE_DEPTH_M: (f64, f64) = (0.005, 0.009);
/// Clearance kept between the handle ends and the rim or the bottom (metres).
const HANDLE_END_MARGIN_M: f64 = 0.006;

/// Segments around the body axis.
const BODY_SEGMENTS: usize = 28;
/// Vertices around the handle tube.
const HANDLE_RING: usize = 10;

/// The shape parameters of one mug (metres).
#[derive(Clone, Debug, PartialEq)]
pub struct MugParams {
    /// Outer body radius.
    pub body_radius_m: f64,
    /// Body height (bottom to rim).
    pub height_m: f64,
    /// Wall thickness.
    pub wall_m: f64,
    /// Bottom thickness.
    pub bottom_m: f64,
    /// Clear width of the handle opening (outer wall to the inside of the bow).
    pub handle_width_m: f64,
    /// Clear height of the handle opening.
    pub handle_height_m: f64,
    /// Height of the handle opening's centre above the bottom.
    pub handle_center_z_m: f64,
    /// Tube section radius in the handle's plane.
    pub handle_tube_m: f64,
    /// Tube half width along y.
    pub handle_depth_m: f64,
}

fn uniform(rng: &mut impl Rng, (lo, hi): (f64, f64)) -> f64 {
    if hi <= lo {
        lo
    } else {
        rng.random_range(lo..hi)
    }
}

impl MugParams {
    /// Draws a mug uniformly within the documented ranges (the handle's height and position are
    /// drawn within what the body height allows).
    pub fn sample(rng: &mut impl Rng) -> Self {
        let body_radius_m = uniform(rng, BODY_RADIUS_M);
        let height_m = uniform(rng, HEIGHT_M);
        let wall_m = uniform(rng, WALL_M);
        let bottom_m = uniform(rng, BOTTOM_M);
        let handle_width_m = uniform(rng, HANDLE_WIDTH_M);
        let handle_tube_m = uniform(rng, HANDLE_TUBE_M);
        let handle_depth_m = uniform(rng, HANDLE_DEPTH_M);
        let max_h = HANDLE_HEIGHT_M
            .1
            .min(2.0 * handle_width_m + wall_m)
            .min(height_m - 2.0 * HANDLE_END_MARGIN_M - 4.0 * handle_tube_m);
        let handle_height_m = uniform(rng, (HANDLE_HEIGHT_M.0, max_h));
        let reach = handle_height_m / 2.0 + 2.0 * handle_tube_m + HANDLE_END_MARGIN_M;
        let handle_center_z_m = uniform(rng, (reach, height_m - reach));
        Self {
            body_radius_m,
            height_m,
            wall_m,
            bottom_m,
            handle_width_m,
            handle_height_m,
            handle_center_z_m,
            handle_tube_m,
            handle_depth_m,
        }
    }

    /// Checks the parameters describe a buildable mug (positive sizes, the handle within the
    /// body, the bow at least a half circle away from the wall).
    pub fn validate(&self) -> Result<(), SimError> {
        let all = [
            self.body_radius_m,
            self.height_m,
            self.wall_m,
            self.bottom_m,
            self.handle_width_m,
            self.handle_height_m,
            self.handle_center_z_m,
            self.handle_tube_m,
            self.handle_depth_m,
        ];
        if all.iter().any(|v| !v.is_finite() || *v <= 0.0) {
            return Err(SimError::InvalidParameter(format!(
                "mug parameters must be positive and finite: {self:?}"
            )));
        }
        if self.wall_m >= self.body_radius_m || self.bottom_m >= self.height_m {
            return Err(SimError::InvalidParameter(format!(
                "mug wall {} m / bottom {} m too thick for radius {} m / height {} m",
                self.wall_m, self.bottom_m, self.body_radius_m, self.height_m
            )));
        }
        let reach = self.handle_height_m / 2.0 + 2.0 * self.handle_tube_m;
        if self.handle_center_z_m - reach < 0.0 || self.handle_center_z_m + reach > self.height_m {
            return Err(SimError::InvalidParameter(format!(
                "mug handle (opening {} m at z {} m) does not fit the body height {} m",
                self.handle_height_m, self.handle_center_z_m, self.height_m
            )));
        }
        Ok(())
    }
}

/// Where a mug's handle opening comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum MugShape {
    /// A procedural mug: the opening follows from its parameters.
    Procedural(MugParams),
    /// A mug given as a mesh (e.g. a real mug's OBJ): the opening measured from the mesh
    /// ([`super::handle_hole`]).
    Measured {
        /// A short name for the mug (the mesh file's stem), used in episode names.
        name: String,
        /// The measured opening, mug frame.
        hole: HandleHole,
        /// The given mesh's frame from the mug frame.
        given_from_mug: Isometry3<f64>,
    },
}

/// One built mug: its shape, its mesh in the mug frame, and derived points.
#[derive(Clone, Debug)]
pub struct Mug {
    /// Where the handle's opening comes from.
    pub shape: MugShape,
    /// The mug's surface in the mug frame. Procedural: two closed, outward-oriented
    /// components (body, then handle) whose ends overlap the wall inside its material.
    pub mesh: SurfaceMesh,
    /// Centre of mass (uniform density), mug frame, metres.
    pub center_of_mass_m: Point3<f64>,
}

/// The smallest and largest extent (metres) a mesh may have to be taken as a mug.
pub const MESH_MUG_EXTENT_M: (f64, f64) = (0.03, 0.4);

impl Mug {
    /// Builds the mesh of a mug (≈1.7k triangles).
    pub fn new(params: MugParams) -> Result<Self, SimError> {
        params.validate()?;
        let p = &params;
        let (r, h, t, b) = (p.body_radius_m, p.height_m, p.wall_m, p.bottom_m);
        let wall_rings = ((h / 0.012).ceil() as usize).max(2);
        let mut profile = Vec::new();
        profile.extend(subdivide((0.0, 0.0), (r, 0.0), 3));
        profile.extend(subdivide((r, 0.0), (r, h), wall_rings));
        profile.extend(subdivide((r, h), (r - t, h), 1));
        profile.extend(subdivide((r - t, h), (r - t, b), wall_rings));
        profile.extend(subdivide((r - t, b), (0.0, b), 3));
        profile.push((0.0, b));
        let mut mesh = revolve(&profile, BODY_SEGMENTS);
        mesh.append(&handle_mesh(p));
        let center_of_mass_m = mesh.volume_centroid_m();
        Ok(Self {
            shape: MugShape::Procedural(params),
            mesh,
            center_of_mass_m,
        })
    }

    /// A mug from a mesh in any frame (metres; e.g. [`super::obj_mesh::read_obj_mesh`]), named
    /// `name`. Each connected component is oriented outward, the centre of mass is the enclosed
    /// volume's, and the handle's opening is measured ([`super::handle_hole::measure`]). The
    /// mesh is then turned into the mug frame (hole axis +y, handle on +x) with its centre of
    /// mass at the origin. Fails on a mesh with non-finite or no vertices, a size outside
    /// [`MESH_MUG_EXTENT_M`] (a mesh in millimetres, say), or no opening a peg can pass.
    pub fn from_mesh(name: &str, mesh: &SurfaceMesh) -> Result<Self, SimError> {
        if mesh
            .vertices_m
            .iter()
            .any(|p| !p.coords.iter().all(|c| c.is_finite()))
        {
            return Err(SimError::Mesh(
                "the mug mesh has non-finite vertices".into(),
            ));
        }
        let Some((lo, hi)) = mesh.aabb_m() else {
            return Err(SimError::Mesh("the mug mesh has no vertices".into()));
        };
        let extent_m = (hi - lo).max();
        if !(MESH_MUG_EXTENT_M.0..=MESH_MUG_EXTENT_M.1).contains(&extent_m) {
            return Err(SimError::Mesh(format!(
                "the mug mesh is {extent_m:.4} m across; a mug is {}-{} m (is the mesh in other units? give its scale)",
                MESH_MUG_EXTENT_M.0, MESH_MUG_EXTENT_M.1
            )));
        }
        let mut oriented = SurfaceMesh::default();
        for mut component in connected_components(mesh) {
            component.orient_outward();
            oriented.append(&component);
        }
        let com = oriented.volume_centroid_m();
        let measured = measure(&oriented, &com)?;
        let mug_from_given = Isometry3::from_parts(
            Translation3::from(-(measured.canonical_from_given * com.coords)),
            UnitQuaternion::from_rotation_matrix(&measured.canonical_from_given),
        );
        let mug = Self {
            shape: MugShape::Measured {
                name: name.to_string(),
                hole: measured.hole.translated(&mug_from_given.translation.vector),
                given_from_mug: mug_from_given.inverse(),
            },
            mesh: oriented.transformed(&mug_from_given),
            center_of_mass_m: Point3::origin(),
        };
        if mug.max_peg_radius_m(0.002) < MIN_PEG_RADIUS_M {
            return Err(SimError::Mesh(format!(
                "the handle opening of mug `{name}` passes a peg of at most {:.1} mm radius with 2 mm clearance ({} mm needed)",
                mug.max_peg_radius_m(0.002) * 1e3,
                MIN_PEG_RADIUS_M * 1e3
            )));
        }
        Ok(mug)
    }

    /// A mesh mug from the OBJ file at `path` (one file unit = `scale_m` metres), named by the
    /// file's stem; errors name the file.
    pub fn from_obj_file(path: &std::path::Path, scale_m: f64) -> Result<Self, SimError> {
        let mesh = super::obj_mesh::read_obj_mesh(path, scale_m)?;
        let name = path
            .file_stem()
            .map(|s| {
                s.to_string_lossy().replace(
                    |c: char| !c.is_ascii_alphanumeric() && c != '_' && c != '-',
                    "_",
                )
            })
            .unwrap_or_else(|| "mug".into());
        Self::from_mesh(&name, &mesh).map_err(|e| match e {
            SimError::Mesh(m) => SimError::Mesh(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    /// The mug's name: the mesh's for a mesh mug, `None` for a procedural one.
    pub fn mesh_name(&self) -> Option<&str> {
        match &self.shape {
            MugShape::Procedural(_) => None,
            MugShape::Measured { name, .. } => Some(name),
        }
    }

    /// For a mesh mug, the pose of the mug frame in the given mesh's frame (`given_from_mug`).
    pub fn mesh_pose_in_given(&self) -> Option<Isometry3<f64>> {
        match &self.shape {
            MugShape::Procedural(_) => None,
            MugShape::Measured { given_from_mug, .. } => Some(*given_from_mug),
        }
    }

    /// The point on the handle's hole axis (mug frame) where the axis of a peg of
    /// `peg_radius_m` lies when the peg rests against the inside of the bow with `gap_m`
    /// clearance. The hole axis is +y through this point.
    pub fn peg_axis_point_m(&self, peg_radius_m: f64, gap_m: f64) -> Point3<f64> {
        match &self.shape {
            MugShape::Procedural(p) => {
                let bow_inner_x = p.body_radius_m + p.handle_width_m;
                Point3::new(bow_inner_x - peg_radius_m - gap_m, 0.0, p.handle_center_z_m)
            }
            MugShape::Measured { hole, .. } => {
                hole.peg_axis_point_m(peg_radius_m, gap_m, &self.center_of_mass_m)
            }
        }
    }

    /// The largest peg radius (metres) that fits through the handle opening with `gap_m`
    /// clearance.
    pub fn max_peg_radius_m(&self, gap_m: f64) -> f64 {
        match &self.shape {
            MugShape::Procedural(p) => p.handle_height_m / 2.0 - gap_m,
            MugShape::Measured { hole, .. } => hole.max_peg_radius_m(gap_m),
        }
    }
}

/// The thinnest peg a mesh mug's opening must pass (with 2 mm clearance), metres: the racks'
/// thinnest pegs.
pub const MIN_PEG_RADIUS_M: f64 = 0.004;

/// The handle: a tube along a D-shaped path in the xz plane (straight arms from inside the wall,
/// a half-circle bow), ends capped inside the wall.
fn handle_mesh(p: &MugParams) -> SurfaceMesh {
    let rt = p.handle_tube_m;
    let half = p.handle_height_m / 2.0 + rt; // centre-line half height
    let x_wall = p.body_radius_m - p.wall_m / 2.0; // ends sit in the middle of the wall
    let x_bow = (p.body_radius_m + p.handle_width_m - p.handle_height_m / 2.0).max(x_wall);
    let zc = p.handle_center_z_m;
    let mut path: Vec<Point3<f64>> = Vec::new();
    let arm = x_bow - x_wall;
    let arm_steps = ((arm / 0.01).ceil() as usize).max(1);
    for i in 0..arm_steps {
        path.push(Point3::new(
            x_wall + arm * i as f64 / arm_steps as f64,
            0.0,
            zc + half,
        ));
    }
    let bow_steps = 16;
    for i in 0..=bow_steps {
        let theta =
            std::f64::consts::FRAC_PI_2 - std::f64::consts::PI * i as f64 / bow_steps as f64;
        path.push(Point3::new(
            x_bow + half * theta.cos(),
            0.0,
            zc + half * theta.sin(),
        ));
    }
    for i in 1..=arm_steps {
        path.push(Point3::new(
            x_bow - arm * i as f64 / arm_steps as f64,
            0.0,
            zc - half,
        ));
    }
    path.dedup_by(|a, b| (*a - *b).norm() < 1e-6);
    let n = path.len();
    let normals: Vec<Unit<Vector3<f64>>> = (0..n)
        .map(|i| {
            let tangent = if i == 0 {
                path[1] - path[0]
            } else if i + 1 == n {
                path[n - 1] - path[n - 2]
            } else {
                path[i + 1] - path[i - 1]
            };
            Unit::new_normalize(Vector3::y().cross(&tangent))
        })
        .collect();
    tube(&path, &normals, rt, p.handle_depth_m, HANDLE_RING)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn sampled_mugs_are_valid_small_closed_meshes() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..50 {
            let params = MugParams::sample(&mut rng);
            let mug = Mug::new(params.clone()).expect("valid mug");
            assert!(
                mug.mesh.triangles.len() <= 2200,
                "{}",
                mug.mesh.triangles.len()
            );
            assert!(mug.mesh.signed_volume_m3() > 0.0);
            // The largest peg fits the opening with 2 mm clearance.
            assert!(mug.max_peg_radius_m(0.002) >= 0.0125, "{params:?}");
            // Centre of mass inside the body radius, below the rim.
            let c = mug.center_of_mass_m;
            assert!(c.x.hypot(c.y) < params.body_radius_m && c.z < params.height_m);
            // Every peg axis point lies outside the wall, inside the bow.
            let a = mug.peg_axis_point_m(0.0125, 0.002);
            assert!(a.x - 0.0125 > params.body_radius_m, "{a:?} {params:?}");
        }
    }

    #[test]
    fn bad_parameters_are_rejected() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut params = MugParams::sample(&mut rng);
        params.wall_m = -1.0;
        assert!(Mug::new(params).is_err());
    }
}
