//! DataFlash message formats: the format characters (C type, size, fixed scaling), the layout a
//! FMT record defines, ArduPilot's built-in multiplier table (MULT), and the decoding of one
//! field from a record's bytes. Everything here works on byte slices and never panics on bad
//! bytes: every read is a checked `get`.

use std::fmt;

use crate::log::number::Number;

/// First byte of every record header.
pub const HEAD1: u8 = 0xA3;
/// Second byte of every record header.
pub const HEAD2: u8 = 0x95;
/// Bytes of the record header: `A3 95 type`.
pub const HEADER_LEN: usize = 3;
/// The message type of FMT records (they define every other type, and themselves).
pub const FMT_TYPE: u8 = 0x80;
/// Total length of a FMT record: header, Type u8, Length u8, Name `char[4]`, Format `char[16]`,
/// Columns `char[64]`.
pub const FMT_LEN: usize = 89;

/// The C type behind one format character (ArduPilot `LogStructure.h`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FieldType {
    /// `b` int8, `B` uint8, `h` int16, `H` uint16, `i` int32, `I` uint32, `q` int64,
    /// `Q` uint64, `f` float, `d` double.
    Number(Number),
    /// `g`: IEEE half-precision float.
    F16,
    /// `n`: `char[4]`.
    Char4,
    /// `N`: `char[16]`.
    Char16,
    /// `Z`: `char[64]`.
    Char64,
    /// `a`: `int16[32]` (not decoded as a number).
    I16Array32,
    /// `c`: int16, value × 100 (centi-units) in logs without FMTU.
    Centi16,
    /// `C`: uint16 × 100.
    CentiU16,
    /// `e`: int32 × 100.
    Centi32,
    /// `E`: uint32 × 100.
    CentiU32,
    /// `L`: int32 latitude/longitude × 1e7.
    LatLon,
    /// `M`: uint8 flight mode.
    Mode,
}

/// The format characters, each with its type.
const CHARS: [(u8, FieldType); 21] = [
    (b'b', FieldType::Number(Number::I8)),
    (b'B', FieldType::Number(Number::U8)),
    (b'h', FieldType::Number(Number::I16)),
    (b'H', FieldType::Number(Number::U16)),
    (b'i', FieldType::Number(Number::I32)),
    (b'I', FieldType::Number(Number::U32)),
    (b'q', FieldType::Number(Number::I64)),
    (b'Q', FieldType::Number(Number::U64)),
    (b'f', FieldType::Number(Number::F32)),
    (b'd', FieldType::Number(Number::F64)),
    (b'g', FieldType::F16),
    (b'n', FieldType::Char4),
    (b'N', FieldType::Char16),
    (b'Z', FieldType::Char64),
    (b'a', FieldType::I16Array32),
    (b'c', FieldType::Centi16),
    (b'C', FieldType::CentiU16),
    (b'e', FieldType::Centi32),
    (b'E', FieldType::CentiU32),
    (b'L', FieldType::LatLon),
    (b'M', FieldType::Mode),
];

impl FieldType {
    /// The type of a format character, None for a character ArduPilot does not define.
    pub fn from_char(c: u8) -> Option<FieldType> {
        CHARS.iter().find(|(k, _)| *k == c).map(|&(_, t)| t)
    }

    /// The format character of the type.
    pub fn to_char(self) -> u8 {
        CHARS
            .iter()
            .find(|(_, t)| *t == self)
            .map_or(b'?', |&(c, _)| c)
    }

    /// The integer or float the field is stored as (the scaled and mode types are their C
    /// integer); None for half floats, text and `a`.
    pub fn stored(self) -> Option<Number> {
        Some(match self {
            FieldType::Number(n) => n,
            FieldType::Centi16 => Number::I16,
            FieldType::CentiU16 => Number::U16,
            FieldType::Centi32 | FieldType::LatLon => Number::I32,
            FieldType::CentiU32 => Number::U32,
            FieldType::Mode => Number::U8,
            FieldType::F16
            | FieldType::Char4
            | FieldType::Char16
            | FieldType::Char64
            | FieldType::I16Array32 => return None,
        })
    }

    /// Bytes the field takes in a record.
    pub fn size(self) -> usize {
        match self {
            FieldType::F16 => 2,
            FieldType::Char4 => 4,
            FieldType::Char16 => 16,
            FieldType::Char64 | FieldType::I16Array32 => 64,
            _ => self.stored().map_or(0, Number::size),
        }
    }

