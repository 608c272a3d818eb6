//! Point clouds of scene objects: area-weighted surface sampling (the fast path used for
//! training), and what 4 virtual depth cameras around the table see (as in NDF), used for
//! episodes. World frame, metres.

use nalgebra::{Point3, Vector3};
use parry3d::math::Pose;
use parry3d::query::{Ray, RayCast};
use rand::Rng;

use super::glam_convert::{vec_from_point, vec_from_vector};
use super::surface_mesh::SurfaceMesh;

/// Camera distance from the scene centre, horizontally, metres.
pub const CAMERA_DISTANCE_M: f64 = 1.2;
/// Camera height above the table, metres.
pub const CAMERA_HEIGHT_M: f64 = 0.8;
/// Number of cameras, evenly spaced in azimuth (first at 45°).
pub const CAMERA_COUNT: usize = 4;

/// A surface sample: point and outward unit normal.
#[derive(Clone, Copy, Debug)]
pub struct SurfacePoint {
    /// Metres.
    pub point_m: Point3<f64>,
    /// Outward unit normal of the triangle it lies on.
    pub normal: Vector3<f64>,
}

/// `n` points drawn uniformly over the surface of `mesh` (each triangle with probability
/// proportional to its area, then uniformly inside it). Same frame as the mesh.
pub fn sample_surface(mesh: &SurfaceMesh, n: usize, rng: &mut impl Rng) -> Vec<SurfacePoint> {
    let mut cumulative = Vec::with_capacity(mesh.triangles.len());
    let mut total = 0.0;
    for t in &mesh.triangles {
        total += mesh.triangle_area_m2(t);
        cumulative.push(total);
    }
    if total <= 0.0 || n == 0 {
        return Vec::new();
    }
    (0..n)
        .map(|_| {
            let x = rng.random_range(0.0..total);
            let i = cumulative
                .partition_point(|&c| c <= x)
                .min(cumulative.len() - 1);
            let [a, b, c] = mesh.corners(&mesh.triangles[i]);
            let (r1, r2): (f64, f64) = (rng.random(), rng.random());
            let s = r1.sqrt();
            let point_m = Point3::from(
                a.coords * (1.0 - s) + b.coords * (s * (1.0 - r2)) + c.coords * (s * r2),
            );
            let normal = (b - a).cross(&(c - a));
            let normal = if normal.norm() > 0.0 {
                normal.normalize()
            } else {
                Vector3::z()
            };
            SurfacePoint { point_m, normal }
        })
        .collect()
}

/// The virtual cameras' positions for a scene centred at `centre`.
pub fn camera_positions(centre: &Point3<f64>) -> Vec<Point3<f64>> {
    (0..CAMERA_COUNT)
        .map(|k| {
            let a = std::f64::consts::FRAC_PI_4
                + std::f64::consts::TAU * k as f64 / CAMERA_COUNT as f64;
            Point3::new(
                centre.x + CAMERA_DISTANCE_M * a.cos(),
                centre.y + CAMERA_DISTANCE_M * a.sin(),
                CAMERA_HEIGHT_M,
            )
        })
        .collect()
}

/// What the depth cameras see: for each object (world-frame meshes), `samples_per_object[i]`
/// area-weighted surface samples, kept when at least one camera sees them: the surface faces
/// the camera and nothing (of any object) lies on the ray between the camera and the point
/// (1.5 mm tolerance). Returns one list of visible points (metres, world frame) per object.
pub fn camera_view(
    objects: &[SurfaceMesh],
    samples_per_object: &[usize],
    cameras: &[Point3<f64>],
    rng: &mut impl Rng,
) -> Vec<Vec<Point3<f64>>> {
    let shapes: Vec<Option<parry3d::shape::TriMesh>> = objects
        .iter()
        .map(|m| super::scene::parry_mesh(m).ok())
        .collect();
    objects
        .iter()
        .zip(samples_per_object)
        .map(|(mesh, &n)| {
            sample_surface(mesh, n, rng)
                .into_iter()
                .filter(|s| {
                    cameras.iter().any(|cam| {
                        let to_cam = cam - s.point_m;
                        let dist = to_cam.norm();
                        if s.normal.dot(&to_cam) <= 0.0 {
                            return false;
                        }
                        let dir = -to_cam / dist;
                        let ray = Ray::new(vec_from_point(cam), vec_from_vector(&dir));
                        let limit = (dist - 0.0015) as f32;
                        !shapes
                            .iter()
                            .flatten()
                            .any(|shape| shape.intersects_ray(&Pose::IDENTITY, &ray, limit))
                    })
                })
                .map(|s| s.point_m)
                .collect()
        })
        .collect()
}
