//! ROS message definitions as MCAP embeds them, and the payload decoders they drive.
//!
//! Owns two things, both written without generated types so that any px4_msgs (or other
//! package) version in a file decodes:
//!
//! - the parser of `.msg` schema text ([`Schema::parse`]): the `ros2msg` / `ros1msg` schema
//!   encodings, where the root definition is followed by its dependencies, each after a line of
//!   `=` and a `MSG: pkg/Type` line. Fields may be primitives, `string`, `string<=N`, nested or
//!   included message types, fixed `T[N]`, bounded `T[<=N]` and unbounded `T[]` arrays; constants
//!   (`uint8 X=1`) and default values (`int32 x 5`) are parsed and kept;
//! - the decoders ([`Schema::decode`]): CDR as ROS 2 writes it (XCDR1: 4-byte encapsulation
//!   header, either endianness, every primitive aligned to its size counted from the end of the
//!   header, at most 8; plain XCDR2 with its 4-byte cap), and the ROS 1 serialisation (no
//!   header, no alignment).
//!
//! Decoding produces the message's numbers in a flat list, named the way the ULog-based mappers
//! expect: nested fields `a.b`, array elements `name[i]` (so `q[0]`, `xyz[1]`, `timestamp`).
//! Strings are checked and skipped; booleans are 0/1. Every length read from the payload is
//! checked against the bytes that remain before anything is allocated or looped over.

use std::fmt;

/// Arrays longer than this emit only their first elements (the rest are still checked).
pub const MAX_EMITTED_ELEMENTS: usize = 1024;

/// A schema declaring a fixed or bounded array longer than this (`float32[4294967295]`) is
/// refused: no real message needs it, and walking it would cost seconds per message.
pub const MAX_DECLARED_ELEMENTS: usize = 1 << 20;

/// A primitive ROS type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Primitive {
    /// `bool`, one byte.
    Bool,
    /// `byte` (unsigned, one byte).
    Byte,
    /// `char` (one byte).
    Char,
    /// `float32`.
    Float32,
    /// `float64`.
    Float64,
    /// `int8`.
    Int8,
    /// `uint8`.
    UInt8,
    /// `int16`.
    Int16,
    /// `uint16`.
    UInt16,
    /// `int32`.
    Int32,
    /// `uint32`.
    UInt32,
    /// `int64`.
    Int64,
    /// `uint64`.
    UInt64,
    /// `string` (u32 length with the terminating NUL, then the bytes).
    String,
    /// `wstring` (u32 count, then 4 bytes per character as Fast-CDR writes them).
    WString,
    /// ROS 1 `time`: u32 seconds, u32 nanoseconds (emitted as `.sec`, `.nsec`).
    Time,
    /// ROS 1 `duration`: i32 seconds, i32 nanoseconds (emitted as `.sec`, `.nsec`).
    Duration,
}

impl Primitive {
    /// Every primitive with its name in schema text (one list for parsing and printing).
    const NAMES: [(Primitive, &'static str); 17] = [
        (Primitive::Bool, "bool"),
        (Primitive::Byte, "byte"),
        (Primitive::Char, "char"),
        (Primitive::Float32, "float32"),
        (Primitive::Float64, "float64"),
        (Primitive::Int8, "int8"),
        (Primitive::UInt8, "uint8"),
        (Primitive::Int16, "int16"),
        (Primitive::UInt16, "uint16"),
        (Primitive::Int32, "int32"),
        (Primitive::UInt32, "uint32"),
        (Primitive::Int64, "int64"),
        (Primitive::UInt64, "uint64"),
        (Primitive::String, "string"),
        (Primitive::WString, "wstring"),
        (Primitive::Time, "time"),
        (Primitive::Duration, "duration"),
    ];

    fn from_name(s: &str) -> Option<Primitive> {
        Primitive::NAMES
            .iter()
            .find(|(_, n)| *n == s)
            .map(|&(p, _)| p)
    }

    /// The name in schema text.
    fn name(self) -> &'static str {
        Primitive::NAMES
            .iter()
            .find(|(p, _)| *p == self)
            .map_or("?", |&(_, n)| n)
    }

    /// The value of a fixed-size numeric primitive from its bytes (`b` at least
    /// [`Primitive::size`] long; booleans 0/1); None for strings, `time` and `duration`.
    #[inline]
    fn number(self, b: &[u8], little: bool) -> Option<f64> {
        macro_rules! num {
            ($t:ty, $n:expr) => {{
                let a: [u8; $n] = b.get(..$n)?.try_into().ok()?;
                (if little {
                    <$t>::from_le_bytes(a)
                } else {
                    <$t>::from_be_bytes(a)
                }) as f64
            }};
        }
        Some(match self {
            Primitive::Bool | Primitive::Byte | Primitive::Char | Primitive::UInt8 => {
                f64::from(*b.first()?)
            }
            Primitive::Int8 => num!(i8, 1),
            Primitive::Int16 => num!(i16, 2),
            Primitive::UInt16 => num!(u16, 2),
            Primitive::Int32 => num!(i32, 4),
            Primitive::UInt32 => num!(u32, 4),
            Primitive::Float32 => num!(f32, 4),
            Primitive::Int64 => num!(i64, 8),
            Primitive::UInt64 => num!(u64, 8),
            Primitive::Float64 => num!(f64, 8),
            _ => return None,
        })
    }

    /// Size in bytes of a fixed-size primitive (None for strings).
    pub fn size(self) -> Option<usize> {
        Some(match self {
            Primitive::Bool | Primitive::Byte | Primitive::Char | Primitive::Int8 => 1,
            Primitive::UInt8 => 1,
            Primitive::Int16 | Primitive::UInt16 => 2,
            Primitive::Float32 | Primitive::Int32 | Primitive::UInt32 => 4,
            Primitive::Float64 | Primitive::Int64 | Primitive::UInt64 => 8,
            Primitive::Time | Primitive::Duration => 8,
            Primitive::String | Primitive::WString => return None,
        })
    }

