//! `sensor_msgs/msg/PointCloud2` in CDR (message encoding `cdr`, ROS 2): a small, bounds-checked
//! decoder. The 4-byte encapsulation header selects the byte order (CDR/XCDR2, LE or BE);
//! alignment is relative to the end of that header. PointCloud2 has no 8-byte members, so
//! XCDR1 and XCDR2 lay it out the same.

use super::cloud_message::CloudMessage;
use super::point_fields::{decode_points, Endian, PackedField, RecordGrid, ScalarType};
use super::EpisodeErrorKind;
use nalgebra::Isometry3;

/// Schema names accepted for PointCloud2.
pub const SCHEMA_NAMES: [&str; 2] = ["sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2"];

struct CdrReader<'a> {
    buf: &'a [u8],
    /// Position relative to the payload start (after the encapsulation header).
    pos: usize,
    endian: Endian,
}

fn short(what: &str) -> EpisodeErrorKind {
    EpisodeErrorKind::Malformed(format!("PointCloud2 CDR ends inside `{what}`"))
}

impl<'a> CdrReader<'a> {
    fn new(bytes: &'a [u8]) -> Result<Self, EpisodeErrorKind> {
        let header = bytes
            .get(..4)
            .ok_or_else(|| short("encapsulation header"))?;
        let endian = match (header[0], header[1]) {
            (0x00, 0x01) | (0x00, 0x03) | (0x00, 0x07) | (0x00, 0x09) | (0x00, 0x0b) => {
                Endian::Little
            }
            (0x00, 0x00) | (0x00, 0x02) | (0x00, 0x06) | (0x00, 0x08) | (0x00, 0x0a) => Endian::Big,
            (a, b) => {
                return Err(EpisodeErrorKind::Malformed(format!(
                    "unknown CDR encapsulation {a:02x} {b:02x}"
                )))
            }
        };
        Ok(Self {
            buf: &bytes[4..],
            pos: 0,
            endian,
        })
    }

    fn align(&mut self, n: usize) {
        let rem = self.pos % n;
        if rem != 0 {
            self.pos += n - rem;
        }
    }

    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], EpisodeErrorKind> {
        let end = self.pos.checked_add(n).ok_or_else(|| short(what))?;
        let s = self.buf.get(self.pos..end).ok_or_else(|| short(what))?;
        self.pos = end;
        Ok(s)
    }

    fn u8(&mut self, what: &str) -> Result<u8, EpisodeErrorKind> {
        Ok(self.take(1, what)?[0])
    }

    fn u32(&mut self, what: &str) -> Result<u32, EpisodeErrorKind> {
        self.align(4);
        let b = self.take(4, what)?;
        let b = [b[0], b[1], b[2], b[3]];
        Ok(match self.endian {
            Endian::Little => u32::from_le_bytes(b),
            Endian::Big => u32::from_be_bytes(b),
        })
    }

    fn string(&mut self, what: &str) -> Result<String, EpisodeErrorKind> {
        let len = self.u32(what)? as usize;
        let raw = self.take(len, what)?;
        // Length includes the terminating NUL; be lenient when it is missing.
        let raw = raw.strip_suffix(&[0]).unwrap_or(raw);
        Ok(String::from_utf8_lossy(raw).into_owned())
    }
}

/// The fields of a decoded PointCloud2 that we use.
struct PointCloud2<'a> {
    height: u32,
    width: u32,
    fields: Vec<PackedField>,
    is_bigendian: bool,
    point_step: u32,
    row_step: u32,
    data: &'a [u8],
}

