//! Reading an episode from an MCAP file (contracts §1): the cloud topics (or `/scene/points`),
//! `/episode` and the mesh topics. Records are streamed from the start of the file, so a file
//! whose summary or footer is missing (a recorder killed before it finished) is read from its
//! complete messages, with a warning.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use mcap::records::{op, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::cloud_message::CloudMessage;
use super::episode_json::{self, EpisodeMeta};
use super::limits::MAX_RECORD_BYTES;
use super::{
    foxglove_json, foxglove_proto, pointcloud2_cdr, Cloud, Episode, EpisodeError, EpisodeErrorKind,
    EpisodeKind, MeshObject, Meshes, Observation, ReadOptions,
};

/// Topic of a single segmented scene cloud with a per-point `class` field.
pub const SCENE_TOPIC: &str = "/scene/points";
/// Topic of the `taxposed.Episode` message.
pub const EPISODE_TOPIC: &str = "/episode";
/// Topic of the action object's `taxposed.Mesh` messages.
pub const ACTION_MESH_TOPIC: &str = "/action/mesh";
/// Topic of the anchor's `taxposed.Mesh` messages.
pub const ANCHOR_MESH_TOPIC: &str = "/anchor/mesh";
/// Class label of action points in `/scene/points`.
pub const ACTION_CLASS: i64 = 0;
/// Class label of anchor points in `/scene/points`.
pub const ANCHOR_CLASS: i64 = 1;

struct ChannelInfo {
    topic: String,
    message_encoding: String,
    schema_name: String,
    schema_encoding: String,
}

/// One message, in file order.
struct RawMessage {
    channel_id: u16,
    log_time_ns: u64,
    data: Vec<u8>,
}

/// Everything streamed out of the file.
struct Streamed {
    channels: HashMap<u16, ChannelInfo>,
    messages: Vec<RawMessage>,
    /// The error that stopped the stream, if any.
    stopped_by: Option<String>,
    /// Whether the DataEnd record was reached.
    data_end: bool,
    /// A record longer than [`MAX_RECORD_BYTES`] stopped the stream: the file is refused.
    over_limit: Option<String>,
}

fn stream_records(bytes: &[u8]) -> Streamed {
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(MAX_RECORD_BYTES),
    );
    let mut schemas: HashMap<u16, (String, String)> = HashMap::new();
    let mut out = Streamed {
        channels: HashMap::new(),
        messages: Vec::new(),
        stopped_by: None,
        data_end: false,
        over_limit: None,
    };
    let mut rest = bytes;
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(need)) => {
                // The reader wants more bytes than the file has (or none, which would not make
                // progress): the file ends inside a record.
                if rest.is_empty() || need == 0 {
                    out.stopped_by = Some("the file ends in the middle of a record".into());
                    break;
                }
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            Ok(LinearReadEvent::Record { data, opcode }) => {
                // Only parse the records we use (the others can hold lengths we need not trust).
                if !matches!(
                    opcode,
                    op::SCHEMA | op::CHANNEL | op::MESSAGE | op::DATA_END
                ) {
                    continue;
                }
                if let Some(why) = lengths_overrun(opcode, data) {
                    out.stopped_by = Some(why);
                    break;
                }
                match mcap::parse_record(opcode, data) {
                    Ok(Record::Schema { header, .. }) => {
                        schemas.insert(header.id, (header.name, header.encoding));
                    }
                    Ok(Record::Channel(ch)) => {
                        let (schema_name, schema_encoding) =
                            schemas.get(&ch.schema_id).cloned().unwrap_or_default();
                        out.channels.insert(
                            ch.id,
                            ChannelInfo {
                                topic: ch.topic,
                                message_encoding: ch.message_encoding,
                                schema_name,
                                schema_encoding,
                            },
                        );
                    }
                    Ok(Record::Message { header, data }) => {
                        if !out.channels.contains_key(&header.channel_id) {
                            out.stopped_by = Some(format!(
                                "message {} refers to unknown channel {}",
                                header.sequence, header.channel_id
                            ));
                            break;
                        }
                        out.messages.push(RawMessage {
                            channel_id: header.channel_id,
                            log_time_ns: header.log_time,
                            data: data.into_owned(),
                        });
                    }
                    Ok(Record::DataEnd(_)) => {
                        out.data_end = true;
                        break;
                    }
                    Ok(_) => {}
                    Err(e) => {
                        out.stopped_by = Some(e.to_string());
                        break;
                    }
                }
            }
            Err(mcap::McapError::RecordTooLarge { opcode, len }) => {
                out.over_limit = Some(format!(
                    "a record (opcode {opcode:#04x}) of {len} bytes, more than the {MAX_RECORD_BYTES} accepted"
                ));
                break;
            }
            Err(e) => {
                out.stopped_by = Some(e.to_string());
                break;
            }
        }
    }
    out
}