    /// Alignment in CDR (before the encoding's cap).
    fn align(self) -> usize {
        match self {
            Primitive::Time | Primitive::Duration => 4,
            Primitive::String | Primitive::WString => 4,
            p => p.size().unwrap_or(1),
        }
    }

    /// Numbers one value of this type emits.
    fn emits(self) -> usize {
        match self {
            Primitive::String | Primitive::WString => 0,
            Primitive::Time | Primitive::Duration => 2,
            _ => 1,
        }
    }
}

/// What a field holds.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FieldType {
    /// A primitive.
    Primitive(Primitive),
    /// A message type: index into [`Schema::types`].
    Message(usize),
}

/// Array-ness of a field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArrayKind {
    /// A single value.
    Single,
    /// `T[N]`: exactly N values, no length on the wire.
    Fixed(usize),
    /// `T[<=N]`: a u32 count (at most N), then the values.
    Bounded(usize),
    /// `T[]`: a u32 count, then the values.
    Unbounded,
}

/// One field of a message definition.
#[derive(Clone, Debug, PartialEq)]
pub struct Field {
    /// Field name.
    pub name: String,
    /// Element type.
    pub ty: FieldType,
    /// Array-ness.
    pub array: ArrayKind,
    /// `string<=N`: the bound N.
    pub string_bound: Option<usize>,
    /// Default value text, as written in the schema.
    pub default: Option<String>,
}

/// One constant of a message definition (`uint8 STATE_ROLL=2`).
#[derive(Clone, Debug, PartialEq)]
pub struct Constant {
    /// Constant name.
    pub name: String,
    /// Its type.
    pub ty: Primitive,
    /// Value text, as written.
    pub value: String,
}

impl Constant {
    /// The value as a number, where it is one (`true`/`false` give 1/0).
    pub fn number(&self) -> Option<f64> {
        match self.value.as_str() {
            "true" | "True" => Some(1.0),
            "false" | "False" => Some(0.0),
            v => v.parse::<f64>().ok(),
        }
    }
}

/// One message definition.
#[derive(Clone, Debug, PartialEq)]
pub struct MessageDef {
    /// Full name, normalised to `pkg/Type` (the `/msg/` part dropped).
    pub name: String,
    /// Fields in wire order.
    pub fields: Vec<Field>,
    /// Constants.
    pub constants: Vec<Constant>,
}

/// A parsed schema: the root message (index 0) and every type it includes.
#[derive(Clone, Debug, PartialEq)]
pub struct Schema {
    /// Index 0 is the root; the others are the dependencies in the order the text gives them.
    pub types: Vec<MessageDef>,
    /// Per type: true when the numbers it emits can change from one message to the next
    /// (a bounded or unbounded array of something numeric inside).
    variable: Vec<bool>,
}

/// Why schema text could not be parsed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("schema `{schema}`, line {line}: {message}")]
pub struct SchemaError {
    /// Schema name.
    pub schema: String,
    /// 1-based line number in the schema text (0 when not tied to a line).
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

/// The wire encodings [`Schema::decode`] understands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wire {
    /// `cdr` message encoding: OMG CDR with the 4-byte encapsulation header first.
    Cdr,
    /// `ros1` message encoding: little-endian, packed, u32 lengths.
    Ros1,
}

/// Why one payload could not be decoded.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// The payload ends before the schema says it should.
    #[error("payload ends at byte {len} but field `{field}` needs {need} bytes at byte {offset}")]
    Short {
        /// Field being read.
        field: String,
        /// Offset in the payload.
        offset: usize,
        /// Bytes needed.
        need: usize,
        /// Payload length.
        len: usize,
    },
    /// A length or count in the payload cannot be right.
    #[error("field `{field}` at byte {offset}: {message}")]
    Bad {
        /// Field being read.
        field: String,
        /// Offset in the payload.
        offset: usize,
        /// What is wrong.
        message: String,
    },
    /// The CDR encapsulation kind is not one this decoder reads.
    #[error("CDR encapsulation 0x{0:04x} is not supported (plain XCDR1/XCDR2 only; parameter-list and delimited encodings are not)")]
    Encapsulation(u16),
}

fn is_separator(line: &str) -> bool {
    let t = line.trim();
    t.len() >= 3 && t.bytes().all(|b| b == b'=')
}

/// Cuts a `#` comment that is not inside a quoted string.
fn strip_comment(line: &str) -> &str {
    let mut quote: Option<char> = None;
    for (i, c) in line.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == '#' => return &line[..i],
            None => {}
        }
    }
    line
}

/// Normalises `pkg/msg/Type` to `pkg/Type`.
fn normalise(name: &str) -> String {
    let name = name.trim();
    let parts: Vec<&str> = name.split('/').filter(|p| !p.is_empty()).collect();
    match parts.as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        [pkg, "srv", ty] => format!("{pkg}/{ty}"),
        [pkg, "action", ty] => format!("{pkg}/{ty}"),
        _ => parts.join("/"),
    }
}

fn package_of(name: &str) -> &str {
    name.split('/').next().unwrap_or("")
}

fn is_ident(s: &str) -> bool {
    !s.is_empty() && s.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_')
}

struct RawField {
    line: usize,
    base: String,
    array: ArrayKind,
    string_bound: Option<usize>,
    name: String,
    default: Option<String>,
}

struct RawDef {
    name: String,
    fields: Vec<RawField>,
    constants: Vec<Constant>,
}

fn parse_bound(s: &str) -> Option<usize> {
    s.trim().parse::<usize>().ok()
}

/// An array size or bound within `limit` elements.
fn declared(tok: &str, b: &str, what: &str, limit: usize) -> Result<usize, String> {
    let n = parse_bound(b).ok_or_else(|| format!("bad array {what} in `{tok}`"))?;
    if n > limit {
        return Err(format!(
            "`{tok}` declares {n} elements, more than vrft's limit of {limit}; the schema is damaged or not a flight message (raise the limit with --max-array-elements)"
        ));
    }
    Ok(n)
}

