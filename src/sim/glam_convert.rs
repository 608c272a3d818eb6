//! Conversions between the nalgebra f64 types used across the crate and the glam f32 types of
//! parry3d 0.31 / rapier3d 0.36 (`parry3d::math::{Vector, Pose}`). The only place that does so.

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use parry3d::math::{Pose, Rotation, Vector};

/// A point (metres, f64) as a parry vector (f32).
pub fn vec_from_point(p: &Point3<f64>) -> Vector {
    Vector::new(p.x as f32, p.y as f32, p.z as f32)
}

/// A point (metres, f32) as a parry vector.
pub fn vec_from_point_f32(p: &Point3<f32>) -> Vector {
    Vector::new(p.x, p.y, p.z)
}

/// A direction (f64) as a parry vector (f32).
pub fn vec_from_vector(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

/// A parry vector as a point (f64).
pub fn point_from_vec(v: Vector) -> Point3<f64> {
    Point3::new(v.x as f64, v.y as f64, v.z as f64)
}

/// A parry vector as a direction (f64).
pub fn vector_from_vec(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

/// `target_from_source` (nalgebra, f64) as a parry pose (f32).
pub fn pose_from_iso(iso: &Isometry3<f64>) -> Pose {
    let q = iso.rotation.quaternion();
    let rotation = Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize();
    Pose::from_parts(vec_from_vector(&iso.translation.vector), rotation)
}

/// A parry pose (f32) as an isometry (f64).
pub fn iso_from_pose(pose: &Pose) -> Isometry3<f64> {
    let r = pose.rotation;
    let q = UnitQuaternion::from_quaternion(Quaternion::new(
        r.w as f64, r.x as f64, r.y as f64, r.z as f64,
    ));
    Isometry3::from_parts(Translation3::from(vector_from_vec(pose.translation)), q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_round_trip_keeps_the_transform() {
        let iso = Isometry3::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.4, 0.5, -0.6));
        let back = iso_from_pose(&pose_from_iso(&iso));
        let p = Point3::new(0.3, 0.2, 0.1);
        assert!(((iso * p) - (back * p)).norm() < 1e-6);
        let glam_p = pose_from_iso(&iso).transform_point(vec_from_point(&p));
        assert!(((iso * p) - point_from_vec(glam_p)).norm() < 1e-6);
    }
}
