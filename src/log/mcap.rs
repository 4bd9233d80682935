//! The MCAP reader and writer (docs/formats/mcap.md).
//!
//! Reading maps the file into memory (memmap2) and walks its records once with the `mcap`
//! crate's sans-io linear reader (zstd and lz4 chunks, every record length checked against the
//! file size before anything is allocated). The summary section, when the file has a readable
//! one, supplies the channels and schemas up front and its statistics are checked against what
//! the walk counted; when it is missing or the file is truncated the walk alone is used, every
//! message before the cut is kept and a warning says where the file ended.
//!
//! Payloads are decoded per channel by message encoding:
//! - `cdr` with a `ros2msg` schema (ROS 2, e.g. PX4's px4_msgs over uXRCE-DDS) and `ros1` with a
//!   `ros1msg` schema, through [`crate::log::ros2msg`];
//! - `json`, numbers found by field name (nested objects `a.b`, arrays `a[i]`);
//! - `mavlink`: raw MAVLink v1/v2 frames, decoded with the `mavlink` crate (ardupilotmega).
//!
//! A channel that cannot be decoded (unknown encoding, unparsable schema) is still counted and
//! is skipped with a warning naming it. PX4 topics go to [`Px4Mapper`]; a message's time is its
//! own `timestamp` field (µs) where the schema has one, else the record's log_time (ns).
//!
//! [`write`] produces the reverse: a ROS 2 MCAP (CDR, zstd chunks, px4_msgs schema text) of a
//! [`Signals`] record plus the `vrft_excitation` channel.

use std::collections::{BTreeMap, HashMap};
use std::io::{Seek, Write};
use std::path::Path;
use std::sync::{mpsc, Arc};

use mcap::records::{op, MessageHeader, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::{Compression, McapError, WriteOptions};

use super::px4::{base_topic, Px4Mapper, Px4Topic};
use super::ros2msg::{FlatBody, FlatPlan, Primitive, Schema, Wire};
use super::{Autopilot, LogData, LogError, Marker, ReadOptions, StreamInfo};
use crate::signals::{Axis, Channel, Signals};
use crate::warning::{details, Warning};

const FORMAT: &str = "MCAP";

/// Bytes handed to the linear reader per read request, at least.
const FEED: usize = 1 << 18;

/// The topic (after [`base_topic`]) that carries the injected excitation.
pub const EXCITATION_TOPIC: &str = "vrft_excitation";

/// PX4's autotune status topic, whose `state` gives the identification windows.
const AUTOTUNE_TOPIC: &str = "autotune_attitude_control_status";

/// How one channel's payloads are decoded.
enum Decoder {
    /// ROS message definition; `ts` locates a root `timestamp` field at a fixed offset.
    Ros {
        schema: Arc<Schema>,
        wire: Wire,
        ts: Option<(usize, Primitive)>,
        /// Fast path for flat fixed-layout messages.
        plan: Option<FlatPlan>,
    },
    /// JSON objects.
    Json,
    /// Raw MAVLink frames.
    Mavlink,
    /// Not decodable; the reason is in the warnings.
    Skip,
}

/// What a wanted channel feeds.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Role {
    /// The PX4 mapper (which maps the excitation topic too).
    Px4,
    /// The autotune markers (and the mapper).
    Autotune,
}

/// What the reader keeps per channel id.
struct ChannelState {
    topic: String,
    role: Role,
    /// The mapper's handle of the topic, resolved once.
    px4: Option<Px4Topic>,
    /// The clock this channel's time comes from has been noted.
    clock_noted: bool,
    /// Index into `Reader::streams`.
    stream: usize,
    decoder: Decoder,
    /// Fed to the PX4 mapper (or to the excitation / autotune collection).
    wanted: bool,
    /// Decoded numbers of the current message.
    values: Vec<f64>,
    /// Names of `values`, when the schema gives the same names for every message.
    names: Vec<String>,
    /// name → index into `values`.
    index: HashMap<String, usize>,
    /// The names looked up, by call position within a message, with their index.
    memo: std::cell::RefCell<Vec<(String, Option<usize>)>>,
    names_known: bool,
    errors: u64,
    first_error: Option<String>,
    /// MAVLink frames decoded from this channel.
    frames: u64,
    /// CDR payloads of this channel cap alignment at 4 although their header says XCDR1.
    align4: bool,
}

/// Decodes one ROS payload into the channel's buffers (names too when `names`).
fn decode_into(
    schema: &Schema,
    payload: &[u8],
    wire: Wire,
    cap: Option<usize>,
    values: &mut Vec<f64>,
    names: Option<&mut Vec<String>>,
) -> Result<usize, super::ros2msg::DecodeError> {
    values.clear();
    match names {
        Some(n) => {
            n.clear();
            schema.decode_with(payload, wire, cap, values, Some(n))
        }
        None => schema.decode_with(payload, wire, cap, values, None),
    }
}

#[derive(Default)]
struct Reader {
    opts: ReadOptions,
    /// Decode every CDR payload with the general decoder (no flat-layout fast paths): the
    /// reference the fast paths are tested against.
    general_only: bool,
    /// channel id → index into `channels` (u32::MAX when unknown).
    by_id: Vec<u32>,
    channels: Vec<ChannelState>,
    /// schema id → (name, encoding, data).
    schemas: HashMap<u16, (String, String, Vec<u8>)>,
    /// schema id → parsed ROS schema or the parse error.
    parsed: HashMap<u16, Result<Arc<Schema>, String>>,
    streams: Vec<StreamInfo>,
    by_topic: HashMap<String, usize>,
    mapper: Px4Mapper,
    /// MAVLink channels, mapped as the tlog reader maps them.
    mav: Option<crate::log::mavlink_map::MavlinkMapper>,
    /// (time, state) of the autotune status messages.
    autotune: Vec<(f64, f64)>,
    autotune_states: (f64, f64),
    unknown_channel: BTreeMap<u16, u64>,
    /// Decompressed records of the current chunk (reused).
    chunk_buf: Vec<u8>,
    /// Chunks that could not be read (their messages are lost).
    chunk_errors: Vec<String>,
    short_messages: u64,
    messages: u64,
    /// Messages that took the flat-layout fast path (fields read by offset).
    fast_messages: u64,
    warnings: Vec<Warning>,
    px4_topics: bool,
    clock_timestamp: Vec<String>,
    clock_log_time: Vec<String>,
}

fn corrupt(path: &Path, offset: u64, message: String) -> LogError {
    LogError::Corrupt {
        path: path.to_path_buf(),
        format: FORMAT,
        offset,
        message,
    }
}

fn flatten_json(
    v: &serde_json::Value,
    path: &mut String,
    out: &mut Vec<(String, f64)>,
    depth: usize,
) {
    if depth > 64 {
        return;
    }
    match v {
        serde_json::Value::Number(n) => {
            if let Some(x) = n.as_f64() {
                out.push((path.clone(), x));
            }
        }
        serde_json::Value::Bool(b) => out.push((path.clone(), if *b { 1.0 } else { 0.0 })),
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                let len = path.len();
                if !path.is_empty() {
                    path.push('.');
                }
                path.push_str(k);
                flatten_json(x, path, out, depth + 1);
                path.truncate(len);
            }
        }
        serde_json::Value::Array(a) => {
            for (i, x) in a
                .iter()
                .enumerate()
                .take(super::ros2msg::MAX_EMITTED_ELEMENTS)
            {
                let len = path.len();
                use std::fmt::Write as _;
                let _ = write!(path, "[{i}]");
                flatten_json(x, path, out, depth + 1);
                path.truncate(len);
            }
        }
        _ => {}
    }
}

/// Flattens a JSON message to `name → number` (nested objects `a.b`, arrays `a[i]`, booleans
/// 0/1; strings and nulls are left out).
///
/// # Errors
/// The serde_json error when the bytes are not JSON.
pub fn json_fields(payload: &[u8]) -> Result<Vec<(String, f64)>, serde_json::Error> {
    let v: serde_json::Value = serde_json::from_slice(payload)?;
    let mut out = Vec::new();
    flatten_json(&v, &mut String::new(), &mut out, 0);
    Ok(out)
}

/// The one place decoded MAVLink messages from MCAP channels leave this reader: into the same
/// mapping as the tlog reader (`crate::log::mavlink_map`).
fn on_mavlink_message(
    mapper: &mut Option<crate::log::mavlink_map::MavlinkMapper>,
    only: Option<u8>,
    header: &mavlink::MavHeader,
    msg: &mavlink::dialects::ardupilotmega::MavMessage,
    t_s: f64,
) {
    let m = mapper.get_or_insert_with(|| crate::log::mavlink_map::MavlinkMapper::new(only));
    let Ok(sys) = u8::try_from(header.system_id) else {
        return;
    };
    m.push(sys, header.component_id, msg, t_s);
}

impl Reader {
    fn new(opts: &ReadOptions) -> Reader {
        Reader {
            opts: opts.clone(),
            by_id: vec![u32::MAX; 1 << 16],
            autotune_states: (2.0, 4.0),
            ..Reader::default()
        }
    }