/// Splits a type token `T`, `T[N]`, `T[<=N]`, `T[]`, `string<=N`, `string<=N[<=M]`.
fn parse_type_token(tok: &str, limit: usize) -> Result<(String, ArrayKind, Option<usize>), String> {
    let (base, array) = match tok.find('[') {
        Some(open) => {
            let inner = tok
                .get(open + 1..)
                .and_then(|r| r.strip_suffix(']'))
                .ok_or_else(|| format!("unclosed array brackets in `{tok}`"))?;
            let kind = if inner.is_empty() {
                ArrayKind::Unbounded
            } else if let Some(b) = inner.strip_prefix("<=") {
                ArrayKind::Bounded(declared(tok, b, "bound", limit)?)
            } else {
                ArrayKind::Fixed(declared(tok, inner, "size", limit)?)
            };
            (&tok[..open], kind)
        }
        None => (tok, ArrayKind::Single),
    };
    let (base, string_bound) = match base.split_once("<=") {
        Some((b, n)) => (
            b,
            Some(parse_bound(n).ok_or_else(|| format!("bad string bound in `{tok}`"))?),
        ),
        None => (base, None),
    };
    if base.is_empty()
        || !base
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'/')
    {
        return Err(format!("`{tok}` is not a type"));
    }
    if string_bound.is_some() && base != "string" && base != "wstring" {
        return Err(format!("only strings take a `<=` bound, not `{base}`"));
    }
    Ok((base.to_string(), array, string_bound))
}

/// A schema error at a line (0: not tied to one).
type ErrAt<'e> = dyn Fn(usize, String) -> SchemaError + 'e;

