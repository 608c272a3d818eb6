//! The documented input limits (`taxposed::episode::limits`, README "Limits"), each tried with a
//! generated file just past it through the real `viz` binary: one clear line naming the file,
//! exit 1, no recording written, and no time or memory spent on what the file claims.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};
mod viz_support;

use taxposed::episode::limits::{
    MAX_CLOUD_POINTS, MAX_COORDINATE_M, MAX_FILE_BYTES, MAX_MESH_ELEMENTS, MAX_RECORD_BYTES,
};

/// Run `viz ARGS --save DIR/out.rrd` and check the contract: exit 1, the last stderr line names
/// `named` and contains `says`, nothing at `--save`, and it took under `limit`.
fn refused(dir: &Path, args: &[&std::ffi::OsStr], named: &Path, says: &str, limit: Duration) {
    let out = dir.join("out.rrd");
    let w = viz_support::weights_in(dir);
    let start = Instant::now();
    let o: Output = Command::new(env!("CARGO_BIN_EXE_viz"))
        .args(args)
        .arg("--save")
        .arg(&out)
        .arg("--weights")
        .arg(&w)
        .env_remove("RERUN")
        .output()
        .unwrap();
    let took = start.elapsed();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let line = err
        .lines()
        .find(|l| l.contains(says))
        .unwrap_or_else(|| panic!("no line says {says:?}: {err}"));
    assert!(
        line.contains(&named.display().to_string()),
        "the line does not name {}: {line}",
        named.display()
    );
    assert!(!out.exists(), "a recording was written");
    assert!(took < limit, "took {took:?}");
}

fn os<S: AsRef<std::ffi::OsStr> + ?Sized>(s: &S) -> &std::ffi::OsStr {
    s.as_ref()
}

/// A binary little-endian PLY with `n` float xyz vertices; `data` gives their bytes, or the
/// file is extended sparsely with zeros (points at the origin) when `None`.
fn write_ply(path: &Path, n: usize, data: Option<&[f32]>) {
    let mut f = std::fs::File::create(path).unwrap();
    write!(
        f,
        "ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    .unwrap();
    match data {
        Some(values) => {
            for v in values {
                f.write_all(&v.to_le_bytes()).unwrap();
            }
        }
        None => {
            let header = f.metadata().unwrap().len();
            f.set_len(header + 12 * n as u64).unwrap();
        }
    }
}

#[test]
fn a_cloud_with_absurd_coordinates_is_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let action = dir.path().join("far.ply");
    let anchor = dir.path().join("rack.ply");
    // Finite, absurd: 1e38 m. (Before the bound, such a pair kept viz busy for minutes.)
    let mut far = Vec::new();
    for i in 0..200 {
        far.extend_from_slice(&[1e38 * (i as f32 / 200.0), -3e37, 1e38]);
    }
    write_ply(&action, 200, Some(&far));
    let mut near = Vec::new();
    for i in 0..200 {
        near.extend_from_slice(&[0.01 * i as f32, 0.0, 0.3]);
    }
    write_ply(&anchor, 200, Some(&near));
    refused(
        dir.path(),
        &[
            os("--action"),
            action.as_os_str(),
            os("--anchor"),
            anchor.as_os_str(),
        ],
        &action,
        &format!("beyond the {MAX_COORDINATE_M} m accepted"),
        Duration::from_secs(60),
    );
}

#[test]
fn a_cloud_one_point_past_the_limit_is_refused_before_it_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let action = dir.path().join("huge.ply");
    let anchor = dir.path().join("rack.ply");
    write_ply(&action, MAX_CLOUD_POINTS + 1, None);
    write_ply(
        &anchor,
        3,
        Some(&[0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.1, 0.0]),
    );
    refused(
        dir.path(),
        &[
            os("--action"),
            action.as_os_str(),
            os("--anchor"),
            anchor.as_os_str(),
        ],
        &action,
        &format!(
            "{} points, more than the {MAX_CLOUD_POINTS}",
            MAX_CLOUD_POINTS + 1
        ),
        Duration::from_secs(60),
    );
}

#[test]
fn a_file_one_byte_past_the_limit_is_refused_before_it_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.mcap");
    let f = std::fs::File::create(&path).unwrap();
    f.set_len(MAX_FILE_BYTES + 1).unwrap(); // sparse: no disk, no memory
    refused(
        dir.path(),
        &[path.as_os_str()],
        &path,
        &format!("more than the {MAX_FILE_BYTES} accepted"),
        Duration::from_secs(60),
    );
}