    fn add_schema(&mut self, id: u16, name: &str, encoding: &str, data: &[u8]) {
        self.schemas
            .entry(id)
            .or_insert_with(|| (name.to_string(), encoding.to_string(), data.to_vec()));
    }

    fn ros_schema(&mut self, schema_id: u16) -> Result<Arc<Schema>, String> {
        if let Some(p) = self.parsed.get(&schema_id) {
            return p.clone();
        }
        let r = match self.schemas.get(&schema_id) {
            None => Err(format!("its schema id {schema_id} has no schema record")),
            Some((name, _, data)) => match std::str::from_utf8(data) {
                Err(e) => Err(format!("schema `{name}` is not UTF-8 text: {e}")),
                Ok(text) => Schema::parse(name, text)
                    .map(Arc::new)
                    .map_err(|e| e.to_string()),
            },
        };
        self.parsed.insert(schema_id, r.clone());
        r
    }

    fn add_channel(&mut self, id: u16, schema_id: u16, topic: &str, encoding: &str) {
        if self
            .by_id
            .get(usize::from(id))
            .is_some_and(|&i| i != u32::MAX)
        {
            return;
        }
        let schema_meta = self.schemas.get(&schema_id).cloned();
        let schema_name = schema_meta.as_ref().map(|s| s.0.clone());
        let schema_enc = schema_meta
            .as_ref()
            .map(|s| s.1.clone())
            .unwrap_or_default();
        let decoder = match encoding {
            "cdr" | "ros1" => {
                let wire = if encoding == "cdr" {
                    Wire::Cdr
                } else {
                    Wire::Ros1
                };
                let expected = if encoding == "cdr" {
                    "ros2msg"
                } else {
                    "ros1msg"
                };
                if schema_enc != expected {
                    self.warnings.push(Warning::ChannelSkipped {
                        topic: topic.to_string(),
                        why: format!("channel `{topic}`: message encoding `{encoding}` with schema encoding `{schema_enc}` (expected `{expected}`); its messages are counted but not decoded"),
                    });
                    Decoder::Skip
                } else {
                    match self.ros_schema(schema_id) {
                        Ok(schema) => Decoder::Ros {
                            ts: schema.fixed_offset("timestamp", wire),
                            plan: schema.flat_plan(wire),
                            schema,
                            wire,
                        },
                        Err(e) => {
                            self.warnings.push(Warning::ChannelSkipped {
                                topic: topic.to_string(),
                                why: format!("channel `{topic}` skipped: its schema cannot be parsed ({e}); its messages are counted but not decoded"),
                            });
                            Decoder::Skip
                        }
                    }
                }
            }
            "json" => Decoder::Json,
            "mavlink" => Decoder::Mavlink,
            other => {
                self.warnings.push(Warning::ChannelSkipped {
                    topic: topic.to_string(),
                    why: format!("channel `{topic}` skipped: message encoding `{other}` is not supported (cdr, ros1, json and mavlink are); its messages are counted but not decoded"),
                });
                Decoder::Skip
            }
        };
        let stream = match self.by_topic.get(topic) {
            Some(&s) => s,
            None => {
                self.streams.push(StreamInfo {
                    name: topic.to_string(),
                    schema: schema_name.clone(),
                    ..StreamInfo::default()
                });
                let s = self.streams.len() - 1;
                self.by_topic.insert(topic.to_string(), s);
                s
            }
        };
        let base = base_topic(topic);
        let wanted = Px4Mapper::wants(topic) || base == EXCITATION_TOPIC || base == AUTOTUNE_TOPIC;
        if base == AUTOTUNE_TOPIC {
            if let Decoder::Ros { schema, .. } = &decoder {
                let roll = schema.constant("STATE_ROLL").and_then(|c| c.number());
                let pitch = schema.constant("STATE_PITCH").and_then(|c| c.number());
                self.autotune_states = (roll.unwrap_or(2.0), pitch.unwrap_or(4.0));
            }
        }
        let role = match base {
            AUTOTUNE_TOPIC => Role::Autotune,
            _ => Role::Px4,
        };
        self.channels.push(ChannelState {
            topic: topic.to_string(),
            role,
            px4: Px4Mapper::topic(topic),
            clock_noted: false,
            stream,
            decoder,
            wanted,
            values: Vec::new(),
            names: Vec::new(),
            index: HashMap::new(),
            memo: std::cell::RefCell::new(Vec::new()),
            names_known: false,
            errors: 0,
            first_error: None,
            frames: 0,
            align4: false,
        });
        if let Some(slot) = self.by_id.get_mut(usize::from(id)) {
            *slot = (self.channels.len() - 1) as u32;
        }
    }

    fn record(&mut self, opcode: u8, body: &[u8]) {
        match opcode {
            op::MESSAGE => self.message(body),
            op::SCHEMA | op::CHANNEL => match mcap::parse_record(opcode, body) {
                Ok(Record::Schema { header, data }) => {
                    self.add_schema(header.id, &header.name, &header.encoding, &data)
                }
                Ok(Record::Channel(c)) => {
                    self.add_channel(c.id, c.schema_id, &c.topic, &c.message_encoding)
                }
                Ok(_) => {}
                Err(e) => self.warnings.push(Warning::BadRecord {
                    error: e.to_string(),
                }),
            },
            _ => {}
        }
    }

    /// Decompresses one chunk record (whole, into a reused buffer) and reads its records.
    /// Reads what is left of a chunk record that the end of the file cuts: its header, then
    /// every complete record in the bytes that are there.
    fn salvage_chunk(&mut self, partial: &[u8], offset: u64) {
        let u64_at = |i: usize| -> Option<u64> {
            Some(u64::from_le_bytes(partial.get(i..i + 8)?.try_into().ok()?))
        };
        let parsed = (|| {
            let message_start_time = u64_at(0)?;
            let message_end_time = u64_at(8)?;
            let uncompressed_size = u64_at(16)?;
            let uncompressed_crc = u32::from_le_bytes(partial.get(24..28)?.try_into().ok()?);
            let clen = u32::from_le_bytes(partial.get(28..32)?.try_into().ok()?) as usize;
            let cend = 32usize.checked_add(clen)?;
            let compression = std::str::from_utf8(partial.get(32..cend)?)
                .ok()?
                .to_string();
            let compressed_size = u64_at(cend)?;
            let rest = partial.get(cend + 8..)?;
            let keep = usize::try_from(compressed_size).map_or(rest.len(), |c| c.min(rest.len()));
            Some((
                mcap::records::ChunkHeader {
                    message_start_time,
                    message_end_time,
                    uncompressed_size,
                    uncompressed_crc,
                    compression,
                    compressed_size,
                },
                rest.get(..keep)?,
            ))
        })();
        if let Some((header, data)) = parsed {
            let before = self.chunk_errors.len();
            self.chunk_data(&header, data, offset);
            // The cut itself is reported by the caller.
            self.chunk_errors.truncate(before);
        }
    }

    fn chunk_data(&mut self, header: &mcap::records::ChunkHeader, data: &[u8], approx_offset: u64) {
        let mut buf = std::mem::take(&mut self.chunk_buf);
        let (where_, fault) = unpack(header, data, &mut buf);
        let records: &[u8] = match where_ {
            Unpacked::InPlace => data,
            Unpacked::Buffer => &buf,
            Unpacked::Nothing => &[],
        };
        self.chunk_records(records, fault, approx_offset);
        self.chunk_buf = buf;
    }

    /// Reads the records of one chunk (decompressed); `fault` is what went wrong with the chunk
    /// (its complete records before the fault are still read).
    fn chunk_records(&mut self, records: &[u8], fault: Option<String>, approx_offset: u64) {
        let mut pos = 0usize;
        let mut fault = fault;
        while pos < records.len() {
            let Some(head) = records.get(pos..pos.saturating_add(9)) else {
                fault.get_or_insert_with(|| "a record header is cut at the chunk's end".into());
                break;
            };
            let opcode = head[0];
            let mut l = [0u8; 8];
            l.copy_from_slice(&head[1..9]);
            let len = u64::from_le_bytes(l);
            let start = pos + 9;
            let end = usize::try_from(len).ok().and_then(|n| start.checked_add(n));
            let Some(rec) = end.and_then(|e| records.get(start..e)) else {
                fault.get_or_insert_with(|| {
                    format!("a record claims {len} bytes, more than the chunk holds")
                });
                break;
            };
            self.record(opcode, rec);
            pos = start + rec.len();
        }
        if let Some(f) = fault {
            self.chunk_errors
                .push(format!("chunk near byte {approx_offset}: {f}"));
        }
    }

