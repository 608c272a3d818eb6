//! Closed triangle meshes built from primitives (surfaces of revolution, swept tubes with an
//! elliptical section, boxes, cylinders), their volume, centroid, and conversion to
//! [`crate::episode::Mesh`]. Vertices are metres (f64) in the frame of the object being built.

use nalgebra::{Isometry3, Point3, Unit, Vector3};

use crate::episode::{Mesh, MeshObject};

/// A triangle mesh: `[V, 3]` vertices (metres) and `[T, 3]` indices, counter-clockwise seen
/// from outside once [`SurfaceMesh::orient_outward`] ran on each closed component.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SurfaceMesh {
    /// `[V, 3]` vertices, metres.
    pub vertices_m: Vec<Point3<f64>>,
    /// `[T, 3]` vertex indices.
    pub triangles: Vec<[u32; 3]>,
}

impl SurfaceMesh {
    /// Appends `other` (its indices shifted); the parts stay separate closed components.
    pub fn append(&mut self, other: &SurfaceMesh) {
        let base = self.vertices_m.len() as u32;
        self.vertices_m.extend_from_slice(&other.vertices_m);
        self.triangles.extend(
            other
                .triangles
                .iter()
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
    }

    /// The mesh moved by `to_from_self`.
    pub fn transformed(&self, to_from_self: &Isometry3<f64>) -> Self {
        Self {
            vertices_m: self.vertices_m.iter().map(|p| to_from_self * p).collect(),
            triangles: self.triangles.clone(),
        }
    }

    /// Signed enclosed volume (m³); positive when triangles wind counter-clockwise seen from
    /// outside. Meaningful for closed meshes.
    pub fn signed_volume_m3(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = self.corners(t);
                a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
            })
            .sum()
    }

    /// Centroid of the enclosed volume (metres); the vertex mean for a degenerate mesh.
    pub fn volume_centroid_m(&self) -> Point3<f64> {
        let mut volume = 0.0;
        let mut moment = Vector3::zeros();
        for t in &self.triangles {
            let [a, b, c] = self.corners(t);
            let v = a.coords.dot(&b.coords.cross(&c.coords)) / 6.0;
            volume += v;
            moment += v * (a.coords + b.coords + c.coords) / 4.0;
        }
        if volume.abs() < 1e-12 {
            let n = self.vertices_m.len().max(1) as f64;
            return Point3::from(
                self.vertices_m
                    .iter()
                    .map(|p| p.coords)
                    .sum::<Vector3<f64>>()
                    / n,
            );
        }
        Point3::from(moment / volume)
    }

    /// Flips every triangle when the enclosed volume is negative (for one closed component).
    pub fn orient_outward(&mut self) {
        if self.signed_volume_m3() < 0.0 {
            for t in &mut self.triangles {
                t.swap(1, 2);
            }
        }
    }

    /// Axis-aligned bounds `(min, max)`, metres; `None` when there are no vertices.
    pub fn aabb_m(&self) -> Option<(Point3<f64>, Point3<f64>)> {
        let first = *self.vertices_m.first()?;
        let (mut lo, mut hi) = (first, first);
        for p in &self.vertices_m {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        Some((lo, hi))
    }

    /// Total surface area (m²).
    pub fn area_m2(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| self.triangle_area_m2(t))
            .sum()
    }

    /// Area of one triangle (m²).
    pub fn triangle_area_m2(&self, t: &[u32; 3]) -> f64 {
        let [a, b, c] = self.corners(t);
        (b - a).cross(&(c - a)).norm() * 0.5
    }

    /// The three corners of a triangle.
    pub fn corners(&self, t: &[u32; 3]) -> [Point3<f64>; 3] {
        [
            self.vertices_m[t[0] as usize],
            self.vertices_m[t[1] as usize],
            self.vertices_m[t[2] as usize],
        ]
    }

    /// As an episode mesh (f32 vertices), same frame.
    pub fn to_episode_mesh(&self, object: MeshObject, part: &str) -> Mesh {
        Mesh {
            object,
            part: part.to_string(),
            vertices_m: self.vertices_m.iter().map(|p| p.cast::<f32>()).collect(),
            triangles: self.triangles.clone(),
        }
    }

    /// From an episode mesh (f32 → f64), same frame.
    pub fn from_episode_mesh(mesh: &Mesh) -> Self {
        Self {
            vertices_m: mesh.vertices_m.iter().map(|p| p.cast::<f64>()).collect(),
            triangles: mesh.triangles.clone(),
        }
    }
}

