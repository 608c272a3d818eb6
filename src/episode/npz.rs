//! TAX-Pose / NDF `.npz` demos: `clouds` `[P, 3]` (float64 or float32, world frame, metres),
//! `classes` `[P]` (0 = action, 1 = anchor, others ignored; float or integer) and optional
//! `colors` `[P, 3]` (uint8, or float in 0–1 or 0–255). Other arrays (pickled ids, poses) are
//! ignored.

use std::fs::File;
use std::io::BufReader;
use std::path::Path;

use nalgebra::Point3;
use ndarray::{Array1, Array2};
use ndarray_npy::{NpzReader, ReadNpzError};

use super::mcap_read::{ACTION_CLASS, ANCHOR_CLASS};
use super::{Cloud, Episode, EpisodeError, EpisodeErrorKind, EpisodeKind, Meshes, Observation};

type Npz = NpzReader<BufReader<File>>;

fn read_f64_2d(npz: &mut Npz, name: &str) -> Result<Array2<f64>, ReadNpzError> {
    match npz.by_name::<ndarray::OwnedRepr<f64>, ndarray::Ix2>(name) {
        Ok(a) => Ok(a),
        Err(_) => npz
            .by_name::<ndarray::OwnedRepr<f32>, ndarray::Ix2>(name)
            .map(|a| a.mapv(f64::from)),
    }
}

fn read_labels(npz: &mut Npz, name: &str) -> Result<Array1<f64>, ReadNpzError> {
    macro_rules! try_as {
        ($first:ty $(, $t:ty)*) => {{
            let result = npz.by_name::<ndarray::OwnedRepr<$first>, ndarray::Ix1>(name).map(|a| a.mapv(|v| v as f64));
            $(
                let result = match result {
                    Ok(a) => Ok(a),
                    Err(_) => npz.by_name::<ndarray::OwnedRepr<$t>, ndarray::Ix1>(name).map(|a| a.mapv(|v| v as f64)),
                };
            )*
            result
        }};
    }
    try_as!(f64, f32, i64, i32, u8, i8, u16, i16, u32, u64)
}

fn read_colors(npz: &mut Npz, name: &str) -> Option<Vec<[u8; 3]>> {
    if let Ok(a) = npz.by_name::<ndarray::OwnedRepr<u8>, ndarray::Ix2>(name) {
        if a.ncols() != 3 {
            return None;
        }
        return Some(a.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect());
    }
    let a = read_f64_2d(npz, name).ok()?;
    if a.ncols() != 3 {
        return None;
    }
    let max = a
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    let scale = if max <= 1.0 { 255.0 } else { 1.0 };
    let to_u8 = |v: f64| (v * scale).round().clamp(0.0, 255.0) as u8;
    Some(
        a.rows()
            .into_iter()
            .map(|r| [to_u8(r[0]), to_u8(r[1]), to_u8(r[2])])
            .collect(),
    )
}

fn u16_at(b: &[u8], at: usize) -> Option<usize> {
    Some(u16::from_le_bytes(b.get(at..at + 2)?.try_into().ok()?) as usize)
}

fn u32_at(b: &[u8], at: usize) -> Option<usize> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?) as usize)
}

/// The header text of an NPY array (the Python dict literal after the magic and length), or
/// `None` where there is none.
fn npy_header(npy: &[u8]) -> Option<&str> {
    if !npy.starts_with(b"\x93NUMPY") {
        return None;
    }
    let (len, start): (usize, usize) = match npy.get(6)? {
        1 => (u16_at(npy, 8)?, 10),
        _ => (u32_at(npy, 8)?, 12),
    };
    std::str::from_utf8(npy.get(start..start.checked_add(len)?)?).ok()
}

/// Longest NPY header accepted, in bytes (NumPy writes about 120; its own reader refuses past
/// 10,000 since 1.24 unless told otherwise).
const MAX_NPY_HEADER_BYTES: usize = 10_000;

