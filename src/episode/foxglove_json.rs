//! `foxglove.PointCloud` in JSON (message encoding `json`, schema encoding `jsonschema`):
//! decoding, encoding for the writer, and the full JSON schema embedded in written files
//! (Foxglove's schema parser needs `properties` on every object).

use base64::Engine as _;
use serde::{Deserialize, Serialize};

use super::cloud_message::{isometry_from_pose, CloudMessage};
use super::point_fields::{decode_points, Endian, PackedField, RecordGrid, ScalarType};
use super::{Cloud, EpisodeErrorKind};

/// Schema name of the Foxglove point cloud.
pub const POINT_CLOUD_SCHEMA_NAME: &str = "foxglove.PointCloud";

/// The JSON schema of `foxglove.PointCloud` (the widely supported form without `lineage`),
/// embedded in every file we write.
pub const POINT_CLOUD_JSON_SCHEMA: &str = r#"{
  "title": "foxglove.PointCloud",
  "description": "A collection of N-dimensional points, which may contain additional fields with information like normals, intensity, etc.",
  "type": "object",
  "properties": {
    "timestamp": {
      "type": "object",
      "title": "time",
      "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}
      },
      "description": "Timestamp of point cloud"
    },
    "frame_id": {"type": "string", "description": "Frame of reference"},
    "pose": {
      "title": "foxglove.Pose",
      "description": "The origin of the point cloud relative to the frame of reference",
      "type": "object",
      "properties": {
        "position": {
          "title": "foxglove.Vector3",
          "description": "Point denoting position in 3D space",
          "type": "object",
          "properties": {
            "x": {"type": "number", "description": "x coordinate length"},
            "y": {"type": "number", "description": "y coordinate length"},
            "z": {"type": "number", "description": "z coordinate length"}
          }
        },
        "orientation": {
          "title": "foxglove.Quaternion",
          "description": "Quaternion denoting orientation in 3D space",
          "type": "object",
          "properties": {
            "x": {"type": "number", "description": "x value"},
            "y": {"type": "number", "description": "y value"},
            "z": {"type": "number", "description": "z value"},
            "w": {"type": "number", "description": "w value"}
          }
        }
      }
    },
    "point_stride": {"type": "integer", "minimum": 0, "description": "Number of bytes between points in the `data`"},
    "fields": {
      "type": "array",
      "items": {
        "title": "foxglove.PackedElementField",
        "description": "A field present within each element in a byte array of packed elements.",
        "type": "object",
        "properties": {
          "name": {"type": "string", "description": "Name of the field"},
          "offset": {"type": "integer", "minimum": 0, "description": "Byte offset from start of data buffer"},
          "type": {
            "title": "foxglove.NumericType",
            "description": "Type of data in the field. Integers are stored using little-endian byte order.",
            "oneOf": [
              {"title": "UNKNOWN", "const": 0},
              {"title": "UINT8", "const": 1},
              {"title": "INT8", "const": 2},
              {"title": "UINT16", "const": 3},
              {"title": "INT16", "const": 4},
              {"title": "UINT32", "const": 5},
              {"title": "INT32", "const": 6},
              {"title": "FLOAT32", "const": 7},
              {"title": "FLOAT64", "const": 8}
            ]
          }
        }
      },
      "description": "Fields in `data`. At least 2 coordinate fields from `x`, `y`, and `z` are required for each point's position; `red`, `green`, `blue`, and `alpha` are optional for customizing each point's color."
    },
    "data": {"type": "string", "contentEncoding": "base64", "description": "Point data, interpreted using `fields`"}
  }
}"#;

#[derive(Deserialize, Serialize, Default)]
struct JsonVector3 {
    #[serde(default)]
    x: f64,
    #[serde(default)]
    y: f64,
    #[serde(default)]
    z: f64,
}

#[derive(Deserialize, Serialize)]
struct JsonQuaternion {
    #[serde(default)]
    x: f64,
    #[serde(default)]
    y: f64,
    #[serde(default)]
    z: f64,
    #[serde(default)]
    w: f64,
}

#[derive(Deserialize, Serialize, Default)]
struct JsonPose {
    #[serde(default)]
    position: Option<JsonVector3>,
    #[serde(default)]
    orientation: Option<JsonQuaternion>,
}

