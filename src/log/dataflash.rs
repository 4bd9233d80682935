//! ArduPilot DataFlash (.bin) reader and writer. The reader walks the records of a memory-mapped
//! file once: FMT defines each message type, FMTU/UNIT/MULT give units and multipliers, PARM the
//! parameters, MSG the firmware, and the messages vrft needs go to the ArduPilot mapping
//! ([`super::ardupilot`]). Every other message is framed and counted without being decoded.
//!
//! Scaling: a message type with an FMTU record takes its multipliers from MULT (ArduPilot's
//! built-in table for ids the log has not defined yet); a type without one (older logs) takes the
//! fixed scaling of its format characters (`c` × 0.01, `L` × 1e-7); never both. Time is the
//! `TimeUS` field / 1e6 (`TimeMS` / 1e3 in old logs), the vehicle clock, never re-based.
//!
//! Bad bytes never panic: a record header that does not match, or an unknown type, starts a
//! resync (the next `A3 95 type` whose record is followed by another header or the end of the
//! file), and a file cut mid-record keeps every record before the cut, with a warning.
//! See `docs/formats/dataflash.md`.

mod fill;
pub mod format;
mod split;
pub mod writer;

pub use writer::{write, write_named, DfWriter, FieldNames, Value};

use std::collections::BTreeMap;
use std::collections::HashMap;
use std::path::Path;

use self::fill::Sink;
use self::format::{
    builtin_multiplier, builtin_unit, clean_multiplier, raw_number, raw_text, MessageFormat, Step,
    FMT_TYPE, HEAD1, HEAD2, HEADER_LEN,
};
use super::ardupilot::{ArdupilotMapper, Message};
use super::{Autopilot, LogData, LogError, ReadOptions, StreamInfo};
use crate::warning::{details, Warning};

const FORMAT: &str = "DataFlash";
/// At most this many detailed warnings of one kind; the rest are counted.
const MAX_DETAILED: usize = 8;
/// The most fields the mapping reads from one message (`RATE`'s nine).
const MAX_FIELDS: usize = 9;

/// What the reader does with a message type beyond counting it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Handler {
    Plain,
    Fmt,
    Fmtu,
    Unit,
    Mult,
    Parm,
    Msg,
    Mapped(Message),
}

/// Reader state for one type id.
#[derive(Clone)]
struct TypeState {
    fmt: MessageFormat,
    stream: usize,
    handler: Handler,
    /// For mapped types: field index of each of `Message::fields()`.
    picks: Vec<Option<usize>>,
    /// For mapped types: how to decode each of `picks`, with its scale, resolved once the
    /// record's units and multipliers are known (None: to be resolved again).
    steps: Option<Vec<Option<Step>>>,
}

/// A kept message type (`ATT`, `ANG`, `RATE`, `SIDD`) whose decoding is resolved: where its
/// stamp and fields lie and how they are scaled, so that a record of it is read straight from
/// its bytes into the mapper ([`Walk::kept`]).
#[derive(Clone, Copy)]
struct Kept {
    msg: Message,
    stream: usize,
    time: format::TimeField,
    /// The decode steps of the first `n` fields of `msg`, as [`TypeState::steps`].
    steps: [Option<Step>; MAX_FIELDS],
    n: usize,
    /// When every field present is an f32 (ArduPilot's own layout): each field's offset
    /// (`usize::MAX` where the log lacks it) and scale, read without dispatch.
    f32s: Option<([usize; MAX_FIELDS], [f64; MAX_FIELDS])>,
}

impl Kept {
    /// The scaled fields of `rec`, NaN where the log lacks one (the mapper treats a missing
    /// and a NaN value alike).
    #[inline(always)]
    fn row(&self, rec: &[u8]) -> [f64; MAX_FIELDS] {
        let mut row = [f64::NAN; MAX_FIELDS];
        match &self.f32s {
            Some((offsets, scales)) => {
                for ((r, &at), &scale) in row.iter_mut().zip(offsets).zip(scales).take(self.n) {
                    let bytes = rec
                        .get(at..at.wrapping_add(4))
                        .and_then(|b| b.try_into().ok());
                    if let Some(b) = bytes {
                        *r = f64::from(f32::from_le_bytes(b)) * scale;
                    }
                }
            }
            None => {
                for (r, st) in row.iter_mut().zip(&self.steps).take(self.n) {
                    if let Some(v) = st.and_then(|st| st.value(rec)) {
                        *r = v;
                    }
                }
            }
        }
        row
    }
}

/// Everything gathered while walking the records.
struct Walk {
    types: Vec<Option<TypeState>>,
    /// Per type id, the record's fast path when it has one (see [`Kept`]).
    kept: Vec<Option<Kept>>,
    /// True for the reference walk that takes every record on the full path
    /// ([`read_bytes_plain`]).
    plain: bool,
    /// Record length of each type id, 0 where the type is not defined.
    lengths: [usize; 256],
    /// FMTU MultIds per type id.
    fmtu_mults: Vec<Option<Vec<u8>>>,
    /// FMTU UnitIds per type id.
    fmtu_units: Vec<Option<Vec<u8>>>,
    mults: [Option<f64>; 256],
    units: Vec<Option<String>>,
    /// "TYPE.Field" whose unit was reported.
    unit_noted: std::collections::BTreeSet<String>,
    /// Mapped message types whose records have no TimeUS/TimeMS (and so cannot be placed).
    untimed: std::collections::BTreeSet<String>,
    streams: Vec<StreamInfo>,
    stream_index: HashMap<String, usize>,
    params: BTreeMap<String, f64>,
    param_changes: Vec<Warning>,
    param_changes_more: usize,
    mapper: ArdupilotMapper,
    warnings: Vec<Warning>,
    garbage_regions: usize,
    garbage_bytes: u64,
    first_garbage: Option<(u64, u64)>,
    records: u64,
    bad_fmt: usize,
    /// On the walk over the later part of a split file: what it leaves for the first part's
    /// walk, in file order (None on every other walk).
    defer: Option<split::Deferred>,
}