/// The sections of a schema text: the root's lines, then each `MSG: pkg/Type` after a
/// separator line, with their 1-based line numbers.
#[allow(clippy::type_complexity)]
fn split_sections<'t>(
    root_name: &str,
    text: &'t str,
    err: &ErrAt<'_>,
) -> Result<Vec<(String, Vec<(usize, &'t str)>)>, SchemaError> {
    let mut sections: Vec<(String, Vec<(usize, &str)>)> = vec![(root_name.to_string(), Vec::new())];
    let mut expect_header = false;
    for (i, line) in text.lines().enumerate() {
        let lineno = i + 1;
        if is_separator(line) {
            expect_header = true;
            continue;
        }
        if expect_header {
            let t = line.trim();
            if t.is_empty() {
                continue;
            }
            let n = t.strip_prefix("MSG:").ok_or_else(|| {
                err(
                    lineno,
                    format!("expected `MSG: pkg/Type` after a separator, found `{t}`"),
                )
            })?;
            sections.push((normalise(n), Vec::new()));
            expect_header = false;
            continue;
        }
        if let Some(last) = sections.last_mut() {
            last.1.push((lineno, line));
        }
    }
    Ok(sections)
}

/// The section a type name used in section `owner` refers to: its full name, the owner's
/// package, `Header` as `std_msgs/Header`, or a short name that only one section has.
fn resolve(names: &[String], base: &str, owner: &str) -> Option<usize> {
    let full = normalise(base);
    if let Some(i) = names.iter().position(|n| *n == full) {
        return Some(i);
    }
    if full.contains('/') {
        return None;
    }
    let candidate = format!("{}/{}", package_of(owner), full);
    if let Some(i) = names.iter().position(|n| *n == candidate) {
        return Some(i);
    }
    if full == "Header" {
        if let Some(i) = names.iter().position(|n| n == "std_msgs/Header") {
            return Some(i);
        }
    }
    let mut short = names
        .iter()
        .enumerate()
        .filter(|(_, n)| n.rsplit('/').next() == Some(full.as_str()))
        .map(|(i, _)| i);
    match (short.next(), short.next()) {
        (Some(i), None) => Some(i),
        _ => None,
    }
}

/// The parsed sections with every field's type resolved (a primitive or a section index).
fn resolve_types(raws: &[RawDef], err: &ErrAt<'_>) -> Result<Vec<MessageDef>, SchemaError> {
    let names: Vec<String> = raws.iter().map(|r| r.name.clone()).collect();
    let mut types = Vec::with_capacity(raws.len());
    for raw in raws {
        let mut fields = Vec::with_capacity(raw.fields.len());
        for f in &raw.fields {
            let ty = match Primitive::from_name(&f.base) {
                Some(p) => FieldType::Primitive(p),
                None => FieldType::Message(resolve(&names, &f.base, &raw.name).ok_or_else(|| {
                    err(
                        f.line,
                        format!(
                            "type `{}` of field `{}` is neither a primitive nor defined in the schema text",
                            f.base, f.name
                        ),
                    )
                })?),
            };
            fields.push(Field {
                name: f.name.clone(),
                ty,
                array: f.array,
                string_bound: f.string_bound,
                default: f.default.clone(),
            });
        }
        types.push(MessageDef {
            name: raw.name.clone(),
            fields,
            constants: raw.constants.clone(),
        });
    }
    Ok(types)
}

/// Refuses types that include themselves (depth-first, colour marking).
fn reject_cycles(types: &[MessageDef], err: &ErrAt<'_>) -> Result<(), SchemaError> {
    // 0 new, 1 on stack, 2 done
    fn visit(i: usize, types: &[MessageDef], state: &mut [u8]) -> Result<(), usize> {
        match state.get(i) {
            Some(1) => return Err(i),
            Some(2) | None => return Ok(()),
            _ => {}
        }
        if let Some(s) = state.get_mut(i) {
            *s = 1;
        }
        if let Some(t) = types.get(i) {
            for f in &t.fields {
                if let FieldType::Message(j) = f.ty {
                    visit(j, types, state)?;
                }
            }
        }
        if let Some(s) = state.get_mut(i) {
            *s = 2;
        }
        Ok(())
    }
    let mut state = vec![0u8; types.len()];
    for i in 0..types.len() {
        visit(i, types, &mut state).map_err(|j| {
            err(
                0,
                format!(
                    "type `{}` includes itself; recursive messages are not supported",
                    types.get(j).map_or("?", |t| t.name.as_str())
                ),
            )
        })?;
    }
    Ok(())
}

/// True when type `i` emits a variable list of numbers (a sequence of something that emits,
/// or a field of such a type); memoised in `memo`. The types have no cycles.
fn var_of(i: usize, types: &[MessageDef], memo: &mut [Option<bool>]) -> bool {
    if let Some(Some(v)) = memo.get(i) {
        return *v;
    }
    let mut v = false;
    if let Some(t) = types.get(i) {
        for f in &t.fields {
            let (elem_var, elem_emits) = match f.ty {
                FieldType::Primitive(p) => (false, p.emits() > 0),
                FieldType::Message(j) => (var_of(j, types, memo), emits_any(j, types)),
            };
            let seq = matches!(f.array, ArrayKind::Bounded(_) | ArrayKind::Unbounded);
            if elem_var || (seq && elem_emits) {
                v = true;
            }
        }
    }
    if let Some(m) = memo.get_mut(i) {
        *m = Some(v);
    }
    v
}

/// True when type `i` emits any number at all.
fn emits_any(i: usize, types: &[MessageDef]) -> bool {
    types.get(i).is_some_and(|t| {
        t.fields.iter().any(|f| {
            f.array != ArrayKind::Fixed(0)
                && match f.ty {
                    FieldType::Primitive(p) => p.emits() > 0,
                    FieldType::Message(j) => emits_any(j, types),
                }
        })
    })
}

fn parse_section(
    schema: &str,
    name: String,
    lines: &[(usize, &str)],
    limit: usize,
) -> Result<RawDef, SchemaError> {
    let err = |line: usize, message: String| SchemaError {
        schema: schema.to_string(),
        line,
        message,
    };
    let mut def = RawDef {
        name,
        fields: Vec::new(),
        constants: Vec::new(),
    };
    for &(lineno, raw) in lines {
        let line = strip_comment(raw).trim();
        if line.is_empty() {
            continue;
        }
        if line == "---" {
            return Err(err(
                lineno,
                "`---` splits a service or action definition into its parts; that text describes no single message (rosbag2 stores it for service-event topics)".into(),
            ));
        }
        let (tok, rest) = match line.split_once(|c: char| c.is_whitespace()) {
            Some((t, r)) => (t, r.trim_start()),
            None => {
                return Err(err(
                    lineno,
                    format!("`{line}` has a type but no field name"),
                ))
            }
        };
        let (base, array, string_bound) =
            parse_type_token(tok, limit).map_err(|m| err(lineno, m))?;
        let name_end = rest
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .unwrap_or(rest.len());
        let fname = &rest[..name_end];
        if !is_ident(fname) {
            return Err(err(
                lineno,
                format!("`{rest}` does not start with a field name"),
            ));
        }
        let after = rest[name_end..].trim();
        if let Some(value) = after.strip_prefix('=') {
            let ty = Primitive::from_name(&base)
                .filter(|_| array == ArrayKind::Single)
                .ok_or_else(|| {
                    err(
                        lineno,
                        format!("constant `{fname}` must have a primitive type, not `{tok}`"),
                    )
                })?;
            // For a string constant the whole rest of the raw line is the value (ROS allows `#` in it).
            let value = if ty == Primitive::String {
                raw.split_once('=')
                    .map(|(_, v)| v.trim())
                    .unwrap_or("")
                    .to_string()
            } else {
                value.trim().to_string()
            };
            def.constants.push(Constant {
                name: fname.to_string(),
                ty,
                value,
            });
        } else {
            def.fields.push(RawField {
                line: lineno,
                base,
                array,
                string_bound,
                name: fname.to_string(),
                default: if after.is_empty() {
                    None
                } else {
                    Some(after.to_string())
                },
            });
        }
    }
    Ok(def)
}

impl Schema {
    /// Parses schema text (`ros2msg` or `ros1msg` encoding) of the message called `name`.
    ///
    /// # Errors
    /// [`SchemaError`] with the line when a line is not a field, a constant, a comment or a
    /// section separator, when a type it names is not defined in the text, or when types
    /// include each other in a cycle.
    pub fn parse(name: &str, text: &str) -> Result<Schema, SchemaError> {
        Self::parse_with_limit(name, text, MAX_DECLARED_ELEMENTS)
    }

    /// [`Schema::parse`] refusing any array that declares more than `limit` elements (size or
    /// bound; `--max-array-elements`, default [`MAX_DECLARED_ELEMENTS`]).
    ///
    /// # Errors
    /// As [`Schema::parse`].
    pub fn parse_with_limit(name: &str, text: &str, limit: usize) -> Result<Schema, SchemaError> {
        let root_name = normalise(name);
        let err = |line: usize, message: String| SchemaError {
            schema: root_name.clone(),
            line,
            message,
        };
        let mut raws = Vec::new();
        for (n, lines) in split_sections(&root_name, text, &err)? {
            raws.push(parse_section(&root_name, n, &lines, limit)?);
        }
        let types = resolve_types(&raws, &err)?;
        reject_cycles(&types, &err)?;
        // Which types emit a variable list of numbers (memoised; no cycles now).
        let mut memo = vec![None; types.len()];
        let variable = (0..types.len())
            .map(|i| var_of(i, &types, &mut memo))
            .collect();
        Ok(Schema { types, variable })
    }

    /// The root message definition.
    pub fn root(&self) -> &MessageDef {
        // `parse` always creates the root section.
        &self.types[0]
    }

    /// True when every message of this schema emits the same names in the same order, so a
    /// reader may compute the names once.
    pub fn fixed_names(&self) -> bool {
        !self.variable.first().copied().unwrap_or(false)
    }

    /// A root-level constant by name (e.g. `STATE_ROLL`).
    pub fn constant(&self, name: &str) -> Option<&Constant> {
        self.root().constants.iter().find(|c| c.name == name)
    }

    /// The root fields that every message has at the same place, from the first up to the
    /// first that is not a fixed-size primitive or a fixed array of them: each with its
    /// primitive, element count and byte offset (within the payload after the CDR header, or the
    /// whole ROS 1 payload). Also the size of the layout when it covers every root field.
    fn fixed_prefix(&self, wire: Wire) -> (Vec<FixedField<'_>>, Option<usize>) {
        let mut out = Vec::new();
        let mut pos = 0usize;
        for f in &self.root().fields {
            let FieldType::Primitive(p) = f.ty else {
                return (out, None);
            };
            let count = match f.array {
                ArrayKind::Single => 1,
                ArrayKind::Fixed(n) => n,
                _ => return (out, None),
            };
            let Some(size) = p.size() else {
                return (out, None);
            };
            if wire == Wire::Cdr {
                pos = align_up(pos, p.align().min(8));
            }
            let Some(end) = size.checked_mul(count).and_then(|n| pos.checked_add(n)) else {
                return (out, None);
            };
            out.push(FixedField {
                field: f,
                primitive: p,
                size,
                count,
                offset: pos,
            });
            pos = end;
        }
        (out, Some(pos))
    }

    /// Byte offset (as [`Schema::fixed_prefix`] counts) of a root-level primitive field that
    /// every message has at the same place: the fields before it are fixed-size primitives or
    /// fixed arrays of them. Lets a reader take a message's `timestamp` without decoding the
    /// rest.
    pub fn fixed_offset(&self, field: &str, wire: Wire) -> Option<(usize, Primitive)> {
        self.fixed_prefix(wire)
            .0
            .iter()
            .find(|f| f.field.name == field && f.field.array == ArrayKind::Single)
            .map(|f| (f.offset, f.primitive))
    }

    /// A precomputed layout for a root message made only of fixed-size numeric primitives and
    /// fixed arrays of them (most px4_msgs): each number at a known offset. None for any other
    /// schema.
    pub fn flat_plan(&self, wire: Wire) -> Option<FlatPlan> {
        let (fields, size) = self.fixed_prefix(wire);
        let size = size?;
        let mut cells = Vec::new();
        for f in &fields {
            if matches!(f.primitive, Primitive::Time | Primitive::Duration) {
                return None;
            }
            for i in 0..f.count.min(MAX_EMITTED_ELEMENTS) {
                cells.push((f.offset.checked_add(i.checked_mul(f.size)?)?, f.primitive));
            }
        }
        if cells.is_empty() {
            return None;
        }
        Some(FlatPlan { cells, size, wire })
    }

    /// Decodes one payload. Appends the numbers to `values`; when `names` is given, appends
    /// each number's name too (same order).
    ///
    /// # Errors
    /// [`DecodeError`] when the payload is shorter than the schema needs, a length in it
    /// cannot be right, or the CDR encapsulation is not plain CDR.
    pub fn decode(
        &self,
        data: &[u8],
        wire: Wire,
        values: &mut Vec<f64>,
        names: Option<&mut Vec<String>>,
    ) -> Result<(), DecodeError> {
        self.decode_with(data, wire, None, values, names)
            .map(|_| ())
    }

    /// [`Schema::decode`] with the CDR alignment cap forced to `max_align` (4 reads payloads
    /// that some writers align as XCDR2 under an XCDR1 header). Returns the bytes consumed,
    /// header included.
    ///
    /// # Errors
    /// As [`Schema::decode`].
    pub fn decode_with(
        &self,
        data: &[u8],
        wire: Wire,
        max_align: Option<usize>,
        values: &mut Vec<f64>,
        names: Option<&mut Vec<String>>,
    ) -> Result<usize, DecodeError> {
        let (body, little, cap, header) = match wire {
            Wire::Ros1 => (data, true, 1, 0),
            Wire::Cdr => {
                let head = data.get(..4).ok_or_else(|| DecodeError::Short {
                    field: "<encapsulation header>".into(),
                    offset: 0,
                    need: 4,
                    len: data.len(),
                })?;
                let kind = u16::from_be_bytes([head[0], head[1]]);
                let (little, cap) = match kind {
                    0x0000 => (false, 8),
                    0x0001 => (true, 8),
                    0x0006 => (false, 4),
                    0x0007 => (true, 4),
                    k => return Err(DecodeError::Encapsulation(k)),
                };
                (&data[4..], little, max_align.unwrap_or(cap), 4)
            }
        };
        let start = values.len();
        let track = names.is_some();
        let mut d = Cursor::new(body, little, cap, wire, values, names);
        d.track = track;
        match d.message(self, 0, true) {
            Ok(()) => Ok(header + d.pos),
            Err(_) if !track => {
                // The fast pass keeps no field path; decode again with it for the message.
                let mut scratch = Vec::new();
                let mut d = Cursor::new(body, little, cap, wire, &mut scratch, None);
                let e = d.message(self, 0, true);
                values.truncate(start);
                Err(e.err().unwrap_or_else(|| DecodeError::Bad {
                    field: String::new(),
                    offset: 0,
                    message: "decoding failed".into(),
                }))
            }
            Err(e) => Err(e),
        }
    }
}

/// A root field at a fixed place ([`Schema::fixed_prefix`]).
struct FixedField<'s> {
    field: &'s Field,
    primitive: Primitive,
    /// Bytes of one element.
    size: usize,
    count: usize,
    offset: usize,
}

