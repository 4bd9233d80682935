//! The ULog reader: one forward pass over the file, memory-mapped (its pages handed back behind
//! the read position) or through a fixed-size buffer (any reader), so memory is the signals
//! kept whatever the file size, the series sized once from a first walk over the message
//! headers; it decodes only the topics the PX4 mapping wants and counts the rest. Handles the
//! definitions section (formats, info, parameters, default parameters, flag bits),
//! subscriptions added and removed at any point, multi-instance topics, dropouts, logged
//! strings, appended data (`DATA_APPENDED` and its offsets), corrupt regions (resynchronised on
//! the next sync marker or the next plausible message) and a file cut mid-message (what came
//! before is kept, with a warning).

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::io::{self, Read, Seek, SeekFrom};
use std::path::Path;
use std::rc::Rc;

use super::format::{self, Format, Layout};
use crate::log::mapped::Mapped;
use crate::log::number::Number;
use crate::log::px4::{self, Fields, LentPart, Px4InstanceMapper, Px4Mapper, Px4Topic};
use crate::log::{Autopilot, LogData, LogError, ReadOptions, StreamInfo};
use crate::signals::{Channel, RawSignals};
use crate::warning::{details, Warning};

/// The format name warnings carry.
const FORMAT: &str = "ULog";

/// The 16-byte file header starts with these 7 bytes, then the version, then a u64 timestamp.
pub const MAGIC: &[u8; 7] = b"ULog\x01\x12\x35";
/// Payload of a sync (`S`) message.
pub const SYNC_MAGIC: [u8; 8] = [0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12];

/// Buffer size. A message is at most 3 + 65535 bytes, and a plausibility check looks at the
/// header of the message after it, so any size above 2 × 65541 works.
const BUF: usize = 1 << 20;
/// Flattened fields allowed over all message layouts (real logs: ~10⁴).
const LEAF_BUDGET: usize = 1 << 21;
/// Formats and subscriptions kept at most (real logs: a few hundred of each).
const MAX_DEFS: usize = 1 << 16;
/// Data messages handled in one run of [`State::data_run`] at most (the progress is told
/// between runs).
const RUN: usize = 4096;
/// Individual warnings kept per kind before they are only counted.
const KEEP: usize = 5;

const NONE: u32 = u32::MAX;

/// The least payload each known message type has.
fn min_payload(ty: u8) -> Option<usize> {
    Some(match ty {
        b'B' => 40,
        b'F' => 2,
        b'I' => 2,
        b'M' => 3,
        b'P' => 3,
        b'Q' => 4,
        b'A' => 4,
        b'R' => 2,
        b'D' => 2,
        b'L' => 9,
        b'C' => 11,
        b'S' => 8,
        b'O' => 2,
        _ => return None,
    })
}

/// The input: a reader behind a buffer, with the file offset of the first unread byte.
struct Input<R> {
    r: R,
    buf: Vec<u8>,
    start: usize,
    end: usize,
    /// File offset of `buf[start]`.
    pos: u64,
    eof: bool,
}

/// Where the reader's bytes come from: a buffered reader ([`Input`]) or the whole file in
/// memory ([`Whole`], a memory map or a slice), which needs no copy.
trait Source {
    /// Makes at least `need` bytes available; false when the file ends first (what there is
    /// stays available).
    fn fill(&mut self, need: usize) -> io::Result<bool>;
    /// The bytes available from the read position on.
    fn avail(&self) -> &[u8];
    /// Moves the read position `n` bytes on (at most to the end of what is available).
    fn consume(&mut self, n: usize);
    /// Moves the read position to file offset `off`.
    fn seek(&mut self, off: u64) -> io::Result<()>;
    /// File offset of the read position.
    fn pos(&self) -> u64;
}

/// A file held whole in memory; the pages of a memory map well behind the read position are
/// handed back as it moves on (nothing reads behind it), so the map does not stay resident.
struct Whole<'a> {
    bytes: &'a [u8],
    pos: usize,
    map: Option<&'a Mapped>,
    released: usize,
}

/// Pages are handed back in steps of this many bytes, this far behind the read position.
const RELEASE_STEP: usize = 4 << 20;

impl Source for Whole<'_> {
    fn fill(&mut self, need: usize) -> io::Result<bool> {
        Ok(self.bytes.len() - self.pos >= need)
    }

    fn avail(&self) -> &[u8] {
        self.bytes.get(self.pos..).unwrap_or(&[])
    }

    fn consume(&mut self, n: usize) {
        self.pos += n.min(self.bytes.len() - self.pos);
        if let Some(map) = self.map {
            if self.pos.saturating_sub(self.released) >= 2 * RELEASE_STEP {
                let upto = (self.pos - RELEASE_STEP) & !((1 << 20) - 1);
                map.release(self.released, upto - self.released);
                self.released = upto;
            }
        }
    }

    fn seek(&mut self, off: u64) -> io::Result<()> {
        self.pos = usize::try_from(off).map_or(self.bytes.len(), |o| o.min(self.bytes.len()));
        Ok(())
    }

    fn pos(&self) -> u64 {
        self.pos as u64
    }
}