/// A CDR `sensor_msgs/msg/PointCloud2` message of `height × width` xyz float points whose
/// data holds `data_len` bytes.
fn pointcloud2(height: u32, width: u32, data_len: u32) -> Vec<u8> {
    let mut b = vec![0x00, 0x01, 0x00, 0x00];
    b.extend_from_slice(&0u32.to_le_bytes());
    b.extend_from_slice(&0u32.to_le_bytes());
    b.extend_from_slice(&6u32.to_le_bytes());
    b.extend_from_slice(b"world\0");
    b.extend_from_slice(&[0, 0]);
    b.extend_from_slice(&height.to_le_bytes());
    b.extend_from_slice(&width.to_le_bytes());
    b.extend_from_slice(&3u32.to_le_bytes());
    for (i, name) in ["x", "y", "z"].iter().enumerate() {
        b.extend_from_slice(&2u32.to_le_bytes());
        b.extend_from_slice(name.as_bytes());
        b.push(0);
        b.extend_from_slice(&[0, 0]);
        b.extend_from_slice(&(4 * i as u32).to_le_bytes());
        b.push(7); // FLOAT32
        b.extend_from_slice(&[0, 0, 0]);
        b.extend_from_slice(&1u32.to_le_bytes());
    }
    b.push(0);
    b.extend_from_slice(&[0, 0, 0]);
    b.extend_from_slice(&12u32.to_le_bytes()); // point_step
    b.extend_from_slice(&width.wrapping_mul(12).to_le_bytes()); // row_step
    b.extend_from_slice(&data_len.to_le_bytes());
    b.extend(std::iter::repeat_n(0u8, data_len as usize));
    b.push(1);
    b
}

#[test]
fn a_64_byte_message_that_claims_2_pow_32_points_is_refused_without_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("claims.mcap");
    let f = std::fs::File::create(&path).unwrap();
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .profile("ros2")
        .create(std::io::BufWriter::new(f))
        .unwrap();
    let schema = w
        .add_schema("sensor_msgs/msg/PointCloud2", "ros2msg", b"")
        .unwrap();
    let meta = BTreeMap::new();
    // 2^16 × 2^16 = 2^32 points; 64 bytes of point data.
    let claim = pointcloud2(1 << 16, 1 << 16, 64);
    for (seq, topic) in ["/action/points", "/anchor/points"].iter().enumerate() {
        let ch = w.add_channel(schema, topic, "cdr", &meta).unwrap();
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: seq as u32,
                log_time: 0,
                publish_time: 0,
            },
            &claim,
        )
        .unwrap();
    }
    w.finish().unwrap();
    drop(w);
    refused(
        dir.path(),
        &[path.as_os_str()],
        &path,
        "point data has 64 bytes",
        Duration::from_secs(60),
    );
}

#[test]
fn a_message_one_byte_past_the_limit_is_refused() {
    // An MCAP file of a header and one top-level message record of MAX_RECORD_BYTES + 1 bytes,
    // all present in the file (a sparse run of zeros), so the file stays under the file limit
    // and it is the record's own length that is refused.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big-message.mcap");
    let mut bytes = b"\x89MCAP0\r\n".to_vec();
    let mut header = Vec::new();
    for s in ["", "input_limits"] {
        header.extend_from_slice(&(s.len() as u32).to_le_bytes());
        header.extend_from_slice(s.as_bytes());
    }
    bytes.push(0x01);
    bytes.extend_from_slice(&(header.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&header);
    let message_len = MAX_RECORD_BYTES as u64 + 1;
    bytes.push(0x05);
    bytes.extend_from_slice(&message_len.to_le_bytes());
    let mut f = std::fs::File::create(&path).unwrap();
    f.write_all(&bytes).unwrap();
    let len = bytes.len() as u64 + message_len;
    f.set_len(len).unwrap();
    drop(f);
    assert!(len < MAX_FILE_BYTES);
    refused(
        dir.path(),
        &[path.as_os_str()],
        &path,
        &format!("over a limit: a record (opcode 0x05) of {message_len} bytes, more than the {MAX_RECORD_BYTES} accepted"),
        Duration::from_secs(60),
    );
}

#[test]
fn a_mesh_one_triangle_past_the_limit_is_refused() {
    // The example episode with its mug mesh grown to MAX_MESH_ELEMENTS + 1 triangles (valid
    // indices, so only the size is wrong), written by the library's MCAP writer.
    let dir = tempfile::tempdir().unwrap();
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/2racks.mcap");
    let mut episode =
        taxposed::episode::read_episode(&example, &Default::default()).expect("the example");
    let mug = &mut episode.meshes.action[0];
    let part = mug.part.clone();
    let first = mug.triangles[0];
    mug.triangles.resize(MAX_MESH_ELEMENTS + 1, first);
    let path = dir.path().join("big-mesh.mcap");
    episode.source = path.clone();
    taxposed::episode::mcap_write::write_mcap(&path, &episode).unwrap();
    refused(
        dir.path(),
        &[path.as_os_str()],
        &path,
        &format!(
            "[mesh {part}]: over a limit: {} vertices or triangles, more than the {MAX_MESH_ELEMENTS}",
            MAX_MESH_ELEMENTS + 1
        ),
        Duration::from_secs(60),
    );
}