/// See [`Schema::flat_plan`].
#[derive(Clone, Debug, PartialEq)]
pub struct FlatPlan {
    cells: Vec<(usize, Primitive)>,
    size: usize,
    wire: Wire,
}

impl FlatPlan {
    /// Decodes one payload the way [`Schema::decode`] would (same numbers, same order), or
    /// returns None without touching `values` when this payload needs the general decoder
    /// (another CDR encapsulation, or too short: the general decoder says why).
    pub fn decode(&self, data: &[u8], values: &mut Vec<f64>) -> Option<()> {
        let body = self.body(data)?;
        values.reserve(self.cells.len());
        let start = values.len();
        for i in 0..self.cells.len() {
            match self.read(body, i) {
                Some(v) => values.push(v),
                None => {
                    values.truncate(start);
                    return None;
                }
            }
        }
        Some(())
    }

    /// Numbers one message emits (the length of what [`FlatPlan::decode`] appends).
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// True when the plan emits nothing (never, for a plan [`Schema::flat_plan`] returns).
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Checks one payload once for the fast path: the CDR encapsulation is plain XCDR1 (either
    /// endianness) and the payload holds the whole fixed layout. None when the general decoder
    /// must take this payload (it says why). The body then feeds [`FlatPlan::read`].
    #[inline]
    pub fn body<'a>(&self, data: &'a [u8]) -> Option<FlatBody<'a>> {
        let (body, little) = match self.wire {
            Wire::Ros1 => (data, true),
            Wire::Cdr => match data.get(..4)? {
                [0, 0, _, _] => (data.get(4..)?, false),
                [0, 1, _, _] => (data.get(4..)?, true),
                _ => return None,
            },
        };
        Some(FlatBody {
            bytes: body.get(..self.size)?,
            little,
        })
    }

    /// Where number `i` of the message is (its byte offset in the body, its type); None when
    /// `i` is out of range.
    #[inline]
    pub fn cell(&self, i: usize) -> Option<(usize, Primitive)> {
        self.cells.get(i).copied()
    }

    /// Number `i` of the message (the `i`-th value [`FlatPlan::decode`] gives), read straight
    /// from a checked body; None when `i` is out of range.
    #[inline]
    pub fn read(&self, body: FlatBody<'_>, i: usize) -> Option<f64> {
        let &(off, p) = self.cells.get(i)?;
        p.number(body.bytes.get(off..)?, body.little)
    }
}