/// Checks every chunk's compressed data before the mcap crate streams it: mcap 0.25 loops
/// forever on a zstd/lz4 chunk whose declared uncompressed size is larger than its data. Returns
/// the byte offset of the first chunk that does not decompress to its declared size (the stream
/// is then cut there), with the reason.
fn first_bad_chunk(bytes: &[u8]) -> Option<(usize, String)> {
    use std::io::Read as _;
    let u64_at = |b: &[u8], at: usize| -> Option<u64> {
        Some(u64::from_le_bytes(
            b.get(at..at.checked_add(8)?)?.try_into().ok()?,
        ))
    };
    let mut pos = mcap::MAGIC.len();
    let mut index = 0usize;
    while let (Some(&opcode), Some(len)) = (bytes.get(pos), u64_at(bytes, pos + 1)) {
        let body_start = pos + 9;
        let Some(end) = usize::try_from(len)
            .ok()
            .and_then(|l| body_start.checked_add(l))
        else {
            return None; // a length past any file: the stream reports it
        };
        // A record cut by the end of the file: the stream reports the truncation; only a cut
        // uncompressed chunk is still checked (its records are streamed as they arrive).
        let cut = end > bytes.len();
        let body = &bytes[body_start.min(bytes.len())..end.min(bytes.len())];
        if cut && opcode != op::CHUNK {
            return None;
        }
        if opcode == op::DATA_END || opcode == op::FOOTER {
            return None;
        }
        if opcode == op::CHUNK {
            index += 1;
            let bad = |why: String| Some((pos, format!("chunk {index} at byte {pos}: {why}")));
            let header_cut = |why: &str| if cut { None } else { bad(why.into()) };
            // start u64, end u64, uncompressed_size u64, crc u32, compression string, compressed_size u64
            let Some(declared) = u64_at(body, 16) else {
                return header_cut("header cut short");
            };
            let Some(name_len) = body
                .get(28..32)
                .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
            else {
                return header_cut("header cut short");
            };
            let Some(name) = body.get(32..32usize.saturating_add(name_len)) else {
                return header_cut("header cut short");
            };
            let at = 32 + name_len;
            if cut {
                let (Some(region), true) = (u64_at(body, at), name.is_empty()) else {
                    return None;
                };
                let available = body.get(at + 8..).unwrap_or_default();
                return records_overrun(available, region).and_then(bad);
            }
            let Some(compressed) = u64_at(body, at)
                .and_then(|c| usize::try_from(c).ok())
                .and_then(|c| body.get(at + 8..(at + 8).checked_add(c)?))
            else {
                return bad("compressed size runs past the chunk".into());
            };
            if declared > MAX_RECORD_BYTES as u64 {
                return bad(format!(
                    "declared uncompressed size {declared} bytes is too large"
                ));
            }
            let limit = declared + 1;
            let mut out = Vec::new();
            let result = match name {
                b"zstd" => zstd::stream::read::Decoder::new(compressed)
                    .and_then(|d| d.take(limit).read_to_end(&mut out)),
                b"lz4" => {
                    lz4::Decoder::new(compressed).and_then(|d| d.take(limit).read_to_end(&mut out))
                }
                _ => Ok(0), // uncompressed (or unsupported: the stream reports it)
            };
            match result {
                Err(e) => return bad(format!("does not decompress: {e}")),
                Ok(n) if !matches!(name, b"zstd" | b"lz4") || n as u64 == declared => {}
                Ok(n) => {
                    return bad(format!(
                        "declares {declared} uncompressed bytes, decompresses to {}{n}",
                        if n as u64 == limit { "more than " } else { "" }
                    ))
                }
            }
            let content = match name {
                b"zstd" | b"lz4" => &out[..],
                b"" => compressed,
                _ => &[][..],
            };
            if let Some(why) = records_overrun(content, content.len() as u64) {
                return bad(why);
            }
        }
        pos = body_start + body.len();
    }
    None
}

