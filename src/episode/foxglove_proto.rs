//! `foxglove.PointCloud` in protobuf (message encoding `protobuf`), with hand-written prost
//! messages for the few types it uses. Field numbers follow foxglove's `.proto` files.

use prost::Message as _;

use super::cloud_message::{isometry_from_pose, CloudMessage};
use super::foxglove_json::decode_flat;
use super::point_fields::{PackedField, ScalarType};
use super::EpisodeErrorKind;

/// `google.protobuf.Timestamp`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Timestamp {
    /// Seconds since the epoch.
    #[prost(int64, tag = "1")]
    pub seconds: i64,
    /// Nanoseconds, 0..1e9.
    #[prost(int32, tag = "2")]
    pub nanos: i32,
}

/// `foxglove.Vector3` (metres).
#[derive(Clone, PartialEq, prost::Message)]
pub struct Vector3 {
    /// x
    #[prost(double, tag = "1")]
    pub x: f64,
    /// y
    #[prost(double, tag = "2")]
    pub y: f64,
    /// z
    #[prost(double, tag = "3")]
    pub z: f64,
}

/// `foxglove.Quaternion` (x, y, z, w).
#[derive(Clone, PartialEq, prost::Message)]
pub struct Quaternion {
    /// x
    #[prost(double, tag = "1")]
    pub x: f64,
    /// y
    #[prost(double, tag = "2")]
    pub y: f64,
    /// z
    #[prost(double, tag = "3")]
    pub z: f64,
    /// w
    #[prost(double, tag = "4")]
    pub w: f64,
}

/// `foxglove.Pose`: the cloud frame's origin and orientation in `frame_id`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Pose {
    /// Position, metres.
    #[prost(message, optional, tag = "1")]
    pub position: Option<Vector3>,
    /// Orientation.
    #[prost(message, optional, tag = "2")]
    pub orientation: Option<Quaternion>,
}

/// `foxglove.PackedElementField`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct PackedElementField {
    /// Field name.
    #[prost(string, tag = "1")]
    pub name: String,
    /// Byte offset inside each point.
    #[prost(fixed32, tag = "2")]
    pub offset: u32,
    /// `foxglove.NumericType` code (UINT8=1 … FLOAT64=8).
    #[prost(int32, tag = "3")]
    pub numeric_type: i32,
}

/// `foxglove.PointCloud`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct PointCloud {
    /// Timestamp.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    /// Frame of reference.
    #[prost(string, tag = "2")]
    pub frame_id: String,
    /// Pose of the cloud in `frame_id`.
    #[prost(message, optional, tag = "3")]
    pub pose: Option<Pose>,
    /// Bytes per point.
    #[prost(fixed32, tag = "4")]
    pub point_stride: u32,
    /// Point fields.
    #[prost(message, repeated, tag = "5")]
    pub fields: Vec<PackedElementField>,
    /// Packed little-endian point data.
    #[prost(bytes = "vec", tag = "6")]
    pub data: Vec<u8>,
}

/// Decodes one protobuf `foxglove.PointCloud` message.
pub fn decode(bytes: &[u8]) -> Result<CloudMessage, EpisodeErrorKind> {
    let msg = PointCloud::decode(bytes)
        .map_err(|e| EpisodeErrorKind::Malformed(format!("foxglove.PointCloud protobuf: {e}")))?;
    let (position, orientation) = match &msg.pose {
        Some(pose) => {
            let p = pose.position.clone().unwrap_or_default();
            // An absent orientation is identity; a present all-zero one is treated the same.
            let q = pose.orientation.clone().unwrap_or(Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            });
            ([p.x, p.y, p.z], [q.x, q.y, q.z, q.w])
        }
        None => ([0.0; 3], [0.0, 0.0, 0.0, 1.0]),
    };
    let world_from_cloud = isometry_from_pose(position, orientation)?;
    let fields: Vec<PackedField> = msg
        .fields
        .iter()
        .map(|f| PackedField {
            name: f.name.clone(),
            offset: f.offset as usize,
            scalar: ScalarType::from_foxglove(i64::from(f.numeric_type)),
            raw_type: i64::from(f.numeric_type),
            count: 1,
        })
        .collect();
    let points = decode_flat(&msg.data, u64::from(msg.point_stride), &fields)?;
    Ok(CloudMessage {
        world_from_cloud,
        points,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes_prost_encoded_cloud_with_pose() {
        let data: Vec<u8> = [1.0f32, 2.0, 3.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let field = |name: &str, offset| PackedElementField {
            name: name.into(),
            offset,
            numeric_type: 7,
        };
        let msg = PointCloud {
            timestamp: None,
            frame_id: "world".into(),
            pose: Some(Pose {
                position: Some(Vector3 {
                    x: 0.5,
                    y: 0.0,
                    z: -1.0,
                }),
                orientation: None,
            }),
            point_stride: 12,
            fields: vec![field("x", 0), field("y", 4), field("z", 8)],
            data,
        };
        let cloud = decode(&msg.encode_to_vec()).unwrap().into_cloud();
        assert_eq!(cloud.points_m, vec![nalgebra::Point3::new(1.5, 2.0, 2.0)]);
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        for bytes in [
            &[0xffu8, 0xff, 0xff][..],
            &[0x0a, 0x80],
            &[0x32, 0x05, 1, 2],
        ] {
            assert!(decode(bytes).is_err());
        }
    }
}
