//! Where a peg goes through a mug's handle, measured from the mesh alone, for mugs given as
//! meshes rather than built from parameters ([`super::mug::Mug::from_mesh`]).
//!
//! - **The hole axis** is the viewing direction along which the mesh's silhouette encloses the
//!   largest empty region: looking through the handle, its opening is a hole in the silhouette;
//!   tilted, the handle's own depth closes it. A coarse search over the half sphere, then a
//!   finer search in a cone around the best direction. Near its peak the opening's area is flat
//!   to a few degrees (the handle's tube is round), so the axis is then set by the mug's mirror
//!   symmetry: the normal of the plane through the centre of mass that maps the surface onto
//!   itself best, searched within that cone. (A mug whose handle is not mirror symmetric keeps
//!   the plane closest to it.)
//! - **The opening** is that region, rasterised at [`FINE_PIXEL_M`], with each pixel's clearance
//!   (its distance to the silhouette).
//! - **Where a peg rests:** a mug hangs with its centre of mass as low under the peg as it can
//!   get, so a peg of radius r rests at the opening's point farthest from the centre of mass
//!   among those with clearance ≥ r + gap.
//!
//! Frames: the measurement returns `canonical_from_given`, a rotation that takes the mesh's own
//! frame to the frame the procedural mugs use: the hole axis along +y, the handle on +x (from
//! the centre of mass towards the opening), z = x × y. Metres throughout.

use nalgebra::{Matrix3, Point3, Rotation3, Vector3};

use parry3d::math::Vector;
use parry3d::query::PointQuery;
use parry3d::shape::TriMesh;

use super::glam_convert::{vec_from_point, vec_from_vector};
use super::penetration::surface_samples_spaced;
use super::surface_mesh::SurfaceMesh;
use super::SimError;

/// Pixel size of the coarse direction search, metres.
const COARSE_PIXEL_M: f64 = 0.0015;
/// Directions of the coarse search over the half sphere.
const COARSE_DIRECTIONS: usize = 600;
/// The refining search: cone half-angle (radians), directions in it, pixel size (metres).
const REFINE_STAGE: (f64, usize, f64) = (0.2, 200, 0.0007);
/// Spacing of the surface samples the mirror-symmetry score compares, metres.
const SYMMETRY_SPACING_M: f64 = 0.006;
/// A reflected sample farther than this from the surface counts as this far, metres (so a logo
/// or a chip does not pull the plane).
const SYMMETRY_CAP_M: f64 = 0.005;
/// Step sizes (radians) of the mirror plane's pattern search.
const SYMMETRY_STEPS_RAD: [f64; 4] = [0.05, 0.015, 0.004, 0.001];
/// Pixel size of the final opening, metres.
pub const FINE_PIXEL_M: f64 = 0.0004;
/// A pixel counts as covered when its centre lies within this many pixels of a triangle (so
/// that thin triangles seen edge-on leave no gaps).
const COVER_PIXELS: f64 = 0.55;
/// The smallest opening that counts as a handle's, m² (a 1 cm × 1 cm hole).
pub const MIN_OPENING_M2: f64 = 1e-4;
/// Vertices within this distance of the opening (seen along the hole axis) set its mid-plane.
const RIM_M: f64 = 0.002;

/// A mug handle's opening as measured, in the canonical mug frame (hole axis +y).
#[derive(Clone, Debug, PartialEq)]
pub struct HandleHole {
    /// The opening's pixels: centre `(x, z)` in the canonical frame, metres, and clearance
    /// (distance to the silhouette), metres.
    pixels: Vec<([f64; 2], f64)>,
    /// The opening's mid-plane along the hole axis (canonical y), metres.
    mid_y_m: f64,
}

/// The result of [`measure`]: the rotation to the canonical frame, and the opening in it.
#[derive(Clone, Debug)]
pub struct Measured {
    /// Rotation from the given mesh's frame to the canonical mug frame.
    pub canonical_from_given: Rotation3<f64>,
    /// The opening, canonical frame.
    pub hole: HandleHole,
}

impl HandleHole {
    /// The same opening in a frame shifted by `t` (canonical axes, metres).
    pub fn translated(&self, t: &Vector3<f64>) -> Self {
        Self {
            pixels: self
                .pixels
                .iter()
                .map(|(c, clearance)| ([c[0] + t.x, c[1] + t.z], *clearance))
                .collect(),
            mid_y_m: self.mid_y_m + t.y,
        }
    }

