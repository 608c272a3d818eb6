//! Packed point layouts shared by every cloud encoding: `foxglove.PointCloud` (JSON, protobuf)
//! and `sensor_msgs/msg/PointCloud2` (CDR) all describe a point as a record of `stride` bytes
//! with named scalar fields at byte offsets. This module decodes such records into finite
//! points (`x`, `y`, `z`), optional colours (`red`/`green`/`blue` or packed `rgb`) and an
//! optional integer `class` label, bounds-checked and without panics.

use super::EpisodeErrorKind;

/// A scalar type of a packed field, independent of the numbering of the schema that declared
/// it (foxglove's NumericType and ROS's PointField datatypes number them differently).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScalarType {
    /// `u8`
    U8,
    /// `i8`
    I8,
    /// `u16`
    U16,
    /// `i16`
    I16,
    /// `u32`
    U32,
    /// `i32`
    I32,
    /// `f32`
    F32,
    /// `f64`
    F64,
}

impl ScalarType {
    /// From foxglove's `NumericType`: UINT8=1, INT8=2, UINT16=3, INT16=4, UINT32=5, INT32=6,
    /// FLOAT32=7, FLOAT64=8.
    pub fn from_foxglove(code: i64) -> Option<Self> {
        Some(match code {
            1 => Self::U8,
            2 => Self::I8,
            3 => Self::U16,
            4 => Self::I16,
            5 => Self::U32,
            6 => Self::I32,
            7 => Self::F32,
            8 => Self::F64,
            _ => return None,
        })
    }

    /// From foxglove's `NumericType` name (`"FLOAT32"`), as some JSON writers spell it.
    pub fn from_foxglove_name(name: &str) -> Option<Self> {
        Some(match name {
            "UINT8" => Self::U8,
            "INT8" => Self::I8,
            "UINT16" => Self::U16,
            "INT16" => Self::I16,
            "UINT32" => Self::U32,
            "INT32" => Self::I32,
            "FLOAT32" => Self::F32,
            "FLOAT64" => Self::F64,
            _ => return None,
        })
    }

    /// From ROS `sensor_msgs/PointField` datatypes: INT8=1, UINT8=2, INT16=3, UINT16=4,
    /// INT32=5, UINT32=6, FLOAT32=7, FLOAT64=8.
    pub fn from_ros(code: u8) -> Option<Self> {
        Some(match code {
            1 => Self::I8,
            2 => Self::U8,
            3 => Self::I16,
            4 => Self::U16,
            5 => Self::I32,
            6 => Self::U32,
            7 => Self::F32,
            8 => Self::F64,
            _ => return None,
        })
    }

    /// Foxglove `NumericType` code of this type (the inverse of [`Self::from_foxglove`]).
    pub fn foxglove_code(self) -> u32 {
        match self {
            Self::U8 => 1,
            Self::I8 => 2,
            Self::U16 => 3,
            Self::I16 => 4,
            Self::U32 => 5,
            Self::I32 => 6,
            Self::F32 => 7,
            Self::F64 => 8,
        }
    }

    /// Size in bytes.
    pub fn size(self) -> usize {
        match self {
            Self::U8 | Self::I8 => 1,
            Self::U16 | Self::I16 => 2,
            Self::U32 | Self::I32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    /// Lowercase name for messages.
    pub fn name(self) -> &'static str {
        match self {
            Self::U8 => "uint8",
            Self::I8 => "int8",
            Self::U16 => "uint16",
            Self::I16 => "int16",
            Self::U32 => "uint32",
            Self::I32 => "int32",
            Self::F32 => "float32",
            Self::F64 => "float64",
        }
    }

    fn is_float(self) -> bool {
        matches!(self, Self::F32 | Self::F64)
    }
}

/// Byte order of the packed point data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Endian {
    /// Little endian (foxglove always; ROS unless `is_bigendian`).
    Little,
    /// Big endian.
    Big,
}

/// One named field of a packed point.
#[derive(Clone, Debug, PartialEq)]
pub struct PackedField {
    /// Field name (`x`, `y`, `z`, `red`, `rgb`, `class`, …).
    pub name: String,
    /// Byte offset inside each point record.
    pub offset: usize,
    /// Scalar type; `None` where the schema's code is unknown (then the field is only an error
    /// if it is one we need).
    pub scalar: Option<ScalarType>,
    /// The schema's raw type code, for error messages.
    pub raw_type: i64,
    /// Number of elements (ROS `count`; 1 for foxglove). Only the first is read.
    pub count: usize,
}