/// A payload body that [`FlatPlan::body`] has checked: long enough for every cell of its plan.
#[derive(Clone, Copy, Debug)]
pub struct FlatBody<'a> {
    bytes: &'a [u8],
    little: bool,
}

impl FlatBody<'_> {
    /// The number at a cell of the plan that checked this body ([`FlatPlan::cell`]): the same
    /// as [`FlatPlan::read`] of that cell's index.
    #[inline(always)]
    pub fn number_at(self, (off, p): (usize, Primitive)) -> Option<f64> {
        p.number(self.bytes.get(off..)?, self.little)
    }
}

fn align_up(pos: usize, a: usize) -> usize {
    if a <= 1 {
        return pos;
    }
    let r = pos % a;
    if r == 0 {
        pos
    } else {
        pos.saturating_add(a - r)
    }
}

struct Cursor<'a, 'o> {
    data: &'a [u8],
    pos: usize,
    little: bool,
    max_align: usize,
    /// ROS 2 serialises a message with no fields as one byte.
    ros2_empty: bool,
    /// Keep `path` (field names) up to date: for names and error messages.
    track: bool,
    values: &'o mut Vec<f64>,
    names: Option<&'o mut Vec<String>>,
    path: String,
}

impl<'a, 'o> Cursor<'a, 'o> {
    /// A cursor at the start of `data` that keeps field paths (`track`).
    fn new(
        data: &'a [u8],
        little: bool,
        max_align: usize,
        wire: Wire,
        values: &'o mut Vec<f64>,
        names: Option<&'o mut Vec<String>>,
    ) -> Self {
        Cursor {
            data,
            pos: 0,
            little,
            max_align,
            ros2_empty: wire == Wire::Cdr,
            track: true,
            values,
            names,
            path: String::new(),
        }
    }

    /// Sets the path to `base_len` bytes of itself followed by the element index `[i]`.
    fn index_path(&mut self, base_len: usize, i: usize) {
        use std::fmt::Write;
        self.path.truncate(base_len);
        let _ = write!(self.path, "[{i}]");
    }

    fn short(&self, need: usize) -> DecodeError {
        DecodeError::Short {
            field: self.path.clone(),
            offset: self.pos,
            need,
            len: self.data.len(),
        }
    }

    fn bad(&self, message: String) -> DecodeError {
        DecodeError::Bad {
            field: self.path.clone(),
            offset: self.pos,
            message,
        }
    }

    fn align(&mut self, a: usize) {
        self.pos = align_up(self.pos, a.min(self.max_align));
    }

    fn take(&mut self, n: usize) -> Result<&[u8], DecodeError> {
        let end = self.pos.checked_add(n).ok_or_else(|| self.short(n))?;
        let s = self.data.get(self.pos..end).ok_or_else(|| self.short(n))?;
        self.pos = end;
        Ok(s)
    }