    /// The largest peg radius (metres) that passes the opening with `gap_m` clearance.
    pub fn max_peg_radius_m(&self, gap_m: f64) -> f64 {
        self.pixels.iter().map(|p| p.1).fold(0.0, f64::max) - gap_m
    }

    /// Where the axis of a peg of `peg_radius_m` lies (canonical frame, metres) when the mug
    /// hangs on it with `gap_m` clearance and its centre of mass `com_m` (canonical frame) as low
    /// as the opening allows: the point of clearance ≥ r + gap farthest from the centre of mass,
    /// seen along the hole axis. A peg too thick for the opening gets its widest point.
    pub fn peg_axis_point_m(
        &self,
        peg_radius_m: f64,
        gap_m: f64,
        com_m: &Point3<f64>,
    ) -> Point3<f64> {
        let need = peg_radius_m + gap_m;
        let far = |p: &&([f64; 2], f64)| (p.0[0] - com_m.x).hypot(p.0[1] - com_m.z);
        let best = self
            .pixels
            .iter()
            .filter(|p| p.1 >= need)
            .max_by(|a, b| far(a).total_cmp(&far(b)))
            .or_else(|| self.pixels.iter().max_by(|a, b| a.1.total_cmp(&b.1)));
        let [x, z] = best.map_or([0.0, 0.0], |p| p.0);
        Point3::new(x, self.mid_y_m, z)
    }
}

/// An orthonormal basis `(e1, e2)` of the plane across `d`.
fn across(d: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if d.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = d.cross(&helper).normalize();
    (e1, d.cross(&e1))
}

/// The mesh's silhouette seen along one direction, as covered pixels.
struct Silhouette {
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    origin: [f64; 2],
    pixel_m: f64,
    width: usize,
    height: usize,
    covered: Vec<bool>,
}

impl Silhouette {
    fn new(mesh: &SurfaceMesh, d: &Vector3<f64>, pixel_m: f64) -> Self {
        let (e1, e2) = across(d);
        let flat: Vec<[f64; 2]> = mesh
            .vertices_m
            .iter()
            .map(|p| [p.coords.dot(&e1), p.coords.dot(&e2)])
            .collect();
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for p in &flat {
            for a in 0..2 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        // Two empty pixels of border all round.
        let origin = [lo[0] - 2.0 * pixel_m, lo[1] - 2.0 * pixel_m];
        let width = ((hi[0] - lo[0]) / pixel_m).ceil() as usize + 5;
        let height = ((hi[1] - lo[1]) / pixel_m).ceil() as usize + 5;
        let mut covered = vec![false; width * height];
        let reach = COVER_PIXELS * pixel_m;
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| flat[i as usize]);
            let x0 = a[0].min(b[0]).min(c[0]) - reach;
            let x1 = a[0].max(b[0]).max(c[0]) + reach;
            let y0 = a[1].min(b[1]).min(c[1]) - reach;
            let y1 = a[1].max(b[1]).max(c[1]) + reach;
            let i0 = (((x0 - origin[0]) / pixel_m - 0.5).ceil().max(0.0)) as usize;
            let i1 = (((x1 - origin[0]) / pixel_m - 0.5).floor() as usize).min(width - 1);
            let j0 = (((y0 - origin[1]) / pixel_m - 0.5).ceil().max(0.0)) as usize;
            let j1 = (((y1 - origin[1]) / pixel_m - 0.5).floor() as usize).min(height - 1);
            for j in j0..=j1 {
                let py = origin[1] + (j as f64 + 0.5) * pixel_m;
                for i in i0..=i1 {
                    let cell = j * width + i;
                    if covered[cell] {
                        continue;
                    }
                    let px = origin[0] + (i as f64 + 0.5) * pixel_m;
                    if near_triangle([px, py], a, b, c, reach) {
                        covered[cell] = true;
                    }
                }
            }
        }
        Self {
            e1,
            e2,
            origin,
            pixel_m,
            width,
            height,
            covered,
        }
    }

    fn centre(&self, cell: usize) -> [f64; 2] {
        let (i, j) = (cell % self.width, cell / self.width);
        [
            self.origin[0] + (i as f64 + 0.5) * self.pixel_m,
            self.origin[1] + (j as f64 + 0.5) * self.pixel_m,
        ]
    }

    /// The empty regions the silhouette encloses (4-connected; not reachable from the border),
    /// largest first.
    fn enclosed(&self) -> Vec<Vec<usize>> {
        let (w, h) = (self.width, self.height);
        // 0 = unvisited, 1 = outside, 2 = enclosed (assigned to a region).
        let mut state = vec![0u8; w * h];
        let mut stack = Vec::new();
        for i in 0..w {
            stack.push(i);
            stack.push((h - 1) * w + i);
        }
        for j in 0..h {
            stack.push(j * w);
            stack.push(j * w + w - 1);
        }
        let neighbours = |cell: usize| {
            let (i, j) = (cell % w, cell / w);
            let mut out = [usize::MAX; 4];
            if i > 0 {
                out[0] = cell - 1;
            }
            if i + 1 < w {
                out[1] = cell + 1;
            }
            if j > 0 {
                out[2] = cell - w;
            }
            if j + 1 < h {
                out[3] = cell + w;
            }
            out
        };
        while let Some(cell) = stack.pop() {
            if self.covered[cell] || state[cell] != 0 {
                continue;
            }
            state[cell] = 1;
            stack.extend(neighbours(cell).into_iter().filter(|&n| n != usize::MAX));
        }
        let mut regions = Vec::new();
        for start in 0..w * h {
            if self.covered[start] || state[start] != 0 {
                continue;
            }
            let mut region = Vec::new();
            stack.push(start);
            while let Some(cell) = stack.pop() {
                if self.covered[cell] || state[cell] != 0 {
                    continue;
                }
                state[cell] = 2;
                region.push(cell);
                stack.extend(neighbours(cell).into_iter().filter(|&n| n != usize::MAX));
            }
            regions.push(region);
        }
        regions.sort_by_key(|r| std::cmp::Reverse(r.len()));
        regions
    }

    fn largest_opening_m2(&self) -> f64 {
        self.enclosed()
            .first()
            .map_or(0.0, |r| r.len() as f64 * self.pixel_m * self.pixel_m)
    }
}