fn fmtu_applies(ids: &[u8], i: usize) -> Option<u8> {
    ids.get(i).copied().filter(|&b| b != 0)
}

impl Walk {
    fn new() -> Walk {
        let mut w = Walk {
            types: (0..256).map(|_| None).collect(),
            kept: vec![None; 256],
            plain: false,
            lengths: [0; 256],
            fmtu_mults: vec![None; 256],
            fmtu_units: vec![None; 256],
            mults: [None; 256],
            units: vec![None; 256],
            unit_noted: std::collections::BTreeSet::new(),
            untimed: std::collections::BTreeSet::new(),
            streams: Vec::new(),
            stream_index: HashMap::new(),
            params: BTreeMap::new(),
            param_changes: Vec::new(),
            param_changes_more: 0,
            mapper: ArdupilotMapper::new(),
            warnings: Vec::new(),
            garbage_regions: 0,
            garbage_bytes: 0,
            first_garbage: None,
            records: 0,
            bad_fmt: 0,
            defer: None,
        };
        w.define(MessageFormat::fmt());
        w
    }

    fn define(&mut self, fmt: MessageFormat) {
        let handler = match fmt.name.as_str() {
            "FMT" => Handler::Fmt,
            "FMTU" => Handler::Fmtu,
            "UNIT" => Handler::Unit,
            "MULT" => Handler::Mult,
            "PARM" => Handler::Parm,
            "MSG" => Handler::Msg,
            name => Message::from_name(name).map_or(Handler::Plain, Handler::Mapped),
        };
        let picks = match handler {
            Handler::Mapped(m) => (m.fields().iter().enumerate())
                .map(|(i, n)| {
                    fmt.field_index(n)
                        .or_else(|| m.older_name(i).and_then(|o| fmt.field_index(o)))
                })
                .collect(),
            _ => Vec::new(),
        };
        let stream = match self.stream_index.get(&fmt.name) {
            Some(&i) => i,
            None => {
                let i = self.streams.len();
                self.streams.push(StreamInfo {
                    name: fmt.name.clone(),
                    schema: Some(fmt.format.clone()),
                    fields: fmt.columns.clone(),
                    ..StreamInfo::default()
                });
                self.stream_index.insert(fmt.name.clone(), i);
                i
            }
        };
        if let Some(s) = self.streams.get_mut(stream) {
            s.schema = Some(fmt.format.clone());
            s.fields = fmt.columns.clone();
        }
        if let Some(problem) = &fmt.problem {
            if self.warnings.len() < 4 * MAX_DETAILED {
                self.warnings.push(Warning::LogDetail {
                    format: FORMAT,
                    detail: format!("message type {}: {problem}", fmt.name),
                });
            }
        }
        let id = usize::from(fmt.type_id);
        if let Some(l) = self.lengths.get_mut(id) {
            *l = fmt.length;
        }
        if let Some(k) = self.kept.get_mut(id) {
            *k = None;
        }
        if let Some(slot) = self.types.get_mut(id) {
            *slot = Some(TypeState {
                fmt,
                stream,
                handler,
                picks,
                steps: None,
            });
        }
    }

    fn invalidate_scales(&mut self, only: Option<usize>) {
        for (i, (t, k)) in self.types.iter_mut().zip(&mut self.kept).enumerate() {
            if only.is_none_or(|o| o == i) {
                if let Some(t) = t.as_mut() {
                    t.steps = None;
                }
                *k = None;
            }
        }
    }

    /// The scale of every field of type `id`: MULT where FMTU exists, else the format
    /// characters; for the fields the mapping reads, also the unit: a field FMTU labels in rad
    /// or rad/s where the mapping takes deg or deg/s is converted, any other unexpected label
    /// is reported once.
    fn scales(&mut self, id: usize) -> Vec<f64> {
        let Some(Some(t)) = self.types.get(id) else {
            return Vec::new();
        };
        let fmtu = self.fmtu_mults.get(id).and_then(|m| m.as_ref());
        let mut s: Vec<f64> = t
            .fmt
            .fields
            .iter()
            .enumerate()
            .map(|(i, f)| match fmtu {
                Some(ids) => fmtu_applies(ids, i)
                    .and_then(|m| self.mults[usize::from(m)].or_else(|| builtin_multiplier(m)))
                    .filter(|m| *m != 0.0 && m.is_finite())
                    .unwrap_or(1.0),
                None => f.ty.fixed_scale(),
            })
            .collect();
        let mut notes = Vec::new();
        if let (Handler::Mapped(msg), Some(Some(unit_ids))) = (t.handler, self.fmtu_units.get(id)) {
            for (j, pick) in t.picks.iter().enumerate() {
                let (Some(i), Some(want)) = (*pick, msg.unit(j)) else {
                    continue;
                };
                let Some(uid) = fmtu_applies(unit_ids, i) else {
                    continue;
                };
                let label = self.units[usize::from(uid)]
                    .as_deref()
                    .or_else(|| builtin_unit(uid));
                let factor = match label {
                    Some(l) if l == want || l.is_empty() => 1.0,
                    Some("rad") if want == "deg" || want == "degheading" => {
                        180.0 / std::f64::consts::PI
                    }
                    Some("deg") if want == "degheading" => 1.0,
                    Some("rad/s") if want == "deg/s" => 180.0 / std::f64::consts::PI,
                    other => {
                        let field = t.fmt.fields.get(i).map_or("?", |f| f.name.as_str());
                        notes.push((
                            format!("{}.{field}", t.fmt.name),
                            format!(
                                "{}.{field} is logged in `{}` (unit id `{}`); it is read as {want}",
                                t.fmt.name,
                                other.unwrap_or("an undefined unit"),
                                uid.escape_ascii()
                            ),
                        ));
                        1.0
                    }
                };
                if let Some(x) = s.get_mut(i) {
                    *x *= factor;
                }
            }
        }
        for (key, note) in notes {
            if self.unit_noted.insert(key) {
                self.warnings.push(Warning::LogDetail {
                    format: FORMAT,
                    detail: note,
                });
            }
        }
        s
    }