    /// The scaling the format character implies (`c` → 0.01, `L` → 1e-7, else 1). It is used
    /// only for message types that have no FMTU record; with FMTU the MULT table rules
    /// (ArduPilot: "the format simply tells you the C type").
    pub fn fixed_scale(self) -> f64 {
        match self {
            FieldType::Centi16 | FieldType::CentiU16 | FieldType::Centi32 | FieldType::CentiU32 => {
                0.01
            }
            FieldType::LatLon => 1e-7,
            _ => 1.0,
        }
    }

    /// True for the character-array types `n`, `N`, `Z`.
    pub fn is_text(self) -> bool {
        matches!(
            self,
            FieldType::Char4 | FieldType::Char16 | FieldType::Char64
        )
    }

    /// True for types that decode to one number (everything but text and `a`).
    pub fn is_number(self) -> bool {
        !self.is_text() && self != FieldType::I16Array32
    }

    /// How the field's bytes become a number, None for text and `a`.
    pub fn read(self) -> Option<Read> {
        match self {
            FieldType::F16 => Some(Read::Half),
            _ => self.stored().map(Read::Number),
        }
    }
}

/// How one field's bytes become a number: a C number, or a half float.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Read {
    /// An integer or float as stored.
    Number(Number),
    /// An IEEE half-precision float.
    Half,
}

impl Read {
    /// The number at `offset` in `rec`, None for bytes past the end.
    #[inline(always)]
    pub fn at(self, rec: &[u8], offset: usize) -> Option<f64> {
        match self {
            Read::Number(n) => n.read_f64(rec, offset),
            Read::Half => Some(f16_to_f64(u16::from_le_bytes(array(rec, offset)?))),
        }
    }
}

/// One field resolved for decoding: where it is, how to read it and the scale to apply, so that
/// decoding a record does no format-character dispatch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// Byte offset from the start of the record (header included).
    pub offset: usize,
    /// How its bytes become a number.
    pub read: Read,
    /// Factor applied to the number (MULT or the format's fixed scale, and any unit conversion).
    pub scale: f64,
}

impl Step {
    /// The field's scaled value in `rec`, None for bytes past the end.
    #[inline(always)]
    pub fn value(&self, rec: &[u8]) -> Option<f64> {
        Some(self.read.at(rec, self.offset)? * self.scale)
    }
}

/// ArduPilot's multiplier table (`log_Multipliers` in `LogStructure.h`), used for ids a log
/// references in FMTU before (or without) defining them in MULT. `-` (0, "no multiplier") is
/// returned as 0 like the log writes it; callers treat 0 as 1.
pub fn builtin_multiplier(id: u8) -> Option<f64> {
    Some(match id {
        b'-' => 0.0,
        b'?' => 1.0,
        b'2' => 1e2,
        b'1' => 1e1,
        b'0' => 1e0,
        b'A' => 1e-1,
        b'B' => 1e-2,
        b'C' => 1e-3,
        b'D' => 1e-4,
        b'E' => 1e-5,
        b'F' => 1e-6,
        b'G' => 1e-7,
        b'I' => 1e-9,
        b'!' => 3.6,
        b'/' => 3600.0,
        _ => return None,
    })
}

/// The labels of ArduPilot's unit ids (`log_Units` in `LogStructure.h`) that the mapping checks,
/// used for ids a log references in FMTU before its UNIT records define them.
pub fn builtin_unit(id: u8) -> Option<&'static str> {
    Some(match id {
        b'-' => "",
        b'd' => "deg",
        b'h' => "degheading",
        b'k' => "deg/s",
        b'r' => "rad",
        b'E' => "rad/s",
        b's' => "s",
        b'z' => "Hz",
        _ => return None,
    })
}

/// Rounds a logged multiplier to 7 significant digits: ArduPilot writes single-precision
/// constants into a double (0.01 arrives as 0.009999999776), and the table means the decimal.
pub fn clean_multiplier(m: f64) -> f64 {
    if !m.is_finite() || m == 0.0 {
        return m;
    }
    format!("{m:.6e}").parse().unwrap_or(m)
}

/// One field of a message type.
#[derive(Clone, Debug, PartialEq)]
pub struct Field {
    /// Column name from the FMT record.
    pub name: String,
    /// C type.
    pub ty: FieldType,
    /// Byte offset from the start of the record (header included).
    pub offset: usize,
}