/// Whether `p` lies within `reach` of the triangle `abc` (2-D).
fn near_triangle(p: [f64; 2], a: [f64; 2], b: [f64; 2], c: [f64; 2], reach: f64) -> bool {
    let edge =
        |u: [f64; 2], v: [f64; 2]| (v[0] - u[0]) * (p[1] - u[1]) - (v[1] - u[1]) * (p[0] - u[0]);
    let (s0, s1, s2) = (edge(a, b), edge(b, c), edge(c, a));
    if (s0 >= 0.0 && s1 >= 0.0 && s2 >= 0.0) || (s0 <= 0.0 && s1 <= 0.0 && s2 <= 0.0) {
        return true;
    }
    let seg = |u: [f64; 2], v: [f64; 2]| {
        let d = [v[0] - u[0], v[1] - u[1]];
        let len2 = d[0] * d[0] + d[1] * d[1];
        let t = if len2 > 0.0 {
            (((p[0] - u[0]) * d[0] + (p[1] - u[1]) * d[1]) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (p[0] - u[0] - t * d[0]).hypot(p[1] - u[1] - t * d[1])
    };
    seg(a, b) <= reach || seg(b, c) <= reach || seg(c, a) <= reach
}

/// Directions within `cone_rad` of `axis` (Fibonacci spiral on the cap), `axis` first; or over
/// the half sphere z ≥ 0 when `axis` is `None`.
fn directions(axis: Option<&Vector3<f64>>, cone_rad: f64, n: usize) -> Vec<Vector3<f64>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let (z, e1, e2, min_cos) = match axis {
        Some(a) => {
            let (e1, e2) = across(a);
            (*a, e1, e2, cone_rad.cos())
        }
        None => (Vector3::z(), Vector3::x(), Vector3::y(), 0.0),
    };
    let mut out: Vec<Vector3<f64>> = axis.into_iter().copied().collect();
    for i in 0..n {
        let c = 1.0 - (1.0 - min_cos) * (i as f64 + 0.5) / n as f64;
        let s = (1.0 - c * c).max(0.0).sqrt();
        let phi = golden * i as f64;
        out.push((z * c + e1 * (s * phi.cos()) + e2 * (s * phi.sin())).normalize());
    }
    out
}

/// The direction of the largest opening among `candidates`, and that opening's area (m²).
fn best_direction(
    mesh: &SurfaceMesh,
    candidates: &[Vector3<f64>],
    pixel_m: f64,
) -> (Vector3<f64>, f64) {
    let mut best = (candidates[0], -1.0);
    for d in candidates {
        let area = Silhouette::new(mesh, d, pixel_m).largest_opening_m2();
        if area > best.1 {
            best = (*d, area);
        }
    }
    best
}

/// The normal near `start` (within `cone_rad`) of the plane through `com` that best maps the
/// surface onto itself: the mean capped distance of the reflected samples, minimised by a
/// pattern search over two tilts.
fn mirror_normal(
    mesh: &SurfaceMesh,
    com: &Vector3<f64>,
    start: &Vector3<f64>,
    cone_rad: f64,
) -> Vector3<f64> {
    let vertices: Vec<Vector> = mesh.vertices_m.iter().map(vec_from_point).collect();
    let Ok(surface) = TriMesh::new(vertices, mesh.triangles.clone()) else {
        return *start;
    };
    let probes = surface_samples_spaced(mesh, SYMMETRY_SPACING_M);
    let score = |n: &Vector3<f64>| {
        probes
            .iter()
            .map(|p| {
                let r = p.coords - n * (2.0 * n.dot(&(p.coords - com)));
                let q = vec_from_vector(&r);
                let projected = surface.project_local_point(q, false);
                f64::from((projected.point - q).length()).min(SYMMETRY_CAP_M)
            })
            .sum::<f64>()
            / probes.len() as f64
    };
    let (e1, e2) = across(start);
    let at = |a: f64, b: f64| (start + e1 * a.tan() + e2 * b.tan()).normalize();
    let (mut a, mut b) = (0.0, 0.0);
    let mut best = score(start);
    for step in SYMMETRY_STEPS_RAD {
        loop {
            let mut moved = false;
            for (da, db) in [(step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)] {
                let (na, nb) = (a + da, b + db);
                if na.hypot(nb) > cone_rad {
                    continue;
                }
                let s = score(&at(na, nb));
                if s < best {
                    (a, b, best, moved) = (na, nb, s, true);
                }
            }
            if !moved {
                break;
            }
        }
    }
    at(a, b)
}

/// Measures the handle's opening of a mug `mesh` (its own frame, metres) whose centre of mass is
/// `com_m` (same frame). Fails when no direction shows an opening of at least
/// [`MIN_OPENING_M2`]: a mug without a handle one can hang it by.
pub fn measure(mesh: &SurfaceMesh, com_m: &Point3<f64>) -> Result<Measured, SimError> {
    if mesh.triangles.is_empty() {
        return Err(SimError::Mesh("the mug mesh has no triangles".into()));
    }
    let (coarse, _) = best_direction(
        mesh,
        &directions(None, 0.0, COARSE_DIRECTIONS),
        COARSE_PIXEL_M,
    );
    let (cone, n, pixel_m) = REFINE_STAGE;
    let (d, area) = best_direction(mesh, &directions(Some(&coarse), cone, n), pixel_m);
    if area < MIN_OPENING_M2 {
        return Err(SimError::Mesh(format!(
            "no handle opening found: the largest hole seen through the mesh is {:.1} cm² (at least {:.1} cm² needed)",
            area.max(0.0) * 1e4,
            MIN_OPENING_M2 * 1e4
        )));
    }
    let d = mirror_normal(mesh, &com_m.coords, &d, cone);
    let silhouette = Silhouette::new(mesh, &d, FINE_PIXEL_M);
    let regions = silhouette.enclosed();
    let Some(region) = regions.first() else {
        return Err(SimError::Mesh(
            "no handle opening found at the fine resolution".into(),
        ));
    };
    let px = silhouette.pixel_m;
    // The covered pixels bordering the opening (8-neighbourhood): the nearest covered pixel to
    // any opening pixel is one of them.
    let w = silhouette.width;
    let mut border = Vec::new();
    for &cell in region {
        let (i, j) = ((cell % w) as isize, (cell / w) as isize);
        for (di, dj) in [
            (-1, -1),
            (0, -1),
            (1, -1),
            (-1, 0),
            (1, 0),
            (-1, 1),
            (0, 1),
            (1, 1),
        ] {
            let n = ((j + dj) as usize) * w + (i + di) as usize;
            if silhouette.covered[n] {
                border.push(silhouette.centre(n));
            }
        }
    }
    border.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    border.dedup();
    let flat_com = [
        com_m.coords.dot(&silhouette.e1),
        com_m.coords.dot(&silhouette.e2),
    ];
    let centres: Vec<[f64; 2]> = region.iter().map(|&c| silhouette.centre(c)).collect();
    let mean = centres
        .iter()
        .fold([0.0, 0.0], |s, c| [s[0] + c[0], s[1] + c[1]]);
    let mean = [
        mean[0] / centres.len() as f64,
        mean[1] / centres.len() as f64,
    ];
    // Canonical axes: y along the hole axis, x from the centre of mass towards the opening.
    let towards = silhouette.e1 * (mean[0] - flat_com[0]) + silhouette.e2 * (mean[1] - flat_com[1]);
    if towards.norm() < 1e-6 {
        return Err(SimError::Mesh(
            "the handle opening is centred on the centre of mass: not a mug handle".into(),
        ));
    }
    let x = towards.normalize();
    let y = d;
    let z = x.cross(&y);
    let canonical_from_given = Rotation3::from_matrix_unchecked(Matrix3::from_rows(&[
        x.transpose(),
        y.transpose(),
        z.transpose(),
    ]));
    // The opening's mid-plane: the vertices seen within RIM_M of it.
    let rim = (RIM_M / px).ceil() as isize;
    let mut near = vec![false; silhouette.covered.len()];
    for &cell in region {
        let (i, j) = ((cell % w) as isize, (cell / w) as isize);
        for dj in -rim..=rim {
            for di in -rim..=rim {
                let (ni, nj) = (i + di, j + dj);
                if ni >= 0 && nj >= 0 && (ni as usize) < w && (nj as usize) < silhouette.height {
                    near[nj as usize * w + ni as usize] = true;
                }
            }
        }
    }
    let mut depths = Vec::new();
    for p in &mesh.vertices_m {
        let f = [p.coords.dot(&silhouette.e1), p.coords.dot(&silhouette.e2)];
        let i = ((f[0] - silhouette.origin[0]) / px).floor();
        let j = ((f[1] - silhouette.origin[1]) / px).floor();
        if i >= 0.0
            && j >= 0.0
            && (i as usize) < w
            && (j as usize) < silhouette.height
            && near[j as usize * w + i as usize]
        {
            depths.push(p.coords.dot(&d));
        }
    }
    let mid_y_m = if depths.is_empty() {
        com_m.coords.dot(&d)
    } else {
        depths.iter().sum::<f64>() / depths.len() as f64
    };
    // Opening pixels in the canonical frame's xz plane, with their clearance.
    let to_canonical = |f: [f64; 2]| {
        let p = silhouette.e1 * f[0] + silhouette.e2 * f[1];
        [p.dot(&x), p.dot(&z)]
    };
    let pixels = centres
        .iter()
        .map(|c| {
            let nearest = border
                .iter()
                .map(|b| (b[0] - c[0]).hypot(b[1] - c[1]))
                .fold(f64::INFINITY, f64::min);
            (to_canonical(*c), (nearest - 0.5 * px).max(0.0))
        })
        .collect();
    Ok(Measured {
        canonical_from_given,
        hole: HandleHole { pixels, mid_y_m },
    })
}

#[cfg(test)]
mod tests {
    use super::super::mug::{Mug, MugParams};
    use super::super::surface_mesh::revolve;
    use super::*;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_motion(rng: &mut impl Rng) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.5..0.5),
                rng.random_range(0.0..0.5),
            ),
            UnitQuaternion::from_scaled_axis(Vector3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
            )),
        )
    }

    /// Procedural mugs moved by random rigid motions: the measured hole axis is the mug's y,
    /// the opening passes the peg the D-shape allows, and a peg rests against the bow.
    #[test]
    fn measures_procedural_handles_in_any_pose() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..3 {
            let params = MugParams::sample(&mut rng);
            let mug = Mug::new(params.clone()).expect("mug");
            let given_from_mug = random_motion(&mut rng);
            let m = Mug::from_mesh("p", &mug.mesh.transformed(&given_from_mug)).expect("measured");
            // The measured mug frame's axes, seen in the procedural mug's frame.
            let mug_from_measured = given_from_mug.inverse()
                * m.mesh_pose_in_given().expect("a mesh mug knows its pose");
            let y = mug_from_measured.rotation * Vector3::y();
            let x = mug_from_measured.rotation * Vector3::x();
            assert!(
                y.dot(&Vector3::y()).abs() > 1.5f64.to_radians().cos(),
                "hole axis {y:?}"
            );
            // x points from the centre of mass to the opening: towards the handle, tilted up or
            // down by where the centre of mass sits.
            assert!(x.x > 0.8 && x.y.abs() < 0.03, "handle direction {x:?}");
            // The largest circle in the D-shaped opening: half its smaller side.
            let fits = params.handle_height_m.min(params.handle_width_m) / 2.0 - 0.002;
            assert!(
                (m.max_peg_radius_m(0.002) - fits).abs() < 0.001,
                "{} vs {fits}",
                m.max_peg_radius_m(0.002)
            );
            // An 8 mm peg rests against the inside of the bow.
            let rest = mug_from_measured * m.peg_axis_point_m(0.008, 0.002);
            let bow_inner_x = params.body_radius_m + params.handle_width_m;
            let from_bow_centre = (rest.x - (bow_inner_x - params.handle_height_m / 2.0))
                .hypot(rest.z - params.handle_center_z_m);
            let fits_circle = params.handle_height_m / 2.0 - 0.010;
            assert!(
                rest.x > params.body_radius_m + 0.010
                    && (from_bow_centre - fits_circle).abs() < 0.0015
                    || rest.x > bow_inner_x - 0.0115,
                "{rest:?} {params:?}"
            );
            assert!(rest.y.abs() < 0.001, "mid-plane {rest:?}");
        }
    }

    /// The measurement depends on the mesh only: the same mug in two poses gives the same mug
    /// frame, vertex for vertex.
    #[test]
    fn the_mug_frame_does_not_depend_on_the_given_pose() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mug = Mug::new(MugParams::sample(&mut rng)).expect("mug");
        let (ga, gb) = (random_motion(&mut rng), random_motion(&mut rng));
        let a = Mug::from_mesh("a", &mug.mesh.transformed(&ga)).expect("a");
        let b = Mug::from_mesh("b", &mug.mesh.transformed(&gb)).expect("b");
        let (ma, mb) = (ga.inverse(), gb.inverse());
        let worst = a
            .mesh
            .vertices_m
            .iter()
            .zip(&b.mesh.vertices_m)
            .map(|(p, q)| (p - q).norm())
            .fold(0.0, f64::max);
        // The same mug frame, seen from the procedural mug's.
        let fa = ma * a.mesh_pose_in_given().expect("pose");
        let fb = mb * b.mesh_pose_in_given().expect("pose");
        assert!(fa.rotation.angle_to(&fb.rotation) < 0.2f64.to_radians());
        assert!(worst < 0.001, "{worst}");
        let (pa, pb) = (
            a.peg_axis_point_m(0.008, 0.002),
            b.peg_axis_point_m(0.008, 0.002),
        );
        assert!((pa - pb).norm() < 0.001, "{pa:?} {pb:?}");
    }

    /// A cup without a handle (or a solid) has nothing to hang it by.
    #[test]
    fn a_cup_without_a_handle_is_refused() {
        let profile = [
            (0.0, 0.0),
            (0.04, 0.0),
            (0.04, 0.1),
            (0.035, 0.1),
            (0.035, 0.005),
            (0.0, 0.005),
        ];
        let cup = revolve(&profile, 28);
        let e = Mug::from_mesh("cup", &cup)
            .expect_err("no handle")
            .to_string();
        assert!(e.contains("no handle opening"), "{e}");
        let tiny = cup.transformed(&Isometry3::identity());
        let tiny = SurfaceMesh {
            vertices_m: tiny.vertices_m.iter().map(|p| p * 0.01).collect(),
            triangles: tiny.triangles,
        };
        let e = Mug::from_mesh("tiny", &tiny)
            .expect_err("too small")
            .to_string();
        assert!(e.contains("m across"), "{e}");
    }
}