/// Where the point records lie inside the data buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RecordGrid {
    /// Bytes per point record.
    pub stride: usize,
    /// Points per row.
    pub width: usize,
    /// Number of rows (1 for unordered clouds).
    pub height: usize,
    /// Bytes per row (≥ `width × stride`).
    pub row_step: usize,
}

impl RecordGrid {
    /// A single row of `count` points at `stride` bytes each.
    pub fn row(stride: usize, count: usize) -> Self {
        Self {
            stride,
            width: count,
            height: 1,
            row_step: stride.saturating_mul(count),
        }
    }
}

/// Decoded points of one cloud message, in the message's own frame (its pose not yet applied).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DecodedPoints {
    /// `[N, 3]` finite points, metres, in the message frame (f64 so a pose can be applied before
    /// rounding to f32).
    pub points: Vec<[f64; 3]>,
    /// `[N, 3]` sRGB colours where the layout has them.
    pub colors: Option<Vec<[u8; 3]>>,
    /// `[N]` class labels where the layout has a `class` field (non-integral values → -1).
    pub classes: Option<Vec<i64>>,
    /// Points dropped because a coordinate was NaN or infinite.
    pub dropped: usize,
}

/// A resolved field: offset and scalar type.
#[derive(Clone, Copy, Debug)]
struct Slot {
    offset: usize,
    scalar: ScalarType,
}

enum ColorSlots {
    None,
    Channels([Slot; 3]),
    Packed(Slot),
}

fn find<'a>(fields: &'a [PackedField], name: &str) -> Option<&'a PackedField> {
    fields.iter().find(|f| f.name == name)
}

fn slot_of(field: &PackedField, stride: usize) -> Result<Slot, EpisodeErrorKind> {
    let Some(scalar) = field.scalar else {
        return Err(EpisodeErrorKind::BadField(format!(
            "field `{}` has unknown type code {}",
            field.name, field.raw_type
        )));
    };
    let end = field.offset.checked_add(scalar.size());
    if end.is_none_or(|end| end > stride) {
        return Err(EpisodeErrorKind::BadField(format!(
            "field `{}` ({} at offset {}) does not fit in the point stride of {} bytes",
            field.name,
            scalar.name(),
            field.offset,
            stride
        )));
    }
    Ok(Slot {
        offset: field.offset,
        scalar,
    })
}

fn coordinate_slot(
    fields: &[PackedField],
    name: &str,
    stride: usize,
) -> Result<Slot, EpisodeErrorKind> {
    let field = find(fields, name).ok_or_else(|| {
        let have: Vec<&str> = fields.iter().map(|f| f.name.as_str()).collect();
        EpisodeErrorKind::BadField(format!("no `{name}` field (fields: {})", have.join(", ")))
    })?;
    let slot = slot_of(field, stride)?;
    if !slot.scalar.is_float() {
        return Err(EpisodeErrorKind::BadField(format!(
            "field `{name}` is {}, expected float32 or float64",
            slot.scalar.name()
        )));
    }
    Ok(slot)
}

fn optional_slot(fields: &[PackedField], name: &str, stride: usize) -> Option<Slot> {
    find(fields, name).and_then(|f| slot_of(f, stride).ok())
}

fn color_slots(fields: &[PackedField], stride: usize) -> ColorSlots {
    let channel = |name| optional_slot(fields, name, stride).filter(|s| s.scalar == ScalarType::U8);
    if let (Some(r), Some(g), Some(b)) = (channel("red"), channel("green"), channel("blue")) {
        return ColorSlots::Channels([r, g, b]);
    }
    for name in ["rgb", "rgba"] {
        if let Some(slot) = optional_slot(fields, name, stride).filter(|s| {
            matches!(
                s.scalar,
                ScalarType::F32 | ScalarType::U32 | ScalarType::I32
            )
        }) {
            return ColorSlots::Packed(slot);
        }
    }
    ColorSlots::None
}

fn bytes<const N: usize>(record: &[u8], offset: usize) -> [u8; N] {
    let mut out = [0u8; N];
    // Callers checked offset + N <= stride == record.len(); stay safe regardless.
    if let Some(src) = record.get(offset..offset + N) {
        out.copy_from_slice(src);
    }
    out
}