    fn message(&mut self, body: &[u8]) {
        // Message record: channel_id u16, sequence u32, log_time u64, publish_time u64, data.
        let Some(head) = body.get(..22) else {
            self.short_messages += 1;
            return;
        };
        let channel_id = u16::from_le_bytes([head[0], head[1]]);
        let mut lt = [0u8; 8];
        lt.copy_from_slice(&head[6..14]);
        let log_time = u64::from_le_bytes(lt);
        let payload = &body[22..];
        let idx = self
            .by_id
            .get(usize::from(channel_id))
            .copied()
            .unwrap_or(u32::MAX);
        let Some(ch) = self.channels.get_mut(idx as usize) else {
            *self.unknown_channel.entry(channel_id).or_insert(0) += 1;
            return;
        };
        self.messages += 1;
        let log_s = log_time as f64 * 1e-9;
        let mut t_s = log_s;
        let mut used_timestamp = false;
        let first = !ch.names_known;
        match &ch.decoder {
            Decoder::Ros {
                schema,
                wire,
                ts,
                plan,
            } => {
                if let Some(t) = ts.and_then(|(off, p)| read_timestamp(payload, *wire, off, p)) {
                    t_s = t;
                    used_timestamp = true;
                }
                // Fast path: a flat fixed-layout message whose names are known. The payload is
                // checked once and each field the mapper asks is read straight from its offset
                // (nothing decoded that is not used, nothing allocated).
                let fast = match plan {
                    Some(plan)
                        if ch.wanted && ch.names_known && !ch.align4 && !self.general_only =>
                    {
                        plan.body(payload).map(|b| (plan, b))
                    }
                    _ => None,
                };
                if let Some((plan, body)) = fast {
                    self.fast_messages += 1;
                    if ts.is_none() {
                        if let Some(v) = ch.index.get("timestamp").and_then(|&i| plan.read(body, i))
                        {
                            t_s = v * 1e-6;
                            used_timestamp = true;
                        }
                    }
                    fast_dispatch(&mut self.mapper, &mut self.autotune, ch, plan, body, t_s);
                } else if ch.wanted || first {
                    let need_names = !ch.names_known || !schema.fixed_names();
                    let cap = ch.align4.then_some(4);
                    let fast = match plan {
                        Some(plan) if !need_names && !ch.align4 && !self.general_only => {
                            ch.values.clear();
                            plan.decode(payload, &mut ch.values).map(|()| payload.len())
                        }
                        _ => None,
                    };
                    let mut r = match fast {
                        Some(n) => Ok(n),
                        None => decode_into(
                            schema,
                            payload,
                            *wire,
                            cap,
                            &mut ch.values,
                            need_names.then_some(&mut ch.names),
                        ),
                    };
                    if r.is_err() && !ch.align4 && *wire == Wire::Cdr {
                        // Some writers align 8-byte values to 4 under an XCDR1 header; accept
                        // that reading only when it consumes the payload exactly.
                        if let Ok(used) = decode_into(
                            schema,
                            payload,
                            *wire,
                            Some(4),
                            &mut ch.values,
                            need_names.then_some(&mut ch.names),
                        ) {
                            if payload.len().saturating_sub(used) < 4 {
                                ch.align4 = true;
                                self.warnings.push(Warning::Xcdr2Alignment {
                                    topic: ch.topic.clone(),
                                });
                                r = Ok(used);
                            }
                        }
                    }
                    match r {
                        Ok(_) => {
                            if need_names {
                                ch.index = ch
                                    .names
                                    .iter()
                                    .enumerate()
                                    .map(|(i, n)| (n.clone(), i))
                                    .collect();
                                ch.memo.get_mut().clear();
                                if !ch.names_known {
                                    if let Some(s) = self.streams.get_mut(ch.stream) {
                                        if s.fields.is_empty() {
                                            s.fields = ch.names.clone();
                                        }
                                    }
                                }
                                ch.names_known = true;
                            }
                            if ts.is_none() {
                                if let Some(&i) = ch.index.get("timestamp") {
                                    if let Some(&v) = ch.values.get(i) {
                                        t_s = v * 1e-6;
                                        used_timestamp = true;
                                    }
                                }
                            }
                            if ch.wanted {
                                let values = &ch.values;
                                let index = &ch.index;
                                let memo = &ch.memo;
                                let cursor = std::cell::Cell::new(0usize);
                                let field = |n: &str| {
                                    let k = cursor.get();
                                    cursor.set(k + 1);
                                    memo_lookup(memo, index, k, n)
                                        .and_then(|i| values.get(i))
                                        .copied()
                                };
                                dispatch(
                                    &mut self.mapper,
                                    &mut self.autotune,
                                    ch.role,
                                    ch.px4,
                                    t_s,
                                    &field,
                                );
                            }
                        }
                        Err(e) => {
                            ch.errors += 1;
                            if ch.first_error.is_none() {
                                ch.first_error = Some(e.to_string());
                            }
                        }
                    }
                }
            }
            Decoder::Json => {
                if ch.wanted || first {
                    match json_fields(payload) {
                        Ok(fields) => {
                            let map: HashMap<&str, f64> =
                                fields.iter().map(|(n, v)| (n.as_str(), *v)).collect();
                            if let Some(&t) = map.get("timestamp") {
                                t_s = t * 1e-6;
                                used_timestamp = true;
                            }
                            if first {
                                if let Some(s) = self.streams.get_mut(ch.stream) {
                                    if s.fields.is_empty() {
                                        s.fields = fields.iter().map(|(n, _)| n.clone()).collect();
                                    }
                                }
                                ch.names_known = true;
                            }
                            if ch.wanted {
                                let field = |n: &str| map.get(n).copied();
                                dispatch(
                                    &mut self.mapper,
                                    &mut self.autotune,
                                    ch.role,
                                    ch.px4,
                                    t_s,
                                    &field,
                                );
                            }
                        }
                        Err(e) => {
                            ch.errors += 1;
                            if ch.first_error.is_none() {
                                ch.first_error = Some(format!("not JSON: {e}"));
                            }
                        }
                    }
                }
            }
            Decoder::Mavlink => {
                let mut r = mavlink::MavlinkReader::new(payload);
                loop {
                    match r.read_any_message::<mavlink::dialects::ardupilotmega::MavMessage>() {
                        Ok((header, msg)) => {
                            ch.frames += 1;
                            let keep = self
                                .opts
                                .sysid
                                .is_none_or(|s| header.system_id == u32::from(s));
                            if keep {
                                on_mavlink_message(
                                    &mut self.mav,
                                    self.opts.sysid,
                                    &header,
                                    &msg,
                                    log_s,
                                );
                            }
                        }
                        Err(mavlink::error::MessageReadError::Io(_)) => break,
                        Err(mavlink::error::MessageReadError::Parse(_)) => {
                            ch.errors += 1;
                        }
                    }
                }
            }
            Decoder::Skip => {}
        }
        if ch.wanted && !ch.clock_noted {
            ch.clock_noted = true;
            let list = if used_timestamp {
                &mut self.clock_timestamp
            } else {
                &mut self.clock_log_time
            };
            if !list.contains(&ch.topic) {
                list.push(ch.topic.clone());
            }
        }
        if let Some(s) = self.streams.get_mut(ch.stream) {
            s.count += 1;
            if s.first_s.is_none_or(|f| t_s < f) {
                s.first_s = Some(t_s);
            }
            if s.last_s.is_none_or(|l| t_s > l) {
                s.last_s = Some(t_s);
            }
        }
    }
}

/// Where [`unpack`] left a chunk's records.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Unpacked {
    /// Uncompressed: the chunk's data are its records.
    InPlace,
    /// Decompressed into the buffer.
    Buffer,
    /// No records (unsupported compression).
    Nothing,
}

/// Decompresses one chunk's data into `buf` (cleared first; it grows with the bytes that
/// really come out, up to the size the header claims, never allocated from the claim itself).
/// Returns where the records are and what went wrong (the records before a fault are kept).
fn unpack(
    header: &mcap::records::ChunkHeader,
    data: &[u8],
    buf: &mut Vec<u8>,
) -> (Unpacked, Option<String>) {
    buf.clear();
    match header.compression.as_str() {
        "" => (Unpacked::InPlace, None),
        "zstd" | "lz4" => {
            use std::io::Read;
            let limit = header.uncompressed_size;
            let r = if header.compression == "zstd" {
                zstd::stream::read::Decoder::with_buffer(data)
                    .and_then(|d| d.single_frame().take(limit).read_to_end(buf))
            } else {
                lz4::Decoder::new(data).and_then(|d| d.take(limit).read_to_end(buf))
            };
            let fault = match r {
                Ok(_) if buf.len() as u64 == limit => None,
                Ok(n) => Some(format!(
                    "{} chunk decompresses to {n} bytes, not the {limit} its header gives",
                    header.compression
                )),
                Err(e) => Some(format!(
                    "{} chunk cannot be decompressed past byte {} of its records: {e}",
                    header.compression,
                    buf.len()
                )),
            };
            (Unpacked::Buffer, fault)
        }
        other => (
            Unpacked::Nothing,
            Some(format!(
                "chunk compression `{other}` is not supported (zstd, lz4 and none are)"
            )),
        ),
    }
}

