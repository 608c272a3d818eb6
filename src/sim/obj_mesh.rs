//! Wavefront OBJ meshes, as Blender, PyBullet's data and ShapeNet ship them: `v` positions
//! (extra values such as `w` or vertex colours are ignored) and `f` polygons whose corners are
//! `i`, `i/t`, `i//n` or `i/t/n`, with 1-based or negative (relative) indices. Polygons are
//! fan-triangulated; vertices at bit-identical positions are welded, so a mesh split at seams
//! stays one connected surface. Normals, texture coordinates, groups, materials, lines and
//! points are ignored. OBJ has no units: `scale_m` says how many metres one file unit is.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::Point3;

use super::surface_mesh::SurfaceMesh;
use super::SimError;

/// The largest OBJ file read, bytes (a mug mesh is well under a megabyte).
pub const MAX_OBJ_BYTES: u64 = 256 << 20;

fn bad(path: &Path, line: usize, what: impl std::fmt::Display) -> SimError {
    SimError::Mesh(format!("{}: line {line}: {what}", path.display()))
}

/// Reads the OBJ file at `path` as one triangle mesh (file frame, metres after `scale_m`).
/// Fails with one line naming the file (and the line) on a missing or unreadable file, a number
/// that does not parse or is not finite, an index that is 0 or out of range, a face with fewer
/// than three corners, or a file without faces.
pub fn read_obj_mesh(path: &Path, scale_m: f64) -> Result<SurfaceMesh, SimError> {
    if !(scale_m.is_finite() && scale_m > 0.0) {
        return Err(SimError::InvalidParameter(format!(
            "mesh scale must be positive and finite, got {scale_m}"
        )));
    }
    let meta =
        std::fs::metadata(path).map_err(|e| SimError::Mesh(format!("{}: {e}", path.display())))?;
    if meta.len() > MAX_OBJ_BYTES {
        return Err(SimError::Mesh(format!(
            "{}: {} bytes, more than the {} MiB an OBJ mesh may have",
            path.display(),
            meta.len(),
            MAX_OBJ_BYTES >> 20
        )));
    }
    let bytes =
        std::fs::read(path).map_err(|e| SimError::Mesh(format!("{}: {e}", path.display())))?;
    let text = String::from_utf8_lossy(&bytes);
    parse_obj(path, &text, scale_m)
}