/// Whether a Schema or Channel record declares a string, byte array or map longer than the
/// record: mcap 0.25 allocates the declared length before reading it (a 4 KB file asked for
/// 4 GB). Found by fuzzing (`tests/fixtures/fuzz/mcap/`).
fn lengths_overrun(opcode: u8, data: &[u8]) -> Option<String> {
    /// Skip a `u32`-length-prefixed field at `at`; the position after it, or `None`.
    fn prefixed(data: &[u8], at: usize) -> Option<usize> {
        let len = u32::from_le_bytes(data.get(at..at.checked_add(4)?)?.try_into().ok()?);
        let end = (at + 4).checked_add(len as usize)?;
        (end <= data.len()).then_some(end)
    }
    // The record's name, the bytes of fixed fields before its first length prefix, and its
    // prefixed fields.
    let (record, mut at, fields): (&str, usize, &[&str]) = match opcode {
        // id u16, name, encoding, data (u32 length)
        op::SCHEMA => ("schema", 2, &["name", "encoding", "data"]),
        // id u16, schema_id u16, topic, message_encoding, metadata (u32 byte length)
        op::CHANNEL => ("channel", 4, &["topic", "message_encoding", "metadata"]),
        _ => return None,
    };
    for field in fields {
        let Some(next) = prefixed(data, at) else {
            return Some(format!(
                "a {record} record's {field} runs past the record's {} bytes",
                data.len()
            ));
        };
        if *field == "metadata" {
            // map<string, string>: every key and value inside the map's bytes.
            let map = &data[at + 4..next];
            let mut m = 0;
            while m < map.len() {
                match prefixed(map, m).and_then(|k| prefixed(map, k)) {
                    Some(after) => m = after,
                    None => {
                        return Some(format!(
                            "a channel record's metadata entry runs past the map's {} bytes",
                            map.len()
                        ))
                    }
                }
            }
        }
        at = next;
    }
    None
}

/// Whether the records inside a chunk's (uncompressed) content run past the chunk's record
/// region of `region_len` bytes: mcap 0.25 subtracts each record's length from the bytes left
/// in the chunk without checking (an overflow panic in a checked build, a wrapped count that
/// reads past the chunk otherwise). `content` may be shorter than the region (a file cut
/// inside the chunk): the records it holds are checked, the cut itself is not an error here.
/// Found by fuzzing (`tests/fixtures/fuzz/mcap/`).
fn records_overrun(content: &[u8], region_len: u64) -> Option<String> {
    let region = usize::try_from(region_len).unwrap_or(usize::MAX);
    let mut at = 0usize;
    while at < content.len().min(region) {
        let Some(len) = content
            .get(at + 1..at + 9)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0xff; 8])))
        else {
            if content.len() < region {
                return None; // cut by the end of the file
            }
            return Some(format!(
                "a record header at byte {at} of the chunk's {region} record bytes is cut short"
            ));
        };
        let end = usize::try_from(len)
            .ok()
            .and_then(|l| (at + 9).checked_add(l))
            .filter(|&end| end <= region);
        let Some(end) = end else {
            return Some(format!(
                "a record of {len} bytes at byte {at} runs past the chunk's {region} record bytes"
            ));
        };
        at = end;
    }
    None
}