fn read_f64(record: &[u8], slot: Slot, endian: Endian) -> f64 {
    macro_rules! get {
        ($t:ty, $n:expr) => {{
            let b = bytes::<$n>(record, slot.offset);
            match endian {
                Endian::Little => <$t>::from_le_bytes(b),
                Endian::Big => <$t>::from_be_bytes(b),
            }
        }};
    }
    match slot.scalar {
        ScalarType::U8 => get!(u8, 1) as f64,
        ScalarType::I8 => get!(i8, 1) as f64,
        ScalarType::U16 => get!(u16, 2) as f64,
        ScalarType::I16 => get!(i16, 2) as f64,
        ScalarType::U32 => get!(u32, 4) as f64,
        ScalarType::I32 => get!(i32, 4) as f64,
        ScalarType::F32 => get!(f32, 4) as f64,
        ScalarType::F64 => get!(f64, 8),
    }
}

fn read_u32_bits(record: &[u8], slot: Slot, endian: Endian) -> u32 {
    let b = bytes::<4>(record, slot.offset);
    match endian {
        Endian::Little => u32::from_le_bytes(b),
        Endian::Big => u32::from_be_bytes(b),
    }
}

fn class_of(value: f64) -> i64 {
    if value.is_finite() && value.fract() == 0.0 && value.abs() < 1e15 {
        value as i64
    } else {
        -1
    }
}