    /// Makes sure the decode steps of mapped type `id` are resolved from its fields and
    /// [`Walk::scales`].
    fn ensure_steps(&mut self, id: usize) {
        if !matches!(self.types.get(id), Some(Some(t)) if t.steps.is_none()) {
            return;
        }
        let scales = self.scales(id);
        if let Some(Some(t)) = self.types.get_mut(id) {
            let fields = &t.fmt.fields;
            let step = |i: usize| {
                let f = fields.get(i)?;
                Some(Step {
                    offset: f.offset,
                    read: f.ty.read()?,
                    scale: scales.get(i).copied().unwrap_or(1.0),
                })
            };
            t.steps = Some(t.picks.iter().map(|p| p.and_then(step)).collect());
        }
    }

    /// Handles one complete record of known type `id` that starts at byte `pos`. A walk over
    /// the later part of a file on its own thread ([`split`]) keeps only the records it can take
    /// whatever came before and leaves the others, in order, for the first part's walk.
    #[inline]
    fn record(&mut self, sink: &mut Sink<'_>, id: usize, pos: usize, rec: &[u8]) {
        if self.kept_record(sink, id, rec) {
            return;
        }
        let Some(Some(t)) = self.types.get(id) else {
            return;
        };
        let time = t.fmt.time_s(rec);
        let (handler, stream) = (t.handler, t.stream);
        if let Some(events) = self.defer.as_mut() {
            if !split::own(handler, time) {
                events.push(split::Event::Record {
                    pos,
                    len: rec.len(),
                });
                if split::defines(handler) {
                    self.meta(id, handler, rec, time);
                }
                return;
            }
        }
        self.records += 1;
        if let Some(s) = self.streams.get_mut(stream) {
            s.count += 1;
            if let Some(ts) = time {
                if s.first_s.is_none() {
                    s.first_s = Some(ts);
                }
                s.last_s = Some(ts);
            }
        }
        match handler {
            Handler::Plain => {}
            Handler::Mapped(msg) => self.mapped(sink, id, msg, rec, time),
            other => self.meta(id, other, rec, time),
        }
    }

    /// A record of the log's own bookkeeping: formats, units, parameters, messages.
    #[inline(never)]
    fn meta(&mut self, id: usize, handler: Handler, rec: &[u8], time: Option<f64>) {
        match handler {
            Handler::Plain | Handler::Mapped(_) => {}
            Handler::Fmt => match MessageFormat::from_fmt_record(rec) {
                Some(f) if f.length >= HEADER_LEN && f.type_id != FMT_TYPE => {
                    let tid = usize::from(f.type_id);
                    self.define(f);
                    self.invalidate_scales(Some(tid));
                }
                Some(f) if f.type_id == FMT_TYPE && f.length == format::FMT_LEN => {}
                _ => {
                    self.bad_fmt += 1;
                }
            },
            Handler::Fmtu => {
                let (Some(tid), Some(units), Some(mults)) = (
                    self.number(id, rec, "FmtType"),
                    self.text(id, rec, "UnitIds"),
                    self.text(id, rec, "MultIds"),
                ) else {
                    return;
                };
                if let Some(tid) = u8::try_from(tid as i64).ok().map(usize::from) {
                    self.fmtu_units[tid] = Some(units.into_bytes());
                    self.fmtu_mults[tid] = Some(mults.into_bytes());
                    self.invalidate_scales(Some(tid));
                }
            }
            Handler::Unit => {
                if let (Some(uid), Some(label)) =
                    (self.number(id, rec, "Id"), self.text(id, rec, "Label"))
                {
                    if let Ok(u) = u8::try_from(uid as i64) {
                        self.units[usize::from(u)] = Some(label);
                        self.invalidate_scales(None);
                    }
                }
            }
            Handler::Mult => {
                if let (Some(mid), Some(m)) =
                    (self.number(id, rec, "Id"), self.number(id, rec, "Mult"))
                {
                    if let Ok(u) = u8::try_from(mid as i64) {
                        self.mults[usize::from(u)] = Some(clean_multiplier(m));
                        self.invalidate_scales(None);
                    }
                }
            }
            Handler::Parm => {
                if let (Some(name), Some(v)) =
                    (self.text(id, rec, "Name"), self.number(id, rec, "Value"))
                {
                    self.parm(name, v, time);
                }
            }
            Handler::Msg => {
                if let Some(text) = self.text(id, rec, "Message") {
                    self.mapper.note_firmware(&text);
                }
            }
        }
    }

    /// A record of type `id` taken on its fast path ([`Kept`]), exactly as [`Walk::record`]
    /// takes it: counted, its stamp placed, its fields decoded into `sink` (`SIDD` into the
    /// mapper). False
    /// when the type has none, or the record must take the full path (the first `RATE`, which
    /// does more than add a sample; a stamp that cannot be read).
    #[inline(always)]
    fn kept_record(&mut self, sink: &mut Sink<'_>, id: usize, rec: &[u8]) -> bool {
        let Some(Some(k)) = self.kept.get(id) else {
            return false;
        };
        if k.msg == Message::Rate && !self.mapper.rate_seen() {
            return false;
        }
        let Some(raw) = k.time.number.read_f64(rec, k.time.offset) else {
            return false;
        };
        let ts = raw / k.time.ticks_per_s;
        let Some(s) = self.streams.get_mut(k.stream) else {
            return false;
        };
        s.count += 1;
        if s.first_s.is_none() {
            s.first_s = Some(ts);
        }
        s.last_s = Some(ts);
        self.records += 1;
        if let Some((offsets, scales)) = &k.f32s {
            if sink.push_f32s(k.msg, ts, rec, (offsets, scales)) {
                return true;
            }
        }
        let row = k.row(rec);
        if k.msg == Message::Sidd {
            // the SystemID run a sample belongs to depends on what came before: a walk over the
            // later part hands it over (split::later)
            if let Some(events) = self.defer.as_mut() {
                let [time, targ, ..] = row;
                events.sidd(ts, time, targ);
                return true;
            }
        }
        if !sink.push(k.msg, ts, |i| row.get(i).copied()) {
            (self.mapper).push_with(k.msg, ts, |i| row.get(i).copied());
        }
        true
    }

