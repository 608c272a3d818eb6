//! Writing an episode as MCAP (contracts §1): JSON `foxglove.PointCloud` clouds with the full
//! JSON schema embedded, `/episode` and the mesh topics. The file is written to a temporary
//! file in the destination's directory and renamed into place, so a failure never leaves a
//! half-written file.

use std::collections::BTreeMap;
use std::io::{BufWriter, Write as _};
use std::path::Path;

use mcap::records::MessageHeader;

use super::episode_json::{
    self, EPISODE_JSON_SCHEMA, EPISODE_SCHEMA_NAME, MESH_JSON_SCHEMA, MESH_SCHEMA_NAME,
};
use super::foxglove_json::{self, POINT_CLOUD_JSON_SCHEMA, POINT_CLOUD_SCHEMA_NAME};
use super::mcap_read::{ACTION_MESH_TOPIC, ANCHOR_MESH_TOPIC, EPISODE_TOPIC};
use super::{Episode, EpisodeError, EpisodeErrorKind, ReadOptions};

/// Log time of the observation X (ns).
pub const OBSERVATION_LOG_TIME_NS: u64 = 0;
/// Log time of the demo Y (ns): 1 s.
pub const DEMO_LOG_TIME_NS: u64 = 1_000_000_000;
/// Frame id written on every cloud.
pub const WORLD_FRAME: &str = "world";

fn write_err(path: &Path, what: impl std::fmt::Display) -> EpisodeError {
    EpisodeError::file(path, EpisodeErrorKind::Write(what.to_string()))
}

/// Writes `episode` to `path` (see [`super::write_mcap`]).
pub fn write_mcap(path: &Path, episode: &Episode) -> Result<(), EpisodeError> {
    let observations = std::iter::once(("observation", &episode.observation))
        .chain(episode.demo.iter().map(|d| ("demo", d)));
    for (which, obs) in observations {
        for (role, cloud) in [("action", &obs.action), ("anchor", &obs.anchor)] {
            if cloud.is_empty() {
                return Err(write_err(
                    path,
                    format!("the {which} {role} cloud is empty"),
                ));
            }
            if cloud
                .points_m
                .iter()
                .any(|p| !p.coords.iter().all(|v| v.is_finite()))
            {
                return Err(write_err(
                    path,
                    format!("the {which} {role} cloud has non-finite points"),
                ));
            }
        }
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::Builder::new()
        .prefix(".taxposed-")
        .suffix(".mcap.tmp")
        .tempfile_in(dir)
        .map_err(|e| {
            write_err(
                path,
                format!("cannot create a temporary file in {}: {e}", dir.display()),
            )
        })?;
    {
        let mut buf = BufWriter::new(tmp.as_file_mut());
        write_records(&mut buf, episode).map_err(|e| write_err(path, e))?;
        buf.flush().map_err(|e| write_err(path, e))?;
    }
    tmp.as_file().sync_all().map_err(|e| write_err(path, e))?;
    tmp.persist(path).map_err(|e| write_err(path, e.error))?;
    Ok(())
}

fn write_records<W: std::io::Write + std::io::Seek>(
    out: W,
    episode: &Episode,
) -> Result<(), mcap::McapError> {
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .library(concat!("taxposed/", env!("CARGO_PKG_VERSION")))
        .create(out)?;
    let no_metadata = BTreeMap::new();
    let cloud_schema = w.add_schema(
        POINT_CLOUD_SCHEMA_NAME,
        "jsonschema",
        POINT_CLOUD_JSON_SCHEMA.as_bytes(),
    )?;
    let defaults = ReadOptions::default();
    let action_ch = w.add_channel(cloud_schema, &defaults.action_topic, "json", &no_metadata)?;
    let anchor_ch = w.add_channel(cloud_schema, &defaults.anchor_topic, "json", &no_metadata)?;
    let episode_schema = w.add_schema(
        EPISODE_SCHEMA_NAME,
        "jsonschema",
        EPISODE_JSON_SCHEMA.as_bytes(),
    )?;
    let episode_ch = w.add_channel(episode_schema, EPISODE_TOPIC, "json", &no_metadata)?;
    let mesh_schema = w.add_schema(MESH_SCHEMA_NAME, "jsonschema", MESH_JSON_SCHEMA.as_bytes())?;
    let action_mesh_ch = w.add_channel(mesh_schema, ACTION_MESH_TOPIC, "json", &no_metadata)?;
    let anchor_mesh_ch = w.add_channel(mesh_schema, ANCHOR_MESH_TOPIC, "json", &no_metadata)?;

    let mut sequence = 0u32;
    let mut put = |w: &mut mcap::Writer<W>, channel_id: u16, t: u64, data: &[u8]| {
        sequence += 1;
        w.write_to_known_channel(
            &MessageHeader {
                channel_id,
                sequence,
                log_time: t,
                publish_time: t,
            },
            data,
        )
    };

    let meta = episode_json::episode_to_json(
        &episode.task,
        episode.kind,
        &episode.name,
        episode.seed,
        &episode.targets,
    );
    put(&mut w, episode_ch, OBSERVATION_LOG_TIME_NS, meta.as_bytes())?;
    for (ch, meshes) in [
        (action_mesh_ch, &episode.meshes.action),
        (anchor_mesh_ch, &episode.meshes.anchor),
    ] {
        for mesh in meshes {
            put(
                &mut w,
                ch,
                OBSERVATION_LOG_TIME_NS,
                episode_json::mesh_to_json(mesh).as_bytes(),
            )?;
        }
    }
    let observations = std::iter::once((OBSERVATION_LOG_TIME_NS, &episode.observation))
        .chain(episode.demo.iter().map(|d| (DEMO_LOG_TIME_NS, d)));
    for (t, obs) in observations {
        for (ch, cloud) in [(action_ch, &obs.action), (anchor_ch, &obs.anchor)] {
            let json = foxglove_json::encode(cloud, WORLD_FRAME, t);
            put(&mut w, ch, t, json.as_bytes())?;
        }
    }
    w.finish()?;
    Ok(())
}
