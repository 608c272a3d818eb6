//! Rotation and translation error between two poses, as in the paper's Table II, and the
//! frame-free distance between where two poses put one point.

use nalgebra::{Isometry3, Point3};

/// Error of a predicted pose against a reference: the angle (degrees) and the translation norm
/// (metres) of `predicted⁻¹ · reference`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseError {
    /// Rotation angle of `predicted⁻¹ · reference`, degrees, in [0, 180].
    pub rotation_deg: f64,
    /// Norm of the translation of `predicted⁻¹ · reference`, metres.
    pub translation_m: f64,
}

/// The error between two cross-poses (both `placed_from_observed`, world frame).
pub fn pose_error(predicted: &Isometry3<f64>, reference: &Isometry3<f64>) -> PoseError {
    let delta = predicted.inverse() * reference;
    PoseError {
        rotation_deg: delta.rotation.angle().to_degrees(),
        translation_m: delta.translation.vector.norm(),
    }
}

/// How far apart `predicted` and `reference` (both `placed_from_observed`, world frame) put the
/// point `observed_m` (observed frame, e.g. the observed mug's centroid), metres:
/// `‖predicted · p − reference · p‖`.
///
/// Unlike [`PoseError::translation_m`], which is the displacement of the world origin carried
/// along with the mug, this does not depend on where the world origin is: a rotation error θ
/// adds about θ · r to `translation_m` for a mug observed r metres from the origin, and nothing
/// here beyond the mug's own turn about `p`.
pub fn displacement_m(
    predicted: &Isometry3<f64>,
    reference: &Isometry3<f64>,
    observed_m: &Point3<f64>,
) -> f64 {
    (predicted * observed_m - reference * observed_m).norm()
}

/// The closest reference (by rotation error, then translation) and its error; `None` when
/// `references` is empty. Closeness is ranked by `translation_m + rotation_deg / 100`, i.e.
/// 1 cm counts as much as 1°.
pub fn closest<'a, T>(
    predicted: &Isometry3<f64>,
    references: impl IntoIterator<Item = (&'a Isometry3<f64>, T)>,
) -> Option<(T, PoseError)> {
    references
        .into_iter()
        .map(|(reference, tag)| (tag, pose_error(predicted, reference)))
        .min_by(|a, b| score(&a.1).total_cmp(&score(&b.1)))
}

fn score(e: &PoseError) -> f64 {
    e.translation_m + e.rotation_deg / 100.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn known_offset_gives_known_error() {
        let a = Isometry3::from_parts(
            Translation3::new(0.1, 0.2, 0.3),
            UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
        );
        let turn = Isometry3::from_parts(
            Translation3::new(0.03, 0.0, 0.04),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 30f64.to_radians()),
        );
        let e = pose_error(&a, &(a * turn));
        assert!((e.rotation_deg - 30.0).abs() < 1e-9, "{e:?}");
        assert!((e.translation_m - 0.05).abs() < 1e-12, "{e:?}");
        assert_eq!(pose_error(&a, &a).translation_m, 0.0);
    }

    #[test]
    fn the_displacement_at_a_point_does_not_depend_on_the_world_frame() {
        let predicted = Isometry3::from_parts(
            Translation3::new(0.4, -0.1, 0.2),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
        );
        // The reference: the prediction turned 10° about the point p, then shifted 5 mm.
        let p = Point3::new(0.35, 0.2, 0.05);
        let turn_about_p = Isometry3::translation(p.x, p.y, p.z)
            * Isometry3::rotation(Vector3::new(0.0, 10f64.to_radians(), 0.0))
            * Isometry3::translation(-p.x, -p.y, -p.z);
        let reference = Isometry3::translation(0.005, 0.0, 0.0) * predicted * turn_about_p;
        let at_p = displacement_m(&predicted, &reference, &p);
        assert!((at_p - 0.005).abs() < 1e-12, "{at_p}");
        // A change of world frame W (the poses conjugated, the point moved with it) changes the
        // origin-based translation error but not the displacement at the point.
        let world = Isometry3::from_parts(
            Translation3::new(-1.5, 2.0, 0.3),
            UnitQuaternion::from_euler_angles(-0.4, 0.9, 0.2),
        );
        let (pw, rw) = (
            world * predicted * world.inverse(),
            world * reference * world.inverse(),
        );
        let moved = displacement_m(&pw, &rw, &(world * p));
        assert!((moved - at_p).abs() < 1e-12, "{moved} vs {at_p}");
        let (before, after) = (
            pose_error(&predicted, &reference).translation_m,
            pose_error(&pw, &rw).translation_m,
        );
        assert!((before - after).abs() > 0.02, "{before} vs {after}");
        // The rotation error is frame-free already.
        let (r0, r1) = (
            pose_error(&predicted, &reference).rotation_deg,
            pose_error(&pw, &rw).rotation_deg,
        );
        assert!(
            (r0 - 10.0).abs() < 1e-9 && (r1 - r0).abs() < 1e-9,
            "{r0} {r1}"
        );
    }

    #[test]
    fn closest_picks_nearest() {
        let p = Isometry3::translation(0.0, 0.0, 0.0);
        let refs = [
            Isometry3::translation(1.0, 0.0, 0.0),
            Isometry3::translation(0.0, 0.01, 0.0),
        ];
        let (idx, e) = closest(&p, refs.iter().zip(0..)).unwrap();
        assert_eq!(idx, 1);
        assert!((e.translation_m - 0.01).abs() < 1e-12);
        assert!(closest::<usize>(&p, []).is_none());
    }
}