    fn arr<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
        let s = self.take(N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    fn u32(&mut self) -> Result<u32, DecodeError> {
        self.align(4);
        let b = self.arr::<4>()?;
        Ok(if self.little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    fn emit(&mut self, suffix: Option<&str>, v: f64) {
        self.values.push(v);
        if let Some(names) = self.names.as_deref_mut() {
            match suffix {
                Some(s) => names.push(format!("{}.{s}", self.path)),
                None => names.push(self.path.clone()),
            }
        }
    }

    /// Reads one primitive value; `emit` false skips it (still checked).
    fn primitive(
        &mut self,
        p: Primitive,
        bound: Option<usize>,
        emit: bool,
    ) -> Result<(), DecodeError> {
        match p {
            Primitive::Time | Primitive::Duration => {
                let a = self.u32()?;
                let b = self.u32()?;
                if emit {
                    let signed = p == Primitive::Duration;
                    let (a, b) = if signed {
                        (f64::from(a as i32), f64::from(b as i32))
                    } else {
                        (f64::from(a), f64::from(b))
                    };
                    self.emit(Some("sec"), a);
                    self.emit(Some("nsec"), b);
                }
            }
            Primitive::String | Primitive::WString => {
                let n = self.u32()? as usize;
                let width = if p == Primitive::WString { 4 } else { 1 };
                let bytes = n.checked_mul(width).ok_or_else(|| self.short(usize::MAX))?;
                if bytes > self.data.len().saturating_sub(self.pos) {
                    return Err(self.bad(format!(
                        "string claims {n} characters but only {} bytes remain",
                        self.data.len().saturating_sub(self.pos)
                    )));
                }
                if let Some(b) = bound {
                    // n counts the terminating NUL for `string`.
                    let chars = if p == Primitive::String {
                        n.saturating_sub(1)
                    } else {
                        n
                    };
                    if chars > b {
                        return Err(self.bad(format!(
                            "string of {chars} characters exceeds its bound {b}"
                        )));
                    }
                }
                self.take(bytes)?;
            }
            _ => {
                let size = p.size().unwrap_or(1);
                self.align(size);
                let little = self.little;
                let b = self.take(size)?;
                let v = p.number(b, little).unwrap_or(f64::NAN);
                if emit {
                    self.emit(None, v);
                }
            }
        }
        Ok(())
    }

    fn value(&mut self, schema: &Schema, f: &Field, emit: bool) -> Result<(), DecodeError> {
        match f.ty {
            FieldType::Primitive(p) => self.primitive(p, f.string_bound, emit),
            FieldType::Message(j) => self.message(schema, j, emit),
        }
    }

    fn message(&mut self, schema: &Schema, ty: usize, emit: bool) -> Result<(), DecodeError> {
        let def = schema
            .types
            .get(ty)
            .ok_or_else(|| self.bad(format!("type index {ty} out of range")))?;
        if def.fields.is_empty() {
            if self.ros2_empty {
                self.take(1)?;
            }
            return Ok(());
        }
        if !self.track {
            for f in &def.fields {
                self.field(schema, f, emit)?;
            }
            return Ok(());
        }
        for f in &def.fields {
            let base_len = self.path.len();
            if !self.path.is_empty() {
                self.path.push('.');
            }
            self.path.push_str(&f.name);
            let r = self.field(schema, f, emit);
            self.path.truncate(base_len);
            r?;
        }
        Ok(())
    }

    fn field(&mut self, schema: &Schema, f: &Field, emit: bool) -> Result<(), DecodeError> {
        let count = match f.array {
            ArrayKind::Single => return self.value(schema, f, emit),
            ArrayKind::Fixed(n) => n,
            ArrayKind::Bounded(b) => {
                let n = self.u32()? as usize;
                if n > b {
                    return Err(self.bad(format!("sequence of {n} elements exceeds its bound {b}")));
                }
                n
            }
            ArrayKind::Unbounded => self.u32()? as usize,
        };
        let remaining = self.data.len().saturating_sub(self.pos);
        // Every element takes at least one byte on the wire (ROS 2 pads empty messages), so a
        // count above the bytes left is corrupt; checking here bounds the loop below.
        if count > remaining {
            let zero_sized = matches!(f.ty, FieldType::Message(j) if !self.ros2_empty
                && schema.types.get(j).is_some_and(|t| t.fields.is_empty()));
            if !zero_sized {
                return Err(self.bad(format!(
                    "array claims {count} elements but only {remaining} bytes remain"
                )));
            }
            return Ok(());
        }
        // Fast path: fixed-size primitives beyond the emitted prefix are skipped in one step.
        if let FieldType::Primitive(p) = f.ty {
            if let Some(size) = p.size() {
                let shown = if emit {
                    count.min(MAX_EMITTED_ELEMENTS)
                } else {
                    0
                };
                let base_len = self.path.len();
                for i in 0..shown {
                    if self.track {
                        self.index_path(base_len, i);
                    }
                    self.primitive(p, None, true)?;
                }
                self.path.truncate(base_len);
                let rest = count - shown;
                if rest > 0 {
                    self.align(p.align());
                    let bytes = rest
                        .checked_mul(size)
                        .ok_or_else(|| self.short(usize::MAX))?;
                    self.take(bytes)?;
                }
                return Ok(());
            }
        }
        let base_len = self.path.len();
        for i in 0..count {
            let show = emit && i < MAX_EMITTED_ELEMENTS;
            if show && self.track {
                self.index_path(base_len, i);
            }
            let r = self.value(schema, f, show);
            self.path.truncate(base_len);
            r?;
        }
        Ok(())
    }
}

impl fmt::Display for Primitive {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_huge_declared_array_is_refused_with_its_line() {
        let e = Schema::parse("a/msg/A", "float64 x\nfloat32[4294967295] big\n").unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("4294967295") && text.contains("limit"),
            "{text}"
        );
        assert!(text.contains('2'), "the line: {text}");
        assert!(Schema::parse("a/msg/A", "float32[1048576] ok\nuint8[<=1048577] no\n").is_err());
        assert!(Schema::parse("a/msg/A", "float32[1048576] ok\n").is_ok());
    }

    fn decode_named(s: &Schema, data: &[u8], wire: Wire) -> Vec<(String, f64)> {
        let mut v = Vec::new();
        let mut n = Vec::new();
        s.decode(data, wire, &mut v, Some(&mut n)).unwrap();
        n.into_iter().zip(v).collect()
    }

    #[test]
    fn parses_fields_constants_defaults_and_arrays() {
        let text = "# comment\nuint8 STATE_ROLL=2\nstring GREETING = \"a # b\"\n\
                    uint64 timestamp # µs\nfloat32[4] q\nint16[<=3] b\nstring<=8 s\nfloat64[] u\n\
                    int32 x 5\n";
        let s = Schema::parse("px4_msgs/msg/Thing", text).unwrap();
        let r = s.root();
        assert_eq!(r.name, "px4_msgs/Thing");
        assert_eq!(r.constants.len(), 2);
        assert_eq!(
            s.constant("STATE_ROLL").and_then(Constant::number),
            Some(2.0)
        );
        assert_eq!(
            s.constant("GREETING").map(|c| c.value.as_str()),
            Some("\"a # b\"")
        );
        let kinds: Vec<_> = r
            .fields
            .iter()
            .map(|f| (f.name.as_str(), f.array))
            .collect();
        assert_eq!(
            kinds,
            vec![
                ("timestamp", ArrayKind::Single),
                ("q", ArrayKind::Fixed(4)),
                ("b", ArrayKind::Bounded(3)),
                ("s", ArrayKind::Single),
                ("u", ArrayKind::Unbounded),
                ("x", ArrayKind::Single),
            ]
        );
        assert_eq!(r.fields[3].string_bound, Some(8));
        assert_eq!(r.fields[5].default.as_deref(), Some("5"));
        assert!(!s.fixed_names());
        assert_eq!(
            s.fixed_offset("timestamp", Wire::Cdr),
            Some((0, Primitive::UInt64))
        );
    }

    #[test]
    fn unknown_type_and_cycles_are_errors() {
        let e = Schema::parse("a/B", "Missing m\n").unwrap_err();
        assert_eq!(e.line, 1);
        let cyc = "a/C c\n================\nMSG: a/C\na/B b\n";
        assert!(Schema::parse("a/B", cyc).is_err());
        assert!(Schema::parse("a/B", "int32\n").is_err());
        assert!(Schema::parse("a/B", "int32[x y\n").is_err());
    }

    #[test]
    fn cdr_little_endian_alignment_and_nesting() {
        let text = "uint8 a\nfloat64 b\nInner[2] c\nint16[] d\nstring e\nuint32 f\n\
                    ================================================================================\n\
                    MSG: pkg/Inner\nuint16 x\n";
        let s = Schema::parse("pkg/msg/Outer", text).unwrap();
        #[rustfmt::skip]
        let data = [
            0x00, 0x01, 0x00, 0x00,             // encapsulation: CDR_LE, options
            0x07,                               // a = 7 (body offset 0)
            0, 0, 0, 0, 0, 0, 0,                // pad to 8
            0, 0, 0, 0, 0, 0, 0xF8, 0x3F,       // b = 1.5 (offset 8)
            0x02, 0x01,                         // c[0].x = 258 (offset 16)
            0x03, 0x00,                         // c[1].x = 3
            0x02, 0x00, 0x00, 0x00,             // d: count 2 (offset 20)
            0xFF, 0xFF, 0x05, 0x00,             // d[0] = -1, d[1] = 5
            0x03, 0x00, 0x00, 0x00, b'h', b'i', 0, // e = "hi" (len 3 with NUL, offset 28)
            0x00,                               // pad to 4 (offset 39)
            0x2A, 0x00, 0x00, 0x00,             // f = 42 (offset 40)
        ];
        let got = decode_named(&s, &data, Wire::Cdr);
        let want: Vec<(String, f64)> = [
            ("a", 7.0),
            ("b", 1.5),
            ("c[0].x", 258.0),
            ("c[1].x", 3.0),
            ("d[0]", -1.0),
            ("d[1]", 5.0),
            ("f", 42.0),
        ]
        .iter()
        .map(|(n, v)| (n.to_string(), *v))
        .collect();
        assert_eq!(got, want);
    }

    #[test]
    fn flat_plan_matches_the_general_decoder() {
        let s =
            Schema::parse("p/M", "uint8 a\nfloat64 b\nint16[3] c\nbool d\nfloat32 e\n").unwrap();
        let plan = s.flat_plan(Wire::Cdr).unwrap();
        #[rustfmt::skip]
        let data = [
            0x00, 0x01, 0x00, 0x00,                   // CDR_LE
            0x05, 0, 0, 0, 0, 0, 0, 0,                // a = 5, pad to 8
            0, 0, 0, 0, 0, 0, 0x04, 0xC0,             // b = -2.5
            0x01, 0x00, 0xFE, 0xFF, 0x03, 0x00,       // c = [1, -2, 3]
            0x01,                                     // d = true
            0x00,                                     // pad to 4 (body offset 27)
            0x00, 0x00, 0x20, 0x41,                   // e = 10.0
        ];
        let mut a = Vec::new();
        let mut b = Vec::new();
        plan.decode(&data, &mut a).unwrap();
        s.decode(&data, Wire::Cdr, &mut b, None).unwrap();
        assert_eq!(a, vec![5.0, -2.5, 1.0, -2.0, 3.0, 1.0, 10.0]);
        assert_eq!(a, b);
        assert!(plan.decode(&data[..20], &mut a).is_none());
        assert!(Schema::parse("p/M", "string s\n")
            .unwrap()
            .flat_plan(Wire::Cdr)
            .is_none());
    }

    #[test]
    fn cdr_big_endian() {
        let s = Schema::parse("p/M", "uint16 a\nint32 b\n").unwrap();
        #[rustfmt::skip]
        let data = [
            0x00, 0x00, 0x00, 0x00, // CDR_BE
            0x01, 0x02,             // a = 0x0102
            0x00, 0x00,             // pad to 4
            0xFF, 0xFF, 0xFF, 0xFE, // b = -2
        ];
        let got = decode_named(&s, &data, Wire::Cdr);
        assert_eq!(got, vec![("a".into(), 258.0), ("b".into(), -2.0)]);
    }

    #[test]
    fn huge_counts_and_short_payloads_are_refused() {
        let s = Schema::parse("p/M", "float64[] a\n").unwrap();
        let data = [0, 1, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF];
        let mut v = Vec::new();
        assert!(matches!(
            s.decode(&data, Wire::Cdr, &mut v, None),
            Err(DecodeError::Bad { .. })
        ));
        let s = Schema::parse("p/M", "uint64 a\n").unwrap();
        assert!(matches!(
            s.decode(&[0, 1, 0, 0, 1, 2], Wire::Cdr, &mut v, None),
            Err(DecodeError::Short { .. })
        ));
        assert!(matches!(
            s.decode(&[0, 2, 0, 0], Wire::Cdr, &mut v, None),
            Err(DecodeError::Encapsulation(2))
        ));
    }

    #[test]
    fn ros1_is_packed_with_time() {
        let s = Schema::parse("p/M", "uint8 a\ntime t\nfloat32 b\n").unwrap();
        #[rustfmt::skip]
        let data = [
            0x01,                   // a = 1
            0x05, 0, 0, 0,          // t.sec = 5 (no alignment in ROS 1)
            0x06, 0, 0, 0,          // t.nsec = 6
            0, 0, 0x80, 0x3F,       // b = 1.0
        ];
        let got = decode_named(&s, &data, Wire::Ros1);
        assert_eq!(
            got,
            vec![
                ("a".into(), 1.0),
                ("t.sec".into(), 5.0),
                ("t.nsec".into(), 6.0),
                ("b".into(), 1.0)
            ]
        );
    }
}
