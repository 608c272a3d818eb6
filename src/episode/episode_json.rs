//! The `taxposed.Episode` and `taxposed.Mesh` JSON messages (contracts §1): parsing, validation
//! and writing, plus their JSON schemas for the writer.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::{EpisodeErrorKind, EpisodeKind, Mesh, MeshObject, Target};

/// Version string of the episode message.
pub const EPISODE_FORMAT: &str = "taxposed.episode/1";
/// Schema name of the episode message.
pub const EPISODE_SCHEMA_NAME: &str = "taxposed.Episode";
/// Schema name of a mesh message.
pub const MESH_SCHEMA_NAME: &str = "taxposed.Mesh";

/// JSON schema of `taxposed.Episode` (every object has `properties`, every array `items`).
pub const EPISODE_JSON_SCHEMA: &str = r#"{
  "title": "taxposed.Episode",
  "type": "object",
  "properties": {
    "format": {"type": "string"},
    "task": {"type": "string"},
    "kind": {"type": "string"},
    "name": {"type": "string"},
    "seed": {"type": "integer"},
    "targets": {
      "type": "array",
      "items": {
        "type": "object",
        "properties": {
          "name": {"type": "string"},
          "transform": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}
        }
      }
    }
  }
}"#;

/// JSON schema of `taxposed.Mesh`.
pub const MESH_JSON_SCHEMA: &str = r#"{
  "title": "taxposed.Mesh",
  "type": "object",
  "properties": {
    "object": {"type": "string"},
    "part": {"type": "string"},
    "vertices": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}},
    "triangles": {"type": "array", "items": {"type": "array", "items": {"type": "integer"}}}
  }
}"#;

/// A parsed `taxposed.Episode` message.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeMeta {
    /// Task name.
    pub task: Option<String>,
    /// sim | demo | observation.
    pub kind: Option<EpisodeKind>,
    /// Episode name.
    pub name: Option<String>,
    /// Generator seed.
    pub seed: Option<u64>,
    /// Ground-truth placements.
    pub targets: Vec<Target>,
}

#[derive(Deserialize, Serialize)]
struct JsonTarget {
    name: String,
    transform: [[f64; 4]; 4],
}

#[derive(Deserialize)]
struct JsonEpisodeIn {
    #[serde(default)]
    format: Option<String>,
    #[serde(default)]
    task: Option<String>,
    #[serde(default)]
    kind: Option<String>,
    #[serde(default)]
    name: Option<String>,
    #[serde(default)]
    seed: Option<u64>,
    #[serde(default)]
    targets: Vec<JsonTarget>,
}

#[derive(Serialize)]
struct JsonEpisodeOut<'a> {
    format: &'static str,
    task: &'a str,
    kind: &'static str,
    name: &'a str,
    #[serde(skip_serializing_if = "Option::is_none")]
    seed: Option<u64>,
    targets: Vec<JsonTarget>,
}

#[derive(Deserialize, Serialize)]
struct JsonMesh {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    object: Option<String>,
    part: String,
    vertices: Vec<[f32; 3]>,
    triangles: Vec<[u32; 3]>,
}

/// The 4×4 row-major matrix of a transform (contracts conventions: `p' = R p + t`).
pub fn matrix_rows(transform: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = transform.to_homogeneous();
    let mut rows = [[0.0; 4]; 4];
    for (r, row) in rows.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
    }
    rows
}

/// A rigid transform from a 4×4 row-major matrix; the rotation block must be orthonormal with
/// determinant +1 (to 1e-4) and the last row `[0,0,0,1]`.
pub fn isometry_from_rows(rows: &[[f64; 4]; 4]) -> Result<Isometry3<f64>, String> {
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err("transform has non-finite entries".into());
    }
    let last = rows[3];
    if last[0].abs() > 1e-9
        || last[1].abs() > 1e-9
        || last[2].abs() > 1e-9
        || (last[3] - 1.0).abs() > 1e-9
    {
        return Err(format!(
            "transform's last row is {last:?}, expected [0,0,0,1]"
        ));
    }
    let r = Matrix3::new(
        rows[0][0], rows[0][1], rows[0][2], rows[1][0], rows[1][1], rows[1][2], rows[2][0],
        rows[2][1], rows[2][2],
    );
    let orth = (r.transpose() * r - Matrix3::identity()).abs().max();
    if orth > 1e-4 || (r.determinant() - 1.0).abs() > 1e-4 {
        return Err(
            "transform's rotation block is not a rotation (not orthonormal, or det ≠ 1)".into(),
        );
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Isometry3::from_parts(
        Translation3::from(Vector3::new(rows[0][3], rows[1][3], rows[2][3])),
        rotation,
    ))
}