/// NumPy writes a flat dict literal, `{'descr': '<f4', 'fortran_order': False, 'shape': (71, 3),
/// }`. The NPY reader's grammar (py_literal, a PEG) backtracks exponentially on nested brackets:
/// a 3.6 KB file whose header starts `{{{{{{…` ran for minutes (found by fuzzing,
/// `tests/fixtures/fuzz/npz/`). Accept one dict with one level of parentheses and no lists
/// (structured dtypes are not point clouds anyway).
fn plain_header(header: &str) -> Result<(), String> {
    if header.len() > MAX_NPY_HEADER_BYTES {
        return Err(format!(
            "is {} bytes, more than the {MAX_NPY_HEADER_BYTES} accepted",
            header.len()
        ));
    }
    let (mut braces, mut parens) = (0usize, 0i32);
    for c in header.chars() {
        match c {
            '{' => braces += 1,
            '(' => parens += 1,
            ')' => parens -= 1,
            '[' | ']' => return Err("holds a list (not a plain array header)".into()),
            _ => {}
        }
        if braces > 1 || !(0..=1).contains(&parens) {
            return Err("nests brackets (not a plain dict literal)".into());
        }
    }
    if braces != 1 || header.matches('}').count() != 1 {
        return Err("is not one dict literal".into());
    }
    Ok(())
}

/// Bytes an NPY header's `descr` and `shape` call for, or `None` when the header does not parse
/// (the NPY reader then reports it).
fn npy_declared_bytes(header: &str) -> Option<u128> {
    let descr = header.split("'descr':").nth(1)?.split('\'').nth(1)?;
    let item: u128 = descr
        .trim_start_matches(|c: char| !c.is_ascii_digit())
        .parse()
        .ok()?;
    let shape = header
        .split("'shape':")
        .nth(1)?
        .split('(')
        .nth(1)?
        .split(')')
        .next()?;
    shape
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .try_fold(item, |acc, d| acc.checked_mul(d.parse::<u128>().ok()?))
}

/// Deflate never expands data by more than about 1032:1, so a member of `compressed` bytes holds
/// at most this many times as much.
const MAX_DEFLATE_RATIO: u128 = 1100;
/// Bytes of a deflated member inflated to read its NPY header (headers are a few hundred bytes).
const NPY_HEADER_PREFIX: u64 = 64 * 1024;

/// The first bytes of a deflated (method 8) member: enough for its NPY header.
fn inflate_prefix(compressed: &[u8]) -> Vec<u8> {
    use std::io::Read as _;
    let mut head = Vec::new();
    // A corrupt stream stops early; what was inflated is still parsed (and may not parse).
    let _ = flate2::read::DeflateDecoder::new(compressed)
        .take(NPY_HEADER_PREFIX)
        .read_to_end(&mut head);
    head
}