impl<R: Read + Seek> Source for Input<R> {
    fn fill(&mut self, need: usize) -> io::Result<bool> {
        if self.end - self.start >= need {
            return Ok(true);
        }
        if self.start + need > self.buf.len() {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        while self.end - self.start < need && !self.eof {
            let Some(dst) = self.buf.get_mut(self.end..) else {
                break;
            };
            match self.r.read(dst) {
                Ok(0) => self.eof = true,
                Ok(n) => self.end += n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        Ok(self.end - self.start >= need)
    }

    fn avail(&self) -> &[u8] {
        self.buf.get(self.start..self.end).unwrap_or(&[])
    }

    fn consume(&mut self, n: usize) {
        let n = n.min(self.end - self.start);
        self.start += n;
        self.pos += n as u64;
    }

    fn seek(&mut self, off: u64) -> io::Result<()> {
        self.r.seek(SeekFrom::Start(off))?;
        self.start = 0;
        self.end = 0;
        self.pos = off;
        self.eof = false;
        Ok(())
    }

    fn pos(&self) -> u64 {
        self.pos
    }
}

/// One subscription (`A` message).
struct Sub {
    stream: usize,
    layout: Rc<Layout>,
    topic: Rc<str>,
    multi_id: u8,
    /// The PX4 mapping's handle, for the topics it reads.
    px4: Option<Px4Topic>,
    /// The layout's least size, and where its timestamp is (copies of `layout`'s, kept at hand).
    min_size: usize,
    stamp: Option<Stamp>,
    /// The index of the mapping's instance ([`Px4InstanceMapper::instance`]).
    instance: usize,
    /// The topic feeds series ([`Px4Topic::is_series`]).
    series: bool,
    /// Where each field of [`Px4Mapper::FIELDS`] is in the message (type, offset), resolved
    /// once per subscription: a data message is then a few typed loads, no name looked up.
    plan: Plan,
}

/// Where each field of [`Px4Mapper::FIELDS`] is in a layout (None: not in it).
type Plan = [Option<Slot>; Px4Mapper::FIELDS.len()];

/// One field's offset and type: `float` (nearly every field the mapping reads) read in place,
/// any other type through [`Number::read_f64`].
#[derive(Clone, Copy)]
enum Slot {
    F32(usize),
    Other(Number, usize),
}

/// One data message read through its subscription's [`Plan`].
struct Planned<'a> {
    plan: &'a Plan,
    /// The message after its msg_id.
    d: &'a [u8],
}

impl Fields for Planned<'_> {
    #[inline(always)]
    fn field(&self, i: usize) -> Option<f64> {
        match (*self.plan.get(i)?)? {
            Slot::F32(off) => {
                let b = self.d.get(off..off.checked_add(4)?)?;
                Some(f32::from_le_bytes(b.try_into().ok()?) as f64)
            }
            Slot::Other(ty, off) => ty.read_f64(self.d, off),
        }
    }
}

/// Where a message's timestamp is: a `uint64_t` (PX4's) read in place, another type through
/// [`Number::read_u64`].
#[derive(Clone, Copy)]
enum Stamp {
    U64(usize),
    Other(Number, usize),
}

impl Stamp {
    fn of(layout: &Layout) -> Option<Stamp> {
        let (off, ty) = layout.timestamp?;
        Some(match ty == Number::U64 {
            true => Stamp::U64(off),
            false => Stamp::Other(ty, off),
        })
    }
}

/// The [`Plan`] of a layout: each field at its first leaf of that name.
fn plan_of(layout: &Layout) -> Plan {
    std::array::from_fn(|i| {
        let name = Px4Mapper::FIELDS[i];
        let l = layout.leaves.iter().find(|l| l.name == name)?;
        Some(match l.ty == Number::F32 {
            true => Slot::F32(l.offset),
            false => Slot::Other(l.ty, l.offset),
        })
    })
}

/// What is counted per topic and instance.
struct StreamAcc {
    topic: String,
    multi_id: u8,
    count: u64,
    first_us: Option<u64>,
    last_us: Option<u64>,
    fields: Vec<String>,
}

/// Counts of things that went wrong, with the first few described (as text, or as typed
/// warnings).
struct Problems<T = String> {
    count: u64,
    first: Vec<T>,
}

impl<T> Default for Problems<T> {
    fn default() -> Self {
        Problems {
            count: 0,
            first: Vec::new(),
        }
    }
}

impl<T> Problems<T> {
    fn add(&mut self, what: impl FnOnce() -> T) {
        self.count += 1;
        if self.first.len() < KEEP {
            self.first.push(what());
        }
    }

    fn more(&self, kind: &'static str, out: &mut Vec<Warning>) {
        if self.count > self.first.len() as u64 {
            out.push(Warning::MoreNotListed {
                count: self.count - self.first.len() as u64,
                kind,
            });
        }
    }
}

impl Problems<String> {
    fn report(&self, kind: &'static str, out: &mut Vec<Warning>) {
        out.extend(details(FORMAT, self.first.iter().cloned()));
        self.more(kind, out);
    }
}

impl Problems<Warning> {
    fn report_typed(&self, kind: &'static str, out: &mut Vec<Warning>) {
        out.extend(self.first.iter().cloned());
        self.more(kind, out);
    }
}

enum Handled {
    Ok,
    /// The bytes at this offset are not a message: resynchronise.
    Corrupt,
}

/// The reader's state over one pass.
struct State<'p> {
    path: &'p Path,
    formats: HashMap<String, Format>,
    layouts: HashMap<String, Rc<Layout>>,
    leaves_used: usize,
    subs: Vec<u32>,
    subs_v: Vec<Sub>,
    streams: Vec<StreamAcc>,
    stream_index: HashMap<(String, u8), usize>,
    mapper: Px4InstanceMapper,
    params: BTreeMap<String, f64>,
    defaults: BTreeMap<String, f64>,
    changed: Problems<Warning>,
    current: BTreeMap<String, f64>,
    in_data: bool,
    last_us: u64,
    appended: Vec<u64>,
    dropouts: (u64, u64, u64, u64),
    logged: Problems<Warning>,
    bad_defs: Problems,
    unknown_ids: BTreeSet<u16>,
    unknown_id_msgs: u64,
    short_msgs: Problems,
    zero_ts: u64,
    corrupt: Problems,
    notes: Vec<String>,
    /// Data messages per message id in the whole file (None: not known), to size the series.
    counts: Option<&'p [u32]>,
    /// The (topic, instance) pairs whose series were sized already.
    reserved: BTreeSet<(usize, u8)>,
    /// Whether the series topics' messages are mapped now (see [`Part`]).
    map_series: bool,
    /// Whether the other mapped topics' messages (state tracks, markers) are mapped.
    map_tracks: bool,
    /// Where a tail pass began to map the series topics (the first message boundary at or
    /// after its split target).
    split_at: Option<u64>,
    /// A tail pass of a split read: where it takes, at the split, its parts of the series'
    /// columns from the head's pass ([`Handoff`]).
    handoff: Option<std::sync::mpsc::Receiver<Handoff>>,
    /// A head pass: the parts of the series' columns it writes, by instance and topic, taken
    /// when the topic's first subscription is met.
    parts: Vec<(u8, Px4Topic, LentPart)>,
}

/// What the head pass of a split read hands the tail's: where the head ends (the first
/// message boundary at or after the target), and the tail's parts of each series topic's
/// final columns, sized for the messages after it (the head writes the front of each).
struct Handoff {
    at: u64,
    parts: Vec<(u8, Px4Topic, LentPart)>,
}

/// How a pass of a split read is tied to the other one.
enum Link {
    /// Not split, or no parts to write.
    None,
    /// A tail pass: takes its parts from the head at the split.
    Tail(std::sync::mpsc::Receiver<Handoff>),
    /// A head pass: the parts it writes.
    Head(Vec<(u8, Px4Topic, LentPart)>),
}