/// Points `[(r, z)]` evenly spaced from `a` to `b`, excluding `b` (`n ≥ 1` pieces).
pub fn subdivide(a: (f64, f64), b: (f64, f64), n: usize) -> Vec<(f64, f64)> {
    let n = n.max(1);
    (0..n)
        .map(|i| {
            let s = i as f64 / n as f64;
            (a.0 + (b.0 - a.0) * s, a.1 + (b.1 - a.1) * s)
        })
        .collect()
}

/// A closed surface of revolution about +z. `profile` is `[(r, z)]` (metres) running from a
/// point on the axis (r = 0) to a point on the axis; points with r = 0 become single pole
/// vertices. `segments` around the axis (≥ 3). Oriented outward.
pub fn revolve(profile: &[(f64, f64)], segments: usize) -> SurfaceMesh {
    let segments = segments.max(3);
    let mut mesh = SurfaceMesh::default();
    // For each profile point, the indices of its ring (one index for a pole).
    let mut rings: Vec<Vec<u32>> = Vec::with_capacity(profile.len());
    for &(r, z) in profile {
        let start = mesh.vertices_m.len() as u32;
        if r.abs() < 1e-9 {
            mesh.vertices_m.push(Point3::new(0.0, 0.0, z));
            rings.push(vec![start]);
        } else {
            for j in 0..segments {
                let phi = std::f64::consts::TAU * j as f64 / segments as f64;
                mesh.vertices_m
                    .push(Point3::new(r * phi.cos(), r * phi.sin(), z));
            }
            rings.push((start..start + segments as u32).collect());
        }
    }
    for w in rings.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        for j in 0..segments {
            let k = (j + 1) % segments;
            match (a.len(), b.len()) {
                (1, 1) => {}
                (1, _) => mesh.triangles.push([a[0], b[j], b[k]]),
                (_, 1) => mesh.triangles.push([a[j], b[0], a[k]]),
                _ => {
                    mesh.triangles.push([a[j], b[j], b[k]]);
                    mesh.triangles.push([a[j], b[k], a[k]]);
                }
            }
        }
    }
    mesh.orient_outward();
    mesh
}

/// A closed tube swept along `path` (≥ 2 points, metres) with an elliptical section: semi-axis
/// `radius_normal_m` along each point's `normals[i]` and `radius_binormal_m` along
/// `tangent × normal`. `ring` vertices per section (≥ 3); flat caps at both ends. Oriented
/// outward.
pub fn tube(
    path: &[Point3<f64>],
    normals: &[Unit<Vector3<f64>>],
    radius_normal_m: f64,
    radius_binormal_m: f64,
    ring: usize,
) -> SurfaceMesh {
    let ring = ring.max(3);
    let mut mesh = SurfaceMesh::default();
    let n = path.len();
    for i in 0..n {
        let tangent = if i + 1 < n {
            path[i + 1] - path[i]
        } else {
            path[i] - path[i - 1]
        };
        let tangent = if i > 0 && i + 1 < n {
            (path[i + 1] - path[i - 1]).normalize()
        } else {
            tangent.normalize()
        };
        let normal = normals[i].into_inner();
        let binormal = tangent.cross(&normal).normalize();
        for j in 0..ring {
            let phi = std::f64::consts::TAU * j as f64 / ring as f64;
            mesh.vertices_m.push(
                path[i]
                    + normal * (radius_normal_m * phi.cos())
                    + binormal * (radius_binormal_m * phi.sin()),
            );
        }
    }
    for i in 0..n - 1 {
        let (a, b) = ((i * ring) as u32, ((i + 1) * ring) as u32);
        for j in 0..ring as u32 {
            let k = (j + 1) % ring as u32;
            mesh.triangles.push([a + j, b + k, b + j]);
            mesh.triangles.push([a + j, a + k, b + k]);
        }
    }
    let c0 = mesh.vertices_m.len() as u32;
    mesh.vertices_m.push(path[0]);
    let c1 = c0 + 1;
    mesh.vertices_m.push(path[n - 1]);
    let last = ((n - 1) * ring) as u32;
    for j in 0..ring as u32 {
        let k = (j + 1) % ring as u32;
        mesh.triangles.push([c0, k, j]);
        mesh.triangles.push([c1, last + j, last + k]);
    }
    mesh.orient_outward();
    mesh
}

/// A closed cylinder from `a` to `b` (metres), `radius_m`, `segments` around.
pub fn cylinder(a: Point3<f64>, b: Point3<f64>, radius_m: f64, segments: usize) -> SurfaceMesh {
    let axis = (b - a).normalize();
    let helper = if axis.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let normal = Unit::new_normalize(axis.cross(&helper));
    tube(&[a, b], &[normal, normal], radius_m, radius_m, segments)
}