/// ndarray-npy allocates an array's full declared shape before reading its data, so a crafted
/// shape aborts the process on allocation. Check every member's declared size first: a stored
/// member (`np.savez`, the TAX-Pose/NDF layout) against the bytes the archive holds, a deflated
/// one (`np.savez_compressed`) against its uncompressed size and the most its compressed bytes
/// can inflate to.
fn check_stored_shapes(bytes: &[u8]) -> Result<(), String> {
    // End of central directory: signature, then the directory's size and offset.
    let Some(eocd) = bytes.windows(4).rposition(|w| w == b"PK\x05\x06") else {
        return Ok(());
    };
    let (Some(entries), Some(mut at)) = (u16_at(bytes, eocd + 10), u32_at(bytes, eocd + 16)) else {
        return Ok(());
    };
    for _ in 0..entries {
        if bytes.get(at..at + 4) != Some(b"PK\x01\x02") {
            return Ok(());
        }
        let (Some(method), Some(compressed), Some(size), Some(n), Some(e), Some(c), Some(local)) = (
            u16_at(bytes, at + 10),
            u32_at(bytes, at + 20),
            u32_at(bytes, at + 24),
            u16_at(bytes, at + 28),
            u16_at(bytes, at + 30),
            u16_at(bytes, at + 32),
            u32_at(bytes, at + 42),
        ) else {
            return Ok(());
        };
        let name = String::from_utf8_lossy(bytes.get(at + 46..at + 46 + n).unwrap_or_default())
            .into_owned();
        at += 46 + n + e + c;
        if (method != 0 && method != 8) || size == u32::MAX as usize {
            continue;
        }
        let (Some(ln), Some(le)) = (u16_at(bytes, local + 26), u16_at(bytes, local + 28)) else {
            continue;
        };
        let data = local + 30 + ln + le;
        // A stored member holds its `size` bytes, a deflated one its `compressed` bytes.
        let stored_len = if method == 0 { size } else { compressed };
        let Some(stream) = bytes.get(data..data.saturating_add(stored_len).min(bytes.len())) else {
            continue;
        };
        // The member's first bytes (inflated if deflated): the NPY magic, length and header.
        let (head, holds) = if method == 0 {
            let head = &stream[..stream.len().min(NPY_HEADER_PREFIX as usize)];
            (head.to_vec(), size as u128)
        } else {
            let most = (stream.len() as u128).saturating_mul(MAX_DEFLATE_RATIO);
            (inflate_prefix(stream), most.min(size as u128))
        };
        if !head.starts_with(b"\x93NUMPY") {
            continue;
        }
        let header = npy_header(&head)
            .ok_or_else(|| {
                format!("is cut short, not UTF-8 or longer than {MAX_NPY_HEADER_BYTES} bytes")
            })
            .and_then(|h| plain_header(h).map(|()| h))
            .map_err(|why| format!("array {name}: its NPY header {why}"))?;
        if let Some(declared) = npy_declared_bytes(header) {
            if declared > holds {
                return Err(format!(
                    "array {name} declares {declared} bytes of data but holds at most {holds}"
                ));
            }
        }
    }
    Ok(())
}