/// Parses a `taxposed.Episode` message.
pub fn parse_episode(bytes: &[u8]) -> Result<EpisodeMeta, EpisodeErrorKind> {
    let json: JsonEpisodeIn = serde_json::from_slice(bytes)
        .map_err(|e| EpisodeErrorKind::Malformed(format!("taxposed.Episode JSON: {e}")))?;
    if let Some(format) = &json.format {
        if !format.starts_with("taxposed.episode/") {
            return Err(EpisodeErrorKind::Malformed(format!(
                "format is {format:?}, expected {EPISODE_FORMAT:?}"
            )));
        }
    }
    let kind = match json.kind.as_deref() {
        None => None,
        Some("sim") => Some(EpisodeKind::Sim),
        Some("demo") => Some(EpisodeKind::Demo),
        Some("observation") => Some(EpisodeKind::Observation),
        Some(other) => {
            return Err(EpisodeErrorKind::Malformed(format!(
                "kind is {other:?}, expected sim, demo or observation"
            )))
        }
    };
    let targets = json
        .targets
        .iter()
        .map(|t| {
            isometry_from_rows(&t.transform)
                .map(|transform| Target {
                    name: t.name.clone(),
                    transform,
                })
                .map_err(|e| EpisodeErrorKind::Malformed(format!("target {:?}: {e}", t.name)))
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(EpisodeMeta {
        task: json.task,
        kind,
        name: json.name,
        seed: json.seed,
        targets,
    })
}

/// Writes a `taxposed.Episode` message.
pub fn episode_to_json(
    task: &str,
    kind: EpisodeKind,
    name: &str,
    seed: Option<u64>,
    targets: &[Target],
) -> String {
    let out = JsonEpisodeOut {
        format: EPISODE_FORMAT,
        task,
        kind: kind.as_str(),
        name,
        seed,
        targets: targets
            .iter()
            .map(|t| JsonTarget {
                name: t.name.clone(),
                transform: matrix_rows(&t.transform),
            })
            .collect(),
    };
    serde_json::to_string(&out).unwrap_or_default()
}

/// Parses a `taxposed.Mesh` message for `object` (from its topic). Vertices must be finite and
/// triangle indices in range.
pub fn parse_mesh(bytes: &[u8], object: MeshObject) -> Result<Mesh, EpisodeErrorKind> {
    let json: JsonMesh = serde_json::from_slice(bytes)
        .map_err(|e| EpisodeErrorKind::Malformed(format!("taxposed.Mesh JSON: {e}")))?;
    if let Some(v) = json
        .vertices
        .iter()
        .find(|v| !v.iter().all(|c| c.is_finite()))
    {
        return Err(EpisodeErrorKind::Malformed(format!(
            "mesh {:?} has a non-finite vertex {v:?}",
            json.part
        )));
    }
    let n = json.vertices.len();
    if let Some(t) = json
        .triangles
        .iter()
        .find(|t| t.iter().any(|&i| i as usize >= n))
    {
        return Err(EpisodeErrorKind::Malformed(format!(
            "mesh {:?} triangle {t:?} indexes past its {n} vertices",
            json.part
        )));
    }
    Ok(Mesh {
        object,
        part: json.part,
        vertices_m: json
            .vertices
            .iter()
            .map(|v| Point3::new(v[0], v[1], v[2]))
            .collect(),
        triangles: json.triangles,
    })
}

/// Writes a `taxposed.Mesh` message.
pub fn mesh_to_json(mesh: &Mesh) -> String {
    let out = JsonMesh {
        object: Some(
            match mesh.object {
                MeshObject::Action => "action",
                MeshObject::Anchor => "anchor",
            }
            .to_string(),
        ),
        part: mesh.part.clone(),
        vertices: mesh.vertices_m.iter().map(|p| [p.x, p.y, p.z]).collect(),
        triangles: mesh.triangles.clone(),
    };
    serde_json::to_string(&out).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transform_rows_round_trip() {
        let iso = Isometry3::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.3, 0.5, -1.1));
        let back = isometry_from_rows(&matrix_rows(&iso)).unwrap();
        assert!((back.to_homogeneous() - iso.to_homogeneous()).abs().max() < 1e-12);
    }

    #[test]
    fn rejects_non_rigid() {
        let mut rows = matrix_rows(&Isometry3::identity());
        rows[0][0] = 2.0;
        assert!(isometry_from_rows(&rows).is_err());
        assert!(parse_episode(b"{\"targets\": 3}").is_err());
        assert!(parse_episode(b"{\"kind\": \"dream\"}").is_err());
    }
}