/// [`dispatch`] for the fast path: the fields are read from the checked payload body by the
/// plan's cell index.
fn fast_dispatch(
    mapper: &mut Px4Mapper,
    autotune: &mut Vec<(f64, f64)>,
    ch: &ChannelState,
    plan: &FlatPlan,
    body: FlatBody<'_>,
    t_s: f64,
) {
    let cursor = std::cell::Cell::new(0usize);
    let field = |n: &str| {
        let k = cursor.get();
        cursor.set(k + 1);
        memo_lookup(&ch.memo, &ch.index, k, n).and_then(|i| plan.read(body, i))
    };
    dispatch(mapper, autotune, ch.role, ch.px4, t_s, &field);
}

/// Hands one decoded message to whoever uses its topic.
fn dispatch(
    mapper: &mut Px4Mapper,
    autotune: &mut Vec<(f64, f64)>,
    role: Role,
    topic: Option<Px4Topic>,
    t_s: f64,
    field: &dyn Fn(&str) -> Option<f64>,
) {
    if role == Role::Autotune {
        if let Some(s) = field("state") {
            autotune.push((t_s, s));
        }
    }
    if let Some(t) = topic {
        mapper.push_topic(t, t_s, field);
    }
}

/// Equality of two names, inline and word-wise for the short names the mapper asks (a library
/// `memcmp` call or a byte loop costs more than the compare): two overlapping loads cover
/// every byte of a 4-16 byte name.
#[inline]
fn same_name(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    let n = a.len();
    if n != b.len() {
        return false;
    }
    let w4 = |s: &[u8], i: usize| {
        s.get(i..i + 4)
            .and_then(|w| w.try_into().ok())
            .map(u32::from_ne_bytes)
    };
    let w8 = |s: &[u8], i: usize| {
        s.get(i..i + 8)
            .and_then(|w| w.try_into().ok())
            .map(u64::from_ne_bytes)
    };
    match n {
        4..=8 => w4(a, 0) == w4(b, 0) && w4(a, n - 4) == w4(b, n - 4),
        9..=16 => w8(a, 0) == w8(b, 0) && w8(a, n - 8) == w8(b, n - 8),
        _ => a == b,
    }
}

/// Index of field `n` in a channel's values, through the channel's memo of the names asked by
/// call position `k` (the mapper asks the same names in the same order for every message of
/// a topic, so a look-up is a short compare instead of a hash). The hit is inline; a miss
/// goes through [`memo_miss`].
#[inline]
fn memo_lookup(
    memo: &std::cell::RefCell<Vec<(String, Option<usize>)>>,
    index: &HashMap<String, usize>,
    k: usize,
    n: &str,
) -> Option<usize> {
    if let Ok(m) = memo.try_borrow() {
        if let Some((name, i)) = m.get(k) {
            if same_name(name, n) {
                return *i;
            }
        }
    }
    memo_miss(memo, index, k, n)
}

/// [`memo_lookup`] when position `k` asks a name it did not ask before: the hash look-up, and
/// the memo updated.
#[cold]
#[inline(never)]
fn memo_miss(
    memo: &std::cell::RefCell<Vec<(String, Option<usize>)>>,
    index: &HashMap<String, usize>,
    k: usize,
    n: &str,
) -> Option<usize> {
    let i = index.get(n).copied();
    if let Ok(mut memo) = memo.try_borrow_mut() {
        let len = memo.len();
        match memo.get_mut(k) {
            Some(slot) => *slot = (n.to_string(), i),
            None if k < 64 && k == len => memo.push((n.to_string(), i)),
            None => {}
        }
    }
    i
}

/// Reads a root `timestamp` (µs) at a known offset without decoding the rest.
fn read_timestamp(payload: &[u8], wire: Wire, off: usize, p: Primitive) -> Option<f64> {
    let (body, little) = match wire {
        Wire::Ros1 => (payload, true),
        Wire::Cdr => {
            let kind = payload.get(1)?;
            (payload.get(4..)?, kind & 1 == 1)
        }
    };
    let size = p.size()?;
    let b = body.get(off..off.checked_add(size)?)?;
    let v = match (p, little) {
        (Primitive::UInt64, true) => u64::from_le_bytes(b.try_into().ok()?) as f64,
        (Primitive::UInt64, false) => u64::from_be_bytes(b.try_into().ok()?) as f64,
        (Primitive::Int64, true) => i64::from_le_bytes(b.try_into().ok()?) as f64,
        (Primitive::Int64, false) => i64::from_be_bytes(b.try_into().ok()?) as f64,
        _ => return None,
    };
    Some(v * 1e-6)
}

/// Where the top-level record around byte `at` starts, and what it is.
struct Located {
    start: u64,
    opcode: Option<u8>,
    claimed: Option<u64>,
    /// The record runs past the end of the file.
    cut: bool,
}

fn locate(data: &[u8], at: usize) -> Located {
    let mut pos = mcap::MAGIC.len();
    loop {
        let Some(head) = data.get(pos..pos.saturating_add(9)) else {
            return Located {
                start: pos as u64,
                opcode: data.get(pos).copied(),
                claimed: None,
                cut: pos < data.len(),
            };
        };
        let opcode = head[0];
        let mut l = [0u8; 8];
        l.copy_from_slice(&head[1..9]);
        let len = u64::from_le_bytes(l);
        let end = (pos as u64).saturating_add(9).saturating_add(len);
        if end > data.len() as u64 || end >= at as u64 {
            return Located {
                start: pos as u64,
                opcode: Some(opcode),
                claimed: Some(len),
                cut: end > data.len() as u64,
            };
        }
        pos = end as usize;
    }
}

fn opcode_name(op: u8) -> &'static str {
    match op {
        op::HEADER => "header",
        op::FOOTER => "footer",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        op::MESSAGE_INDEX => "message index",
        op::CHUNK_INDEX => "chunk index",
        op::ATTACHMENT => "attachment",
        op::STATISTICS => "statistics",
        op::DATA_END => "data end",
        op::SUMMARY_OFFSET => "summary offset",
        op::METADATA => "metadata",
        _ => "unknown",
    }
}

/// Reads an MCAP file: every channel counted by topic, PX4 topics mapped to the canonical
/// channels, excitation and autotune spans collected.
///
/// # Errors
/// [`LogError::Io`] when the file cannot be opened or mapped; [`LogError::Corrupt`] (with the
/// byte offset) when it is not MCAP or breaks before its first message. A file that breaks
/// later gives the messages before the break and a warning.
pub fn read(path: &Path, opts: &ReadOptions) -> Result<LogData, LogError> {
    let io = |source| LogError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    if len < mcap::MAGIC.len() as u64 {
        return Err(corrupt(
            path,
            0,
            format!("the file has {len} bytes, fewer than the 8-byte MCAP magic"),
        ));
    }
    // SAFETY: the map is read-only and lives only inside this call. A file truncated by another
    // process while mapped could fault; flight logs are finished files, and every length read
    // from the bytes is checked against the map's length before use.
    let map = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
    #[cfg(unix)]
    let _ = map.advise(memmap2::Advice::Sequential);
    let release = |from: usize, len: usize| {
        #[cfg(unix)]
        // SAFETY: the map is a read-only shared file mapping, so MADV_DONTNEED only drops pages
        // that are copies of the file; a later access reads them from the file again. The bytes
        // released here have already been copied into the linear reader.
        unsafe {
            let _ = map.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, from, len);
        }
        #[cfg(not(unix))]
        let _ = (from, len);
    };
    read_inner(path, &map, opts, &release, Mode::default()).map(|(d, _)| d)
}

/// [`read`] on bytes already in memory (`path` only names them in messages).
///
/// # Errors
/// As [`read`].
pub fn read_bytes(path: &Path, data: &[u8], opts: &ReadOptions) -> Result<LogData, LogError> {
    read_inner(path, data, opts, &|_, _| {}, Mode::default()).map(|(d, _)| d)
}

/// How [`read_inner`] reads (the defaults are the fast ones; the others are the references
/// the tests compare them with).
#[derive(Clone, Copy, Debug, Default)]
struct Mode {
    /// Every CDR payload through the general decoder.
    general_only: bool,
    /// Compressed chunks decompressed on the reading thread.
    serial: bool,
}

/// Compressed chunks in the decompression pipeline at once (bounds its memory to a few chunk
/// buffers).
const IN_FLIGHT: usize = 2;

/// A compressed chunk on its way through the decompression thread.
struct Job {
    header: mcap::records::ChunkHeader,
    compressed: Vec<u8>,
    out: Vec<u8>,
    offset: u64,
    unpacked: Unpacked,
    fault: Option<String>,
}

/// The reading thread's end of the decompression pipeline: chunks go out in file order and
/// come back in the same order (one worker, FIFO channels).
struct Pipeline {
    to: mpsc::Sender<Job>,
    from: mpsc::Receiver<Job>,
    pending: usize,
    /// Buffers of finished jobs, reused.
    spare: Vec<(Vec<u8>, Vec<u8>)>,
}

