//! Convex pieces of a triangle mesh, for the physics and penetration queries: a closed component
//! that is convex becomes its hull; any other component (a mug's shell, its handle) becomes the
//! hulls of its triangles grouped in a voxel grid, each triangle thickened inwards so thin
//! patches stay solid. Works on any mesh; exact for the convex parts of our racks.

use std::collections::BTreeMap;

use parry3d::bounding_volume::Aabb;
use parry3d::math::Vector;
use parry3d::shape::SharedShape;

use super::glam_convert::vec_from_point;
use super::surface_mesh::{connected_components, SurfaceMesh};

/// A component counts as convex when its hull's volume is within this fraction of its own.
const CONVEX_VOLUME_TOLERANCE: f64 = 0.03;

/// One convex piece, in the frame of the mesh it came from.
#[derive(Clone)]
pub struct ConvexPart {
    /// The hull (a `ConvexPolyhedron`).
    pub shape: SharedShape,
    /// Its bounds, mesh frame, metres.
    pub aabb: Aabb,
    /// Which connected component of the mesh it came from.
    pub component: usize,
}

/// The hull of a closed component when the component is convex (within 3% of volume).
pub fn convex_hull_if_convex(component: &SurfaceMesh) -> Option<ConvexPart> {
    let points: Vec<Vector> = component.vertices_m.iter().map(vec_from_point).collect();
    let (hull_v, hull_i) = parry3d::transformation::try_convex_hull(&points).ok()?;
    let hull_mesh = SurfaceMesh {
        vertices_m: hull_v
            .iter()
            .map(|v| super::glam_convert::point_from_vec(*v))
            .collect(),
        triangles: hull_i,
    };
    let hull_volume = hull_mesh.signed_volume_m3().abs();
    let volume = component.signed_volume_m3().abs();
    if hull_volume <= 0.0 || (hull_volume - volume).abs() > CONVEX_VOLUME_TOLERANCE * hull_volume {
        return None;
    }
    let shape = SharedShape::convex_hull(&points)?;
    let aabb = Aabb::from_points(points.iter().copied());
    Some(ConvexPart {
        shape,
        aabb,
        component: 0,
    })
}

/// Convex pieces of `mesh`: convex components whole, the rest as voxel pieces of side
/// `cell_m` whose triangles are thickened inwards by `thickness_m` (keep it under half the
/// thinnest wall).
pub fn convex_parts(mesh: &SurfaceMesh, cell_m: f64, thickness_m: f64) -> Vec<ConvexPart> {
    let mut parts = Vec::new();
    for (index, component) in connected_components(mesh).iter().enumerate() {
        if let Some(mut hull) = convex_hull_if_convex(component) {
            hull.component = index;
            parts.push(hull);
            continue;
        }
        let mut cells: BTreeMap<(i64, i64, i64), Vec<Vector>> = BTreeMap::new();
        for t in &component.triangles {
            let [a, b, c] = component.corners(t);
            let normal = (b - a).cross(&(c - a));
            let norm = normal.norm();
            if norm < 1e-14 {
                continue;
            }
            let inward = -normal / norm * thickness_m;
            let centroid = (a.coords + b.coords + c.coords) / 3.0;
            let key = (
                (centroid.x / cell_m).floor() as i64,
                (centroid.y / cell_m).floor() as i64,
                (centroid.z / cell_m).floor() as i64,
            );
            let entry = cells.entry(key).or_default();
            for p in [a, b, c] {
                entry.push(vec_from_point(&p));
                entry.push(vec_from_point(&(p + inward)));
            }
        }
        for points in cells.values() {
            if let Some(shape) = SharedShape::convex_hull(points) {
                parts.push(ConvexPart {
                    shape,
                    aabb: Aabb::from_points(points.iter().copied()),
                    component: index,
                });
            }
        }
    }
    parts
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::surface_mesh::{cuboid, cylinder, revolve};
    use nalgebra::Point3;

    #[test]
    fn convex_components_stay_whole_and_shells_are_split() {
        let mut mesh = cuboid(Point3::origin(), Point3::new(0.1, 0.1, 0.01));
        mesh.append(&cylinder(
            Point3::new(0.05, 0.05, 0.0),
            Point3::new(0.05, 0.05, 0.3),
            0.02,
            24,
        ));
        assert_eq!(convex_parts(&mesh, 0.0125, 0.0015).len(), 2);
        let cup = revolve(
            &[
                (0.0, 0.0),
                (0.04, 0.0),
                (0.04, 0.1),
                (0.036, 0.1),
                (0.036, 0.01),
                (0.0, 0.01),
            ],
            28,
        );
        let pieces = convex_parts(&cup, 0.0125, 0.0015);
        assert!(pieces.len() > 20, "{}", pieces.len());
        // The inside of the cup stays empty: no piece contains its centre.
        let centre = parry3d::math::Vector::new(0.0, 0.0, 0.05);
        assert!(pieces.iter().all(|p| !p
            .shape
            .contains_point(&parry3d::math::Pose::IDENTITY, centre)));
    }
}
