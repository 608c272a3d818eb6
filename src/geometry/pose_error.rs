//! Rotation and translation error between two poses, as in the paper's Table II.

use nalgebra::Isometry3;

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