impl Pipeline {
    fn submit(
        &mut self,
        rd: &mut Reader,
        header: mcap::records::ChunkHeader,
        data: &[u8],
        offset: u64,
    ) {
        while self.pending >= IN_FLIGHT {
            if !self.finish_one(rd) {
                break;
            }
        }
        let (mut compressed, out) = self.spare.pop().unwrap_or_default();
        compressed.clear();
        compressed.extend_from_slice(data);
        let job = Job {
            header,
            compressed,
            out,
            offset,
            unpacked: Unpacked::Nothing,
            fault: None,
        };
        match self.to.send(job) {
            Ok(()) => self.pending += 1,
            // The worker is gone: read this chunk here.
            Err(mpsc::SendError(job)) => {
                self.drain(rd);
                rd.chunk_data(&job.header, &job.compressed, job.offset);
            }
        }
    }

    /// Reads the oldest chunk in flight; false when the worker has stopped.
    fn finish_one(&mut self, rd: &mut Reader) -> bool {
        match self.from.recv() {
            Ok(job) => {
                self.pending = self.pending.saturating_sub(1);
                let records: &[u8] = match job.unpacked {
                    Unpacked::Buffer => &job.out,
                    Unpacked::InPlace => &job.compressed,
                    Unpacked::Nothing => &[],
                };
                rd.chunk_records(records, job.fault, job.offset);
                if self.spare.len() <= IN_FLIGHT {
                    self.spare.push((job.compressed, job.out));
                }
                true
            }
            Err(_) => {
                if self.pending > 0 {
                    rd.chunk_errors.push(format!(
                        "{} chunks were lost: the decompression thread stopped",
                        self.pending
                    ));
                }
                self.pending = 0;
                false
            }
        }
    }

    fn drain(&mut self, rd: &mut Reader) {
        while self.pending > 0 && self.finish_one(rd) {}
    }
}

/// Bytes of the map kept resident behind the read position before they are released.
const RELEASE_STEP: usize = 32 << 20;

/// [`read_bytes`], calling `release(offset, len)` on spans of `data` it has finished with (so a
/// memory map's pages do not accumulate: memory stays bounded by the signals kept). Also
/// returns how many messages took the fast path.
fn read_inner(
    path: &Path,
    data: &[u8],
    opts: &ReadOptions,
    release: &dyn Fn(usize, usize),
    mode: Mode,
) -> Result<(LogData, u64), LogError> {
    if !data.starts_with(mcap::MAGIC) {
        return Err(corrupt(
            path,
            0,
            "the file does not start with the MCAP magic `\\x89MCAP0\\r\\n`".into(),
        ));
    }
    let mut rd = Reader::new(opts);
    rd.general_only = mode.general_only;
    let progress = opts.progress.as_ref();
    if let Some(p) = progress {
        p.set_total(data.len() as u64);
        p.set(0);
    }
    let mut stats_count = None;
    match mcap::Summary::read(data) {
        Ok(Some(summary)) => {
            let mut schemas: Vec<_> = summary.schemas.values().collect();
            schemas.sort_by_key(|s| s.id);
            for s in schemas {
                rd.add_schema(s.id, &s.name, &s.encoding, &s.data);
            }
            let mut channels: Vec<_> = summary.channels.values().collect();
            channels.sort_by_key(|c| c.id);
            for c in channels {
                let sid = c.schema.as_ref().map_or(0, |s| s.id);
                rd.add_channel(c.id, sid, &c.topic, &c.message_encoding);
            }
            stats_count = summary.stats.as_ref().map(|s| s.message_count);
            // Room for the mapped series up front, from the summary's per-channel counts; a
            // count is only a claim, so all of them together are bounded by the messages the
            // file's bytes could hold (a message record takes at least 31 bytes).
            if let Some(stats) = &summary.stats {
                let mut budget = data.len() / 31;
                for (id, &n) in &stats.channel_message_counts {
                    let ch = rd.by_id.get(usize::from(*id)).copied().unwrap_or(u32::MAX);
                    let topic = rd.channels.get(ch as usize).and_then(|c| c.px4);
                    if let Some(t) = topic {
                        let n = usize::try_from(n).unwrap_or(usize::MAX).min(budget);
                        rd.mapper.reserve(t, n);
                        budget -= n;
                    }
                }
            }
        }
        Ok(None) => rd.warnings.push(Warning::NoSummary { error: None }),
        Err(e) => rd.warnings.push(Warning::NoSummary {
            error: Some(e.to_string()),
        }),
    }

    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_record_length_limit(data.len())
            .with_emit_chunks(true),
    );
    let mut fed = 0usize;
    let mut released = 0usize;
    let mut failure: Option<McapError> = None;
    let parallel = !mode.serial && std::thread::available_parallelism().is_ok_and(|n| n.get() > 1);
    std::thread::scope(|sc| {
        // Compressed chunks are decompressed on a second thread while this one decodes the
        // previous chunk's messages; the records are still read here, in file order, so the
        // result is the serial one exactly (tested).
        // The thread is started at the first compressed chunk (none for uncompressed files).
        let mut pipe: Option<Pipeline> = None;
        let mut may_spawn = parallel;
        let mut start_pipe = || -> Option<Pipeline> {
            if !std::mem::take(&mut may_spawn) {
                return None;
            }
            let (to, work) = mpsc::channel::<Job>();
            let (done, from) = mpsc::channel::<Job>();
            std::thread::Builder::new()
                .name("mcap-unpack".into())
                .spawn_scoped(sc, move || {
                    for mut job in work {
                        let (unpacked, fault) = unpack(&job.header, &job.compressed, &mut job.out);
                        job.unpacked = unpacked;
                        job.fault = fault;
                        if done.send(job).is_err() {
                            break;
                        }
                    }
                })
                .ok()
                .map(|_| Pipeline {
                    to,
                    from,
                    pending: 0,
                    spare: Vec::new(),
                })
        };
        while let Some(event) = reader.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let n = need.max(FEED).min(data.len() - fed);
                    let src = &data[fed..fed + n];
                    reader.insert(n).copy_from_slice(src);
                    reader.notify_read(n);
                    fed += n;
                    // Every read request (at least FEED bytes): a relaxed store per 256 KiB.
                    if let Some(p) = progress {
                        p.set(fed as u64);
                    }
                    if fed - released >= 2 * RELEASE_STEP {
                        let upto = (fed - RELEASE_STEP) & !((1 << 20) - 1);
                        release(released, upto - released);
                        released = upto;
                    }
                }
                Ok(LinearReadEvent::Record {
                    opcode: op::CHUNK,
                    data: body,
                }) => {
                    let offset = fed.saturating_sub(body.len()) as u64;
                    let chunk = mcap::parse_record(op::CHUNK, body);
                    if pipe.is_none() {
                        if let Ok(Record::Chunk { header, .. }) = &chunk {
                            if matches!(header.compression.as_str(), "zstd" | "lz4") {
                                pipe = start_pipe();
                            }
                        }
                    }
                    match (&mut pipe, chunk) {
                        (Some(p), Ok(Record::Chunk { header, data }))
                            if matches!(header.compression.as_str(), "zstd" | "lz4") =>
                        {
                            p.submit(&mut rd, header, &data, offset)
                        }
                        (p, r) => {
                            if let Some(p) = p {
                                p.drain(&mut rd);
                            }
                            match r {
                                Ok(Record::Chunk { header, data }) => {
                                    rd.chunk_data(&header, &data, offset)
                                }
                                Ok(_) => {}
                                Err(e) => rd.chunk_errors.push(format!("near byte {offset}: {e}")),
                            }
                        }
                    }
                }
                Ok(LinearReadEvent::Record { opcode, data: body }) => {
                    // Only these records change what the reader knows (message indexes and
                    // the like between chunks do not wait for the pipeline).
                    if matches!(opcode, op::MESSAGE | op::SCHEMA | op::CHANNEL) {
                        if let Some(p) = &mut pipe {
                            p.drain(&mut rd);
                        }
                        rd.record(opcode, body);
                    }
                }
                Err(e) => {
                    failure = Some(e);
                    break;
                }
            }
        }
        if let Some(p) = &mut pipe {
            p.drain(&mut rd);
        }
    });

    if let Some(p) = progress {
        p.set(data.len() as u64);
    }
    if let Some(e) = failure {
        let at = locate(data, fed);
        if at.cut && at.opcode == Some(op::CHUNK) {
            let from = usize::try_from(at.start)
                .unwrap_or(usize::MAX)
                .saturating_add(9);
            if let Some(partial) = data.get(from..) {
                rd.salvage_chunk(partial, at.start);
            }
        }
        let what = at.opcode.map_or("record", opcode_name);
        let claim = at
            .claimed
            .map(|c| format!(", claiming {c} bytes"))
            .unwrap_or_default();
        let place = if at.cut {
            format!(
                "the file ({} bytes) ends inside the {what} record at byte {}{claim}",
                data.len(),
                at.start
            )
        } else {
            format!(
                "reading stopped in the {what} record at byte {}{claim}: {e}",
                at.start
            )
        };
        if rd.messages == 0 {
            return Err(corrupt(
                path,
                at.start,
                format!("{place}; no message precedes it (was the writer stopped before it closed the file? `mcap recover` from the MCAP CLI may rebuild what is left)"),
            ));
        }
        rd.warnings.push(Warning::Truncated {
            format: FORMAT,
            detail: format!("{place}; the {} messages before it are used", rd.messages),
        });
    } else if let Some(n) = stats_count {
        if n != rd.messages {
            rd.warnings.push(Warning::CountMismatch {
                counted: n,
                read: rd.messages,
            });
        }
    }
    let fast = rd.fast_messages;
    Ok((rd.finish(), fast))
}

