//! The MCAP reader's state over one walk: the channels and how each is decoded, the
//! per-message dispatch to the PX4 mapper, and the summary of what was read (warnings, streams,
//! markers) once the walk ends.

use super::*;

/// How one channel's payloads are decoded.
pub(super) enum Decoder {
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
pub(super) enum Role {
    /// The PX4 mapper (which maps the excitation topic too).
    Px4,
    /// The autotune markers (and the mapper).
    Autotune,
}

/// What the reader keeps per channel id.
pub(super) struct ChannelState {
    pub(super) topic: String,
    pub(super) role: Role,
    /// The mapper's handle of the topic, resolved once.
    pub(super) px4: Option<Px4Topic>,
    /// The clock this channel's time comes from has been noted.
    pub(super) clock_noted: bool,
    /// Index into `Reader::streams`.
    pub(super) stream: usize,
    pub(super) decoder: Decoder,
    /// Fed to the PX4 mapper (or to the excitation / autotune collection).
    pub(super) wanted: bool,
    /// Decoded numbers of the current message.
    pub(super) values: Vec<f64>,
    /// Names of `values`, when the schema gives the same names for every message.
    pub(super) names: Vec<String>,
    /// name → index into `values`.
    pub(super) index: HashMap<String, usize>,
    /// The names looked up, by call position within a message, with their index.
    pub(super) memo: std::cell::RefCell<Vec<(String, Option<usize>)>>,
    /// For a schema that gives the same names for every message, once they are known: the
    /// index into `values` of each of [`Px4Mapper::FIELDS`] (empty otherwise).
    pub(super) by_field: Vec<Option<usize>>,
    pub(super) names_known: bool,
    pub(super) errors: u64,
    pub(super) first_error: Option<String>,
    /// MAVLink frames decoded from this channel.
    pub(super) frames: u64,
    /// CDR payloads of this channel cap alignment at 4 although their header says XCDR1.
    pub(super) align4: bool,
    /// A message of this unwanted channel, read before its names were known, gave another
    /// time or an error than it would have once they were (a two-thread read whose head
    /// learnt them cannot then be joined).
    pub(super) unnamed_diverged: bool,
    /// The shortest way to this channel's messages, once it is known to apply (see [`Direct`]).
    pub(super) direct: Option<Direct>,
}

/// A wanted channel of a flat fixed-layout schema with a root `timestamp` and the same names in
/// every message, once they are known: its messages are read by [`Reader::direct_message`]
/// straight from the payload, with the plan's cell of each of [`Px4Mapper::FIELDS`] composed
/// once (what the fast path of [`Reader::ros_message`] reads through the field table and the
/// plan, without the steps that only the first message or the other channels need).
pub(super) struct Direct {
    plan: FlatPlan,
    wire: Wire,
    ts: (usize, Primitive),
    /// The plan's cell of each of [`Px4Mapper::FIELDS`] (None: the message has no such field).
    cells: Vec<Option<(usize, Primitive)>>,
}

/// One message's fields as [`Direct`] reads them (a type of its own, so that each read is put
/// in place in the mapping instead of called).
struct DirectFields<'a> {
    cells: &'a [Option<(usize, Primitive)>],
    body: FlatBody<'a>,
}

impl Fields for DirectFields<'_> {
    #[inline(always)]
    fn field(&self, i: usize) -> Option<f64> {
        self.body.number_at(self.cells.get(i).copied().flatten()?)
    }
}

impl Direct {
    /// The direct read of a channel with `ch`'s field table and decoder, when it applies.
    fn new(ch: &ChannelState, ros: &RosDecoder<'_>) -> Option<Direct> {
        let plan = ros.plan?;
        if !ch.wanted || !ch.names_known || ch.align4 || ch.by_field.is_empty() {
            return None;
        }
        let cells = ch
            .by_field
            .iter()
            .map(|i| i.and_then(|i| plan.cell(i)))
            .collect();
        Some(Direct {
            plan: plan.clone(),
            wire: ros.wire,
            ts: ros.ts?,
            cells,
        })
    }
}

/// A message of a topic that feeds no series (status, landing, autotune), as the tail of a
/// two-thread read keeps it: the answers the mapper had to the fields it asked, by index into
/// [`Px4Mapper::FIELDS`], to be given again to the head's mapper in order.
pub(super) struct Deferred {
    pub(super) topic: Px4Topic,
    pub(super) t_s: f64,
    pub(super) answers: Vec<(usize, Option<f64>)>,
}