/// NumericType as the integer code (Foxglove's JSON) or its name (some SDK serialisers).
#[derive(Deserialize)]
#[serde(untagged)]
enum JsonNumericType {
    Code(i64),
    Name(String),
}

#[derive(Deserialize)]
struct JsonField {
    name: String,
    offset: u64,
    #[serde(rename = "type")]
    numeric_type: JsonNumericType,
}

/// `data`: a base64 string (the schema's `contentEncoding`), or a plain byte array.
#[derive(Deserialize)]
#[serde(untagged)]
enum JsonData {
    Base64(String),
    Bytes(Vec<u8>),
}

#[derive(Deserialize)]
struct JsonPointCloud {
    #[serde(default)]
    pose: Option<JsonPose>,
    point_stride: u64,
    fields: Vec<JsonField>,
    data: JsonData,
}

fn packed_field(f: JsonField) -> PackedField {
    let (scalar, raw_type) = match &f.numeric_type {
        JsonNumericType::Code(c) => (ScalarType::from_foxglove(*c), *c),
        JsonNumericType::Name(n) => (ScalarType::from_foxglove_name(n), -1),
    };
    PackedField {
        name: f.name,
        offset: usize::try_from(f.offset).unwrap_or(usize::MAX),
        scalar,
        raw_type,
        count: 1,
    }
}

/// Decodes one JSON `foxglove.PointCloud` message (UTF-8 JSON bytes).
pub fn decode(bytes: &[u8]) -> Result<CloudMessage, EpisodeErrorKind> {
    let msg: JsonPointCloud = serde_json::from_slice(bytes)
        .map_err(|e| EpisodeErrorKind::Malformed(format!("foxglove.PointCloud JSON: {e}")))?;
    let data = match msg.data {
        JsonData::Base64(s) => base64::engine::general_purpose::STANDARD
            .decode(s.as_bytes())
            .map_err(|e| EpisodeErrorKind::Malformed(format!("`data` is not base64: {e}")))?,
        JsonData::Bytes(b) => b,
    };
    let pose = msg.pose.unwrap_or_default();
    let position = pose.position.unwrap_or_default();
    let orientation = pose.orientation.unwrap_or(JsonQuaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    });
    let world_from_cloud = isometry_from_pose(
        [position.x, position.y, position.z],
        [orientation.x, orientation.y, orientation.z, orientation.w],
    )?;
    let fields: Vec<PackedField> = msg.fields.into_iter().map(packed_field).collect();
    let points = decode_flat(&data, msg.point_stride, &fields)?;
    Ok(CloudMessage {
        world_from_cloud,
        points,
    })
}

/// Decodes foxglove-style flat point data (`N = len / stride`, little endian); shared with the
/// protobuf encoding.
pub fn decode_flat(
    data: &[u8],
    point_stride: u64,
    fields: &[PackedField],
) -> Result<super::point_fields::DecodedPoints, EpisodeErrorKind> {
    let stride = usize::try_from(point_stride).map_err(|_| {
        EpisodeErrorKind::Malformed(format!("point_stride {point_stride} is too large"))
    })?;
    if stride == 0 {
        return Err(EpisodeErrorKind::Malformed("point_stride is 0".into()));
    }
    if !data.len().is_multiple_of(stride) {
        let count = data.len() / stride + 1;
        return Err(EpisodeErrorKind::ShortData {
            have: data.len(),
            need: count * stride,
        });
    }
    decode_points(
        data,
        RecordGrid::row(stride, data.len() / stride),
        fields,
        Endian::Little,
    )
}

#[derive(Serialize)]
struct OutTime {
    sec: u64,
    nsec: u64,
}

#[derive(Serialize)]
struct OutField {
    name: &'static str,
    offset: u32,
    #[serde(rename = "type")]
    numeric_type: u32,
}

#[derive(Serialize)]
struct OutPointCloud<'a> {
    timestamp: OutTime,
    frame_id: &'a str,
    pose: JsonPose,
    point_stride: u32,
    fields: Vec<OutField>,
    data: String,
}