    /// Sets up the fast path of type `id` ([`Kept`]) once its steps are resolved, for the
    /// messages that only add samples (and `SIDD`, whose samples the mapper places in runs).
    fn keep(&mut self, id: usize, msg: Message) {
        let Some(Some(t)) = self.types.get(id) else {
            return;
        };
        let (Some(time), Some(steps)) = (t.fmt.time, t.steps.as_ref()) else {
            return;
        };
        let sidd = msg == Message::Sidd && steps.len() == 2;
        if self.plain
            || !(sidd || matches!(msg, Message::Att | Message::Ang | Message::Rate))
            || steps.len() > MAX_FIELDS
        {
            return;
        }
        let mut k = Kept {
            msg,
            stream: t.stream,
            time,
            steps: [None; MAX_FIELDS],
            n: steps.len(),
            f32s: None,
        };
        for (a, b) in k.steps.iter_mut().zip(steps) {
            *a = *b;
        }
        let f32 = format::Read::Number(crate::log::number::Number::F32);
        if steps.iter().flatten().all(|st| st.read == f32) {
            let mut offsets = [usize::MAX; MAX_FIELDS];
            let mut scales = [1.0; MAX_FIELDS];
            for ((o, sc), st) in offsets.iter_mut().zip(&mut scales).zip(steps) {
                if let Some(st) = st {
                    (*o, *sc) = (st.offset, st.scale);
                }
            }
            k.f32s = Some((offsets, scales));
        }
        if let Some(slot) = self.kept.get_mut(id) {
            *slot = Some(k);
        }
    }

    /// A record of a message the mapping reads: decoded and handed to the mapper (`ATT`,
    /// `ANG`, `RATE` samples to `sink`).
    #[inline]
    fn mapped(
        &mut self,
        sink: &mut Sink<'_>,
        id: usize,
        msg: Message,
        rec: &[u8],
        time: Option<f64>,
    ) {
        let Some(ts) = time else {
            if let Some(Some(t)) = self.types.get(id) {
                if !self.untimed.contains(&t.fmt.name) {
                    self.untimed.insert(t.fmt.name.clone());
                }
            }
            return;
        };
        if !self.mapper.wants(msg) {
            return;
        }
        let fresh = matches!(self.types.get(id), Some(Some(t)) if t.steps.is_none());
        if fresh {
            self.ensure_steps(id);
            self.keep(id, msg);
        }
        let Some(Some(TypeState {
            steps: Some(steps), ..
        })) = self.types.get(id)
        else {
            return;
        };
        // decoded in one tight loop, then handed over by index
        let mut values = [None; MAX_FIELDS];
        for (v, s) in values.iter_mut().zip(steps) {
            *v = s.and_then(|s| s.value(rec));
        }
        if let Some(events) = self.defer.as_mut() {
            if split::later(events, &self.mapper, id, fresh, msg, ts, &values) {
                return;
            }
        }
        let value = |i: usize| values.get(i).copied().flatten();
        if msg == Message::Rate {
            // what the first RATE does besides its samples
            self.mapper.saw_rate();
        }
        if !sink.push(msg, ts, value) {
            (self.mapper).push_with(msg, ts, value);
        }
    }

    fn parm(&mut self, name: String, v: f64, time: Option<f64>) {
        let watched = name.starts_with("ATC_RAT_")
            || name.starts_with("ATC_ANG_")
            || name == "SCHED_LOOP_RATE"
            || name == "INS_GYRO_FILTER";
        if let Some(old) = self.params.insert(name.clone(), v) {
            if watched && old != v {
                if self.param_changes.len() < MAX_DETAILED {
                    self.param_changes.push(Warning::ParamChanged {
                        format: FORMAT,
                        name: name.clone(),
                        at_s: time,
                        from: old.to_string(),
                        to: v.to_string(),
                    });
                } else {
                    self.param_changes_more += 1;
                }
            }
        }
    }

    /// `MSG.Field` of slot `slot` of a mapped message, with the field name the log used (the
    /// modern one, or the older one it fell back to).
    fn source_name(&self, msg: Message, slot: usize) -> String {
        let used = self.types.iter().flatten().find_map(|t| match t.handler {
            Handler::Mapped(m) if m == msg => t
                .picks
                .get(slot)
                .copied()
                .flatten()
                .and_then(|i| t.fmt.fields.get(i))
                .map(|f| format!("{}.{}", t.fmt.name, f.name)),
            _ => None,
        });
        used.unwrap_or_else(|| format!("{msg:?}"))
    }

    fn number(&self, id: usize, rec: &[u8], field: &str) -> Option<f64> {
        let t = self.types.get(id)?.as_ref()?;
        let f = t.fmt.fields.get(t.fmt.field_index(field)?)?;
        raw_number(f.ty, rec, f.offset)
    }

    fn text(&self, id: usize, rec: &[u8], field: &str) -> Option<String> {
        let t = self.types.get(id)?.as_ref()?;
        let f = t.fmt.fields.get(t.fmt.field_index(field)?)?;
        raw_text(f.ty, rec, f.offset)
    }