/// Which messages one pass maps. A read split over two threads at a message boundary runs a
/// head pass over the bytes before the split, mapping only the series topics, and a tail pass
/// over the whole file that does everything else (every count, warning, parameter and state
/// track, as one pass does) and maps the series topics from the split on; the head's series
/// are then put in front of the tail's ([`Px4InstanceMapper::prepend_series`]).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Part {
    /// One pass over everything.
    Whole,
    /// The series topics' messages only (of bytes that end at the split).
    Head,
    /// Everything but the series topics' messages that start before this file offset.
    Tail(u64),
}

fn u16_at(b: &[u8], off: usize) -> Option<u16> {
    Some(u16::from_le_bytes(b.get(off..off + 2)?.try_into().ok()?))
}

fn u64_at(b: &[u8], off: usize) -> Option<u64> {
    Some(u64::from_le_bytes(b.get(off..off + 8)?.try_into().ok()?))
}

fn text(b: &[u8]) -> String {
    let b = match b.iter().position(|&c| c == 0) {
        Some(n) => b.get(..n).unwrap_or(b),
        None => b,
    };
    String::from_utf8_lossy(b).into_owned()
}

fn short(s: &str) -> String {
    let mut out: String = s.chars().take(160).collect();
    if out.len() < s.len() {
        out.push('…');
    }
    out
}

/// A value as f32 shown shortest, so that a parameter 0.15 reads back 0.15, not 0.15000000596.
fn f32_value(v: f32) -> f64 {
    format!("{v}").parse::<f64>().unwrap_or(v as f64)
}

/// Key-value body of `I`, `P`, `Q` messages: u8 key length, `type name`, value bytes.
fn key_value(p: &[u8]) -> Option<(String, String, &[u8])> {
    let klen = *p.first()? as usize;
    let key = text(p.get(1..1 + klen)?);
    let value = p.get(1 + klen..)?;
    let (ty, name) = key.split_once(' ')?;
    Some((ty.to_string(), name.to_string(), value))
}

fn param_value(ty: &str, v: &[u8]) -> Option<f64> {
    match ty {
        "float" => Some(f32_value(f32::from_le_bytes(v.get(..4)?.try_into().ok()?))),
        "int32_t" => Some(i32::from_le_bytes(v.get(..4)?.try_into().ok()?) as f64),
        "double" => Some(f64::from_le_bytes(v.get(..8)?.try_into().ok()?)),
        _ => None,
    }
}

fn level_name(level: u8) -> Option<&'static str> {
    let l = if level >= b'0' { level - b'0' } else { level };
    Some(match l {
        0 => "EMERGENCY",
        1 => "ALERT",
        2 => "CRITICAL",
        3 => "ERROR",
        4 => "WARNING",
        _ => return None,
    })
}

