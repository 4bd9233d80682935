//! ULog message formats (`F` messages): parsing the `name:type field;…` text, and flattening a
//! format with its nested types into the byte layout of one data message (a list of leaves,
//! each a base type at an offset, named as pyulog names them: `q[0]`, `esc[1].rpm`).

use std::collections::HashMap;

use crate::log::number::Number;

/// Largest payload a ULog message can have (the size field is a u16).
pub const MAX_PAYLOAD: usize = u16::MAX as usize;

/// Nesting deeper than this is refused (a format that contains itself would recurse forever).
const MAX_DEPTH: usize = 16;

/// The base types of ULog fields: the C numbers, and `bool` and `char` (one byte each, read as
/// an unsigned byte).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BaseType {
    /// `int8_t` … `uint64_t`, `float`, `double`.
    Number(Number),
    /// `bool`
    Bool,
    /// `char`
    Char,
}

impl BaseType {
    /// The type of a ULog type name, None for a nested (message) type.
    pub fn parse(name: &str) -> Option<BaseType> {
        Some(BaseType::Number(match name {
            "int8_t" => Number::I8,
            "uint8_t" => Number::U8,
            "int16_t" => Number::I16,
            "uint16_t" => Number::U16,
            "int32_t" => Number::I32,
            "uint32_t" => Number::U32,
            "int64_t" => Number::I64,
            "uint64_t" => Number::U64,
            "float" => Number::F32,
            "double" => Number::F64,
            "bool" => return Some(BaseType::Bool),
            "char" => return Some(BaseType::Char),
            _ => return None,
        }))
    }

    /// Size in bytes.
    pub fn size(self) -> usize {
        match self {
            BaseType::Number(n) => n.size(),
            BaseType::Bool | BaseType::Char => 1,
        }
    }

    /// The number its bytes are read as (`bool` and `char` as their unsigned byte).
    pub fn number(self) -> Number {
        match self {
            BaseType::Number(n) => n,
            BaseType::Bool | BaseType::Char => Number::U8,
        }
    }
}

/// One field of a format, as declared.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldDef {
    /// Base type, or the name of a nested format.
    pub ty: FieldType,
    /// Array length, None for a scalar.
    pub array: Option<usize>,
    /// Field name.
    pub name: String,
}

/// A field's type.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FieldType {
    /// One of the base types.
    Base(BaseType),
    /// Another format, by name.
    Nested(String),
}

/// A parsed `F` message.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Format {
    /// Message name.
    pub name: String,
    /// Fields in order.
    pub fields: Vec<FieldDef>,
}

/// Why an `F` message's format, or the layout of a message type, cannot be used. The fields
/// are clipped to 60 characters of the log's text.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FormatError {
    /// The text has no `name:` prefix.
    #[error("format `{text}` has no `:`")]
    NoColon {
        /// The format text.
        text: String,
    },
    /// The name before `:` is empty.
    #[error("format with an empty name")]
    EmptyName,
    /// A field without a type.
    #[error("field `{field}` of `{format}` has no type")]
    NoType {
        /// The field's text.
        field: String,
        /// The format's name.
        format: String,
    },
    /// An array length that is not a number up to 65535.
    #[error("field `{field}` of `{format}`: bad array length")]
    BadArrayLength {
        /// The field's text.
        field: String,
        /// The format's name.
        format: String,
    },
    /// A field with an empty type or name.
    #[error("field `{field}` of `{format}` is malformed")]
    Malformed {
        /// The field's text.
        field: String,
        /// The format's name.
        format: String,
    },
    /// Nested formats deeper than the reader follows.
    #[error("`{name}` is nested more than {MAX_DEPTH} deep")]
    TooDeep {
        /// The message type.
        name: String,
    },
    /// A nested type no `F` message defines.
    #[error("no format defined for `{name}`")]
    Undefined {
        /// The type.
        name: String,
    },
    /// More leaves than any valid message can have.
    #[error("`{name}` has more than {} fields", 4 * MAX_PAYLOAD)]
    TooManyFields {
        /// The message type.
        name: String,
    },
    /// A message over 65535 bytes.
    #[error("`{name}` is larger than 65535 bytes")]
    TooLarge {
        /// The message type.
        name: String,
    },
}