    fn garbage(&mut self, from: usize, to: usize) {
        if to <= from {
            return;
        }
        self.garbage_regions += 1;
        self.garbage_bytes += (to - from) as u64;
        if self.first_garbage.is_none() {
            self.first_garbage = Some((from as u64, (to - from) as u64));
        }
    }

    #[inline]
    fn length_of(&self, id: u8) -> Option<usize> {
        Some(self.lengths[usize::from(id)]).filter(|&l| l > 0)
    }

    /// True when a record of a known type starts at `pos` and is followed by another record
    /// header, or runs exactly or past the end of the file (the truncation check takes it).
    fn plausible(&self, data: &[u8], pos: usize) -> bool {
        let (Some(&h1), Some(&h2), Some(&id)) =
            (data.get(pos), data.get(pos + 1), data.get(pos + 2))
        else {
            return false;
        };
        if h1 != HEAD1 || h2 != HEAD2 {
            return false;
        }
        let Some(len) = self.length_of(id) else {
            return false;
        };
        let end = pos + len;
        if end >= data.len() {
            return true;
        }
        match (data.get(end), data.get(end + 1)) {
            (Some(&a), Some(&b)) => a == HEAD1 && b == HEAD2,
            _ => true,
        }
    }

    /// The next position at or after `from` where a plausible record starts.
    fn resync(&self, data: &[u8], from: usize) -> usize {
        let mut p = from;
        while let Some(rest) = data.get(p..) {
            match rest.iter().position(|&b| b == HEAD1) {
                None => return data.len(),
                Some(k) => {
                    let cand = p + k;
                    if self.plausible(data, cand) {
                        return cand;
                    }
                    p = cand + 1;
                }
            }
        }
        data.len()
    }
}

/// Reads an ArduPilot DataFlash log from memory. `path` is used only in errors and warnings.
///
/// # Errors
/// [`LogError::Corrupt`] when the bytes hold no DataFlash record at all (empty file, another
/// format). A file that is cut or damaged part-way gives Ok with warnings.
pub fn read_bytes(data: &[u8], path: &Path, opts: &ReadOptions) -> Result<LogData, LogError> {
    let watch = Watch {
        progress: opts.progress.as_ref(),
        map: None,
    };
    read_bytes_with(data, path, watch)
}

/// What a walk does besides reading: stores the byte it reached in `progress` every few
/// thousand records, and hands the pages it has passed back to `map` (the file's memory map),
/// so that they are let go on the reading threads as they go rather than all at the end.
#[derive(Clone, Copy, Default)]
struct Watch<'a> {
    progress: Option<&'a super::progress::Progress>,
    map: Option<&'a super::mapped::Mapped>,
}

/// Pages are handed back in steps of this many bytes, a step behind the walk.
const RELEASE_STEP: usize = 4 << 20;

/// [`read_bytes`], storing the byte offset in `progress` every few thousand records; a file of
/// [`split::MIN_BYTES`] or more is read on two threads where the machine has them, the second
/// from two fifths of the file on: the first thread also walks its part's headers once before
/// (the sizing walk), takes the records the second leaves it and allocates the columns, and at
/// two fifths both walks end together (instructions per thread, 502,000-sample flight).
fn read_bytes_with(data: &[u8], path: &Path, watch: Watch<'_>) -> Result<LogData, LogError> {
    let split_at = (crate::parallel::threads() > 1 && data.len() >= split::MIN_BYTES)
        .then_some(data.len() / 5 * 2);
    read_split(data, path, watch, split_at).map(|(log, _)| log)
}

/// [`read_bytes`] on two threads, the second from the first record at or after byte `split_at`
/// (one thread when it is None, or when the file's records cannot be followed up to there);
/// the result is the one-thread read's, whatever `split_at`, with the byte the second thread
/// started at (None: one thread read it all). For tests and benchmarks.
///
/// # Errors
/// As [`read_bytes`].
#[doc(hidden)]
pub fn read_bytes_split(
    data: &[u8],
    path: &Path,
    split_at: Option<usize>,
) -> Result<(LogData, Option<usize>), LogError> {
    read_split(data, path, Watch::default(), split_at)
}

fn read_split(
    data: &[u8],
    path: &Path,
    watch: Watch<'_>,
    split_at: Option<usize>,
) -> Result<(LogData, Option<usize>), LogError> {
    let corrupt = |offset: u64, message: String| LogError::Corrupt {
        path: path.to_path_buf(),
        format: FORMAT,
        offset,
        message,
    };
    if data.is_empty() {
        return Err(corrupt(
            0,
            "the file is empty; download the log from the vehicle again".into(),
        ));
    }
    let (w, cut, split) = split::read(data, watch, split_at);
    finish_read(data, path, w, cut).map(|log| (log, split))
}

/// [`read_bytes`] on one thread with every record on the full path: no fast path for the kept
/// messages and no sizing walk. The reference the fast path is tested against.
///
/// # Errors
/// As [`read_bytes`].
#[doc(hidden)]
pub fn read_bytes_plain(data: &[u8], path: &Path) -> Result<LogData, LogError> {
    if data.is_empty() {
        return read_split(data, path, Watch::default(), None).map(|(log, _)| log);
    }
    let (w, cut) = split::whole(data, Watch::default(), &[], true);
    finish_read(data, path, w, cut)
}

/// The result of walk `w` over `data`, which ended early at `cut` if it did.
fn finish_read(data: &[u8], path: &Path, w: Walk, cut: Option<Cut>) -> Result<LogData, LogError> {
    if w.records == 0 {
        return Err(LogError::Corrupt {
            path: path.to_path_buf(),
            format: FORMAT,
            offset: w.first_garbage.map_or(0, |g| g.0),
            message: "no DataFlash record found (a record starts with bytes A3 95 and the first defines its format with FMT); is this a text log or another format?".into(),
        });
    }
    let truncated = cut.map(|c| c.detail(data.len(), w.records));
    Ok(w.into_log_data(truncated))
}