fn parse(bytes: &[u8]) -> Result<PointCloud2<'_>, EpisodeErrorKind> {
    let mut r = CdrReader::new(bytes)?;
    // std_msgs/Header: builtin_interfaces/Time stamp (int32 sec, uint32 nanosec), string frame_id
    r.u32("header.stamp.sec")?;
    r.u32("header.stamp.nanosec")?;
    r.string("header.frame_id")?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    let n_fields = r.u32("fields")? as usize;
    // Each PointField takes at least 13 bytes; refuse counts the buffer cannot hold.
    if n_fields > r.buf.len() / 13 + 1 {
        return Err(short("fields"));
    }
    let mut fields = Vec::with_capacity(n_fields);
    for _ in 0..n_fields {
        let name = r.string("fields.name")?;
        let offset = r.u32("fields.offset")?;
        let datatype = r.u8("fields.datatype")?;
        let count = r.u32("fields.count")?;
        fields.push(PackedField {
            name,
            offset: offset as usize,
            scalar: ScalarType::from_ros(datatype),
            raw_type: i64::from(datatype),
            count: count as usize,
        });
    }
    let is_bigendian = r.u8("is_bigendian")? != 0;
    let point_step = r.u32("point_step")?;
    let row_step = r.u32("row_step")?;
    let data_len = r.u32("data")? as usize;
    let data = r
        .take(data_len, "data")
        .map_err(|_| EpisodeErrorKind::ShortData {
            have: r.buf.len().saturating_sub(r.pos),
            need: data_len,
        })?;
    // is_dense (bool) follows; not needed.
    Ok(PointCloud2 {
        height,
        width,
        fields,
        is_bigendian,
        point_step,
        row_step,
        data,
    })
}

/// Decodes one CDR `sensor_msgs/msg/PointCloud2` message. Points are read at
/// `row × row_step + col × point_step`; the cloud's frame is taken as the world frame.
pub fn decode(bytes: &[u8]) -> Result<CloudMessage, EpisodeErrorKind> {
    let msg = parse(bytes)?;
    let grid = RecordGrid {
        stride: msg.point_step as usize,
        width: msg.width as usize,
        height: msg.height as usize,
        row_step: msg.row_step as usize,
    };
    let endian = if msg.is_bigendian {
        Endian::Big
    } else {
        Endian::Little
    };
    let points = decode_points(msg.data, grid, &msg.fields, endian)?;
    Ok(CloudMessage {
        world_from_cloud: Isometry3::identity(),
        points,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The 137-byte, 2-point xyz message written by Python's mcap-ros2-support (from the notes),
    /// with the 24 data bytes filled in.
    fn two_point_message() -> Vec<u8> {
        let mut b = vec![0x00, 0x01, 0x00, 0x00];
        b.extend_from_slice(&1u32.to_le_bytes()); // sec
        b.extend_from_slice(&5u32.to_le_bytes()); // nanosec
        b.extend_from_slice(&6u32.to_le_bytes());
        b.extend_from_slice(b"world\0");
        b.extend_from_slice(&[0, 0]);
        b.extend_from_slice(&1u32.to_le_bytes()); // height
        b.extend_from_slice(&2u32.to_le_bytes()); // width
        b.extend_from_slice(&3u32.to_le_bytes()); // fields
        for (i, name) in ["x", "y", "z"].iter().enumerate() {
            b.extend_from_slice(&2u32.to_le_bytes());
            b.extend_from_slice(name.as_bytes());
            b.push(0);
            b.extend_from_slice(&[0, 0]); // align to 4
            b.extend_from_slice(&(4 * i as u32).to_le_bytes());
            b.push(7);
            b.extend_from_slice(&[0, 0, 0]);
            b.extend_from_slice(&1u32.to_le_bytes());
        }
        b.push(0); // is_bigendian
        b.extend_from_slice(&[0, 0, 0]);
        b.extend_from_slice(&12u32.to_le_bytes());
        b.extend_from_slice(&24u32.to_le_bytes());
        b.extend_from_slice(&24u32.to_le_bytes());
        for v in [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.push(1);
        b
    }

    #[test]
    fn decodes_the_reference_layout() {
        let b = two_point_message();
        assert_eq!(b.len(), 137);
        let cloud = decode(&b).unwrap().into_cloud();
        assert_eq!(cloud.len(), 2);
        assert_eq!(cloud.points_m[1], nalgebra::Point3::new(4.0, 5.0, 6.0));
    }

    #[test]
    fn every_truncation_is_an_error() {
        let b = two_point_message();
        for cut in 0..b.len() - 1 {
            assert!(decode(&b[..cut]).is_err(), "cut at {cut} decoded");
        }
    }
}