/// Reads a TAX-Pose/NDF `.npz` as an observation episode (no demo, no targets).
pub fn read_npz(path: &Path) -> Result<Episode, EpisodeError> {
    let file = File::open(path).map_err(|e| EpisodeError::file(path, EpisodeErrorKind::Io(e)))?;
    let len = file.metadata().map(|m| m.len()).unwrap_or(0);
    if len == 0 {
        return Err(EpisodeError::file(path, EpisodeErrorKind::Empty));
    }
    let not_npz = |detail: String| {
        EpisodeError::file(
            path,
            EpisodeErrorKind::NotFormat {
                format: "NPZ",
                detail,
            },
        )
    };
    let raw = std::fs::read(path).map_err(|e| EpisodeError::file(path, EpisodeErrorKind::Io(e)))?;
    check_stored_shapes(&raw).map_err(not_npz)?;
    drop(raw);
    let mut npz = NpzReader::new(BufReader::new(file)).map_err(|e| not_npz(e.to_string()))?;
    let names = npz.names().map_err(|e| not_npz(e.to_string()))?;
    for required in ["clouds", "classes"] {
        if !names.iter().any(|n| n == required) {
            return Err(EpisodeError::topic(
                path,
                required,
                EpisodeErrorKind::MissingTopic {
                    available: format!("arrays: {}", names.join(", ")),
                },
            ));
        }
    }
    let clouds = read_f64_2d(&mut npz, "clouds").map_err(|e| {
        EpisodeError::topic(
            path,
            "clouds",
            EpisodeErrorKind::BadField(format!("expected a float [P, 3] array: {e}")),
        )
    })?;
    if clouds.ncols() != 3 {
        return Err(EpisodeError::topic(
            path,
            "clouds",
            EpisodeErrorKind::BadField(format!("shape is {:?}, expected [P, 3]", clouds.shape())),
        ));
    }
    let classes = read_labels(&mut npz, "classes").map_err(|e| {
        EpisodeError::topic(
            path,
            "classes",
            EpisodeErrorKind::BadField(format!("expected a numeric [P] array: {e}")),
        )
    })?;
    if classes.len() != clouds.nrows() {
        return Err(EpisodeError::topic(
            path,
            "classes",
            EpisodeErrorKind::BadField(format!(
                "has {} labels for {} points",
                classes.len(),
                clouds.nrows()
            )),
        ));
    }
    let mut warnings = Vec::new();
    let colors = if names.iter().any(|n| n == "colors") {
        let c = read_colors(&mut npz, "colors").filter(|c| c.len() == clouds.nrows());
        if c.is_none() {
            warnings.push(format!(
                "{}: array `colors` is not a [P, 3] numeric array (e.g. pickled None); ignored",
                path.display()
            ));
        }
        c
    } else {
        None
    };

    let mut action = Cloud {
        points_m: Vec::new(),
        colors: colors.as_ref().map(|_| Vec::new()),
    };
    let mut anchor = action.clone();
    let mut dropped = 0;
    for (i, row) in clouds.rows().into_iter().enumerate() {
        let p = [row[0], row[1], row[2]];
        if !p.iter().all(|v| v.is_finite()) {
            dropped += 1;
            continue;
        }
        let label = classes[i];
        let target = if label == ACTION_CLASS as f64 {
            &mut action
        } else if label == ANCHOR_CLASS as f64 {
            &mut anchor
        } else {
            continue;
        };
        target
            .points_m
            .push(Point3::new(p[0] as f32, p[1] as f32, p[2] as f32));
        if let (Some(out), Some(src)) = (target.colors.as_mut(), colors.as_ref()) {
            out.push(src[i]);
        }
    }
    for (cloud, class, role) in [
        (&action, ACTION_CLASS, "action"),
        (&anchor, ANCHOR_CLASS, "anchor"),
    ] {
        if cloud.is_empty() {
            return Err(EpisodeError::topic(
                path,
                "classes",
                EpisodeErrorKind::EmptyClass { class, role },
            ));
        }
    }
    Ok(Episode {
        source: path.to_path_buf(),
        name: super::file_stem(path),
        task: super::UNKNOWN_TASK.into(),
        kind: EpisodeKind::Observation,
        seed: None,
        observation: Observation { action, anchor },
        demo: None,
        targets: Vec::new(),
        meshes: Meshes::default(),
        dropped_points: dropped,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;
    use ndarray_npy::NpzWriter;

    #[test]
    fn splits_by_class_and_drops_nan() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("demo.npz");
        let mut w = NpzWriter::new(File::create(&p).unwrap());
        let clouds = array![
            [0.0, 0.0, 1.0],
            [1.0, 2.0, 3.0],
            [f64::NAN, 0.0, 0.0],
            [4.0, 5.0, 6.0],
            [9.0, 9.0, 9.0]
        ];
        w.add_array("clouds", &clouds).unwrap();
        w.add_array("classes", &array![0.0, 1.0, 0.0, 1.0, 2.0])
            .unwrap();
        w.add_array(
            "colors",
            &array![[1u8, 2, 3], [4, 5, 6], [7, 8, 9], [10, 11, 12], [0, 0, 0]],
        )
        .unwrap();
        w.finish().unwrap();
        let ep = read_npz(&p).unwrap();
        assert_eq!(
            ep.observation.action.points_m,
            vec![Point3::new(0.0, 0.0, 1.0)]
        );
        assert_eq!(ep.observation.anchor.len(), 2);
        assert_eq!(
            ep.observation.anchor.colors,
            Some(vec![[4, 5, 6], [10, 11, 12]])
        );
        assert_eq!(ep.dropped_points, 1);
    }
}