fn parse_obj(path: &Path, text: &str, scale_m: f64) -> Result<SurfaceMesh, SimError> {
    let mut positions: Vec<[f64; 3]> = Vec::new();
    let mut faces: Vec<Vec<usize>> = Vec::new();
    // A trailing backslash continues a statement on the next line.
    let mut pending = String::new();
    let mut start_line = 0;
    for (n, raw) in text.lines().enumerate() {
        let line_no = n + 1;
        let content = raw.split('#').next().unwrap_or("");
        if pending.is_empty() {
            start_line = line_no;
        }
        if let Some(cont) = content.trim_end().strip_suffix('\\') {
            pending.push_str(cont);
            pending.push(' ');
            continue;
        }
        pending.push_str(content);
        let statement = std::mem::take(&mut pending);
        let mut words = statement.split_whitespace();
        match words.next() {
            Some("v") => {
                let mut xyz = [0.0; 3];
                for (a, slot) in xyz.iter_mut().enumerate() {
                    let word = words
                        .next()
                        .ok_or_else(|| bad(path, start_line, "a vertex needs x, y and z"))?;
                    let v: f64 = word.parse().map_err(|_| {
                        bad(
                            path,
                            start_line,
                            format!("vertex coordinate {a} `{word}` is not a number"),
                        )
                    })?;
                    if !v.is_finite() {
                        return Err(bad(
                            path,
                            start_line,
                            format!("vertex coordinate {a} is {v}"),
                        ));
                    }
                    *slot = v * scale_m;
                }
                positions.push(xyz);
            }
            Some("f") => {
                let mut corners = Vec::new();
                for word in words {
                    let index = word.split('/').next().unwrap_or("");
                    let i: i64 = index.parse().map_err(|_| {
                        bad(
                            path,
                            start_line,
                            format!("face corner `{word}` has no vertex index"),
                        )
                    })?;
                    // Relative indices count back from the vertices read so far.
                    let resolved = if i > 0 {
                        i - 1
                    } else if i < 0 {
                        positions.len() as i64 + i
                    } else {
                        return Err(bad(
                            path,
                            start_line,
                            "vertex index 0 (OBJ indices start at 1)",
                        ));
                    };
                    if resolved < 0 || resolved as usize >= positions.len() {
                        return Err(bad(
                            path,
                            start_line,
                            format!(
                                "vertex index {i} with {} vertices read so far",
                                positions.len()
                            ),
                        ));
                    }
                    corners.push(resolved as usize);
                }
                if corners.len() < 3 {
                    return Err(bad(
                        path,
                        start_line,
                        format!("a face with {} corners", corners.len()),
                    ));
                }
                faces.push(corners);
            }
            _ => {}
        }
    }
    if faces.is_empty() {
        return Err(SimError::Mesh(format!(
            "{}: no faces (`f` lines)",
            path.display()
        )));
    }
    // Weld bit-identical positions, keep only the vertices the faces use.
    let mut welded: HashMap<[u64; 3], u32> = HashMap::new();
    let mut remap: Vec<Option<u32>> = vec![None; positions.len()];
    let mut mesh = SurfaceMesh::default();
    let mut index_of = |i: usize, mesh: &mut SurfaceMesh| -> u32 {
        if let Some(j) = remap[i] {
            return j;
        }
        let p = positions[i];
        let key = p.map(|c| (c + 0.0).to_bits());
        let j = *welded.entry(key).or_insert_with(|| {
            mesh.vertices_m.push(Point3::new(p[0], p[1], p[2]));
            (mesh.vertices_m.len() - 1) as u32
        });
        remap[i] = Some(j);
        j
    };
    for corners in &faces {
        let c: Vec<u32> = corners.iter().map(|&i| index_of(i, &mut mesh)).collect();
        for k in 1..c.len() - 1 {
            let t = [c[0], c[k], c[k + 1]];
            if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
                mesh.triangles.push(t);
            }
        }
    }
    if mesh.triangles.is_empty() {
        return Err(SimError::Mesh(format!(
            "{}: every face is degenerate (repeated corners)",
            path.display()
        )));
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<SurfaceMesh, SimError> {
        parse_obj(Path::new("m.obj"), text, 1.0)
    }

    #[test]
    fn reads_polygons_with_texture_and_normal_indices() {
        let text = "# a unit square and a triangle\no thing\nv 0 0 0\nv 1 0 0\nv 1 1 0 1.0\nv 0 1 0 0.5 0.5 0.5\n\
                    vn 0 0 1\nvt 0 0\nusemtl red\ns 1\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf -4//1 -3//1 -1//1\n";
        let mesh = parse(text).expect("parses");
        assert_eq!(mesh.vertices_m.len(), 4);
        assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 1, 3]]);
        assert_eq!(mesh.vertices_m[2], Point3::new(1.0, 1.0, 0.0));
    }

    #[test]
    fn scales_welds_and_continues_lines() {
        let text = "v 0 0 0\nv 1000 0 0\nv 0 1000 0\nv 1000 0 0\nf 1 2 \\\n 3\nf 1 4 3\n";
        let mesh = parse_obj(Path::new("m.obj"), text, 0.001).expect("parses");
        // Vertex 4 sits where vertex 2 does: welded.
        assert_eq!(mesh.vertices_m.len(), 3);
        assert_eq!(mesh.triangles, vec![[0, 1, 2], [0, 1, 2]]);
        assert!((mesh.vertices_m[1].x - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_files_name_the_line() {
        for (text, needle) in [
            ("v 0 0\nf 1 1 1\n", "line 1: a vertex needs"),
            ("v 0 0 x\n", "line 1: vertex coordinate 2 `x`"),
            ("v 0 0 nan\n", "line 1: vertex coordinate 2 is NaN"),
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n",
                "line 4: vertex index 4 with 3",
            ),
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n",
                "line 4: vertex index 0",
            ),
            ("v 0 0 0\nv 1 0 0\nf 1 2\n", "line 3: a face with 2 corners"),
            (
                "v 0 0 0\nv 1 0 0\nv 0 1 0\nf a b c\n",
                "line 4: face corner `a`",
            ),
            ("v 0 0 0\n", "no faces"),
            ("v 0 0 0\nv 1 0 0\nf 1 1 2\n", "degenerate"),
        ] {
            let e = parse(text).expect_err(text).to_string();
            assert!(e.contains("m.obj") && e.contains(needle), "{text:?}: {e}");
        }
        let e = read_obj_mesh(Path::new("/nonexistent/mug.obj"), 1.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/mug.obj"), "{e}");
        assert!(read_obj_mesh(Path::new("x.obj"), 0.0).is_err());
    }
}