/// Where a message type keeps its timestamp.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimeField {
    /// Index into [`MessageFormat::fields`].
    pub index: usize,
    /// Byte offset of the field in the record.
    pub offset: usize,
    /// The integer type it is stored as.
    pub number: Number,
    /// Ticks per second: 1e6 for `TimeUS`, 1e3 for `TimeMS`.
    pub ticks_per_s: f64,
}

/// A message type as a FMT record defines it.
#[derive(Clone, Debug, PartialEq)]
pub struct MessageFormat {
    /// Type id (the third header byte).
    pub type_id: u8,
    /// Name (up to 4 characters).
    pub name: String,
    /// Total record length, header included.
    pub length: usize,
    /// The format string as logged.
    pub format: String,
    /// Column names as logged.
    pub columns: Vec<String>,
    /// Fields that can be decoded (known type, inside `length`), in record order.
    pub fields: Vec<Field>,
    /// The timestamp field, if the type has `TimeUS` or `TimeMS`.
    pub time: Option<TimeField>,
    /// Why some columns cannot be decoded (unknown format character, layout longer than the
    /// record, column count different from the format), for a warning.
    pub problem: Option<String>,
}

/// Text of a NUL-padded character array (lossy UTF-8, cut at the first NUL).
pub fn text(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(bytes.get(..end).unwrap_or(bytes)).into_owned()
}

impl MessageFormat {
    /// The definition of FMT itself, which every reader knows before the first byte.
    pub fn fmt() -> MessageFormat {
        MessageFormat::new(
            FMT_TYPE,
            "FMT",
            FMT_LEN,
            "BBnNZ",
            "Type,Length,Name,Format,Columns",
        )
    }

    /// Builds the layout of a message type from the strings of its FMT record.
    pub fn new(
        type_id: u8,
        name: &str,
        length: usize,
        format: &str,
        columns: &str,
    ) -> MessageFormat {
        let columns: Vec<String> = if columns.is_empty() {
            Vec::new()
        } else {
            columns.split(',').map(|c| c.trim().to_string()).collect()
        };
        let mut fields = Vec::new();
        let mut problem = None;
        let mut offset = HEADER_LEN;
        for (i, c) in format.bytes().enumerate() {
            let Some(ty) = FieldType::from_char(c) else {
                problem = Some(format!(
                    "format character `{}` (column {}) is not a DataFlash type; columns from it on are not decoded",
                    c.escape_ascii(),
                    i + 1
                ));
                break;
            };
            let end = offset + ty.size();
            if end > length {
                problem = Some(format!(
                    "format `{format}` needs {} bytes but the record is {length} long; columns from {} on are not decoded",
                    HEADER_LEN + format.bytes().filter_map(FieldType::from_char).map(FieldType::size).sum::<usize>(),
                    i + 1
                ));
                break;
            }
            let name = match columns.get(i) {
                Some(n) => n.clone(),
                None => {
                    if problem.is_none() {
                        problem = Some(format!(
                            "format `{format}` has {} fields but only {} column names",
                            format.len(),
                            columns.len()
                        ));
                    }
                    format!("field{}", i + 1)
                }
            };
            fields.push(Field { name, ty, offset });
            offset = end;
        }
        let time =
            fields.iter().enumerate().find_map(|(index, f)| {
                let FieldType::Number(
                    number @ (Number::U64 | Number::I64 | Number::U32 | Number::I32),
                ) = f.ty
                else {
                    return None;
                };
                let ticks_per_s = match f.name.as_str() {
                    "TimeUS" => 1e6,
                    "TimeMS" => 1e3,
                    _ => return None,
                };
                Some(TimeField {
                    index,
                    offset: f.offset,
                    number,
                    ticks_per_s,
                })
            });
        MessageFormat {
            type_id,
            name: name.to_string(),
            length,
            format: format.to_string(),
            columns,
            fields,
            time,
            problem,
        }
    }

    /// Parses the body of a FMT record (the whole record, header included).
    pub fn from_fmt_record(rec: &[u8]) -> Option<MessageFormat> {
        let type_id = *rec.get(3)?;
        let length = usize::from(*rec.get(4)?);
        let name = text(rec.get(5..9)?);
        let format = text(rec.get(9..25)?);
        let columns = text(rec.get(25..89)?);
        Some(MessageFormat::new(
            type_id, &name, length, &format, &columns,
        ))
    }