/// Parses the text of an `F` message: `name:type field;type[n] field;…`.
///
/// # Errors
/// [`FormatError`] saying what is malformed.
pub fn parse_format(text: &str) -> Result<Format, FormatError> {
    let text = text.trim_end_matches('\0');
    let (name, rest) = text
        .split_once(':')
        .ok_or_else(|| FormatError::NoColon { text: clip(text) })?;
    if name.is_empty() {
        return Err(FormatError::EmptyName);
    }
    let mut fields = Vec::new();
    for part in rest.split(';') {
        if part.is_empty() {
            continue;
        }
        let (ty, fname) = part.split_once(' ').ok_or_else(|| FormatError::NoType {
            field: clip(part),
            format: name.to_string(),
        })?;
        let fname = fname.trim();
        let (tname, array) = match ty.split_once('[') {
            None => (ty, None),
            Some((t, n)) => {
                let n = n
                    .strip_suffix(']')
                    .and_then(|n| n.parse::<usize>().ok())
                    .filter(|&n| n <= MAX_PAYLOAD)
                    .ok_or_else(|| FormatError::BadArrayLength {
                        field: clip(part),
                        format: name.to_string(),
                    })?;
                (t, Some(n))
            }
        };
        if fname.is_empty() || tname.is_empty() {
            return Err(FormatError::Malformed {
                field: clip(part),
                format: name.to_string(),
            });
        }
        let ty = match BaseType::parse(tname) {
            Some(b) => FieldType::Base(b),
            None => FieldType::Nested(tname.to_string()),
        };
        fields.push(FieldDef {
            ty,
            array,
            name: fname.to_string(),
        });
    }
    Ok(Format {
        name: name.to_string(),
        fields,
    })
}

fn clip(s: &str) -> String {
    s.chars().take(60).collect()
}

/// One scalar of a flattened message.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Leaf {
    /// Flattened name (`q[0]`, `esc[1].esc_rpm`).
    pub name: String,
    /// The number its bytes are read as (a `bool` or `char` as its byte).
    pub ty: Number,
    /// Byte offset in the payload (after the 2-byte msg_id).
    pub offset: usize,
    /// True for `_padding*` fields.
    pub padding: bool,
}

/// The byte layout of one message type.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layout {
    /// Every scalar, padding included, in payload order.
    pub leaves: Vec<Leaf>,
    /// Full size in bytes.
    pub size: usize,
    /// Size without the trailing padding, which PX4 does not write: the least a data message
    /// must hold.
    pub min_size: usize,
    /// Offset and integer type of the top-level `timestamp` field.
    pub timestamp: Option<(usize, Number)>,
}

/// Flattens `name` with its nested formats.
///
/// # Errors
/// [`FormatError`]: an unknown nested type, nesting too deep, a message over 65535 bytes.
pub fn layout(name: &str, formats: &HashMap<String, Format>) -> Result<Layout, FormatError> {
    let mut leaves = Vec::new();
    let mut size = 0usize;
    let mut steps = 0usize;
    flatten(name, "", formats, 0, &mut leaves, &mut size, &mut steps)?;
    let mut min_size = size;
    for l in leaves.iter().rev() {
        if !l.padding {
            break;
        }
        min_size = l.offset;
    }
    // the leaf named `timestamp` is the first top-level scalar of that name
    let declared = formats.get(name).and_then(|f| {
        f.fields.iter().find_map(|d| match d.ty {
            FieldType::Base(b) if d.name == "timestamp" && d.array.is_none() => Some(b),
            _ => None,
        })
    });
    let timestamp = leaves
        .iter()
        .find(|l| l.name == "timestamp")
        .zip(declared)
        .and_then(|(l, b)| match b {
            BaseType::Number(n) if n.is_integer() => Some((l.offset, n)),
            _ => None,
        });
    Ok(Layout {
        leaves,
        size,
        min_size,
        timestamp,
    })
}