/// Where a file cut short ends: inside a record header, or inside a record of the named type
/// that needs `len` bytes, at byte `pos`.
enum Cut {
    Header {
        pos: usize,
    },
    Record {
        pos: usize,
        name: String,
        len: usize,
    },
}

impl Cut {
    /// The warning's words for a file of `size` bytes whose `records` records before the cut
    /// are used.
    fn detail(&self, size: usize, records: u64) -> String {
        match self {
            Cut::Header { pos } => format!(
                "the file ends at byte {size} inside a record header ({} byte(s) after the last complete record at byte {pos}); the {records} records before it are used",
                size.saturating_sub(*pos)
            ),
            Cut::Record { pos, name, len } => format!(
                "the file ends mid-record: a {name} record at byte {pos} needs {len} bytes but only {} remain; the {records} records before it are used",
                size.saturating_sub(*pos)
            ),
        }
    }
}

/// True when byte `end` of `data` starts another record header (or the file ends there, or
/// with the first header byte).
#[inline]
fn followed(data: &[u8], end: usize) -> bool {
    match (data.get(end), data.get(end + 1)) {
        (None, _) => true,
        (Some(&a), None) => a == HEAD1,
        (Some(&a), Some(&b)) => a == HEAD1 && b == HEAD2,
    }
}

/// Walks the records of `data` from byte `from` (a record start) once, handing each complete
/// record to `w`; returns where the file ended early (a record or header cut short), if it did.
fn walk(
    w: &mut Walk,
    sink: &mut Sink<'_>,
    data: &[u8],
    from: usize,
    watch: Watch<'_>,
) -> Option<Cut> {
    let mut pos = from;
    let mut truncated: Option<Cut> = None;
    let mut seen = 0u32;
    // the pages before this byte have been handed back (none before the walk's first)
    let mut released = from.next_multiple_of(RELEASE_STEP);
    while pos < data.len() {
        seen = seen.wrapping_add(1);
        if seen.is_multiple_of(8192) {
            if let Some(p) = watch.progress {
                p.set(pos as u64);
            }
            if let Some(map) = watch.map.filter(|_| pos >= released + 2 * RELEASE_STEP) {
                let upto = (pos - RELEASE_STEP) / RELEASE_STEP * RELEASE_STEP;
                map.release(released, upto - released);
                released = upto;
            }
        }
        let head = data.get(pos..pos + HEADER_LEN);
        let Some(&[h1, h2, id]) = head else {
            if data.get(pos) != Some(&HEAD1) {
                w.garbage(pos, data.len());
                break;
            }
            truncated = Some(Cut::Header { pos });
            break;
        };
        let len = if h1 == HEAD1 && h2 == HEAD2 {
            w.length_of(id)
        } else {
            None
        };
        let Some(len) = len else {
            let next = w.resync(data, pos + 1);
            w.garbage(pos, next);
            pos = next;
            continue;
        };
        let Some(rec) = data.get(pos..pos + len) else {
            let name = w
                .types
                .get(usize::from(id))
                .and_then(|t| t.as_ref())
                .map_or(String::new(), |t| t.fmt.name.clone());
            truncated = Some(Cut::Record { pos, name, len });
            break;
        };
        // A record must be followed by another header (or the end of the file). When it is not,
        // it may be a false header inside garbage: prefer a plausible record starting inside it.
        let end = pos + len;
        if !followed(data, end) {
            let next = w.resync(data, pos + 1);
            if next < end {
                w.garbage(pos, next);
                pos = next;
                continue;
            }
        }
        w.record(sink, usize::from(id), pos, rec);
        pos = end;
    }
    truncated
}

impl Walk {
    /// What the walk found, as the reader's result: the warnings in their order, the mapped
    /// channels with the field names the log used, the streams by name.
    fn into_log_data(mut self, truncated: Option<String>) -> LogData {
        let mut warnings = std::mem::take(&mut self.warnings);
        if let Some((first, len)) = self.first_garbage {
            warnings.push(Warning::SkippedBytes {
                bytes: self.garbage_bytes,
                regions: self.garbage_regions as u64,
                first_len: len,
                first_at: first,
            });
        }
        if self.bad_fmt > 0 {
            warnings.push(Warning::BadFormatRecords {
                count: self.bad_fmt as u64,
            });
        }
        warnings.append(&mut self.param_changes);
        if self.param_changes_more > 0 {
            warnings.push(Warning::MoreParamChanges {
                count: self.param_changes_more,
            });
        }
        if !self.untimed.is_empty() {
            warnings.push(Warning::Untimed {
                names: self.untimed.iter().cloned().collect(),
            });
        }
        if let Some(detail) = truncated {
            warnings.push(Warning::Truncated {
                format: FORMAT,
                detail,
            });
        }
        let mapped = std::mem::take(&mut self.mapper).finish();
        warnings.extend(details(FORMAT, mapped.notes));
        let sources = mapped
            .sources
            .map(|src| src.map(|(msg, slot)| self.source_name(msg, slot)));
        let mut streams = std::mem::take(&mut self.streams);
        streams.retain(|s| s.count > 0);
        streams.sort_by(|a, b| a.name.cmp(&b.name));
        LogData {
            sources,
            autopilot: Autopilot::Ardupilot,
            streams,
            raw: mapped.raw,
            markers: mapped.markers,
            yaw_markers: mapped.yaw_markers,
            params: std::mem::take(&mut self.params),
            warnings,
        }
    }
}

