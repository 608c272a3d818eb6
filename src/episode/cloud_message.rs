//! One decoded cloud message: its packed points (in the message frame) and the pose that places
//! that frame in the world. Shared by the three cloud encodings.

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};

use super::point_fields::DecodedPoints;
use super::{Cloud, EpisodeErrorKind};

/// A cloud message after decoding, before its pose is applied.
#[derive(Clone, Debug, PartialEq)]
pub struct CloudMessage {
    /// `world_from_cloud`: the message's pose (identity where the schema has none).
    pub world_from_cloud: Isometry3<f64>,
    /// Finite points in the cloud frame, with optional colours and class labels.
    pub points: DecodedPoints,
}

/// Builds `world_from_cloud` from a position (metres) and a quaternion `[x, y, z, w]`.
///
/// A quaternion of zero norm (e.g. an unset protobuf field) means identity; others are
/// normalised. Non-finite values are an error.
pub fn isometry_from_pose(
    position_m: [f64; 3],
    quaternion_xyzw: [f64; 4],
) -> Result<Isometry3<f64>, EpisodeErrorKind> {
    if !position_m
        .iter()
        .chain(quaternion_xyzw.iter())
        .all(|v| v.is_finite())
    {
        return Err(EpisodeErrorKind::Malformed(format!(
            "pose has non-finite values: position {position_m:?}, orientation {quaternion_xyzw:?}"
        )));
    }
    let [qx, qy, qz, qw] = quaternion_xyzw;
    let q = Quaternion::new(qw, qx, qy, qz);
    let rotation = if q.norm() < 1e-12 {
        UnitQuaternion::identity()
    } else {
        UnitQuaternion::from_quaternion(q)
    };
    Ok(Isometry3::from_parts(
        Translation3::new(position_m[0], position_m[1], position_m[2]),
        rotation,
    ))
}

/// Applies `world_from_cloud` to points (f64) and rounds to f32. The identity pose is applied
/// exactly (plain rounding), so clouds written without a pose read back bit for bit.
pub fn to_world(points: &[[f64; 3]], world_from_cloud: &Isometry3<f64>) -> Vec<Point3<f32>> {
    if *world_from_cloud == Isometry3::identity() {
        return points
            .iter()
            .map(|p| Point3::new(p[0] as f32, p[1] as f32, p[2] as f32))
            .collect();
    }
    points
        .iter()
        .map(|p| {
            let w = world_from_cloud * Point3::new(p[0], p[1], p[2]);
            Point3::new(w.x as f32, w.y as f32, w.z as f32)
        })
        .collect()
}

impl CloudMessage {
    /// The whole message as one world-frame cloud.
    pub fn into_cloud(self) -> Cloud {
        Cloud {
            points_m: to_world(&self.points.points, &self.world_from_cloud),
            colors: self.points.colors,
        }
    }

    /// The points whose class label is `class`, as one world-frame cloud (for `/scene/points`).
    pub fn class_cloud(&self, class: i64) -> Cloud {
        let Some(labels) = self.points.classes.as_ref() else {
            return Cloud::default();
        };
        let keep: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] == class).collect();
        let pts: Vec<[f64; 3]> = keep
            .iter()
            .filter_map(|&i| self.points.points.get(i).copied())
            .collect();
        let colors = self
            .points
            .colors
            .as_ref()
            .map(|c| keep.iter().filter_map(|&i| c.get(i).copied()).collect());
        Cloud {
            points_m: to_world(&pts, &self.world_from_cloud),
            colors,
        }
    }
}