impl Reader {
    fn finish(mut self) -> LogData {
        if let Some(first) = self.chunk_errors.first() {
            self.warnings.push(Warning::BadChunks {
                count: self.chunk_errors.len(),
                first: first.clone(),
            });
        }
        for (id, n) in &self.unknown_channel {
            self.warnings.push(Warning::UnknownChannel {
                id: *id,
                messages: *n,
            });
        }
        if self.short_messages > 0 {
            self.warnings.push(Warning::ShortMessages {
                count: self.short_messages,
            });
        }
        for ch in &self.channels {
            if ch.errors > 0 {
                let what = match ch.decoder {
                    Decoder::Mavlink => "MAVLink frames failed to parse".to_string(),
                    _ => format!(
                        "messages could not be decoded ({})",
                        ch.first_error.as_deref().unwrap_or("")
                    ),
                };
                self.warnings.push(Warning::DecodeErrors {
                    topic: ch.topic.clone(),
                    count: ch.errors,
                    what,
                });
            }
            if ch.wanted && !matches!(ch.decoder, Decoder::Mavlink) {
                self.px4_topics = true;
            }
        }
        let empty = self
            .streams
            .iter()
            .filter(|s| s.count == 0)
            .map(|s| Warning::EmptyChannel {
                topic: s.name.clone(),
            });
        self.warnings.extend(empty.collect::<Vec<_>>());
        self.streams.retain(|s| s.count > 0);
        if !self.clock_timestamp.is_empty() && !self.clock_log_time.is_empty() {
            self.warnings.push(Warning::MixedClocks {
                timestamp: self.clock_timestamp.clone(),
                log_time: self.clock_log_time.clone(),
            });
        }

        let (mut raw, notes) = self.mapper.finish();
        self.warnings.extend(details(FORMAT, notes));
        // `vrft_excitation` is mapped by the PX4 mapper (Px4Mapper::push_topic).
        let mut markers = autotune_markers(&self.autotune, self.autotune_states);
        let mut mav_autopilot = None;
        let mut mav_params = BTreeMap::new();
        if let Some(mav) = self.mav.take() {
            if !self.px4_topics {
                match mav.finish(self.opts.sysid) {
                    Ok(v) => {
                        raw = v.raw;
                        markers.extend(v.markers);
                        mav_params = v.params;
                        mav_autopilot = Some(v.autopilot);
                        self.warnings.extend(details(FORMAT, v.notes));
                    }
                    Err(e) => self.warnings.push(Warning::MavlinkChannels {
                        error: e.to_string(),
                    }),
                }
            } else {
                self.warnings.push(Warning::BothPx4AndMavlink);
            }
        }
        let has_exc = raw.get(Channel::RollExc).is_some() || raw.get(Channel::PitchExc).is_some();
        if self.px4_topics && !has_exc {
            self.warnings.push(Warning::NoExcitationTopic {
                topic: EXCITATION_TOPIC,
                autotune_spans: markers.len(),
            });
        }
        let autopilot = if self.px4_topics {
            Autopilot::Px4
        } else {
            mav_autopilot.unwrap_or(Autopilot::Unknown)
        };
        LogData {
            sources: Default::default(),
            autopilot,
            streams: self.streams,
            raw,
            markers,
            params: mav_params,
            warnings: self.warnings,
        }
    }
}