impl<'p> State<'p> {
    fn new(path: &'p Path, opts: &ReadOptions, part: Part) -> State<'p> {
        State {
            map_series: !matches!(part, Part::Tail(_)),
            map_tracks: part != Part::Head,
            split_at: None,
            path,
            formats: HashMap::new(),
            layouts: HashMap::new(),
            leaves_used: 0,
            subs: vec![NONE; 1 << 16],
            subs_v: Vec::new(),
            streams: Vec::new(),
            stream_index: HashMap::new(),
            mapper: Px4InstanceMapper::new(opts.instance),
            params: BTreeMap::new(),
            defaults: BTreeMap::new(),
            changed: Problems::default(),
            current: BTreeMap::new(),
            in_data: false,
            last_us: 0,
            appended: Vec::new(),
            dropouts: (0, 0, 0, 0),
            logged: Problems::default(),
            bad_defs: Problems::default(),
            unknown_ids: BTreeSet::new(),
            unknown_id_msgs: 0,
            short_msgs: Problems::default(),
            zero_ts: 0,
            corrupt: Problems::default(),
            notes: Vec::new(),
            counts: None,
            reserved: BTreeSet::new(),
            handoff: None,
            parts: Vec::new(),
        }
    }

    fn sub(&self, msg_id: u16) -> Option<&Sub> {
        match self.subs.get(msg_id as usize) {
            Some(&i) if i != NONE => self.subs_v.get(i as usize),
            _ => None,
        }
    }

    /// True when a message header at the start of `a` looks like a real message and, where
    /// the bytes are there, so does the next one.
    fn plausible(&self, a: &[u8], at_eof: bool) -> bool {
        let header_ok = |a: &[u8]| -> Option<(usize, u8)> {
            let size = u16_at(a, 0)? as usize;
            let ty = *a.get(2)?;
            (size >= min_payload(ty)?).then_some((size, ty))
        };
        let Some((size, ty)) = header_ok(a) else {
            return false;
        };
        let payload = a.get(3..3 + size);
        match ty {
            b'S' => return payload == Some(&SYNC_MAGIC[..]),
            b'D' => {
                let ok = u16_at(a, 3)
                    .and_then(|id| self.sub(id))
                    .is_some_and(|s| size - 2 >= s.layout.min_size && size - 2 <= s.layout.size);
                if !ok {
                    return false;
                }
            }
            _ => {}
        }
        match a.get(3 + size..) {
            Some(next) if next.len() >= 3 => header_ok(next).is_some(),
            Some(next) => at_eof && next.is_empty(),
            None => false,
        }
    }

    fn handle(&mut self, ty: u8, p: &[u8], off: u64) -> Result<Handled, LogError> {
        let Some(min) = min_payload(ty) else {
            // pyulog's test: a zero type or size, or a size no message has, is corruption;
            // anything else is a message type newer than this reader, skipped
            return Ok(if ty == 0 || p.is_empty() || p.len() > 10_000 {
                Handled::Corrupt
            } else {
                Handled::Ok
            });
        };
        if p.len() < min {
            return Ok(Handled::Corrupt);
        }
        match ty {
            b'D' => self.data(p),
            b'A' => self.add_logged(p, off),
            b'R' => {
                if let Some(id) = u16_at(p, 0) {
                    if let Some(slot) = self.subs.get_mut(id as usize) {
                        *slot = NONE;
                    }
                }
            }
            b'F' => match format::parse_format(&text(p)) {
                Ok(f) if self.formats.len() < MAX_DEFS || self.formats.contains_key(&f.name) => {
                    self.formats.insert(f.name.clone(), f);
                }
                Ok(_) => self.bad_defs.add(|| {
                    format!("format message at byte {off} ignored: more than {MAX_DEFS} formats")
                }),
                Err(e) => self
                    .bad_defs
                    .add(|| format!("format message at byte {off} ignored: {e}")),
            },
            b'I' => {
                if let Some((t, k, v)) = key_value(p) {
                    if t == "uint32_t" && k == "ver_sw_release" {
                        if let Some(r) = v.get(..4).and_then(|b| b.try_into().ok()) {
                            self.mapper.set_firmware_release(u32::from_le_bytes(r));
                        }
                    }
                }
            }
            b'P' => self.param(p, off),
            b'Q' => {
                // bit 0: system default, bit 1: current-configuration (airframe) default
                let flags = p.first().copied().unwrap_or(0);
                let kv = p.get(1..).and_then(key_value);
                if let Some((t, k, v)) = kv {
                    if let Some(v) = param_value(&t, v) {
                        if flags & 1 != 0 || !self.defaults.contains_key(&k) {
                            self.defaults.insert(k, v);
                        }
                    }
                }
            }
            b'B' => self.flag_bits(p, off)?,
            b'L' | b'C' => {
                self.in_data = true;
                let (level, ts_off) = (
                    p.first().copied().unwrap_or(0),
                    if ty == b'L' { 1 } else { 3 },
                );
                if let Some(name) = level_name(level) {
                    let t = u64_at(p, ts_off).unwrap_or(0);
                    let msg = text(p.get(ts_off + 8..).unwrap_or(&[]));
                    self.logged.add(|| Warning::LoggedMessage {
                        level: name,
                        at_s: t as f64 / 1e6,
                        text: short(msg.trim()),
                    });
                }
            }
            b'O' => {
                let ms = u16_at(p, 0).unwrap_or(0) as u64;
                let d = &mut self.dropouts;
                d.0 += 1;
                d.1 += ms;
                if ms > d.2 {
                    d.2 = ms;
                    d.3 = self.last_us;
                }
            }
            _ => {} // S, M
        }
        Ok(Handled::Ok)
    }

    /// Handles the data messages at the start of `a` that are there whole (at most [`RUN`]),
    /// as [`State::handle`] would one by one; returns the bytes they take. Stops at the first
    /// other message, a data message too short to hold its id, or one cut by the end of `a`:
    /// those go through [`read_message`].
    fn data_run(&mut self, a: &[u8]) -> usize {
        let mut at = 0usize;
        for _ in 0..RUN {
            let Some(&[s0, s1, ty]) = a.get(at..at + 3) else {
                break;
            };
            let end = at + 3 + u16::from_le_bytes([s0, s1]) as usize;
            let Some(p) = a.get(at + 3..end).filter(|p| ty == b'D' && p.len() >= 2) else {
                break;
            };
            self.data(p);
            at = end;
        }
        at
    }

    #[inline]
    fn data(&mut self, p: &[u8]) {
        let Some(id) = u16_at(p, 0) else {
            return;
        };
        let idx = self.subs.get(id as usize).copied().unwrap_or(NONE);
        let Some(sub) = self.subs_v.get(idx as usize) else {
            self.unknown_id_msgs += 1;
            if self.unknown_ids.len() < 64 {
                self.unknown_ids.insert(id);
            }
            return;
        };
        let d = p.get(2..).unwrap_or(&[]);
        if d.len() < sub.min_size {
            let (topic, need, got) = (&sub.topic, sub.min_size, d.len());
            self.short_msgs.add(|| {
                format!("a `{topic}` message of {got} bytes (its format needs {need}) was skipped")
            });
            return;
        }
        let ts = match sub.stamp {
            Some(Stamp::U64(o)) => d
                .get(o..o.saturating_add(8))
                .and_then(|b| Some(u64::from_le_bytes(b.try_into().ok()?))),
            Some(Stamp::Other(t, o)) => t.read_u64(d, o),
            None => None,
        };
        if let Some(acc) = self.streams.get_mut(sub.stream) {
            acc.count += 1;
            if let Some(t) = ts {
                acc.first_us = Some(acc.first_us.map_or(t, |f| f.min(t)));
                acc.last_us = Some(acc.last_us.map_or(t, |l| l.max(t)));
                if t > self.last_us {
                    self.last_us = t;
                }
            }
        }
        if let Some(px4) = sub.px4 {
            match ts {
                Some(t) if t > 0 => {
                    if match sub.series {
                        true => self.map_series,
                        false => self.map_tracks,
                    } {
                        let msg = Planned { plan: &sub.plan, d };
                        self.mapper
                            .push_fields(sub.instance, px4, t as f64 / 1e6, msg);
                    }
                }
                _ => self.zero_ts += 1,
            }
        }
    }

    fn add_logged(&mut self, p: &[u8], off: u64) {
        self.in_data = true;
        let (Some(&multi_id), Some(msg_id)) = (p.first(), u16_at(p, 1)) else {
            return;
        };
        let topic = text(p.get(3..).unwrap_or(&[]));
        // the same subscription again: nothing new
        if let Some(s) = self.sub(msg_id) {
            if s.multi_id == multi_id && *s.topic == *topic {
                return;
            }
        }
        if self.subs_v.len() >= MAX_DEFS {
            self.bad_defs.add(|| {
                format!("subscription at byte {off} ignored: more than {MAX_DEFS} subscriptions")
            });
            return;
        }
        let layout = match self.layouts.get(&topic) {
            Some(l) => Rc::clone(l),
            None => match format::layout(&topic, &self.formats) {
                Ok(l) if self.leaves_used + l.leaves.len() <= LEAF_BUDGET => {
                    self.leaves_used += l.leaves.len();
                    let l = Rc::new(l);
                    self.layouts.insert(topic.clone(), Rc::clone(&l));
                    l
                }
                Ok(_) => {
                    self.bad_defs.add(|| {
                        format!("subscription to `{}` at byte {off} ignored: the formats of this file have more than {LEAF_BUDGET} fields in all", short(&topic))
                    });
                    return;
                }
                Err(e) => {
                    self.bad_defs.add(|| {
                        format!(
                            "subscription to `{}` at byte {off} ignored: {e}",
                            short(&topic)
                        )
                    });
                    return;
                }
            },
        };
        let key = (topic.clone(), multi_id);
        let stream = match self.stream_index.get(&key) {
            Some(&i) => i,
            None => {
                let fields = layout
                    .leaves
                    .iter()
                    .filter(|l| !l.padding)
                    .map(|l| l.name.clone())
                    .collect();
                self.streams.push(StreamAcc {
                    topic: topic.clone(),
                    multi_id,
                    count: 0,
                    first_us: None,
                    last_us: None,
                    fields,
                });
                self.stream_index.insert(key, self.streams.len() - 1);
                self.streams.len() - 1
            }
        };
        let px4 = Px4Mapper::topic(&topic);
        let plan = match px4 {
            Some(_) => plan_of(&layout),
            None => [None; Px4Mapper::FIELDS.len()],
        };
        if let Some(t) = px4 {
            self.size_series(t, multi_id, msg_id, stream);
        }
        let instance = match px4 {
            Some(_) => self.mapper.instance(multi_id),
            None => 0,
        };
        self.subs_v.push(Sub {
            stream,
            min_size: layout.min_size,
            stamp: Stamp::of(&layout),
            layout,
            topic: Rc::from(topic.as_str()),
            multi_id,
            px4,
            instance,
            series: px4.is_some_and(Px4Topic::is_series),
            plan,
        });
        if let Some(slot) = self.subs.get_mut(msg_id as usize) {
            *slot = (self.subs_v.len() - 1) as u32;
        }
    }

    /// Sizes the series of a topic's first subscription for the data messages its id has in
    /// the file: each series then grows once, not by doubling. The counts are of messages in
    /// the file, so the room is bounded by the file's size.
    fn size_series(&mut self, topic: Px4Topic, multi_id: u8, msg_id: u16, stream: usize) {
        if let Some(i) = self
            .parts
            .iter()
            .position(|p| (p.0, p.1) == (multi_id, topic))
        {
            let (_, _, part) = self.parts.swap_remove(i);
            self.mapper.take_part(topic, multi_id, part);
            return;
        }
        let Some(&n) = self.counts.and_then(|c| c.get(msg_id as usize)) else {
            return;
        };
        if n > 0 && topic.is_series() && self.reserved.insert((stream, multi_id)) {
            self.mapper.reserve(topic, multi_id, n as usize);
        }
    }

    /// At a tail's split (byte `at` of `len`): the tail's parts of the series' columns from the
    /// head ([`Handoff`], when it split at the same place), and for every other series topic
    /// room for the rest of its messages, guessed from its count before the split as
    /// [`rest_of`] guesses.
    fn take_rest(&mut self, at: u64, len: u64) {
        let parts = match self.handoff.take().map(|rx| rx.recv()) {
            Some(Ok(h)) if h.at == at => h.parts,
            _ => Vec::new(),
        };
        let mut lent = Vec::new();
        for (multi_id, t, part) in parts {
            if self.mapper.take_part(t, multi_id, part) {
                lent.push((multi_id, t));
            }
        }
        let done = at.saturating_sub(16).max(1);
        for acc in &self.streams {
            if let Some(t) = Px4Mapper::topic(&acc.topic).filter(|t| t.is_series()) {
                if !lent.contains(&(acc.multi_id, t)) {
                    let n = rest_of(acc.count, done, len.saturating_sub(at));
                    self.mapper.reserve(t, acc.multi_id, n);
                }
            }
        }
    }

    fn param(&mut self, p: &[u8], off: u64) {
        let Some((t, k, v)) = key_value(p) else {
            self.bad_defs
                .add(|| format!("parameter message at byte {off} is malformed"));
            return;
        };
        let Some(v) = param_value(&t, v) else {
            return;
        };
        if !self.in_data {
            self.params.insert(k, v);
            return;
        }
        let old = self.current.get(&k).or(self.params.get(&k)).copied();
        match old {
            Some(old) if old == v => {}
            old => {
                let at = self.last_us as f64 / 1e6;
                let was = old.map_or("unset".to_string(), |o| o.to_string());
                self.changed.add(|| Warning::ParamChanged {
                    format: FORMAT,
                    name: k.clone(),
                    at_s: Some(at),
                    from: was,
                    to: v.to_string(),
                });
                self.params.entry(k.clone()).or_insert(v);
                self.current.insert(k, v);
            }
        }
    }

    fn flag_bits(&mut self, p: &[u8], off: u64) -> Result<(), LogError> {
        if off != 16 {
            self.notes.push(format!(
                "flag-bits message at byte {off}, not first in the file"
            ));
        }
        let incompat = p.get(8..16).unwrap_or(&[]);
        let known = incompat.first().is_some_and(|&b| b & !1 == 0)
            && incompat.iter().skip(1).all(|&b| b == 0);
        if !known {
            return Err(LogError::Unsupported {
                path: self.path.to_path_buf(),
                message: format!(
                    "the ULog flag bits at byte {off} set incompatible flags {incompat:02x?} this reader does not know; the log needs a newer reader (or is corrupt)"
                ),
            });
        }
        if incompat.first().is_some_and(|&b| b & 1 != 0) {
            self.appended = (0..3)
                .filter_map(|i| u64_at(p, 16 + 8 * i))
                .filter(|&o| o != 0)
                .collect();
            self.notes.push(format!(
                "the log has appended data (at byte{} {})",
                if self.appended.len() == 1 { "" } else { "s" },
                self.appended
                    .iter()
                    .map(|o| o.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        Ok(())
    }
}

/// Reads a ULog from any seekable reader; `path` is used in messages only.
///
/// # Errors
/// As [`super::read`].
pub fn read_from<R: Read + Seek>(
    r: R,
    path: &Path,
    opts: &ReadOptions,
) -> Result<LogData, LogError> {
    let io_err = |source: io::Error| LogError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut inp = Input {
        r,
        buf: vec![0; BUF],
        start: 0,
        end: 0,
        pos: 0,
        eof: false,
    };
    let file_len = inp.r.seek(SeekFrom::End(0)).map_err(io_err)?;
    inp.seek(0).map_err(io_err)?;
    read_source(&mut inp, file_len, path, opts, None)
}

/// Reads a ULog held whole in memory (a slice, or the memory map `map` whose pages are handed
/// back behind the read position); `path` is used in messages only. A file of at least
/// [`SPLIT_MIN`] bytes is read on two threads where there are two ([`read_split`]).
///
/// # Errors
/// As [`super::read`].
pub(crate) fn read_whole(
    bytes: &[u8],
    map: Option<&Mapped>,
    path: &Path,
    opts: &ReadOptions,
) -> Result<LogData, LogError> {
    // appended data (the flag bits, first message) is read in one pass: its sections may go
    // back in time
    let appended = bytes.get(18) == Some(&b'B') && bytes.get(27).is_some_and(|b| b & 1 != 0);
    if bytes.len() >= SPLIT_MIN && !appended && crate::parallel::threads() >= 2 {
        let target = 16 + (bytes.len() - 16) / SPLIT_DEN * SPLIT_NUM;
        if let Some(data) = read_split(bytes, map, path, opts, target)? {
            return Ok(data);
        }
    }
    let mut counts = vec![0u32; 1 << 16];
    count_span(bytes, 16, usize::MAX, &mut counts, None);
    let mut inp = Whole {
        bytes,
        pos: 0,
        map,
        released: 0,
    };
    let len = bytes.len() as u64;
    read_source(&mut inp, len, path, opts, Some(&counts))
}

/// Files below this size are read on one thread (a second one would not pay for itself).
const SPLIT_MIN: usize = 4 << 20;
/// Where a two-thread read is split, as a fraction of the file (the tail thread does the light
/// part of the head's messages too, the head walks its part's headers first).
const SPLIT_NUM: usize = 1;
const SPLIT_DEN: usize = 2;

/// Reads `bytes` split at the first message boundary at or after `target`: the head pass on a
/// second thread, the tail pass on this one (see [`Part`]). The head first walks its part's
/// headers, which counts its messages per id and finds its subscriptions, and makes each
/// series topic's final columns, room for its messages before the split (counted) and after
/// (guessed, [`rest_of`]); it writes the front of each and hands the tail the rest, which the
/// tail takes at the split ([`Handoff`]): each pass writes its series in place, and the join
/// moves nothing where the parts were filled as counted. `Ok(None)` when the two passes do
/// not fit together (they split at different places, the head was cut short, appended data, a
/// failed thread or allocation): the caller then reads in one pass. An error is the tail's,
/// which is the one pass's.
fn read_split(
    bytes: &[u8],
    map: Option<&Mapped>,
    path: &Path,
    opts: &ReadOptions,
    target: usize,
) -> Result<Option<LogData>, LogError> {
    let instance = opts.instance;
    let (tx, rx) = std::sync::mpsc::channel::<Handoff>();
    let (head, tail) = std::thread::scope(|sc| {
        let head = sc.spawn(move || {
            let mut before = vec![0u32; 1 << 16];
            let mut subs = Vec::new();
            let at = count_span(bytes, 16, target, &mut before, Some(&mut subs));
            let head_bytes = bytes.get(..at).filter(|_| at >= target)?;
            let (heads, tails) = lend_parts(&before, &subs, at, bytes.len());
            // a tail that is gone (an error) drops its parts
            let _ = tx.send(Handoff {
                at: at as u64,
                parts: tails,
            });
            let opts = ReadOptions {
                instance,
                ..ReadOptions::default()
            };
            let mut inp = Whole {
                bytes: head_bytes,
                pos: 0,
                map,
                released: 0,
            };
            let (len, link) = (at as u64, Link::Head(heads));
            let (st, cut) = pass(&mut inp, len, path, &opts, None, Part::Head, link).ok()?;
            (cut.is_none() && inp.pos == at).then_some((st.mapper, len))
        });
        let mut inp = Whole {
            bytes,
            pos: 0,
            map,
            // the head hands back the pages before the split
            released: target.div_ceil(1 << 20) << 20,
        };
        let len = bytes.len() as u64;
        let link = Link::Tail(rx);
        let tail = pass(
            &mut inp,
            len,
            path,
            opts,
            None,
            Part::Tail(target as u64),
            link,
        );
        (head.join().ok().flatten(), tail)
    });
    let (mut st, cut) = tail?;
    let Some((head, at)) = head else {
        return Ok(None);
    };
    if st.split_at != Some(at) || !st.appended.is_empty() || !st.mapper.prepend_series(head) {
        return Ok(None);
    }
    Ok(Some(finish(st, cut)))
}

/// Subscriptions to series topics a split read's head sizes parts for at most (real logs: a
/// few dozen); the topics of later ones grow as they are read.
const MAX_LENT: usize = 1024;

/// A series part of a split read: the instance, the topic and the part of its columns.
type Lent = (u8, Px4Topic, LentPart);

/// The head's and the tail's parts of each series topic subscribed before byte `at` of a file
/// of `len` bytes (`subs`: instance, message id and topic), room for the messages of its ids
/// counted before `at` (`before`) and for those guessed after ([`rest_of`]). The counts are of
/// message headers, so each part is bounded by the file's size; one that is off costs a copy
/// at the join, never a sample.
fn lend_parts(
    before: &[u32],
    subs: &[(u8, u16, Px4Topic)],
    at: usize,
    len: usize,
) -> (Vec<Lent>, Vec<Lent>) {
    let (mut heads, mut tails) = (Vec::new(), Vec::new());
    let mut seen: Vec<(u8, Px4Topic)> = Vec::new();
    for &(multi_id, _, t) in subs {
        if seen.contains(&(multi_id, t)) {
            continue;
        }
        seen.push((multi_id, t));
        let mut ids: Vec<u16> = subs
            .iter()
            .filter(|s| (s.0, s.2) == (multi_id, t))
            .map(|s| s.1)
            .collect();
        ids.sort_unstable();
        ids.dedup();
        let h: u64 = ids
            .iter()
            .map(|&id| before.get(id as usize).map_or(0, |&c| u64::from(c)))
            .sum();
        let n = rest_of(
            h,
            at.saturating_sub(16).max(1) as u64,
            len.saturating_sub(at) as u64,
        );
        let parts = usize::try_from(h).ok().and_then(|h| px4::lend(h, n));
        if let Some((hp, tp)) = parts {
            heads.push((multi_id, t, hp));
            tails.push((multi_id, t, tp));
        }
    }
    (heads, tails)
}

/// The messages guessed in the `rest` bytes after a split from the `count` in the `done` bytes
/// before it: in proportion, a little over (room only: a short guess costs a regrowth, a long
/// one address space).
fn rest_of(count: u64, done: u64, rest: u64) -> usize {
    let n = count.saturating_mul(rest) / done.max(1);
    usize::try_from(n + n / 64).unwrap_or(0)
}

/// Counts the data messages per id from the message at `at` on, until the first header at or
/// after `stop` or the first that cannot be a message; returns where it stopped. With `subs`,
/// also lists the subscriptions to series topics met (instance, message id, topic; the first
/// [`MAX_LENT`]).
fn count_span(
    bytes: &[u8],
    mut at: usize,
    stop: usize,
    counts: &mut [u32],
    mut subs: Option<&mut Vec<(u8, u16, Px4Topic)>>,
) -> usize {
    while let Some(&[s0, s1, ty, i0, i1]) = bytes.get(at..at.saturating_add(5)) {
        let size = u16::from_le_bytes([s0, s1]) as usize;
        if at >= stop || min_payload(ty).is_none_or(|m| size < m) {
            break;
        }
        if ty == b'D' {
            if let Some(c) = counts.get_mut(u16::from_le_bytes([i0, i1]) as usize) {
                *c = c.saturating_add(1);
            }
        } else if let (b'A', Some(subs)) = (ty, subs.as_deref_mut().filter(|s| s.len() < MAX_LENT))
        {
            let p = bytes.get(at + 3..at + 3 + size).unwrap_or(&[]);
            if let (Some(&m), Some(id)) = (p.first(), u16_at(p, 1)) {
                let topic = text(p.get(3..).unwrap_or(&[]));
                if let Some(t) = Px4Mapper::topic(&topic).filter(|t| t.is_series()) {
                    subs.push((m, id, t));
                }
            }
        }
        at += 3 + size;
    }
    at
}

/// The one pass over the messages, from any [`Source`].
fn read_source<S: Source>(
    inp: &mut S,
    file_len: u64,
    path: &Path,
    opts: &ReadOptions,
    counts: Option<&[u32]>,
) -> Result<LogData, LogError> {
    let (st, truncated) = pass(inp, file_len, path, opts, counts, Part::Whole, Link::None)?;
    Ok(finish(st, truncated))
}

/// One pass over the messages of `inp` mapping those `part` says; the state at the end and
/// what cut the file short, if anything.
fn pass<'p, S: Source>(
    inp: &mut S,
    file_len: u64,
    path: &'p Path,
    opts: &ReadOptions,
    counts: Option<&'p [u32]>,
    part: Part,
    link: Link,
) -> Result<(State<'p>, Option<String>), LogError> {
    let io_err = |source: io::Error| LogError::Io {
        path: path.to_path_buf(),
        source,
    };
    let version = read_header(inp, path)?;
    let mut st = State::new(path, opts, part);
    st.counts = counts;
    match link {
        Link::None => {}
        Link::Tail(rx) => st.handoff = Some(rx),
        Link::Head(parts) => st.parts = parts,
    }
    if let Some(v) = version.filter(|&v| v > 1) {
        st.notes.push(format!(
            "ULog version {v}: newer than this reader knows (1); read as version 1"
        ));
    }
    inp.consume(16);
    let mut switch = match part {
        Part::Tail(at) => Some(at),
        _ => None,
    };
    let mut segment = 0usize; // index of the next appended offset
    let mut messages = 0u32;
    let truncated = loop {
        messages = messages.wrapping_add(1);
        if messages.is_multiple_of(4096) {
            if let Some(p) = &opts.progress {
                p.set(inp.pos());
            }
        }
        if switch.is_some_and(|at| inp.pos() >= at) {
            // the tail maps the series topics from the first message at or after the target on
            st.split_at = Some(inp.pos());
            st.map_series = true;
            st.take_rest(inp.pos(), file_len);
            switch = None;
        }
        if let Some(&limit) = st.appended.get(segment) {
            if at_appended_offset(&mut st, inp, limit, file_len).map_err(io_err)? {
                segment += 1;
                continue;
            }
        } else {
            // no appended offset ahead: the data messages that are there whole, in one run
            // (a tail's run stops at the split)
            let a = inp.avail();
            let a = match switch {
                Some(at) => {
                    a.get(..usize::try_from(at.saturating_sub(inp.pos())).unwrap_or(usize::MAX))
                }
                None => None,
            }
            .unwrap_or(a);
            let n = st.data_run(a);
            if n > 0 {
                inp.consume(n);
                if let Some(p) = &opts.progress {
                    p.set(inp.pos());
                }
                continue;
            }
        }
        if let Step::End(truncated) = read_message(&mut st, inp, file_len, &io_err)? {
            break truncated;
        }
    };
    Ok((st, truncated))
}

/// Checks the 16-byte file header (left in the input); returns its version byte.
fn read_header<S: Source>(inp: &mut S, path: &Path) -> Result<Option<u8>, LogError> {
    let filled = inp.fill(16).map_err(|source| LogError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if !filled {
        return Err(LogError::Corrupt {
            path: path.to_path_buf(),
            format: "ULog",
            offset: inp.avail().len() as u64,
            message: format!(
                "the file is {} bytes long; a ULog file starts with a 16-byte header",
                inp.avail().len()
            ),
        });
    }
    let head = inp.avail();
    if head.get(..7) != Some(&MAGIC[..]) {
        return Err(LogError::Corrupt {
            path: path.to_path_buf(),
            format: "ULog",
            offset: 0,
            message: "the file does not start with the ULog magic `ULog 01 12 35`; is it a PX4 .ulg file?".into(),
        });
    }
    Ok(head.get(7).copied())
}

/// Appended data: the section before an offset ends at the last message that fits before
/// it (the writer may have stopped mid-message), then reading goes on at it. Returns true
/// when the offset `limit` is done with (ignored, or reached).
fn at_appended_offset<S: Source>(
    st: &mut State,
    inp: &mut S,
    limit: u64,
    file_len: u64,
) -> io::Result<bool> {
    if limit < inp.pos() || limit > file_len {
        st.notes.push(format!(
            "appended-data offset {limit} ignored: it is {}",
            if limit > file_len {
                "past the end of the file"
            } else {
                "behind data already read"
            }
        ));
        return Ok(true);
    }
    inp.fill(3)?;
    let size = u16_at(inp.avail(), 0).map_or(0, |s| s as u64 + 3);
    let fits = inp.pos() + size.max(3) <= limit;
    if inp.avail().len() >= 3 && fits {
        return Ok(false);
    }
    if inp.pos() != limit {
        st.notes.push(format!(
            "{} bytes before the appended data at byte {limit} skipped (an unfinished message)",
            limit - inp.pos()
        ));
        inp.seek(limit)?;
    }
    Ok(true)
}

/// After one message: go on, or the end of reading (with what cut the file short, if anything).
enum Step {
    Next,
    End(Option<String>),
}

/// Reads and handles one message.
fn read_message<S: Source>(
    st: &mut State,
    inp: &mut S,
    file_len: u64,
    io_err: &dyn Fn(io::Error) -> LogError,
) -> Result<Step, LogError> {
    if !inp.fill(3).map_err(io_err)? {
        if inp.avail().is_empty() {
            return Ok(Step::End(None));
        }
        let why = format!(
            "the file ends inside a message header at byte {}",
            inp.pos()
        );
        return Ok(Step::End(Some(why)));
    }
    let a = inp.avail();
    let (size, ty) = (
        u16_at(a, 0).unwrap_or(0) as usize,
        a.get(2).copied().unwrap_or(0),
    );
    let total = 3 + size;
    if !inp.fill(total).map_err(io_err)? {
        if st.plausible(inp.avail(), false) || min_payload(ty).is_some() {
            let why = format!(
                "the file ends inside a message at byte {} ({} of its {total} bytes are there)",
                inp.pos(),
                inp.avail().len()
            );
            return Ok(Step::End(Some(why)));
        }
        // garbage at the end: look for a message in it
        let found = resync(st, inp, file_len).map_err(io_err)?;
        return Ok(if found { Step::Next } else { Step::End(None) });
    }
    let off = inp.pos();
    let payload = inp.avail().get(3..total).unwrap_or(&[]);
    match st.handle(ty, payload, off)? {
        Handled::Ok => inp.consume(total),
        Handled::Corrupt => {
            if !resync(st, inp, file_len).map_err(io_err)? {
                return Ok(Step::End(None));
            }
        }
    }
    Ok(Step::Next)
}

/// Skips forward from a corrupt message to the next sync marker or plausible message; false
/// when the file ends first.
fn resync<S: Source>(st: &mut State, inp: &mut S, file_len: u64) -> io::Result<bool> {
    let from = inp.pos();
    inp.consume(1);
    loop {
        let full = inp.fill(2 * (3 + format::MAX_PAYLOAD) + 3)?;
        let a = inp.avail();
        if a.len() < 3 {
            let skipped = file_len.saturating_sub(from);
            st.corrupt.add(|| {
                format!("corrupt data at byte {from}: no valid message after it, the last {skipped} bytes were not read")
            });
            return Ok(false);
        }
        if a.starts_with(&SYNC_MAGIC) {
            inp.consume(SYNC_MAGIC.len());
            break;
        }
        if st.plausible(a, !full) {
            break;
        }
        inp.consume(1);
    }
    let (to, skipped) = (inp.pos(), inp.pos() - from);
    st.corrupt.add(|| {
        format!("corrupt data at byte {from}: {skipped} bytes skipped to the next valid message at byte {to}")
    });
    Ok(true)
}

/// Sorts a series by time when a log's messages came out of order (appended sections).
fn sort_raw(raw: &mut RawSignals, warnings: &mut Vec<Warning>) {
    // the channels of one message share their stamps: each vector checked once
    let mut in_order: Vec<crate::signals::Stamps> = Vec::new();
    for (i, s) in raw.series.iter_mut().enumerate() {
        let Some(s) = s else { continue };
        if in_order.iter().any(|k| k.same(&s.t)) {
            continue;
        }
        if crate::signals::all_steps(&s.t, |a, b| a <= b) {
            in_order.push(s.t.clone());
            continue;
        }
        let mut idx: Vec<usize> = (0..s.t.len()).collect();
        idx.sort_by(|&a, &b| s.t[a].total_cmp(&s.t[b]));
        s.t = idx.iter().map(|&k| s.t[k]).collect();
        s.y = idx.iter().map(|&k| s.y[k]).collect();
        if let Some(c) = Channel::ALL.get(i) {
            warnings.push(Warning::UnsortedTimestamps { channel: c.name() });
        }
    }
}

fn finish(st: State, truncated: Option<String>) -> LogData {
    let State {
        mut streams,
        mapper,
        mut params,
        defaults,
        changed,
        dropouts,
        logged,
        bad_defs,
        unknown_ids,
        unknown_id_msgs,
        short_msgs,
        zero_ts,
        corrupt,
        notes,
        ..
    } = st;
    let mut warnings = details(FORMAT, notes);
    if let Some(t) = truncated {
        warnings.push(Warning::Truncated {
            format: FORMAT,
            detail: format!("{t}: the log is truncated; the messages before it were read"),
        });
    }
    corrupt.report("corrupt regions", &mut warnings);
    bad_defs.report("bad definitions", &mut warnings);
    short_msgs.report("short data messages", &mut warnings);
    if unknown_id_msgs > 0 {
        warnings.push(Warning::Unsubscribed {
            messages: unknown_id_msgs,
            ids: unknown_ids.iter().copied().collect(),
        });
    }
    if zero_ts > 0 {
        warnings.push(Warning::ZeroTimestamps { messages: zero_ts });
    }
    let (n, total, max, at) = dropouts;
    if n > 0 {
        warnings.push(Warning::Dropouts {
            count: n,
            total_ms: total,
            max_ms: max,
            at_s: at as f64 / 1e6,
        });
    }
    changed.report_typed("parameter changes", &mut warnings);
    logged.report_typed("logged warnings or errors", &mut warnings);
    for (k, v) in defaults {
        params.entry(k).or_insert(v);
    }
    let (mapper, pick_notes) = mapper.select();
    let markers = mapper.markers();
    let yaw_markers = mapper.yaw_markers();
    let sources = mapper.sources();
    let (mut raw, map_notes) = mapper.finish();
    warnings.extend(details(FORMAT, pick_notes));
    warnings.extend(details(FORMAT, map_notes));
    sort_raw(&mut raw, &mut warnings);
    streams.sort_by(|a, b| (&a.topic, a.multi_id).cmp(&(&b.topic, b.multi_id)));
    let streams = streams
        .into_iter()
        .map(|s| StreamInfo {
            name: if s.multi_id == 0 {
                s.topic.clone()
            } else {
                format!("{}#{}", s.topic, s.multi_id)
            },
            count: s.count,
            first_s: s.first_us.map(|t| t as f64 / 1e6),
            last_s: s.last_us.map(|t| t as f64 / 1e6),
            schema: Some(s.topic),
            fields: s.fields,
        })
        .collect();
    LogData {
        sources,
        autopilot: Autopilot::Px4,
        streams,
        raw,
        markers,
        yaw_markers,
        params,
        warnings,
    }
}

#[cfg(test)]
mod split_tests;
