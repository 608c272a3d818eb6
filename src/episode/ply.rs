//! PLY point clouds (binary little/big endian or ASCII; `x,y,z` as float or double; optional
//! uchar `red,green,blue`), read with `ply-rs-bw`. Only the `vertex` element is decoded; the
//! header is checked first so that counts a file cannot hold, and list properties (whose
//! lengths the parser would trust), are refused before any allocation.

use std::io::{BufRead, BufReader};
use std::path::Path;

use nalgebra::Point3;
use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::{Encoding, Header, Property, PropertyAccess, PropertyType, ScalarType};

use super::{Cloud, EpisodeError, EpisodeErrorKind};

/// One vertex as read: coordinates (f64) and optional colour channels.
#[derive(Clone, Copy, Debug, Default)]
struct PlyVertex {
    xyz: [f64; 3],
    rgb: [Option<u8>; 3],
}

fn scalar(p: &Property) -> Option<f64> {
    Some(match *p {
        Property::Char(v) => f64::from(v),
        Property::UChar(v) => f64::from(v),
        Property::Short(v) => f64::from(v),
        Property::UShort(v) => f64::from(v),
        Property::Int(v) => f64::from(v),
        Property::UInt(v) => f64::from(v),
        Property::Float(v) => f64::from(v),
        Property::Double(v) => v,
        _ => return None,
    })
}

impl PropertyAccess for PlyVertex {
    fn new() -> Self {
        Self::default()
    }

    fn set_property(&mut self, name: &str, property: Property) {
        let Some(v) = scalar(&property) else { return };
        match name {
            "x" => self.xyz[0] = v,
            "y" => self.xyz[1] = v,
            "z" => self.xyz[2] = v,
            "red" => self.rgb[0] = Some(v as u8),
            "green" => self.rgb[1] = Some(v as u8),
            "blue" => self.rgb[2] = Some(v as u8),
            _ => {}
        }
    }
}

/// ASCII payloads are read here rather than by `ply-rs-bw`, whose number grammar rejects `nan`,
/// `inf`, `.5` and `5.`: one element per line, whitespace-separated, parsed with Rust's float
/// parser. Elements before `vertex` are skipped line by line.
fn read_ascii_vertices(
    path: &Path,
    reader: &mut impl BufRead,
    header: &Header,
    vertex_pos: usize,
) -> Result<Vec<PlyVertex>, EpisodeError> {
    let mut line = String::new();
    let mut line_no = 0usize;
    let mut next_line = |reader: &mut dyn BufRead, line: &mut String, element: &str| {
        line.clear();
        line_no += 1;
        match reader.read_line(line) {
            Ok(0) => Err(EpisodeError::topic(
                path,
                element,
                EpisodeErrorKind::Truncated(format!("file ends at payload line {line_no}")),
            )),
            Ok(_) => Ok(line_no),
            Err(e) => Err(EpisodeError::file(path, EpisodeErrorKind::Io(e))),
        }
    };
    for (name, element) in header.elements.iter().take(vertex_pos) {
        for _ in 0..element.count {
            next_line(reader, &mut line, name)?;
        }
    }
    let (_, vertex) = header.elements.get_index(vertex_pos).ok_or_else(|| {
        EpisodeError::file(
            path,
            EpisodeErrorKind::Malformed("no vertex element".into()),
        )
    })?;
    let names: Vec<&str> = vertex.properties.keys().map(|k| k.as_str()).collect();
    let mut out = Vec::with_capacity(vertex.count.min(1 << 20));
    for _ in 0..vertex.count {
        let n = next_line(reader, &mut line, "vertex")?;
        let mut v = PlyVertex::default();
        let mut tokens = line.split_ascii_whitespace();
        for name in &names {
            let value = tokens
                .next()
                .and_then(|t| t.parse::<f64>().ok())
                .ok_or_else(|| {
                    EpisodeError::topic(
                        path,
                        "vertex",
                        EpisodeErrorKind::Malformed(format!(
                            "payload line {n}: property `{name}` is missing or not a number"
                        )),
                    )
                })?;
            let property = if matches!(*name, "red" | "green" | "blue") {
                Property::UChar(value.clamp(0.0, 255.0) as u8)
            } else {
                Property::Double(value)
            };
            v.set_property(name, property);
        }
        out.push(v);
    }
    Ok(out)
}

fn bad(path: &Path, kind: EpisodeErrorKind) -> EpisodeError {
    EpisodeError::topic(path, "vertex", kind)
}