/// Decodes one ROS payload into the channel's buffers (names too when `names`).
pub(super) fn decode_into(
    schema: &Schema,
    payload: &[u8],
    wire: Wire,
    cap: Option<usize>,
    values: &mut Vec<f64>,
    names: Option<&mut Vec<String>>,
) -> Result<usize, crate::log::ros2msg::DecodeError> {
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
pub(super) struct Reader {
    pub(super) opts: ReadOptions,
    /// Decode every CDR payload with the general decoder (no flat-layout fast paths): the
    /// reference the fast paths are tested against.
    pub(super) general_only: bool,
    /// channel id → index into `channels` (u32::MAX when unknown).
    pub(super) by_id: Vec<u32>,
    pub(super) channels: Vec<ChannelState>,
    /// schema id → (name, encoding, data).
    pub(super) schemas: HashMap<u16, (String, String, Vec<u8>)>,
    /// schema id → parsed ROS schema or the parse error.
    pub(super) parsed: HashMap<u16, Result<Arc<Schema>, String>>,
    pub(super) streams: Vec<StreamInfo>,
    pub(super) by_topic: HashMap<String, usize>,
    pub(super) mapper: Px4Mapper,
    /// MAVLink channels, mapped as the tlog reader maps them.
    pub(super) mav: Option<crate::log::mavlink_map::MavlinkMapper>,
    /// (time, state) of the autotune status messages.
    pub(super) autotune: Vec<(f64, f64)>,
    pub(super) autotune_states: (f64, f64),
    /// The autotune state number of the yaw excitation (`STATE_YAW`).
    pub(super) autotune_yaw_state: f64,
    pub(super) unknown_channel: BTreeMap<u16, u64>,
    /// Decompressed records of the current chunk (reused).
    pub(super) chunk_buf: Vec<u8>,
    /// The decompression context of the chunks read on this thread.
    pub(super) unpacker: Unpacker,
    /// Chunks that could not be read (their messages are lost).
    pub(super) chunk_errors: Vec<String>,
    pub(super) short_messages: u64,
    pub(super) messages: u64,
    /// Messages that took the flat-layout fast path (fields read by offset).
    pub(super) fast_messages: u64,
    pub(super) warnings: Vec<Warning>,
    pub(super) px4_topics: bool,
    pub(super) clock_timestamp: Vec<String>,
    pub(super) clock_log_time: Vec<String>,
    /// Each channel's clock as noted, in order: (index into `channels`, own `timestamp`).
    pub(super) notings: Vec<(u32, bool)>,
    /// Schemas and channels added (by the summary or by records in the walk).
    pub(super) defs: usize,
    /// Some in the tail of a two-thread read: the messages of the topics that feed no series.
    pub(super) deferred: Option<Vec<Deferred>>,
}

impl Reader {
    pub(super) fn new(opts: &ReadOptions) -> Reader {
        Reader {
            opts: opts.clone(),
            by_id: vec![u32::MAX; 1 << 16],
            autotune_states: (2.0, 4.0),
            autotune_yaw_state: 6.0,
            ..Reader::default()
        }
    }

    pub(super) fn add_schema(&mut self, id: u16, name: &str, encoding: &str, data: &[u8]) {
        if let std::collections::hash_map::Entry::Vacant(e) = self.schemas.entry(id) {
            e.insert((name.to_string(), encoding.to_string(), data.to_vec()));
            self.defs += 1;
        }
    }

    pub(super) fn ros_schema(&mut self, schema_id: u16) -> Result<Arc<Schema>, String> {
        if let Some(p) = self.parsed.get(&schema_id) {
            return p.clone();
        }
        let r = match self.schemas.get(&schema_id) {
            None => Err(format!("its schema id {schema_id} has no schema record")),
            Some((name, _, data)) => match std::str::from_utf8(data) {
                Err(e) => Err(format!("schema `{name}` is not UTF-8 text: {e}")),
                Ok(text) => Schema::parse_with_limit(name, text, self.opts.array_cap())
                    .map(Arc::new)
                    .map_err(|e| e.to_string()),
            },
        };
        self.parsed.insert(schema_id, r.clone());
        r
    }

    pub(super) fn add_channel(&mut self, id: u16, schema_id: u16, topic: &str, encoding: &str) {
        if self
            .by_id
            .get(usize::from(id))
            .is_some_and(|&i| i != u32::MAX)
        {
            return;
        }
        self.defs += 1;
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
                let yaw = schema.constant("STATE_YAW").and_then(|c| c.number());
                self.autotune_yaw_state = yaw.unwrap_or(6.0);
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
            by_field: Vec::new(),
            names_known: false,
            errors: 0,
            first_error: None,
            frames: 0,
            align4: false,
            unnamed_diverged: false,
            direct: None,
        });
        if let Some(slot) = self.by_id.get_mut(usize::from(id)) {
            *slot = (self.channels.len() - 1) as u32;
        }
    }

    /// One record outside the chunks or inside one; `place` says where it is (for messages).
    #[inline(never)]
    pub(super) fn record(&mut self, opcode: u8, body: &[u8], place: &dyn Fn() -> String) {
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
                    kind: opcode_name(opcode),
                    place: place(),
                    error: e.to_string(),
                }),
            },
            _ => {}
        }
    }

    /// Decompresses one chunk record (whole, into a reused buffer) and reads its records.
    /// Reads what is left of a chunk record that the end of the file cuts: its header, then
    /// every complete record in the bytes that are there.
    pub(super) fn salvage_chunk(&mut self, partial: &[u8], offset: u64) {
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

    pub(super) fn chunk_data(
        &mut self,
        header: &mcap::records::ChunkHeader,
        data: &[u8],
        approx_offset: u64,
    ) {
        if let Some(m) = over_cap(header, data.len(), approx_offset, self.opts.chunk_cap()) {
            self.chunk_errors.push(m);
            return;
        }
        let mut buf = std::mem::take(&mut self.chunk_buf);
        let (where_, fault) = unpack(header, data, &mut buf, &mut self.unpacker);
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
    pub(super) fn chunk_records(
        &mut self,
        records: &[u8],
        fault: Option<String>,
        approx_offset: u64,
    ) {
        let mut pos = 0usize;
        let mut fault = fault;
        while pos < records.len() {
            let Some(head) = records.get(pos..pos.saturating_add(9)) else {
                fault.get_or_insert_with(|| "a record header is cut at the chunk's end".into());
                break;
            };
            let (opcode, len) = record_header(head);
            let start = pos + 9;
            let end = usize::try_from(len).ok().and_then(|n| start.checked_add(n));
            let Some(rec) = end.and_then(|e| records.get(start..e)) else {
                fault.get_or_insert_with(|| {
                    format!("a record claims {len} bytes, more than the chunk holds")
                });
                break;
            };
            if opcode == op::MESSAGE {
                self.message(rec);
            } else {
                self.record(opcode, rec, &|| {
                    format!("at byte {pos} of the records of the chunk near byte {approx_offset}")
                });
            }
            pos = start + rec.len();
        }
        if let Some(f) = fault {
            self.chunk_errors
                .push(format!("chunk near byte {approx_offset}: {f}"));
        }
    }

    #[inline]
    pub(super) fn message(&mut self, body: &[u8]) {
        // Message record: channel_id u16, sequence u32, log_time u64, publish_time u64, data.
        let Some(head @ &[c0, c1, ..]) = body.get(..22) else {
            self.short_messages += 1;
            return;
        };
        let channel_id = u16::from_le_bytes([c0, c1]);
        let log_time = le_u64(head.get(6..14));
        let payload = body.get(22..).unwrap_or_default();
        let idx = self
            .by_id
            .get(usize::from(channel_id))
            .copied()
            .unwrap_or(u32::MAX);
        if !self.direct_message(idx, log_time as f64 * 1e-9, payload) {
            self.other_message(channel_id, idx, log_time, payload);
        }
    }

    /// [`Reader::message`] for a message that is not read directly: through its channel's
    /// decoder (out of line, so that the direct read stays small).
    #[inline(never)]
    fn other_message(&mut self, channel_id: u16, idx: u32, log_time: u64, payload: &[u8]) {
        // The channel is taken out of the list for the message (three words moved), so that
        // the steps below can borrow it and the rest of the reader apart.
        let mut channels = std::mem::take(&mut self.channels);
        match channels.get_mut(idx as usize) {
            Some(ch) => self.channel_message(ch, idx, log_time as f64 * 1e-9, payload),
            None => *self.unknown_channel.entry(channel_id).or_insert(0) += 1,
        }
        self.channels = channels;
    }

    /// A message of channel `idx` read directly (see [`Direct`]); false when that does not
    /// apply (no such channel, no direct read, a payload the plan does not take, the clock not
    /// yet noted): [`Reader::channel_message`] then reads it. What it does is what that path
    /// does for such a message.
    #[inline]
    fn direct_message(&mut self, idx: u32, log_s: f64, payload: &[u8]) -> bool {
        let Some(ch) = self.channels.get(idx as usize) else {
            return false;
        };
        let Some(d) = ch.direct.as_ref().filter(|_| ch.clock_noted) else {
            return false;
        };
        let Some(body) = d.plan.body(payload) else {
            return false;
        };
        self.messages += 1;
        self.fast_messages += 1;
        let (off, p) = d.ts;
        let t_s = read_timestamp(payload, d.wire, off, p).unwrap_or(log_s);
        let field = DirectFields {
            cells: &d.cells,
            body,
        };
        let sink = Sink {
            mapper: &mut self.mapper,
            autotune: &mut self.autotune,
            deferred: self.deferred.as_mut(),
        };
        dispatch(sink, ch.role, ch.px4, t_s, field);
        if let Some(s) = self.streams.get_mut(ch.stream) {
            note_time(s, t_s);
        }
        true
    }

    /// One message of a known channel: decoded by the channel's decoder, its time noted in
    /// the channel's stream.
    fn channel_message(&mut self, ch: &mut ChannelState, idx: u32, log_s: f64, payload: &[u8]) {
        self.messages += 1;
        // The decoder is moved out for the message too (the steps borrow it and `ch`).
        let decoder = std::mem::replace(&mut ch.decoder, Decoder::Skip);
        let unnamed = (!ch.wanted && !ch.names_known).then_some(ch.errors);
        let stamp = match &decoder {
            Decoder::Ros {
                schema,
                wire,
                ts,
                plan,
            } => {
                let ros = RosDecoder {
                    schema,
                    wire: *wire,
                    ts: *ts,
                    plan: plan.as_ref(),
                };
                self.ros_message(ch, &ros, log_s, payload)
            }
            Decoder::Json => self.json_message(ch, payload, log_s),
            Decoder::Mavlink => {
                self.mavlink_message(ch, payload, log_s);
                None
            }
            Decoder::Skip => None,
        };
        if let Some(errors) = unnamed {
            let named = match &decoder {
                Decoder::Ros { wire, ts, .. } => {
                    ts.and_then(|(off, p)| read_timestamp(payload, *wire, off, p))
                }
                _ => None,
            };
            let same = named.map(f64::to_bits) == stamp.map(f64::to_bits);
            ch.unnamed_diverged |= !same || ch.errors != errors;
        }
        ch.decoder = decoder;
        let t_s = stamp.unwrap_or(log_s);
        if ch.wanted && !ch.clock_noted {
            ch.clock_noted = true;
            self.notings.push((idx, stamp.is_some()));
            let list = if stamp.is_some() {
                &mut self.clock_timestamp
            } else {
                &mut self.clock_log_time
            };
            if !list.contains(&ch.topic) {
                list.push(ch.topic.clone());
            }
        }
        if let Some(s) = self.streams.get_mut(ch.stream) {
            note_time(s, t_s);
        }
    }

    /// A ROS (CDR or ROS 1) message: the flat-layout fast path where it applies, else the
    /// general decoder (wanted channels, and the first message of the others, for their field
    /// names). Returns the message's own `timestamp` in seconds, when it has one.
    fn ros_message(
        &mut self,
        ch: &mut ChannelState,
        ros: &RosDecoder<'_>,
        log_s: f64,
        payload: &[u8],
    ) -> Option<f64> {
        let stamp = ros
            .ts
            .and_then(|(off, p)| read_timestamp(payload, ros.wire, off, p));
        // Fast path: a flat fixed-layout message whose names are known. The payload is checked
        // once and each field the mapper asks is read straight from its offset (nothing
        // decoded that is not used, nothing allocated).
        let fast = match ros.plan {
            Some(plan) if ch.wanted && ch.names_known && !ch.align4 && !self.general_only => {
                plan.body(payload).map(|b| (plan, b))
            }
            _ => None,
        };
        if let Some((plan, body)) = fast {
            self.fast_messages += 1;
            let stamp = match ros.ts {
                Some(_) => stamp,
                None => ch
                    .index
                    .get("timestamp")
                    .and_then(|&i| plan.read(body, i))
                    .map(|v| v * 1e-6),
            };
            let t_s = stamp.unwrap_or(log_s);
            let value = |i| plan.read(body, i);
            let sink = self.sink();
            memo_dispatch(sink, ch, t_s, value);
            return stamp;
        }
        if !ch.wanted && ch.names_known {
            return stamp;
        }
        self.ros_general(ch, ros, log_s, payload, stamp)
    }

    /// [`Reader::ros_message`] off the fast path: the payload through the decoder (names
    /// learnt where needed), the message dispatched when its channel is wanted (out of line,
    /// so that the fast path stays small).
    #[inline(never)]
    fn ros_general(
        &mut self,
        ch: &mut ChannelState,
        ros: &RosDecoder<'_>,
        log_s: f64,
        payload: &[u8],
        stamp: Option<f64>,
    ) -> Option<f64> {
        let need_names = !ch.names_known || !ros.schema.fixed_names();
        if let Err(e) = self.decode_payload(ch, ros, payload, need_names) {
            ch.errors += 1;
            if ch.first_error.is_none() {
                ch.first_error = Some(e.to_string());
            }
            return stamp;
        }
        if need_names {
            self.learn_names(ch);
            ch.by_field.clear();
            if ros.schema.fixed_names() {
                let at = |n: &&str| ch.index.get(*n).copied();
                ch.by_field.extend(Px4Mapper::FIELDS.iter().map(at));
            }
            ch.direct = if self.general_only {
                None
            } else {
                Direct::new(ch, ros)
            };
        }
        let stamp = match ros.ts {
            Some(_) => stamp,
            None => ch
                .index
                .get("timestamp")
                .and_then(|&i| ch.values.get(i))
                .map(|v| v * 1e-6),
        };
        if ch.wanted {
            let t_s = stamp.unwrap_or(log_s);
            let value = |i| ch.values.get(i).copied();
            memo_dispatch(self.sink(), ch, t_s, value);
        }
        stamp
    }

    /// Decodes one ROS payload into the channel's values (and names when `need_names`): the
    /// flat plan where it applies, else the general decoder, with a second reading that caps
    /// alignment at 4 for writers that do so under an XCDR1 header (accepted only when it
    /// consumes the payload exactly; the channel then keeps that reading, with a warning).
    fn decode_payload(
        &mut self,
        ch: &mut ChannelState,
        ros: &RosDecoder<'_>,
        payload: &[u8],
        need_names: bool,
    ) -> Result<usize, crate::log::ros2msg::DecodeError> {
        let (schema, wire) = (ros.schema, ros.wire);
        if let Some(plan) = ros.plan {
            if !need_names && !ch.align4 && !self.general_only {
                ch.values.clear();
                if plan.decode(payload, &mut ch.values).is_some() {
                    return Ok(payload.len());
                }
            }
        }
        let cap = ch.align4.then_some(4);
        let names = need_names.then_some(&mut ch.names);
        let r = decode_into(schema, payload, wire, cap, &mut ch.values, names);
        if r.is_ok() || ch.align4 || wire != Wire::Cdr {
            return r;
        }
        let names = need_names.then_some(&mut ch.names);
        match decode_into(schema, payload, wire, Some(4), &mut ch.values, names) {
            Ok(used) if payload.len().saturating_sub(used) < 4 => {
                ch.align4 = true;
                ch.direct = None;
                self.warnings.push(Warning::Xcdr2Alignment {
                    topic: ch.topic.clone(),
                });
                Ok(used)
            }
            _ => r,
        }
    }

    /// After a decode that gave names: the name index rebuilt, and the stream's field list
    /// set from the channel's first decoded message.
    fn learn_names(&mut self, ch: &mut ChannelState) {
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

    /// A JSON message (wanted channels, and the first message of the others, for their field
    /// names); returns its `timestamp` in seconds, when it has one.
    #[inline(never)]
    fn json_message(&mut self, ch: &mut ChannelState, payload: &[u8], log_s: f64) -> Option<f64> {
        let first = !ch.names_known;
        if !(ch.wanted || first) {
            return None;
        }
        let fields = match json_fields(payload) {
            Ok(fields) => fields,
            Err(e) => {
                ch.errors += 1;
                if ch.first_error.is_none() {
                    ch.first_error = Some(format!("not JSON: {e}"));
                }
                return None;
            }
        };
        let map: HashMap<&str, f64> = fields.iter().map(|(n, v)| (n.as_str(), *v)).collect();
        let stamp = map.get("timestamp").map(|t| t * 1e-6);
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
            let t_s = stamp.unwrap_or(log_s);
            let field = |i: usize| Px4Mapper::FIELDS.get(i).and_then(|n| field(n));
            dispatch(self.sink(), ch.role, ch.px4, t_s, field);
        }
        stamp
    }

    /// A MAVLink message: every frame in the payload decoded and mapped (of the system asked
    /// for, when one is).
    #[inline(never)]
    fn mavlink_message(&mut self, ch: &mut ChannelState, payload: &[u8], log_s: f64) {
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
                        on_mavlink_message(&mut self.mav, self.opts.sysid, &header, &msg, log_s);
                    }
                }
                Err(mavlink::error::MessageReadError::Io(_)) => break,
                Err(mavlink::error::MessageReadError::Parse(_)) => ch.errors += 1,
            }
        }
    }
}

