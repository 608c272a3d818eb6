//! Penetration depth of a surface into convex solids, by points: the surface is sampled densely
//! (a barycentric grid on every triangle, spacing ≲ 3 mm on our meshes) and each sample's depth
//! inside a convex hull is exact from the hull's face planes. Robust where GJK/EPA on nearly
//! parallel triangle–face pairs is not (parry 0.31 reports phantom centimetre contacts there).

use nalgebra::Point3;
use parry3d::bounding_volume::Aabb;
use parry3d::math::{Pose, Vector};

use super::glam_convert::{point_from_vec, vec_from_point};
use super::surface_mesh::SurfaceMesh;

/// A convex solid as its face planes `n · p ≤ d` (unit outward normals), and its bounds.
#[derive(Clone, Debug)]
pub struct ConvexPlanes {
    planes: Vec<(Vector, f32)>,
    /// Bounds, same frame as the points it was built from.
    pub aabb: Aabb,
}

impl ConvexPlanes {
    /// The hull of `points`; `None` when they span no volume.
    pub fn hull_of(points: &[Vector]) -> Option<Self> {
        let (vertices, triangles) = parry3d::transformation::try_convex_hull(points).ok()?;
        let hull = SurfaceMesh {
            vertices_m: vertices.iter().map(|v| point_from_vec(*v)).collect(),
            triangles,
        };
        // Orient outward with the hull's own volume sign.
        let sign = if hull.signed_volume_m3() < 0.0 {
            -1.0
        } else {
            1.0
        };
        if hull.signed_volume_m3().abs() < 1e-12 {
            return None;
        }
        let planes = hull
            .triangles
            .iter()
            .filter_map(|t| {
                let [a, b, c] = hull.corners(t);
                let n = (b - a).cross(&(c - a)) * sign;
                let norm = n.norm();
                (norm > 1e-12).then(|| {
                    let n = n / norm;
                    let n = Vector::new(n.x as f32, n.y as f32, n.z as f32);
                    (n, n.dot(vec_from_point(&a)))
                })
            })
            .collect();
        Some(Self {
            planes,
            aabb: Aabb::from_points(points.iter().copied()),
        })
    }

    /// How deep `p` is inside (metres; 0 when outside).
    pub fn depth(&self, p: Vector) -> f32 {
        let outside = self
            .planes
            .iter()
            .map(|(n, d)| n.dot(p) - d)
            .fold(f32::MIN, f32::max);
        (-outside).max(0.0)
    }
}

/// Sample points of `mesh` (its frame): a barycentric grid with `divisions` steps per edge on
/// every triangle (vertices included).
pub fn surface_samples(mesh: &SurfaceMesh, divisions: usize) -> Vec<Vector> {
    let n = divisions.max(1);
    let mut out = Vec::with_capacity(mesh.triangles.len() * (n + 1) * (n + 2) / 2);
    barycentric_grid(mesh, |_| n, |p| out.push(vec_from_point(&p)));
    out
}

/// Sample points of `mesh` (its frame, metres) about `spacing_m` apart: the barycentric grid
/// of [`surface_samples`] with, on each triangle, as many steps as its longest edge needs.
pub fn surface_samples_spaced(mesh: &SurfaceMesh, spacing_m: f64) -> Vec<Point3<f64>> {
    let mut out = Vec::new();
    let steps = |[a, b, c]: &[Point3<f64>; 3]| {
        let longest = (b - a).norm().max((c - b).norm()).max((a - c).norm());
        ((longest / spacing_m).ceil() as usize).max(1)
    };
    barycentric_grid(mesh, steps, |p| out.push(p));
    out
}

/// Calls `emit` with the points `a + (b − a)·i/n + (c − a)·j/n` (i + j ≤ n) of every triangle,
/// `n = steps(corners)` (≥ 1).
fn barycentric_grid(
    mesh: &SurfaceMesh,
    steps: impl Fn(&[Point3<f64>; 3]) -> usize,
    mut emit: impl FnMut(Point3<f64>),
) {
    for t in &mesh.triangles {
        let corners = mesh.corners(t);
        let [a, b, c] = corners;
        let n = steps(&corners).max(1);
        for i in 0..=n {
            for j in 0..=n - i {
                let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                emit(a + (b - a) * u + (c - a) * v);
            }
        }
    }
}

/// The deepest sample of `samples` (placed by `pose`) inside any of `solids`: (depth in
/// metres, index of that solid).
pub fn max_depth(samples: &[Vector], pose: &Pose, solids: &[ConvexPlanes]) -> (f32, Option<usize>) {
    let mut best = (0.0f32, None);
    if solids.is_empty() {
        return best;
    }
    let placed: Vec<Vector> = samples.iter().map(|p| pose.transform_point(*p)).collect();
    let bounds = Aabb::from_points(placed.iter().copied());
    for (i, solid) in solids.iter().enumerate() {
        use parry3d::bounding_volume::BoundingVolume;
        if !bounds.intersects(&solid.aabb) {
            continue;
        }
        for p in &placed {
            if solid.aabb.contains_local_point(*p) {
                let d = solid.depth(*p);
                if d > best.0 {
                    best = (d, Some(i));
                }
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::surface_mesh::{cuboid, cylinder};
    use nalgebra::Point3;

    #[test]
    fn depth_inside_a_box_is_the_distance_to_its_nearest_face() {
        let b = cuboid(Point3::origin(), Point3::new(0.1, 0.1, 0.1));
        let points: Vec<Vector> = b.vertices_m.iter().map(vec_from_point).collect();
        let solid = ConvexPlanes::hull_of(&points).expect("hull");
        assert!((solid.depth(Vector::new(0.05, 0.05, 0.02)) - 0.02).abs() < 1e-6);
        assert_eq!(solid.depth(Vector::new(0.05, 0.05, 0.2)), 0.0);
    }

    #[test]
    fn a_plate_through_a_peg_is_deep_and_a_plate_beside_it_is_not() {
        let peg = cylinder(
            Point3::new(0.0, 0.0, -0.1),
            Point3::new(0.0, 0.0, 0.1),
            0.01,
            16,
        );
        let points: Vec<Vector> = peg.vertices_m.iter().map(vec_from_point).collect();
        let solid = ConvexPlanes::hull_of(&points).expect("hull");
        let plate = cuboid(
            Point3::new(-0.05, -0.05, 0.0),
            Point3::new(0.05, 0.05, 0.004),
        );
        let samples = surface_samples(&plate, 8);
        let (depth, which) = max_depth(&samples, &Pose::IDENTITY, std::slice::from_ref(&solid));
        assert!(depth > 0.008 && which == Some(0), "{depth}");
        let beside = Pose::translation(0.0, 0.07, 0.0);
        assert_eq!(max_depth(&samples, &beside, &[solid]).0, 0.0);
    }
}