/// Reads the `vertex` element of a PLY file as a cloud (metres, the file's frame taken as the
/// world frame). Returns the cloud and the number of non-finite points dropped. Files and clouds
/// past the bounds in [`super::limits`] are refused.
pub fn read_ply_cloud(path: &Path) -> Result<(Cloud, usize), EpisodeError> {
    let file_len = super::limits::check_file_size(path)?;
    if file_len == 0 {
        return Err(EpisodeError::file(path, EpisodeErrorKind::Empty));
    }
    let file =
        std::fs::File::open(path).map_err(|e| EpisodeError::file(path, EpisodeErrorKind::Io(e)))?;
    let mut reader = BufReader::new(file);
    let parser = Parser::<PlyVertex>::new();
    let header = parser.read_header(&mut reader).map_err(|e| {
        EpisodeError::file(
            path,
            EpisodeErrorKind::NotFormat {
                format: "PLY",
                detail: e
                    .to_string()
                    .lines()
                    .next()
                    .unwrap_or("bad header")
                    .to_string(),
            },
        )
    })?;
    let Some(vertex_pos) = header.elements.get_index_of("vertex") else {
        let have: Vec<&str> = header.elements.keys().map(|k| k.as_str()).collect();
        return Err(EpisodeError::file(
            path,
            EpisodeErrorKind::MissingTopic {
                available: format!("elements: {}", have.join(", ")),
            },
        ));
    };
    let ascii = header.encoding == Encoding::Ascii;
    // Validate the elements we will read: the vertex element and any before it.
    for (name, element) in header.elements.iter().take(vertex_pos + 1) {
        if element.count as u64 > file_len {
            return Err(EpisodeError::topic(
                path,
                name.as_str(),
                EpisodeErrorKind::Truncated(format!(
                    "header declares {} elements but the file has only {file_len} bytes",
                    element.count
                )),
            ));
        }
        let list = element
            .properties
            .values()
            .find(|p| matches!(p.data_type, PropertyType::List(..)));
        if let (Some(list), false) = (list, ascii && name != "vertex") {
            return Err(EpisodeError::topic(
                path,
                name.as_str(),
                EpisodeErrorKind::BadField(format!(
                    "list property `{}` before/in the vertex element is not supported",
                    list.name
                )),
            ));
        }
    }
    let vertex_def = &header.elements[vertex_pos];
    super::limits::check_point_count(vertex_def.count).map_err(|kind| bad(path, kind))?;
    for axis in ["x", "y", "z"] {
        match vertex_def.properties.get(axis).map(|p| &p.data_type) {
            Some(PropertyType::Scalar(ScalarType::Float | ScalarType::Double)) => {}
            Some(other) => {
                return Err(bad(
                    path,
                    EpisodeErrorKind::BadField(format!(
                        "`{axis}` is {other:?}, expected float or double"
                    )),
                ))
            }
            None => {
                return Err(bad(
                    path,
                    EpisodeErrorKind::BadField(format!("no `{axis}` property")),
                ))
            }
        }
    }
    let has_color = ["red", "green", "blue"].iter().all(|c| {
        matches!(
            vertex_def.properties.get(*c).map(|p| &p.data_type),
            Some(PropertyType::Scalar(ScalarType::UChar))
        )
    });

    let vertices = if ascii {
        read_ascii_vertices(path, &mut reader, &header, vertex_pos)?
    } else {
        let mut vertices = Vec::new();
        for (i, (_, element)) in header.elements.iter().take(vertex_pos + 1).enumerate() {
            let read = parser
                .read_payload_for_element(&mut reader, element, &header)
                .map_err(|e| {
                    let first = e.to_string().lines().next().unwrap_or("").to_string();
                    EpisodeError::topic(
                        path,
                        element.name.as_str(),
                        EpisodeErrorKind::Truncated(format!(
                            "payload ends early or is malformed: {first}"
                        )),
                    )
                })?;
            if i == vertex_pos {
                vertices = read;
            }
        }
        vertices
    };

    let mut cloud = Cloud {
        points_m: Vec::with_capacity(vertices.len()),
        colors: has_color.then(|| Vec::with_capacity(vertices.len())),
    };
    let mut dropped = 0;
    for v in &vertices {
        if !v.xyz.iter().all(|c| c.is_finite()) {
            dropped += 1;
            continue;
        }
        cloud.points_m.push(Point3::new(
            v.xyz[0] as f32,
            v.xyz[1] as f32,
            v.xyz[2] as f32,
        ));
        if let Some(colors) = cloud.colors.as_mut() {
            colors.push([
                v.rgb[0].unwrap_or(0),
                v.rgb[1].unwrap_or(0),
                v.rgb[2].unwrap_or(0),
            ]);
        }
    }
    if cloud.is_empty() {
        return Err(bad(path, EpisodeErrorKind::NoFinitePoints { dropped }));
    }
    super::limits::check_cloud_of(path, "vertex", &cloud)?;
    Ok((cloud, dropped))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn write(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::File::create(&p).unwrap().write_all(bytes).unwrap();
        p
    }

    #[test]
    fn ascii_double_with_colour_and_nan() {
        let dir = tempfile::tempdir().unwrap();
        let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\n\
                    property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 0\n\
                    property list uchar int vertex_indices\nend_header\n\
                    0.5 1 -2 10 20 30\nnan 0 0 1 2 3\n1e-3 2.5 3 255 0 7\n";
        let p = write(dir.path(), "a.ply", text.as_bytes());
        let (cloud, dropped) = read_ply_cloud(&p).unwrap();
        assert_eq!(dropped, 1);
        assert_eq!(
            cloud.points_m,
            vec![Point3::new(0.5, 1.0, -2.0), Point3::new(1e-3, 2.5, 3.0)]
        );
        assert_eq!(cloud.colors, Some(vec![[10, 20, 30], [255, 0, 7]]));
    }

    #[test]
    fn binary_float_without_colour() {
        let dir = tempfile::tempdir().unwrap();
        let mut bytes = b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
        for v in [1.0f32, 2.0, 3.0, -4.0, 5.5, 6.0] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        let p = write(dir.path(), "b.ply", &bytes);
        let (cloud, _) = read_ply_cloud(&p).unwrap();
        assert_eq!(cloud.points_m[1], Point3::new(-4.0, 5.5, 6.0));
        assert!(cloud.colors.is_none());
        // Cut inside the payload, inside the header, and a huge count: errors, no panic.
        let cut = write(dir.path(), "c.ply", &bytes[..bytes.len() - 3]);
        assert!(read_ply_cloud(&cut).is_err());
        let cut = write(dir.path(), "d.ply", &bytes[..30]);
        assert!(read_ply_cloud(&cut).is_err());
        let mut huge = b"ply\nformat binary_little_endian 1.0\nelement vertex 99999999999\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
        huge.extend_from_slice(&bytes[bytes.len() - 24..]);
        let huge = write(dir.path(), "e.ply", &huge);
        assert!(read_ply_cloud(&huge).is_err());
    }
}