/// The parts of a [`Decoder::Ros`] one message needs, borrowed.
struct RosDecoder<'d> {
    schema: &'d Schema,
    wire: Wire,
    ts: Option<(usize, Primitive)>,
    plan: Option<&'d FlatPlan>,
}

/// [`dispatch`] through the channel's table of the mapper's fields where it has one, else its
/// memo of field names: `value(i)` gives the message's number `i` (read from the checked
/// payload body by the plan's cell index on the fast path, from the decoded values otherwise).
pub(super) fn memo_dispatch(
    sink: Sink<'_>,
    ch: &ChannelState,
    t_s: f64,
    value: impl Fn(usize) -> Option<f64>,
) {
    if !ch.by_field.is_empty() {
        let field = |i: usize| ch.by_field.get(i).copied().flatten().and_then(&value);
        return dispatch(sink, ch.role, ch.px4, t_s, field);
    }
    let cursor = std::cell::Cell::new(0usize);
    let field = |n: &str| {
        let k = cursor.get();
        cursor.set(k + 1);
        memo_lookup(&ch.memo, &ch.index, k, n).and_then(&value)
    };
    let field = |i: usize| Px4Mapper::FIELDS.get(i).and_then(|n| field(n));
    dispatch(sink, ch.role, ch.px4, t_s, field);
}