fn flatten(
    name: &str,
    prefix: &str,
    formats: &HashMap<String, Format>,
    depth: usize,
    leaves: &mut Vec<Leaf>,
    size: &mut usize,
    steps: &mut usize,
) -> Result<(), FormatError> {
    let err_name = || name.to_string();
    if depth > MAX_DEPTH {
        return Err(FormatError::TooDeep { name: err_name() });
    }
    let f = formats
        .get(name)
        .ok_or_else(|| FormatError::Undefined { name: err_name() })?;
    for fd in &f.fields {
        let padding = fd.name.starts_with("_padding");
        let n = fd.array.unwrap_or(1);
        for i in 0..n {
            // arrays of empty nested types add no bytes but could take forever
            *steps += 1;
            if *steps > 4 * MAX_PAYLOAD {
                return Err(FormatError::TooManyFields { name: err_name() });
            }
            let fname = match fd.array {
                Some(_) => format!("{prefix}{}[{i}]", fd.name),
                None => format!("{prefix}{}", fd.name),
            };
            match &fd.ty {
                FieldType::Base(b) => {
                    let offset = *size;
                    *size += b.size();
                    if *size > MAX_PAYLOAD {
                        return Err(FormatError::TooLarge { name: err_name() });
                    }
                    leaves.push(Leaf {
                        name: fname,
                        ty: b.number(),
                        offset,
                        padding,
                    });
                }
                FieldType::Nested(t) => {
                    flatten(
                        t,
                        &format!("{fname}."),
                        formats,
                        depth + 1,
                        leaves,
                        size,
                        steps,
                    )?;
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_px4_format_with_nested_type_and_padding() {
        let mut formats = HashMap::new();
        for text in [
            "esc_report:uint32_t esc_errorcount;int32_t esc_rpm;",
            "esc_status:uint64_t timestamp;uint16_t counter;uint8_t esc_count;uint8_t[5] _padding0;esc_report[2] esc;uint8_t[3] _padding1;",
        ] {
            let f = parse_format(text).unwrap();
            formats.insert(f.name.clone(), f);
        }
        let l = layout("esc_status", &formats).unwrap();
        // 8 + 2 + 1 + 5 + 2 * 8 + 3
        assert_eq!(l.size, 35);
        assert_eq!(l.min_size, 32);
        assert_eq!(l.timestamp, Some((0, Number::U64)));
        let names: Vec<&str> = l
            .leaves
            .iter()
            .filter(|x| !x.padding)
            .map(|x| x.name.as_str())
            .collect();
        assert_eq!(
            names,
            [
                "timestamp",
                "counter",
                "esc_count",
                "esc[0].esc_errorcount",
                "esc[0].esc_rpm",
                "esc[1].esc_errorcount",
                "esc[1].esc_rpm"
            ]
        );
        assert_eq!(
            l.leaves
                .iter()
                .find(|x| x.name == "esc[1].esc_rpm")
                .map(|x| x.offset),
            Some(28)
        );
    }

    #[test]
    fn bad_formats_are_errors_not_panics() {
        assert!(parse_format("nocolon").is_err());
        assert!(parse_format("x:float[99999999] a;").is_err());
        assert!(parse_format("x:float[3 a;").is_err());
        let mut formats = HashMap::new();
        let f = parse_format("loop:loop inner;").unwrap();
        formats.insert(f.name.clone(), f);
        assert!(layout("loop", &formats).is_err());
        let f = parse_format("big:double[9000] a;").unwrap();
        formats.insert(f.name.clone(), f);
        for text in ["empty:", "a:empty[65535] x;", "b:a[65535] y;"] {
            let f = parse_format(text).unwrap();
            formats.insert(f.name.clone(), f);
        }
        assert!(layout("b", &formats).is_err());
        assert!(layout("big", &formats).is_err());
        assert!(layout("missing", &formats).is_err());
    }
}