/// Reads an ArduPilot DataFlash (.bin) log: counts and spans of every message type, the
/// canonical channels (ATT/ANG, RATE, SIDD by SIDS axis, PIDR/PIDP as fallback), SystemID
/// markers and PARM parameters. The file is memory-mapped; memory grows only with the channels
/// kept.
///
/// # Errors
/// [`LogError::Io`] when the file cannot be opened or mapped; [`LogError::Corrupt`] when it
/// holds no DataFlash record.
pub fn read(path: &Path, opts: &ReadOptions) -> Result<LogData, LogError> {
    let map = super::mapped::Mapped::open(path)?;
    let watch = Watch {
        progress: opts.progress.as_ref(),
        map: Some(&map),
    };
    read_bytes_with(&map, path, watch)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The FMT record that defines FMT itself, byte by byte.
    fn fmt_of_fmt() -> Vec<u8> {
        let mut r = vec![0xA3, 0x95, 0x80]; // header, type 128 = FMT
        r.push(0x80); // Type: 128
        r.push(89); // Length: 89 bytes
        r.extend(b"FMT\0"); // Name char[4]
        let mut f = b"BBnNZ".to_vec(); // Format char[16]
        f.resize(16, 0);
        r.extend(f);
        let mut c = b"Type,Length,Name,Format,Columns".to_vec(); // Columns char[64]
        c.resize(64, 0);
        r.extend(c);
        r
    }

    fn fmt(id: u8, len: u8, name: &str, format: &str, cols: &str) -> Vec<u8> {
        let mut r = vec![0xA3, 0x95, 0x80, id, len];
        let pad = |s: &str, n: usize| {
            let mut v = s.as_bytes().to_vec();
            v.resize(n, 0);
            v
        };
        r.extend(pad(name, 4));
        r.extend(pad(format, 16));
        r.extend(pad(cols, 64));
        r
    }

    #[test]
    fn old_log_centidegrees_and_timems_are_scaled_by_the_format() {
        let mut d = fmt_of_fmt();
        assert_eq!(d.len(), 89);
        // ATT of a 3.x log: TimeMS u32, Roll c (int16 centidegrees), Pitch c. 3 + 4 + 2 + 2 = 11.
        d.extend(fmt(30, 11, "ATT", "Icc", "TimeMS,Roll,Pitch"));
        d.extend([0xA3, 0x95, 30]); // ATT header
        d.extend(2500u32.to_le_bytes()); // TimeMS = 2.5 s
        d.extend(4500i16.to_le_bytes()); // Roll = 45.00 deg
        d.extend((-9000i16).to_le_bytes()); // Pitch = -90.00 deg
        let log = read_bytes(&d, Path::new("t.bin"), &ReadOptions::default()).unwrap();
        let roll = log.raw.get(crate::signals::Channel::Roll).unwrap();
        assert_eq!(roll.t[..], [2.5]);
        assert!((roll.y[0] - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        let att = log.streams.iter().find(|s| s.name == "ATT").unwrap();
        assert_eq!((att.count, att.first_s), (1, Some(2.5)));
        assert!(log.warnings.is_empty(), "{:?}", log.warnings);
    }

    #[test]
    fn with_fmtu_the_multiplier_rules_and_the_character_does_not() {
        let mut d = fmt_of_fmt();
        d.extend(fmt(1, 44, "FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds"));
        d.extend(fmt(2, 13, "XYZ", "Qc", "TimeUS,V"));
        // FMTU for type 2: units "s-", mults "F0": V has multiplier '0' (1×), not the c's 0.01.
        d.extend([0xA3, 0x95, 1]);
        d.extend(0u64.to_le_bytes());
        d.push(2);
        let mut u = b"s-".to_vec();
        u.resize(16, 0);
        d.extend(u);
        let mut m = b"F0".to_vec();
        m.resize(16, 0);
        d.extend(m);
        d.extend([0xA3, 0x95, 2]);
        d.extend(1_000_000u64.to_le_bytes());
        d.extend(123i16.to_le_bytes());
        let mut w = Walk::new();
        let mut sink = Sink::default();
        let mut pos = 0;
        while let Some(&id) = d.get(pos + 2) {
            let len = w.length_of(id).unwrap();
            w.record(&mut sink, usize::from(id), pos, &d[pos..pos + len]);
            pos += len;
        }
        assert_eq!(w.scales(2), vec![1e-6, 1.0]);
        assert_eq!(w.records, 5);
    }

    #[test]
    fn copter_3_3_rate_names_and_ev_arming_are_read() {
        // ArduCopter 3.3 RATE: TimeUS,RllDes,Rll,RllOut,PitDes,Pit,PitOut (deg/s, no FMTU);
        // EV: TimeUS,Id (10 armed, 28 not landed, 18 land complete, 11 disarmed)
        let mut d = fmt_of_fmt();
        d.extend(fmt(
            40,
            35,
            "RATE",
            "Qffffff",
            "TimeUS,RllDes,Rll,RllOut,PitDes,Pit,PitOut",
        ));
        d.extend(fmt(41, 12, "EV", "QB", "TimeUS,Id"));
        let ev = |d: &mut Vec<u8>, t: u64, id: u8| {
            d.extend([0xA3, 0x95, 41]);
            d.extend(t.to_le_bytes());
            d.push(id);
        };
        ev(&mut d, 1_000_000, 10);
        ev(&mut d, 2_000_000, 28);
        for k in 0..4u64 {
            d.extend([0xA3, 0x95, 40]);
            d.extend((2_500_000 + k * 10_000).to_le_bytes());
            for v in [10.0f32, 90.0, 0.1, -5.0, 45.0, -0.2] {
                d.extend(v.to_le_bytes());
            }
        }
        ev(&mut d, 3_000_000, 18);
        ev(&mut d, 3_500_000, 11);
        let log = read_bytes(&d, Path::new("c33.bin"), &ReadOptions::default()).unwrap();
        use crate::signals::Channel as C;
        let get = |c: C| log.raw.get(c).map(|s| s.y.clone()).unwrap_or_default();
        assert_eq!(get(C::RollRate).len(), 4);
        assert!((get(C::RollRate)[0] - std::f64::consts::FRAC_PI_2).abs() < 1e-6);
        assert!((get(C::PitchRate)[0] - std::f64::consts::FRAC_PI_4).abs() < 1e-6);
        assert!((get(C::RollCmd)[0] - 0.1).abs() < 1e-6);
        assert!((get(C::PitchRateSp)[0] + 5f64.to_radians()).abs() < 1e-6);
        assert_eq!(
            log.sources[C::RollRate.index()].as_deref(),
            Some("RATE.Rll")
        );
        let f = &log.raw.flight;
        let armed = f.armed.as_ref().unwrap();
        assert_eq!((armed[0].start_s, armed[0].end_s), (1.0, 3.5));
        let flying = f.flying().unwrap();
        assert_eq!(flying.len(), 1);
        assert_eq!((flying[0].start_s, flying[0].end_s), (2.0, 3.0));
    }

    /// FMT + FMTU + one reduced RATE record (`TimeUS,R`) whose R FMTU labels with `unit`.
    fn rate_with_unit(unit: u8) -> Vec<u8> {
        let mut d = fmt_of_fmt();
        d.extend(fmt(1, 44, "FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds"));
        d.extend(fmt(75, 15, "RATE", "Qf", "TimeUS,R")); // 3 + 8 + 4 bytes
        d.extend([0xA3, 0x95, 1]); // FMTU header
        d.extend(0u64.to_le_bytes()); // TimeUS
        d.push(75); // FmtType: RATE
        let mut u = vec![b's', unit]; // UnitIds: TimeUS in s, R in `unit`
        u.resize(16, 0);
        d.extend(u);
        let mut m = b"F0".to_vec(); // MultIds: TimeUS × 1e-6, R × 1
        m.resize(16, 0);
        d.extend(m);
        d.extend([0xA3, 0x95, 75]); // RATE header
        d.extend(2_000_000u64.to_le_bytes()); // TimeUS = 2 s
        d.extend(1.5f32.to_le_bytes()); // R = 1.5 (in `unit`)
        d
    }

    #[test]
    fn the_logged_unit_of_a_mapped_field_is_honoured() {
        use crate::signals::Channel;
        let r = |unit| {
            let log = read_bytes(
                &rate_with_unit(unit),
                Path::new("u.bin"),
                &ReadOptions::default(),
            )
            .unwrap();
            (log.raw.get(Channel::RollRate).unwrap().y[0], log.warnings)
        };
        let (deg_s, w) = r(b'k'); // deg/s: converted to rad/s
        assert!(
            (deg_s - 1.5f64.to_radians()).abs() < 1e-15 && w.is_empty(),
            "{w:?}"
        );
        let (rad_s, w) = r(b'E'); // rad/s: kept
        assert!((rad_s - 1.5).abs() < 1e-15 && w.is_empty(), "{w:?}");
        let (other, w) = r(b'm'); // metres: reported, read as deg/s
        assert!((other - 1.5f64.to_radians()).abs() < 1e-15);
        assert!(
            w.iter()
                .map(ToString::to_string)
                .any(|w| w.contains("RATE.R is logged in `an undefined unit`")),
            "{w:?}"
        );
    }

    #[test]
    fn garbage_between_records_is_skipped_and_counted() {
        let mut d = fmt_of_fmt();
        d.extend(fmt(5, 13, "XYZ", "Qh", "TimeUS,V")); // 3 + 8 + 2 bytes
        let rec = |t: u64| {
            let mut r = vec![0xA3, 0x95, 5];
            r.extend(t.to_le_bytes());
            r.extend(7i16.to_le_bytes());
            r
        };
        d.extend(rec(1));
        d.extend([0xA3, 0x95, 5, 0xA3, 0x00, 0x11]); // a false header, then junk
        d.extend(rec(2));
        d.extend(rec(3));
        let log = read_bytes(&d, Path::new("t.bin"), &ReadOptions::default()).unwrap();
        let x = log.streams.iter().find(|s| s.name == "XYZ").unwrap();
        assert_eq!(x.count, 3);
        assert!(
            log.warnings
                .iter()
                .map(ToString::to_string)
                .any(|w| w.contains("skipped 6 byte(s)")),
            "{:?}",
            log.warnings
        );
    }

    #[test]
    fn a_mapped_message_without_time_is_counted_and_reported() {
        let mut d = fmt_of_fmt();
        d.extend(fmt(30, 7, "ATT", "cc", "Roll,Pitch")); // 3 + 2 + 2 bytes, no time field
        d.extend([0xA3, 0x95, 30, 0x10, 0x00, 0x20, 0x00]); // ATT: Roll 16, Pitch 32
        let log = read_bytes(&d, Path::new("t.bin"), &ReadOptions::default()).unwrap();
        let att = log.streams.iter().find(|s| s.name == "ATT").unwrap();
        assert_eq!((att.count, att.first_s), (1, None));
        assert!(log.raw.get(crate::signals::Channel::Roll).is_none());
        assert!(log
            .warnings
            .iter()
            .map(ToString::to_string)
            .any(|w| w.starts_with("ATT record(s) have no TimeUS")));
    }

    #[test]
    fn every_mapped_message_fits_the_decode_buffer() {
        let names = [
            "ATT", "ANG", "RATE", "SIDD", "SIDS", "MODE", "PIDR", "PIDP", "PIDY", "EV", "ARM",
        ];
        for name in names {
            let m = Message::from_name(name).unwrap();
            assert!(m.fields().len() <= MAX_FIELDS, "{name}");
        }
    }

    #[test]
    fn empty_and_foreign_files_are_errors() {
        assert!(read_bytes(&[], Path::new("e.bin"), &ReadOptions::default()).is_err());
        assert!(read_bytes(
            b"ULog\x01\x12\x35 not dataflash",
            Path::new("x.bin"),
            &ReadOptions::default()
        )
        .is_err());
    }
}