/// Where decoded messages go: the mapper, the autotune states, and (in the tail of a
/// two-thread read) the list of messages that feed no series.
pub(super) struct Sink<'r> {
    pub(super) mapper: &'r mut Px4Mapper,
    pub(super) autotune: &'r mut Vec<(f64, f64)>,
    pub(super) deferred: Option<&'r mut Vec<Deferred>>,
}

impl Reader {
    /// The reader's [`Sink`].
    pub(super) fn sink(&mut self) -> Sink<'_> {
        Sink {
            mapper: &mut self.mapper,
            autotune: &mut self.autotune,
            deferred: self.deferred.as_mut(),
        }
    }
}

/// Hands one decoded message to whoever uses its topic; `field.field(i)` gives its field
/// [`Px4Mapper::FIELDS`]`[i]`.
#[inline]
pub(super) fn dispatch(
    sink: Sink<'_>,
    role: Role,
    topic: Option<Px4Topic>,
    t_s: f64,
    field: impl Fields,
) {
    if role == Role::Autotune {
        if let Some(s) = field.field(Px4Mapper::STATE) {
            sink.autotune.push((t_s, s));
        }
    }
    let Some(t) = topic else {
        return;
    };
    match sink.deferred {
        Some(list) if !t.is_series() => {
            let answers = std::cell::RefCell::new(Vec::new());
            let asked = |i: usize| {
                let v = field.field(i);
                if let Ok(mut a) = answers.try_borrow_mut() {
                    a.push((i, v));
                }
                v
            };
            sink.mapper.push_fields(t, t_s, asked);
            list.push(Deferred {
                topic: t,
                t_s,
                answers: answers.into_inner(),
            });
        }
        _ => sink.mapper.push_fields(t, t_s, field),
    }
}