/// Encodes `cloud` (world frame) as a JSON `foxglove.PointCloud` with identity pose in
/// `frame_id`: float32 `x,y,z` at offsets 0/4/8, plus uint8 `red,green,blue` at 12/13/14 when
/// the cloud has colours (stride 16, else 12).
pub fn encode(cloud: &Cloud, frame_id: &str, log_time_ns: u64) -> String {
    let with_color = cloud
        .colors
        .as_ref()
        .is_some_and(|c| c.len() == cloud.points_m.len());
    let stride: u32 = if with_color { 16 } else { 12 };
    let mut fields = vec![
        OutField {
            name: "x",
            offset: 0,
            numeric_type: 7,
        },
        OutField {
            name: "y",
            offset: 4,
            numeric_type: 7,
        },
        OutField {
            name: "z",
            offset: 8,
            numeric_type: 7,
        },
    ];
    if with_color {
        fields.push(OutField {
            name: "red",
            offset: 12,
            numeric_type: 1,
        });
        fields.push(OutField {
            name: "green",
            offset: 13,
            numeric_type: 1,
        });
        fields.push(OutField {
            name: "blue",
            offset: 14,
            numeric_type: 1,
        });
    }
    let mut data = Vec::with_capacity(cloud.points_m.len() * stride as usize);
    for (i, p) in cloud.points_m.iter().enumerate() {
        for v in [p.x, p.y, p.z] {
            data.extend_from_slice(&v.to_le_bytes());
        }
        if with_color {
            let c = cloud
                .colors
                .as_ref()
                .and_then(|c| c.get(i))
                .copied()
                .unwrap_or([0; 3]);
            data.extend_from_slice(&[c[0], c[1], c[2], 0]);
        }
    }
    let msg = OutPointCloud {
        timestamp: OutTime {
            sec: log_time_ns / 1_000_000_000,
            nsec: log_time_ns % 1_000_000_000,
        },
        frame_id,
        pose: JsonPose {
            position: Some(JsonVector3::default()),
            orientation: Some(JsonQuaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }),
        },
        point_stride: stride,
        fields,
        data: base64::engine::general_purpose::STANDARD.encode(&data),
    };
    // Serialising plain structs of numbers and strings cannot fail.
    serde_json::to_string(&msg).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn schema_is_valid_json_with_properties_on_every_object() {
        fn check(v: &serde_json::Value, path: &str) {
            if let Some(obj) = v.as_object() {
                if obj.get("type").and_then(|t| t.as_str()) == Some("object") {
                    assert!(obj.contains_key("properties"), "{path} has no properties");
                }
                if obj.get("type").and_then(|t| t.as_str()) == Some("array") {
                    assert!(obj.contains_key("items"), "{path} has no items");
                }
                for (k, child) in obj {
                    check(child, &format!("{path}/{k}"));
                }
            } else if let Some(arr) = v.as_array() {
                for (i, child) in arr.iter().enumerate() {
                    check(child, &format!("{path}/{i}"));
                }
            }
        }
        let v: serde_json::Value = serde_json::from_str(POINT_CLOUD_JSON_SCHEMA).unwrap();
        check(&v, "");
    }

    #[test]
    fn encode_decode_round_trip() {
        let cloud = Cloud {
            points_m: vec![Point3::new(0.1, -0.2, 0.3), Point3::new(1e-7, 5.5, -3.25)],
            colors: Some(vec![[1, 2, 3], [250, 128, 0]]),
        };
        let text = encode(&cloud, "world", 1_500_000_000);
        let back = decode(text.as_bytes()).unwrap().into_cloud();
        assert_eq!(back, cloud);
    }

    #[test]
    fn pose_is_applied() {
        // 90° about z, then +1 in x: (1,0,0) → (1,1,0).
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let data = base64::engine::general_purpose::STANDARD.encode(
            [1.0f32, 0.0, 0.0]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect::<Vec<u8>>(),
        );
        let text = format!(
            r#"{{"pose":{{"position":{{"x":1,"y":0,"z":0}},"orientation":{{"x":0,"y":0,"z":{s},"w":{s}}}}},
               "point_stride":12,"fields":[{{"name":"x","offset":0,"type":7}},
               {{"name":"y","offset":4,"type":"FLOAT32"}},{{"name":"z","offset":8,"type":7}}],"data":"{data}"}}"#
        );
        let cloud = decode(text.as_bytes()).unwrap().into_cloud();
        let p = cloud.points_m[0];
        assert!(
            (p.x - 1.0).abs() < 1e-6 && (p.y - 1.0).abs() < 1e-6 && p.z.abs() < 1e-6,
            "{p:?}"
        );
    }
}