    /// Index of the field with this column name.
    pub fn field_index(&self, name: &str) -> Option<usize> {
        self.fields.iter().position(|f| f.name == name)
    }

    /// The record's timestamp in seconds (vehicle clock), if the type has one.
    #[inline]
    pub fn time_s(&self, rec: &[u8]) -> Option<f64> {
        let tf = self.time.as_ref()?;
        Some(tf.number.read_f64(rec, tf.offset)? / tf.ticks_per_s)
    }
}

impl fmt::Display for MessageFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} (type {}, {} bytes, `{}`)",
            self.name, self.type_id, self.length, self.format
        )
    }
}

#[inline]
fn array<const N: usize>(rec: &[u8], offset: usize) -> Option<[u8; N]> {
    rec.get(offset..offset.checked_add(N)?)?.try_into().ok()
}

/// Converts an IEEE half-precision float to f64.
pub fn f16_to_f64(bits: u16) -> f64 {
    let sign = if bits & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = i32::from((bits >> 10) & 0x1F);
    let frac = f64::from(bits & 0x3FF);
    match exp {
        0 => sign * frac * 2f64.powi(-24),
        31 if frac == 0.0 => sign * f64::INFINITY,
        31 => f64::NAN,
        _ => sign * (1.0 + frac / 1024.0) * 2f64.powi(exp - 15),
    }
}

/// The number a field holds, before any scaling (None for text, arrays, or bytes past the end).
#[inline]
pub fn raw_number(ty: FieldType, rec: &[u8], offset: usize) -> Option<f64> {
    ty.read()?.at(rec, offset)
}

/// The text a character-array field holds (None for other types or bytes past the end).
pub fn raw_text(ty: FieldType, rec: &[u8], offset: usize) -> Option<String> {
    if !ty.is_text() {
        return None;
    }
    Some(text(rec.get(offset..offset.checked_add(ty.size())?)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_match_the_format_string_of_att() {
        // ArduCopter 4.6 ATT: "QffffffB" is 8 + 6*4 + 1 = 33 bytes plus the 3-byte header = 36.
        let f = MessageFormat::new(
            72,
            "ATT",
            36,
            "QffffffB",
            "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,AEKF",
        );
        assert_eq!(f.fields.len(), 8);
        assert!(f.problem.is_none());
        assert_eq!(f.fields[7].offset, 35);
        assert_eq!(f.time.map(|t| t.ticks_per_s), Some(1e6));
    }

    #[test]
    fn unknown_character_and_short_record_are_reported_not_panicked() {
        let f = MessageFormat::new(1, "X", 8, "Qx", "TimeUS,A");
        assert_eq!(f.fields.len(), 0, "Q needs 8 bytes after the 3-byte header");
        assert!(f.problem.is_some());
        let g = MessageFormat::new(1, "X", 20, "Qxf", "TimeUS,A,B");
        assert_eq!(g.fields.len(), 1);
        assert!(g.problem.unwrap().contains("`x`"));
    }

    #[test]
    fn half_floats_decode() {
        assert_eq!(f16_to_f64(0x3C00), 1.0);
        assert_eq!(f16_to_f64(0xC000), -2.0);
        assert_eq!(f16_to_f64(0x3555), 0.333251953125);
        assert_eq!(f16_to_f64(0x0001), 2f64.powi(-24));
        assert!(f16_to_f64(0x7E00).is_nan());
    }

    #[test]
    fn logged_multipliers_are_cleaned_to_their_decimal() {
        assert_eq!(clean_multiplier(0.009999999776482582), 0.01);
        assert_eq!(clean_multiplier(9.999999974752427e-07), 1e-6);
        assert_eq!(clean_multiplier(3.5999999046325684), 3.6);
        assert_eq!(clean_multiplier(0.0), 0.0);
    }

    #[test]
    fn reads_past_the_end_are_none() {
        assert_eq!(
            raw_number(FieldType::Number(Number::F32), &[0, 0, 0], 0),
            None
        );
        assert_eq!(
            raw_number(FieldType::Number(Number::U64), &[0; 8], usize::MAX),
            None
        );
        assert_eq!(raw_text(FieldType::Char16, &[b'a'; 10], 0), None);
        assert_eq!(
            raw_number(FieldType::Number(Number::U8), &[7], 0),
            Some(7.0)
        );
    }
}