/// Equality of two names, inline and word-wise for the short names the mapper asks (a library
/// `memcmp` call or a byte loop costs more than the compare): two overlapping loads cover
/// every byte of a 4-16 byte name.
#[inline]
pub(super) fn same_name(a: &str, b: &str) -> bool {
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
pub(super) fn memo_lookup(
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
pub(super) fn memo_miss(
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

/// One more message of a stream, at `t_s`: its count, first and last times.
#[inline]
fn note_time(s: &mut StreamInfo, t_s: f64) {
    s.count += 1;
    if s.first_s.is_none_or(|f| t_s < f) {
        s.first_s = Some(t_s);
    }
    if s.last_s.is_none_or(|l| t_s > l) {
        s.last_s = Some(t_s);
    }
}

/// Reads a root `timestamp` (µs) at a known offset without decoding the rest.
pub(super) fn read_timestamp(payload: &[u8], wire: Wire, off: usize, p: Primitive) -> Option<f64> {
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

pub(super) fn opcode_name(op: u8) -> &'static str {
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

impl Reader {
    pub(super) fn finish(mut self) -> LogData {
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

        // the real source of each channel after the mapper's fallbacks (as the ULog path)
        let mut sources = self.mapper.sources();
        let (mut raw, notes) = self.mapper.finish();
        self.warnings.extend(details(FORMAT, notes));
        // `vrft_excitation` is mapped by the PX4 mapper (Px4Mapper::push_topic).
        let mut markers = autotune_markers(&self.autotune, self.autotune_states);
        let yaw_markers = autotune_yaw_markers(&self.autotune, self.autotune_yaw_state);
        let mut mav_autopilot = None;
        let mut mav_params = BTreeMap::new();
        if let Some(mav) = self.mav.take() {
            if !self.px4_topics {
                match mav.finish(self.opts.sysid) {
                    Ok(v) => {
                        sources = v
                            .sources
                            .map(|s| s.map(|s| format!("{}.{}", s.message, s.field)));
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
            sources,
            autopilot,
            streams: self.streams,
            raw,
            markers,
            yaw_markers,
            params: mav_params,
            warnings: self.warnings,
        }
    }
}

/// Spans where PX4's autotune was exciting yaw (state `yaw`), each with axis None.
pub(super) fn autotune_yaw_markers(states: &[(f64, f64)], yaw: f64) -> Vec<Marker> {
    let mut out: Vec<Marker> = Vec::new();
    let mut open: Option<(f64, f64)> = None;
    for &(t, s) in states {
        match (open, s == yaw) {
            (Some((t0, _)), true) => open = Some((t0, t)),
            (None, true) => open = Some((t, t)),
            (Some((t0, t1)), false) => {
                out.push(Marker {
                    axis: None,
                    start_s: t0,
                    end_s: t.max(t1),
                    source: format!("{AUTOTUNE_TOPIC} state yaw"),
                });
                open = None;
            }
            (None, false) => {}
        }
    }
    if let Some((t0, t1)) = open {
        out.push(Marker {
            axis: None,
            start_s: t0,
            end_s: t1,
            source: format!("{AUTOTUNE_TOPIC} state yaw"),
        });
    }
    out
}

/// Spans where PX4's autotune was exciting roll or pitch.
pub(super) fn autotune_markers(states: &[(f64, f64)], (roll, pitch): (f64, f64)) -> Vec<Marker> {
    let mut out = Vec::new();
    let mut open: Option<(Axis, f64, f64)> = None;
    for &(t, s) in states {
        let axis = crate::log::px4::roll_or_pitch(s, (roll, pitch));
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

/// Opcode and length of a record header (`opcode u8, length u64`); a short header reads as zeros
/// past its end (callers pass 9 bytes).
pub(super) fn record_header(head: &[u8]) -> (u8, u64) {
    (head.first().copied().unwrap_or(0), le_u64(head.get(1..9)))
}

/// A little-endian u64 from exactly 8 bytes; 0 when they are not there.
fn le_u64(b: Option<&[u8]>) -> u64 {
    b.and_then(|b| <[u8; 8]>::try_from(b).ok())
        .map_or(0, u64::from_le_bytes)
}