/// Spans where PX4's autotune was exciting roll or pitch.
fn autotune_markers(states: &[(f64, f64)], (roll, pitch): (f64, f64)) -> Vec<Marker> {
    let mut out = Vec::new();
    let mut open: Option<(Axis, f64, f64)> = None;
    for &(t, s) in states {
        let axis = if s == roll {
            Some(Axis::Roll)
        } else if s == pitch {
            Some(Axis::Pitch)
        } else {
            None
        };
        match (open, axis) {
            (Some((a, t0, _)), Some(b)) if a == b => open = Some((a, t0, t)),
            (cur, next) => {
                if let Some((a, t0, t1)) = cur {
                    out.push(Marker {
                        axis: Some(a),
                        start_s: t0,
                        end_s: t.max(t1),
                        source: format!("{AUTOTUNE_TOPIC} state {}", a.name()),
                    });
                }
                open = next.map(|a| (a, t, t));
            }
        }
    }
    if let Some((a, t0, t1)) = open {
        out.push(Marker {
            axis: Some(a),
            start_s: t0,
            end_s: t1,
            source: format!("{AUTOTUNE_TOPIC} state {}", a.name()),
        });
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Writing

/// px4_msgs definitions of the topics the PX4 mapper reads (the fields vrft fills; PX4's own
/// comments shortened).
const VEHICLE_ATTITUDE: &str = "\
uint64 timestamp # time since system start (microseconds)
uint64 timestamp_sample # the timestamp of the raw data (microseconds)
float32[4] q # quaternion (w, x, y, z) rotating FRD body to NED earth
float32[4] delta_q_reset # change of q at the last estimator reset
uint8 quat_reset_counter # incremented at every reset
";
const VEHICLE_ATTITUDE_SETPOINT: &str = "\
uint64 timestamp # time since system start (microseconds)
float32 yaw_sp_move_rate # rad/s, commanded by the user
float32[4] q_d # desired quaternion (w, x, y, z)
float32[3] thrust_body # normalised thrust in body FRD [-1, 1]
bool reset_integral # reset roll/pitch/yaw integrals
bool fw_control_yaw_wheel # fixed-wing steering-wheel yaw control
";
const VEHICLE_ANGULAR_VELOCITY: &str = "\
uint64 timestamp # time since system start (microseconds)
uint64 timestamp_sample # timestamp of the raw data (microseconds)
float32[3] xyz # body angular rates, FRD, rad/s
float32[3] xyz_derivative # body angular acceleration, FRD, rad/s^2
";
const VEHICLE_RATES_SETPOINT: &str = "\
uint64 timestamp # time since system start (microseconds)
float32 roll # body roll-rate set-point, rad/s
float32 pitch # body pitch-rate set-point, rad/s
float32 yaw # body yaw-rate set-point, rad/s
float32[3] thrust_body # normalised thrust in body FRD [-1, 1]
bool reset_integral # reset roll/pitch/yaw integrals
";
const VEHICLE_TORQUE_SETPOINT: &str = "\
uint64 timestamp # time since system start (microseconds)
uint64 timestamp_sample # timestamp of the data the set-point was computed from
float32[3] xyz # normalised torque set-point, body FRD [-1, 1]
";
const EXCITATION: &str = "\
# The excitation vrft injected on top of the rate controller's output (normalised moment).
uint64 timestamp # time since system start (microseconds)
float32 roll # roll moment excitation
float32 pitch # pitch moment excitation
";

/// Little-endian CDR (XCDR1) serialiser for the flat messages [`write`] emits.
struct Cdr(Vec<u8>);

impl Cdr {
    fn new() -> Cdr {
        Cdr(vec![0x00, 0x01, 0x00, 0x00])
    }
    fn align(&mut self, n: usize) {
        while !(self.0.len() - 4).is_multiple_of(n) {
            self.0.push(0);
        }
    }
    fn u64(&mut self, v: u64) -> &mut Self {
        self.align(8);
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn f32(&mut self, v: f64) -> &mut Self {
        self.align(4);
        self.0.extend_from_slice(&(v as f32).to_le_bytes());
        self
    }
    fn f32s(&mut self, v: &[f64]) -> &mut Self {
        for &x in v {
            self.f32(x);
        }
        self
    }
    fn u8(&mut self, v: u8) -> &mut Self {
        self.0.push(v);
        self
    }
}

/// Quaternion (w, x, y, z) of roll and pitch with zero yaw (ZYX, PX4's convention).
fn quat(roll: f64, pitch: f64) -> [f64; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    [cr * cp, sr * cp, cr * sp, -sr * sp]
}

/// Writes `s` as a ROS 2 MCAP with zstd chunks (see [`write_with`]).
///
/// # Errors
/// As [`write_with`].
pub fn write<W: Write + Seek>(s: &Signals, out: W) -> Result<(), McapError> {
    write_with(s, out, Some(Compression::Zstd))
}

/// Writes `s` as a ROS 2 MCAP: profile `ros2`, CDR messages with embedded px4_msgs schema text
/// on `/fmu/out/vehicle_attitude`, `vehicle_attitude_setpoint`, `vehicle_angular_velocity`,
/// `vehicle_rates_setpoint`, `vehicle_torque_setpoint`, plus `/vrft/vrft_excitation`
/// (`timestamp`, `roll`, `pitch`). One message per topic per sample; `timestamp` is the
/// sample time in µs and log_time the same instant in ns. Yaw is written as 0.
///
/// # Errors
/// [`McapError::Io`] on a write failure or when a sample time is negative or not finite
/// (MCAP times are unsigned); any other [`McapError`] the writer raises.
pub fn write_with<W: Write + Seek>(
    s: &Signals,
    out: W,
    compression: Option<Compression>,
) -> Result<(), McapError> {
    let mut w = WriteOptions::new()
        .compression(compression)
        .profile("ros2")
        .library(concat!("vrft/", env!("CARGO_PKG_VERSION")))
        .create(out)?;
    let meta = BTreeMap::new();
    let chan = |w: &mut mcap::Writer<W>, schema: &str, text: &str, topic: &str| {
        let sid = w.add_schema(schema, "ros2msg", text.as_bytes())?;
        w.add_channel(sid, topic, "cdr", &meta)
    };
    let c_att = chan(
        &mut w,
        "px4_msgs/msg/VehicleAttitude",
        VEHICLE_ATTITUDE,
        "/fmu/out/vehicle_attitude",
    )?;
    let c_sp = chan(
        &mut w,
        "px4_msgs/msg/VehicleAttitudeSetpoint",
        VEHICLE_ATTITUDE_SETPOINT,
        "/fmu/out/vehicle_attitude_setpoint",
    )?;
    let c_rate = chan(
        &mut w,
        "px4_msgs/msg/VehicleAngularVelocity",
        VEHICLE_ANGULAR_VELOCITY,
        "/fmu/out/vehicle_angular_velocity",
    )?;
    let c_rsp = chan(
        &mut w,
        "px4_msgs/msg/VehicleRatesSetpoint",
        VEHICLE_RATES_SETPOINT,
        "/fmu/out/vehicle_rates_setpoint",
    )?;
    let c_tq = chan(
        &mut w,
        "px4_msgs/msg/VehicleTorqueSetpoint",
        VEHICLE_TORQUE_SETPOINT,
        "/fmu/out/vehicle_torque_setpoint",
    )?;
    let c_exc = chan(
        &mut w,
        "vrft_msgs/msg/Excitation",
        EXCITATION,
        "/vrft/vrft_excitation",
    )?;
    let mut seq = 0u32;
    for (k, &t) in s.time_s.iter().enumerate() {
        if !(t.is_finite() && t >= 0.0) {
            return Err(McapError::Io(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("sample {k} has time {t} s; MCAP needs non-negative times"),
            )));
        }
        let us = (t * 1e6).round() as u64;
        let g = |c: Channel| s.data[c.index()].get(k).copied().unwrap_or(0.0);
        let q = quat(g(Channel::Roll), g(Channel::Pitch));
        let qd = quat(g(Channel::RollSp), g(Channel::PitchSp));
        let mut msgs: Vec<(u16, Cdr)> = Vec::with_capacity(6);
        let mut m = Cdr::new();
        m.u64(us).u64(us).f32s(&q).f32s(&[1.0, 0.0, 0.0, 0.0]).u8(0);
        msgs.push((c_att, m));
        let mut m = Cdr::new();
        m.u64(us)
            .f32(0.0)
            .f32s(&qd)
            .f32s(&[0.0, 0.0, -0.5])
            .u8(0)
            .u8(0);
        msgs.push((c_sp, m));
        let mut m = Cdr::new();
        m.u64(us)
            .u64(us)
            .f32s(&[g(Channel::RollRate), g(Channel::PitchRate), 0.0])
            .f32s(&[0.0; 3]);
        msgs.push((c_rate, m));
        let mut m = Cdr::new();
        m.u64(us)
            .f32(g(Channel::RollRateSp))
            .f32(g(Channel::PitchRateSp))
            .f32(0.0)
            .f32s(&[0.0, 0.0, -0.5])
            .u8(0);
        msgs.push((c_rsp, m));
        let mut m = Cdr::new();
        m.u64(us)
            .u64(us)
            .f32s(&[g(Channel::RollCmd), g(Channel::PitchCmd), 0.0]);
        msgs.push((c_tq, m));
        let mut m = Cdr::new();
        m.u64(us).f32(g(Channel::RollExc)).f32(g(Channel::PitchExc));
        msgs.push((c_exc, m));
        for (channel_id, m) in msgs {
            seq = seq.wrapping_add(1);
            w.write_to_known_channel(
                &MessageHeader {
                    channel_id,
                    sequence: seq,
                    log_time: us.saturating_mul(1000),
                    publish_time: us.saturating_mul(1000),
                },
                &m.0,
            )?;
        }
    }
    w.finish()?;
    Ok(())
}

/// Writes `s` as an MCAP with JSON messages (no schema records) on the same topics and fields as
/// [`write_with`]; numbers are written as f64, so they round-trip exactly.
///
/// # Errors
/// As [`write_with`].
pub fn write_json<W: Write + Seek>(
    s: &Signals,
    out: W,
    compression: Option<Compression>,
) -> Result<(), McapError> {
    let mut w = WriteOptions::new()
        .compression(compression)
        .library(concat!("vrft/", env!("CARGO_PKG_VERSION")))
        .create(out)?;
    let meta = BTreeMap::new();
    let topics = [
        "/fmu/out/vehicle_attitude",
        "/fmu/out/vehicle_attitude_setpoint",
        "/fmu/out/vehicle_angular_velocity",
        "/fmu/out/vehicle_rates_setpoint",
        "/fmu/out/vehicle_torque_setpoint",
        "/vrft/vrft_excitation",
    ];
    let mut ids = [0u16; 6];
    for (id, topic) in ids.iter_mut().zip(topics) {
        *id = w.add_channel(0, topic, "json", &meta)?;
    }
    let mut seq = 0u32;
    for (k, &t) in s.time_s.iter().enumerate() {
        if !(t.is_finite() && t >= 0.0) {
            return Err(McapError::Io(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("sample {k} has time {t} s; MCAP needs non-negative times"),
            )));
        }
        let us = (t * 1e6).round() as u64;
        let g = |c: Channel| s.data[c.index()].get(k).copied().unwrap_or(0.0);
        let q = quat(g(Channel::Roll), g(Channel::Pitch));
        let qd = quat(g(Channel::RollSp), g(Channel::PitchSp));
        let msgs = [
            serde_json::json!({"timestamp": us, "timestamp_sample": us, "q": q}),
            serde_json::json!({"timestamp": us, "q_d": qd}),
            serde_json::json!({"timestamp": us, "timestamp_sample": us,
                "xyz": [g(Channel::RollRate), g(Channel::PitchRate), 0.0]}),
            serde_json::json!({"timestamp": us, "roll": g(Channel::RollRateSp),
                "pitch": g(Channel::PitchRateSp), "yaw": 0.0}),
            serde_json::json!({"timestamp": us, "timestamp_sample": us,
                "xyz": [g(Channel::RollCmd), g(Channel::PitchCmd), 0.0]}),
            serde_json::json!({"timestamp": us, "roll": g(Channel::RollExc),
                "pitch": g(Channel::PitchExc)}),
        ];
        for (&channel_id, m) in ids.iter().zip(msgs) {
            seq = seq.wrapping_add(1);
            let bytes = serde_json::to_vec(&m).map_err(|e| McapError::Io(e.into()))?;
            w.write_to_known_channel(
                &MessageHeader {
                    channel_id,
                    sequence: seq,
                    log_time: us.saturating_mul(1000),
                    publish_time: us.saturating_mul(1000),
                },
                &bytes,
            )?;
        }
    }
    w.finish()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_reaches_the_file_size() {
        let mut out = std::io::Cursor::new(Vec::new());
        write_with(&varied_signals(2000), &mut out, Some(Compression::Zstd)).unwrap();
        let bytes = out.into_inner();
        let p = crate::log::progress::Progress::new();
        let opts = ReadOptions {
            progress: Some(p.clone()),
            ..ReadOptions::default()
        };
        read_bytes(Path::new("progress"), &bytes, &opts).unwrap();
        assert_eq!(p.get(), (bytes.len() as u64, bytes.len() as u64));
    }

    #[test]
    fn same_name_compares_every_byte() {
        let names = [
            "",
            "a",
            "ab",
            "abc",
            "q[0]",
            "q[1]",
            "xyz[0]",
            "xyz[1]",
            "q_d[0]",
            "q_d[3]",
            "rollspeed",
            "pitchspeed",
            "gyro_rad[0]",
            "gyro_rad[1]",
            "control[0]",
            "sixteen_bytes_ab",
            "sixteen_bytes_ac",
            "seventeen_bytes_x",
            "seventeen_bytes_y",
        ];
        for a in names {
            for b in names {
                assert_eq!(same_name(a, b), a == b, "{a:?} vs {b:?}");
            }
            // Every single-byte change at every position is seen.
            for i in 0..a.len() {
                let mut c = a.as_bytes().to_vec();
                c[i] ^= 1;
                let c = String::from_utf8(c).unwrap();
                assert!(!same_name(a, &c), "{a:?} vs {c:?}");
            }
        }
    }

    #[test]
    fn json_is_flattened_by_name() {
        let f =
            json_fields(br#"{"timestamp": 5, "q": [1, 0.5], "a": {"b": true, "s": "x"}}"#).unwrap();
        let m: HashMap<_, _> = f.into_iter().collect();
        assert_eq!(m.get("timestamp"), Some(&5.0));
        assert_eq!(m.get("q[1]"), Some(&0.5));
        assert_eq!(m.get("a.b"), Some(&1.0));
        assert!(!m.contains_key("a.s"));
    }

    #[test]
    fn autotune_states_give_axis_spans() {
        let st = [
            (0.0, 1.0),
            (1.0, 2.0),
            (2.0, 2.0),
            (3.0, 3.0),
            (4.0, 4.0),
            (5.0, 4.0),
            (6.0, 11.0),
        ];
        let m = autotune_markers(&st, (2.0, 4.0));
        assert_eq!(m.len(), 2);
        assert_eq!(
            (m[0].axis, m[0].start_s, m[0].end_s),
            (Some(Axis::Roll), 1.0, 3.0)
        );
        assert_eq!(
            (m[1].axis, m[1].start_s, m[1].end_s),
            (Some(Axis::Pitch), 4.0, 6.0)
        );
    }

    /// A record with every canonical channel varying (sines of different frequencies plus a
    /// deterministic jitter), so that swapped or misread fields show.
    fn varied_signals(n: usize) -> Signals {
        let mut s = Signals::zeros(n, 0.004, 3.0);
        for (i, c) in Channel::ALL.into_iter().enumerate() {
            let v = s.get_mut(c);
            for (k, x) in v.iter_mut().enumerate() {
                let t = k as f64 * 0.004;
                *x = 0.3 * (0.7 * (i + 1) as f64 * t).sin() + ((k * 31 + i * 7) % 17) as f64 * 1e-3;
            }
        }
        s
    }

    /// Asserts that two reads of one file gave the same result, field by field (every series,
    /// every stream, marker and warning, through their exact `Debug` text: f64 `Debug` is the
    /// shortest round-trip form, so equal text is equal bits).
    fn assert_same(
        name: &str,
        a: &Result<(LogData, u64), LogError>,
        b: &Result<(LogData, u64), LogError>,
    ) {
        match (a, b) {
            (Ok((f, _)), Ok((g, _))) => {
                assert_eq!(format!("{:?}", f.raw), format!("{:?}", g.raw), "{name}");
                assert_eq!(
                    format!("{:?}", f.streams),
                    format!("{:?}", g.streams),
                    "{name}"
                );
                assert_eq!(f.markers, g.markers, "{name}");
                assert_eq!(f.warnings, g.warnings, "{name}");
                assert_eq!(f.autopilot, g.autopilot, "{name}");
            }
            (Err(x), Err(y)) => assert_eq!(x.to_string(), y.to_string(), "{name}"),
            (x, y) => panic!(
                "{name}: one read gave {:?}, the other {:?}",
                x.as_ref().map(|_| ()),
                y.as_ref().map(|_| ())
            ),
        }
    }

    /// The default read (fast paths, decompression thread) against the serial read with the
    /// fast paths, and against the serial general decoder. Returns the fast-path count.
    fn fast_equals_general(name: &str, bytes: &[u8]) -> u64 {
        let path = Path::new(name);
        let opts = ReadOptions::default();
        let read = |general_only, serial| {
            read_inner(
                path,
                bytes,
                &opts,
                &|_, _| {},
                Mode {
                    general_only,
                    serial,
                },
            )
        };
        let fast = read(false, false);
        let serial = read(false, true);
        let general = read(true, true);
        assert_same(&format!("{name} (parallel vs serial)"), &fast, &serial);
        assert_same(&format!("{name} (fast vs general)"), &fast, &general);
        if let Ok((_, m)) = general {
            assert_eq!(m, 0, "{name}: the reference took the fast path");
        }
        fast.map_or(0, |(_, n)| n)
    }

    #[test]
    fn fast_path_equals_the_general_decoder_on_written_files() {
        let n_samples = 12_000;
        let s = varied_signals(n_samples);
        for comp in [None, Some(Compression::Zstd), Some(Compression::Lz4)] {
            let mut out = std::io::Cursor::new(Vec::new());
            write_with(&s, &mut out, comp).unwrap();
            let bytes = out.into_inner();
            // Enough chunks for the decompression pipeline to have several in flight.
            let chunks = mcap::Summary::read(&bytes)
                .unwrap()
                .map_or(0, |s| s.chunk_indexes.len());
            assert!(chunks >= 4, "{comp:?}: {chunks} chunks");
            let n = fast_equals_general(&format!("write_with {comp:?}"), &bytes);
            // 6 topics x n samples, all mapped; the first message of each topic takes the
            // general decoder (it learns the names).
            assert_eq!(n, 6 * n_samples as u64 - 6, "{comp:?}");
            // Cut mid-file: the messages before the cut agree as well.
            let cut = &bytes[..bytes.len() * 2 / 3];
            fast_equals_general(&format!("write_with {comp:?} cut"), cut);
        }
    }

    /// Every `.mcap` under `dir`, recursively.
    fn mcaps(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
        let Ok(rd) = std::fs::read_dir(dir) else {
            return;
        };
        let mut entries: Vec<_> = rd.filter_map(|e| e.ok()).map(|e| e.path()).collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                mcaps(&p, out);
            } else if p.extension().is_some_and(|e| e == "mcap") {
                out.push(p);
            }
        }
    }

    #[test]
    fn fast_path_equals_the_general_decoder_on_every_real_mcap() {
        let root = Path::new("../shared/real-logs");
        if !root.exists() {
            eprintln!("skipping: ../shared/real-logs not found (no shared sample logs here)");
            return;
        }
        let mut files = Vec::new();
        mcaps(root, &mut files);
        assert!(!files.is_empty(), "no .mcap under {}", root.display());
        let (mut flat_messages, mut px4_fast) = (0u64, 0u64);
        for file in &files {
            let bytes = std::fs::read(file).unwrap();
            let name = file.display().to_string();
            px4_fast += fast_equals_general(&name, &bytes);
            // The flat-layout cells against the general decoder on every CDR message of every
            // schema that has a flat plan (rosbag2's test_msgs/BasicTypes has every primitive).
            let mut parsed: HashMap<u16, Option<(Schema, FlatPlan)>> = HashMap::new();
            for m in mcap::MessageStream::new(&bytes).into_iter().flatten() {
                let Ok(m) = m else { break };
                let Some(sch) = m.channel.schema.as_ref() else {
                    continue;
                };
                if m.channel.message_encoding != "cdr" || sch.encoding != "ros2msg" {
                    continue;
                }
                let entry = parsed.entry(sch.id).or_insert_with(|| {
                    let text = std::str::from_utf8(&sch.data).ok()?;
                    let schema = Schema::parse(&sch.name, text).ok()?;
                    let plan = schema.flat_plan(Wire::Cdr)?;
                    Some((schema, plan))
                });
                let Some((schema, plan)) = entry.as_ref() else {
                    continue;
                };
                let mut want = Vec::new();
                let general = schema.decode(&m.data, Wire::Cdr, &mut want, None);
                match plan.body(&m.data) {
                    Some(body) => {
                        assert!(general.is_ok(), "{name}: the fast path took a bad payload");
                        let got: Vec<f64> = (0..plan.len())
                            .map(|i| plan.read(body, i).unwrap())
                            .collect();
                        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                        assert_eq!(bits(&got), bits(&want), "{name}: {}", sch.name);
                        flat_messages += 1;
                    }
                    None => assert!(
                        general.is_err() || !matches!(m.data.get(..2), Some([0, 0 | 1])),
                        "{name}: the fast path refused a good XCDR1 payload"
                    ),
                }
            }
        }
        // None of the shared sample MCAPs carries px4_msgs channels (MANIFEST.md): the mapped
        // fast path is covered by the written files above; the flat cells by these.
        eprintln!(
            "{} real MCAPs: {flat_messages} flat CDR messages checked cell by cell, {px4_fast} PX4 messages on the fast path",
            files.len()
        );
        assert!(flat_messages > 0, "no flat CDR message in the real MCAPs");
    }

    #[test]
    fn cdr_writer_aligns_after_the_header() {
        let mut m = Cdr::new();
        m.u8(1).u64(2);
        // header 4, u8 at body 0, pad to body 8, u64
        assert_eq!(m.0.len(), 4 + 8 + 8);
        assert_eq!(m.0[12], 2);
    }
}