/// True when the file ends with a footer record and the closing magic.
fn has_footer(bytes: &[u8]) -> bool {
    bytes.ends_with(mcap::MAGIC) && mcap::read::footer(bytes).is_ok()
}

fn decode_cloud(ch: &ChannelInfo, data: &[u8]) -> Result<CloudMessage, EpisodeErrorKind> {
    let enc = ch.message_encoding.as_str();
    let schema = ch.schema_name.as_str();
    match (enc, schema) {
        ("json", foxglove_json::POINT_CLOUD_SCHEMA_NAME) => foxglove_json::decode(data),
        ("protobuf", foxglove_json::POINT_CLOUD_SCHEMA_NAME) => foxglove_proto::decode(data),
        ("cdr", s) if pointcloud2_cdr::SCHEMA_NAMES.contains(&s) => pointcloud2_cdr::decode(data),
        _ => Err(EpisodeErrorKind::UnknownSchema {
            schema: if schema.is_empty() {
                "(none)".into()
            } else {
                schema.into()
            },
            encoding: format!(
                "{enc}/{}",
                if ch.schema_encoding.is_empty() {
                    "-"
                } else {
                    &ch.schema_encoding
                }
            ),
        }),
    }
}

/// Messages of one topic (file order, stably sorted by log time).
fn topic_messages<'a>(s: &'a Streamed, topic: &str) -> Vec<(&'a ChannelInfo, &'a RawMessage)> {
    let mut v: Vec<_> = s
        .messages
        .iter()
        .filter_map(|m| s.channels.get(&m.channel_id).map(|c| (c, m)))
        .filter(|(c, _)| c.topic == topic)
        .collect();
    v.sort_by_key(|(_, m)| m.log_time_ns);
    v
}

/// Index of the observation message: the first, or the last at or before `at_s`.
fn observation_index(
    msgs: &[(&ChannelInfo, &RawMessage)],
    at_s: Option<f64>,
) -> Result<usize, EpisodeErrorKind> {
    let Some(at_s) = at_s else { return Ok(0) };
    if !at_s.is_finite() || at_s < 0.0 {
        return Err(EpisodeErrorKind::NothingAt {
            at_s,
            first_s: None,
        });
    }
    let at_ns = (at_s * 1e9).round().min(u64::MAX as f64) as u64;
    msgs.iter()
        .rposition(|(_, m)| m.log_time_ns <= at_ns)
        .ok_or(EpisodeErrorKind::NothingAt {
            at_s,
            first_s: msgs.first().map(|(_, m)| m.log_time_ns as f64 * 1e-9),
        })
}

struct Decoder<'a> {
    path: &'a Path,
    dropped: usize,
}

impl Decoder<'_> {
    fn cloud(
        &mut self,
        topic: &str,
        (ch, m): (&ChannelInfo, &RawMessage),
    ) -> Result<Cloud, EpisodeError> {
        let msg =
            decode_cloud(ch, &m.data).map_err(|k| EpisodeError::topic(self.path, topic, k))?;
        let dropped = msg.points.dropped;
        self.dropped += dropped;
        let cloud = msg.into_cloud();
        if cloud.is_empty() {
            return Err(EpisodeError::topic(
                self.path,
                topic,
                EpisodeErrorKind::NoFinitePoints { dropped },
            ));
        }
        Ok(cloud)
    }

    fn scene(&mut self, (ch, m): (&ChannelInfo, &RawMessage)) -> Result<Observation, EpisodeError> {
        let err = |k| EpisodeError::topic(self.path, SCENE_TOPIC, k);
        let msg = decode_cloud(ch, &m.data).map_err(err)?;
        let dropped = msg.points.dropped;
        self.dropped += dropped;
        if msg.points.points.is_empty() {
            return Err(err(EpisodeErrorKind::NoFinitePoints { dropped }));
        }
        if msg.points.classes.is_none() {
            return Err(err(EpisodeErrorKind::BadField(
                "no `class` field (0 = action, 1 = anchor)".into(),
            )));
        }
        let action = msg.class_cloud(ACTION_CLASS);
        let anchor = msg.class_cloud(ANCHOR_CLASS);
        for (cloud, class, role) in [
            (&action, ACTION_CLASS, "action"),
            (&anchor, ANCHOR_CLASS, "anchor"),
        ] {
            if cloud.is_empty() {
                return Err(err(EpisodeErrorKind::EmptyClass { class, role }));
            }
        }
        Ok(Observation { action, anchor })
    }
}