/// Decodes the point records of `data` laid out as `grid` with `fields`.
///
/// `x`, `y` and `z` must exist and be float32 or float64; every used field must fit inside the
/// stride; the data must hold `height` rows of `row_step` bytes (the last row may end after its
/// last point). Points with a non-finite coordinate are dropped and counted. Never panics.
pub fn decode_points(
    data: &[u8],
    grid: RecordGrid,
    fields: &[PackedField],
    endian: Endian,
) -> Result<DecodedPoints, EpisodeErrorKind> {
    let stride = grid.stride;
    if stride == 0 {
        return Err(EpisodeErrorKind::Malformed("point stride is 0".into()));
    }
    let xs = coordinate_slot(fields, "x", stride)?;
    let ys = coordinate_slot(fields, "y", stride)?;
    let zs = coordinate_slot(fields, "z", stride)?;
    let colors = color_slots(fields, stride);
    let class = optional_slot(fields, "class", stride);

    let row_bytes = grid.width.checked_mul(stride).ok_or_else(|| {
        EpisodeErrorKind::Malformed(format!(
            "{} points × {} bytes overflows",
            grid.width, stride
        ))
    })?;
    if grid.height > 1 && grid.row_step < row_bytes {
        return Err(EpisodeErrorKind::Malformed(format!(
            "row_step {} is shorter than width {} × point_step {}",
            grid.row_step, grid.width, stride
        )));
    }
    let need = if grid.height == 0 || grid.width == 0 {
        0
    } else {
        (grid.height - 1)
            .checked_mul(grid.row_step)
            .and_then(|n| n.checked_add(row_bytes))
            .ok_or_else(|| EpisodeErrorKind::Malformed("cloud size overflows".into()))?
    };
    if data.len() < need {
        return Err(EpisodeErrorKind::ShortData {
            have: data.len(),
            need,
        });
    }

    let count = grid.width * grid.height; // ≤ need / stride, no overflow
    super::limits::check_point_count(count)?;
    let mut out = DecodedPoints {
        points: Vec::with_capacity(count),
        colors: (!matches!(colors, ColorSlots::None)).then(|| Vec::with_capacity(count)),
        classes: class.map(|_| Vec::with_capacity(count)),
        dropped: 0,
    };
    if count == 0 {
        // No points, however many empty rows (2^29 rows of width 0 were a loop; found by fuzzing).
        return Ok(out);
    }
    for row in 0..grid.height {
        let row_start = row * grid.row_step;
        for col in 0..grid.width {
            let start = row_start + col * stride;
            let Some(record) = data.get(start..start + stride) else {
                return Err(EpisodeErrorKind::ShortData {
                    have: data.len(),
                    need,
                });
            };
            let p = [
                read_f64(record, xs, endian),
                read_f64(record, ys, endian),
                read_f64(record, zs, endian),
            ];
            if !p.iter().all(|v| v.is_finite()) {
                out.dropped += 1;
                continue;
            }
            out.points.push(p);
            if let Some(c) = out.colors.as_mut() {
                c.push(match &colors {
                    ColorSlots::Channels(s) => [
                        read_f64(record, s[0], endian) as u8,
                        read_f64(record, s[1], endian) as u8,
                        read_f64(record, s[2], endian) as u8,
                    ],
                    ColorSlots::Packed(s) => {
                        let v = read_u32_bits(record, *s, endian);
                        [(v >> 16) as u8, (v >> 8) as u8, v as u8]
                    }
                    ColorSlots::None => [0, 0, 0],
                });
            }
            if let (Some(labels), Some(slot)) = (out.classes.as_mut(), class) {
                labels.push(class_of(read_f64(record, slot, endian)));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(name: &str, offset: usize, scalar: ScalarType) -> PackedField {
        PackedField {
            name: name.into(),
            offset,
            scalar: Some(scalar),
            raw_type: scalar.foxglove_code() as i64,
            count: 1,
        }
    }

    #[test]
    fn decodes_f64_with_gap_and_drops_nan() {
        // x f64 @0, pad u8 @8, y f64 @9, z f64 @17, stride 25
        let fields = [
            field("x", 0, ScalarType::F64),
            field("pad", 8, ScalarType::U8),
            field("y", 9, ScalarType::F64),
            field("z", 17, ScalarType::F64),
        ];
        let mut data = Vec::new();
        for p in [[1.0f64, 2.0, 3.0], [f64::NAN, 0.0, 0.0], [-1.5, 0.25, 8.0]] {
            data.extend_from_slice(&p[0].to_le_bytes());
            data.push(7);
            data.extend_from_slice(&p[1].to_le_bytes());
            data.extend_from_slice(&p[2].to_le_bytes());
        }
        let out = decode_points(&data, RecordGrid::row(25, 3), &fields, Endian::Little).unwrap();
        assert_eq!(out.points, vec![[1.0, 2.0, 3.0], [-1.5, 0.25, 8.0]]);
        assert_eq!(out.dropped, 1);
        assert!(out.colors.is_none());
    }

    #[test]
    fn rejects_short_data_and_bad_types() {
        let fields = [
            field("x", 0, ScalarType::F32),
            field("y", 4, ScalarType::F32),
            field("z", 8, ScalarType::F32),
        ];
        let err = decode_points(&[0u8; 20], RecordGrid::row(12, 2), &fields, Endian::Little);
        assert!(matches!(
            err,
            Err(EpisodeErrorKind::ShortData { have: 20, need: 24 })
        ));
        let bad = [
            field("x", 0, ScalarType::U16),
            field("y", 4, ScalarType::F32),
            field("z", 8, ScalarType::F32),
        ];
        let err = decode_points(&[0u8; 24], RecordGrid::row(12, 2), &bad, Endian::Little);
        assert!(matches!(err, Err(EpisodeErrorKind::BadField(_))));
        let outside = [
            field("x", 0, ScalarType::F32),
            field("y", 4, ScalarType::F32),
            field("z", 10, ScalarType::F32),
        ];
        let err = decode_points(&[0u8; 24], RecordGrid::row(12, 2), &outside, Endian::Little);
        assert!(matches!(err, Err(EpisodeErrorKind::BadField(_))));
    }

    #[test]
    fn packed_rgb_and_class() {
        let fields = [
            field("x", 0, ScalarType::F32),
            field("y", 4, ScalarType::F32),
            field("z", 8, ScalarType::F32),
            field("rgb", 12, ScalarType::F32),
            field("class", 16, ScalarType::U8),
        ];
        let mut data = Vec::new();
        for v in [0.0f32, 1.0, 2.0] {
            data.extend_from_slice(&v.to_le_bytes());
        }
        data.extend_from_slice(&0x00ff_8001u32.to_le_bytes());
        data.extend_from_slice(&[1, 0, 0, 0]);
        let out = decode_points(&data, RecordGrid::row(20, 1), &fields, Endian::Little).unwrap();
        assert_eq!(out.colors, Some(vec![[0xff, 0x80, 0x01]]));
        assert_eq!(out.classes, Some(vec![1]));
    }
}