/// A closed axis-aligned box between `lo` and `hi` (metres).
pub fn cuboid(lo: Point3<f64>, hi: Point3<f64>) -> SurfaceMesh {
    let v = |x: bool, y: bool, z: bool| {
        Point3::new(
            if x { hi.x } else { lo.x },
            if y { hi.y } else { lo.y },
            if z { hi.z } else { lo.z },
        )
    };
    let vertices_m = vec![
        v(false, false, false),
        v(true, false, false),
        v(true, true, false),
        v(false, true, false),
        v(false, false, true),
        v(true, false, true),
        v(true, true, true),
        v(false, true, true),
    ];
    let triangles = vec![
        [0, 2, 1],
        [0, 3, 2],
        [4, 5, 6],
        [4, 6, 7],
        [0, 1, 5],
        [0, 5, 4],
        [1, 2, 6],
        [1, 6, 5],
        [2, 3, 7],
        [2, 7, 6],
        [3, 0, 4],
        [3, 4, 7],
    ];
    let mut mesh = SurfaceMesh {
        vertices_m,
        triangles,
    };
    mesh.orient_outward();
    mesh
}

/// Groups triangles into connected components (triangles sharing a vertex index), each
/// returned as its own mesh with re-indexed vertices, ordered by their smallest vertex index.
pub fn connected_components(mesh: &SurfaceMesh) -> Vec<SurfaceMesh> {
    let n = mesh.vertices_m.len();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for t in &mesh.triangles {
        for &v in &t[1..] {
            let a = find(&mut parent, t[0] as usize);
            let b = find(&mut parent, v as usize);
            if a != b {
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    // Roots are the smallest index of their component; number components by root order.
    let mut roots: Vec<usize> = mesh
        .triangles
        .iter()
        .map(|t| find(&mut parent, t[0] as usize))
        .collect();
    roots.sort_unstable();
    roots.dedup();
    let rank: std::collections::HashMap<usize, usize> =
        roots.iter().enumerate().map(|(i, &r)| (r, i)).collect();
    let mut out = vec![SurfaceMesh::default(); roots.len()];
    let mut index_of: Vec<u32> = vec![u32::MAX; n];
    for t in &mesh.triangles {
        let c = rank[&find(&mut parent, t[0] as usize)];
        let mut tri = [0u32; 3];
        for (k, &v) in t.iter().enumerate() {
            if index_of[v as usize] == u32::MAX {
                index_of[v as usize] = out[c].vertices_m.len() as u32;
                out[c].vertices_m.push(mesh.vertices_m[v as usize]);
            }
            tri[k] = index_of[v as usize];
        }
        out[c].triangles.push(tri);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cylinder_volume_and_orientation() {
        let c = cylinder(Point3::origin(), Point3::new(0.0, 0.0, 0.1), 0.02, 64);
        let exact = std::f64::consts::PI * 0.02 * 0.02 * 0.1;
        let v = c.signed_volume_m3();
        assert!(
            v > 0.0 && (v - exact).abs() / exact < 0.01,
            "{v} vs {exact}"
        );
        let centroid = c.volume_centroid_m();
        assert!((centroid - Point3::new(0.0, 0.0, 0.05)).norm() < 1e-6);
    }

    #[test]
    fn revolve_closed_cup_has_the_shell_volume() {
        // A cup: outer r 0.04, h 0.1, wall 0.005, bottom 0.01.
        let profile = [
            (0.0, 0.0),
            (0.04, 0.0),
            (0.04, 0.1),
            (0.035, 0.1),
            (0.035, 0.01),
            (0.0, 0.01),
        ];
        let m = revolve(&profile, 128);
        let pi = std::f64::consts::PI;
        let exact = pi * 0.04f64.powi(2) * 0.1 - pi * 0.035f64.powi(2) * 0.09;
        let v = m.signed_volume_m3();
        assert!((v - exact).abs() / exact < 0.01, "{v} vs {exact}");
    }

    #[test]
    fn components_are_split() {
        let mut m = cuboid(Point3::origin(), Point3::new(1.0, 1.0, 1.0));
        m.append(&cuboid(
            Point3::new(2.0, 0.0, 0.0),
            Point3::new(3.0, 1.0, 1.0),
        ));
        let parts = connected_components(&m);
        assert_eq!(parts.len(), 2);
        assert_eq!(parts[0].triangles.len(), 12);
        assert!(parts[1].vertices_m.iter().all(|p| p.x >= 2.0));
    }
}