fn available_topics(s: &Streamed) -> String {
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for m in &s.messages {
        if let Some(c) = s.channels.get(&m.channel_id) {
            *counts.entry(c.topic.as_str()).or_default() += 1;
        }
    }
    if counts.is_empty() {
        return "no messages".into();
    }
    counts.keys().copied().collect::<Vec<_>>().join(", ")
}

/// Reads an MCAP episode. See [`super::read_episode`].
pub fn read_mcap(path: &Path, opts: &ReadOptions) -> Result<Episode, EpisodeError> {
    let bytes =
        std::fs::read(path).map_err(|e| EpisodeError::file(path, EpisodeErrorKind::Io(e)))?;
    if bytes.is_empty() {
        return Err(EpisodeError::file(path, EpisodeErrorKind::Empty));
    }
    if !bytes.starts_with(mcap::MAGIC) {
        if mcap::MAGIC.starts_with(&bytes) {
            return Err(EpisodeError::file(
                path,
                EpisodeErrorKind::Truncated(format!(
                    "only {} bytes, cut inside the magic",
                    bytes.len()
                )),
            ));
        }
        return Err(EpisodeError::file(
            path,
            EpisodeErrorKind::NotFormat {
                format: "MCAP",
                detail: "does not start with the MCAP magic bytes".into(),
            },
        ));
    }

    // The stream is driven by the mcap crate's state machine; guard against a panic in it so a
    // crafted file becomes an error, never a crash.
    let bad_chunk = first_bad_chunk(&bytes);
    let readable = bad_chunk
        .as_ref()
        .map_or(&bytes[..], |(at, _)| &bytes[..*at]);
    let mut streamed = std::panic::catch_unwind(|| stream_records(readable)).map_err(|_| {
        EpisodeError::file(
            path,
            EpisodeErrorKind::NotFormat {
                format: "MCAP",
                detail: "the MCAP parser failed on these bytes".into(),
            },
        )
    })?;

    if let Some(over) = streamed.over_limit {
        return Err(EpisodeError::file(path, EpisodeErrorKind::OverLimit(over)));
    }
    if let Some((_, why)) = bad_chunk {
        if streamed.stopped_by.is_some() || !streamed.data_end {
            streamed.stopped_by = Some(why);
        }
    }
    let complete = has_footer(&bytes);
    let n = streamed.messages.len();
    let mut warnings = Vec::new();
    if let Some(why) = &streamed.stopped_by {
        if n == 0 {
            let kind = if complete {
                EpisodeErrorKind::NotFormat {
                    format: "MCAP",
                    detail: why.clone(),
                }
            } else {
                EpisodeErrorKind::Truncated(format!("cut inside its first records ({why})"))
            };
            return Err(EpisodeError::file(path, kind));
        }
        warnings.push(format!(
            "{}: file is truncated or damaged ({why}); read its {n} complete messages",
            path.display()
        ));
    } else if !complete || !streamed.data_end {
        warnings.push(format!(
            "{}: file has no summary or footer (recording not finished?); read its {n} complete messages",
            path.display()
        ));
    }

    let mut dec = Decoder { path, dropped: 0 };
    let action_msgs = topic_messages(&streamed, &opts.action_topic);
    let anchor_msgs = topic_messages(&streamed, &opts.anchor_topic);
    let scene_msgs = topic_messages(&streamed, SCENE_TOPIC);
    let at_err = |topic: &str, k| EpisodeError::topic(path, topic, k);

    let (observation, demo) = if !action_msgs.is_empty() && !anchor_msgs.is_empty() {
        let ia = observation_index(&action_msgs, opts.at_s)
            .map_err(|k| at_err(&opts.action_topic, k))?;
        let ib = observation_index(&anchor_msgs, opts.at_s)
            .map_err(|k| at_err(&opts.anchor_topic, k))?;
        let observation = Observation {
            action: dec.cloud(&opts.action_topic, action_msgs[ia])?,
            anchor: dec.cloud(&opts.anchor_topic, anchor_msgs[ib])?,
        };
        let demo = if action_msgs.len() > 1 && anchor_msgs.len() > 1 {
            let (la, lb) = (action_msgs.len() - 1, anchor_msgs.len() - 1);
            if (la, lb) == (ia, ib) {
                Some(observation.clone())
            } else {
                Some(Observation {
                    action: dec.cloud(&opts.action_topic, action_msgs[la])?,
                    anchor: dec.cloud(&opts.anchor_topic, anchor_msgs[lb])?,
                })
            }
        } else {
            None
        };
        (observation, demo)
    } else if !scene_msgs.is_empty() {
        let i = observation_index(&scene_msgs, opts.at_s).map_err(|k| at_err(SCENE_TOPIC, k))?;
        let observation = dec.scene(scene_msgs[i])?;
        let last = scene_msgs.len() - 1;
        let demo = match (scene_msgs.len() > 1, last == i) {
            (false, _) => None,
            (true, true) => Some(observation.clone()),
            (true, false) => Some(dec.scene(scene_msgs[last])?),
        };
        (observation, demo)
    } else {
        let missing = if action_msgs.is_empty() {
            &opts.action_topic
        } else {
            &opts.anchor_topic
        };
        return Err(EpisodeError::topic(
            path,
            missing.as_str(),
            EpisodeErrorKind::MissingTopic {
                available: available_topics(&streamed),
            },
        ));
    };

    let meta = match topic_messages(&streamed, EPISODE_TOPIC).first() {
        Some((ch, m)) => {
            if ch.message_encoding != "json" {
                return Err(EpisodeError::topic(
                    path,
                    EPISODE_TOPIC,
                    EpisodeErrorKind::UnknownSchema {
                        schema: ch.schema_name.clone(),
                        encoding: ch.message_encoding.clone(),
                    },
                ));
            }
            episode_json::parse_episode(&m.data)
                .map_err(|k| EpisodeError::topic(path, EPISODE_TOPIC, k))?
        }
        None => EpisodeMeta {
            task: None,
            kind: None,
            name: None,
            seed: None,
            targets: Vec::new(),
        },
    };

    let mut meshes = Meshes::default();
    for (topic, object) in [
        (ACTION_MESH_TOPIC, MeshObject::Action),
        (ANCHOR_MESH_TOPIC, MeshObject::Anchor),
    ] {
        for (ch, m) in topic_messages(&streamed, topic) {
            if ch.message_encoding != "json" {
                return Err(EpisodeError::topic(
                    path,
                    topic,
                    EpisodeErrorKind::UnknownSchema {
                        schema: ch.schema_name.clone(),
                        encoding: ch.message_encoding.clone(),
                    },
                ));
            }
            let mesh = episode_json::parse_mesh(&m.data, object)
                .map_err(|k| EpisodeError::topic(path, topic, k))?;
            match object {
                MeshObject::Action => meshes.action.push(mesh),
                MeshObject::Anchor => meshes.anchor.push(mesh),
            }
        }
    }

    let kind = meta.kind.unwrap_or(if demo.is_some() {
        EpisodeKind::Demo
    } else {
        EpisodeKind::Observation
    });
    Ok(Episode {
        source: path.to_path_buf(),
        name: meta.name.unwrap_or_else(|| super::file_stem(path)),
        task: meta.task.unwrap_or_else(|| super::UNKNOWN_TASK.to_string()),
        kind,
        seed: meta.seed,
        observation,
        demo,
        targets: meta.targets,
        meshes,
        dropped_points: dec.dropped,
        warnings,
    })
}
