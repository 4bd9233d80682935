//! DataFlash writing: [`DfWriter`], a record-level writer (FMT definitions and typed records),
//! and [`write()`], which writes a canonical record as an ArduCopter 4.6-style SystemID log (FMT,
//! UNIT, MULT, FMTU, PARM, MODE, ATT, RATE, SIDD, SIDS) that the reader maps back to the same
//! channels within the precision of the format (f32 values, whole-microsecond times).
//! [`write_named`] with [`FieldNames::Copter33`] writes the same flight with the RATE field
//! names of ArduCopter 3.3-3.6 (`RllDes, Rll, RllOut, PitDes, Pit, PitOut`, roll, pitch and yaw only) and
//! no FMTU/UNIT/MULT, as those logs have; the other records are as in the modern log (the
//! excitation stays in SIDD/SIDS, so the two logs tune alike).

use std::collections::BTreeMap;
use std::io::{self, BufWriter, Write};

use super::format::{FieldType, FMT_LEN, FMT_TYPE, HEAD1, HEAD2, HEADER_LEN};
use crate::log::ardupilot::{
    MODE_SYSTEMID, SID_AXIS_MIX_PITCH, SID_AXIS_MIX_ROLL, SID_AXIS_MIX_YAW,
};
use crate::log::number::Number;
use crate::signals::{Channel, Signals};

/// One field value for [`DfWriter::record`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value<'a> {
    /// An unsigned integer (any integer field).
    U(u64),
    /// A signed integer (any integer field).
    I(i64),
    /// A float (float fields; integer fields take it rounded).
    F(f64),
    /// Text (character-array fields; at most the field's size in bytes).
    S(&'a str),
}

fn invalid(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, msg)
}

/// Writes DataFlash records: FMT definitions first, then records of the defined types.
pub struct DfWriter<W: Write> {
    out: W,
    types: Vec<Option<(String, Vec<FieldType>, usize)>>,
    buf: Vec<u8>,
}

fn pad(s: &str, n: usize) -> io::Result<Vec<u8>> {
    if s.len() > n {
        return Err(invalid(format!("`{s}` is longer than {n} bytes")));
    }
    let mut v = s.as_bytes().to_vec();
    v.resize(n, 0);
    Ok(v)
}

impl<W: Write> DfWriter<W> {
    /// A writer that has written the FMT record defining FMT itself.
    ///
    /// # Errors
    /// Whatever `out` returns.
    pub fn new(out: W) -> io::Result<DfWriter<W>> {
        let mut w = DfWriter {
            out,
            types: vec![None; 256],
            buf: Vec::with_capacity(256),
        };
        w.define(FMT_TYPE, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")?;
        Ok(w)
    }

    /// Defines message type `type_id` and writes its FMT record. The record length follows from
    /// the format characters.
    ///
    /// # Errors
    /// `InvalidInput` for an unknown format character, a name over 4 bytes, a format over 16,
    /// columns over 64, a column count that differs from the format, or a record over 255 bytes.
    pub fn define(
        &mut self,
        type_id: u8,
        name: &str,
        format: &str,
        columns: &str,
    ) -> io::Result<()> {
        let types = format
            .bytes()
            .map(|c| {
                FieldType::from_char(c).ok_or_else(|| {
                    invalid(format!(
                        "format character `{}` is not a DataFlash type",
                        c as char
                    ))
                })
            })
            .collect::<io::Result<Vec<_>>>()?;
        if columns.split(',').count() != types.len() {
            return Err(invalid(format!(
                "{name}: format `{format}` has {} fields but columns `{columns}` name {}",
                types.len(),
                columns.split(',').count()
            )));
        }
        let len = HEADER_LEN + types.iter().map(|t| t.size()).sum::<usize>();
        let len8 = u8::try_from(len)
            .map_err(|_| invalid(format!("{name}: a record of {len} bytes is over 255")))?;
        let mut r = vec![HEAD1, HEAD2, FMT_TYPE, type_id, len8];
        r.extend(pad(name, 4)?);
        r.extend(pad(format, 16)?);
        r.extend(pad(columns, 64)?);
        debug_assert_eq!(r.len(), FMT_LEN);
        // FMT itself is written once, by `new`.
        if type_id != FMT_TYPE || self.types[usize::from(FMT_TYPE)].is_none() {
            self.out.write_all(&r)?;
        }
        self.types[usize::from(type_id)] = Some((name.to_string(), types, len));
        Ok(())
    }

    /// Writes one record of a defined type, values in format order.
    ///
    /// # Errors
    /// `InvalidInput` for an undefined type, a wrong number of values, a value that does not fit
    /// its field (out of range, text into a number, too long); otherwise whatever `out` returns.
    pub fn record(&mut self, type_id: u8, values: &[Value<'_>]) -> io::Result<()> {
        let Some((name, types, len)) = &self.types[usize::from(type_id)] else {
            return Err(invalid(format!("message type {type_id} is not defined")));
        };
        if values.len() != types.len() {
            return Err(invalid(format!(
                "{name} takes {} values, {} given",
                types.len(),
                values.len()
            )));
        }
        self.buf.clear();
        self.buf.extend([HEAD1, HEAD2, type_id]);
        for (ty, v) in types.iter().zip(values) {
            encode(&mut self.buf, *ty, *v).map_err(|m| invalid(format!("{name}: {m}")))?;
        }
        debug_assert_eq!(self.buf.len(), *len);
        self.out.write_all(&self.buf)
    }

    /// The underlying writer.
    pub fn into_inner(self) -> W {
        self.out
    }

    /// The underlying writer, mutable (to flush it).
    pub fn get_mut(&mut self) -> &mut W {
        &mut self.out
    }
}

fn int_of(v: Value<'_>) -> Result<i128, String> {
    match v {
        Value::U(u) => Ok(i128::from(u)),
        Value::I(i) => Ok(i128::from(i)),
        Value::F(f) if f.is_finite() && f.abs() < 1.8e19 => Ok(f.round() as i128),
        Value::F(f) => Err(format!("{f} is not an integer")),
        Value::S(s) => Err(format!("text `{s}` for a number field")),
    }
}

fn float_of(v: Value<'_>) -> Result<f64, String> {
    match v {
        Value::U(u) => Ok(u as f64),
        Value::I(i) => Ok(i as f64),
        Value::F(f) => Ok(f),
        Value::S(s) => Err(format!("text `{s}` for a number field")),
    }
}

fn encode(buf: &mut Vec<u8>, ty: FieldType, v: Value<'_>) -> Result<(), String> {
    macro_rules! int {
        ($t:ty) => {{
            let i = int_of(v)?;
            let x =
                <$t>::try_from(i).map_err(|_| format!("{i} does not fit {}", stringify!($t)))?;
            buf.extend(x.to_le_bytes());
        }};
    }
    match (ty, ty.stored()) {
        (_, Some(Number::I8)) => int!(i8),
        (_, Some(Number::U8)) => int!(u8),
        (_, Some(Number::I16)) => int!(i16),
        (_, Some(Number::U16)) => int!(u16),
        (_, Some(Number::I32)) => int!(i32),
        (_, Some(Number::U32)) => int!(u32),
        (_, Some(Number::I64)) => int!(i64),
        (_, Some(Number::U64)) => int!(u64),
        (_, Some(Number::F32)) => buf.extend((float_of(v)? as f32).to_le_bytes()),
        (_, Some(Number::F64)) => buf.extend(float_of(v)?.to_le_bytes()),
        (FieldType::F16, None) => return Err("writing half floats is not supported".into()),
        (FieldType::Char4 | FieldType::Char16 | FieldType::Char64, None) => {
            let Value::S(s) = v else {
                return Err(format!("a number for a text field: {v:?}"));
            };
            buf.extend(pad(s, ty.size()).map_err(|e| e.to_string())?);
        }
        (_, None) => {
            let Value::S(s) = v else {
                return Err("int16[32] arrays are written as 64 raw bytes of text".into());
            };
            buf.extend(pad(s, 64).map_err(|e| e.to_string())?);
        }
    }
    Ok(())
}

// Type ids as ArduCopter 4.6 numbers them.
const SIDD: u8 = 9;
const SIDS: u8 = 10;
const PARM: u8 = 32;
const ATT: u8 = 72;
const RATE: u8 = 75;
const FMTU: u8 = 118;
const UNIT: u8 = 119;
const MULT: u8 = 120;
const MODE: u8 = 122;

/// The RATE layout of ArduCopter 3.3-3.6: floats as today, the older names, roll, pitch and
/// yaw only (the names fill the 64-byte column list).
const RATE_COPTER33: (&str, &str) = (
    "Qfffffffff",
    "TimeUS,RllDes,Rll,RllOut,PitDes,Pit,PitOut,YawDes,Yaw,YawOut",
);
/// Fields of the modern RATE the 3.3 layout leaves out (ADes, A, AOut, AOutSlew).
const RATE_COPTER33_FEWER: usize = 4;

/// Which generation of field names [`write_named`] writes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FieldNames {
    /// ArduCopter 4.x (`RATE` `RDes, R, ROut, …`, with FMTU/UNIT/MULT).
    #[default]
    Modern,
    /// ArduCopter 3.3-3.6 (`RATE` `RllDes, Rll, RllOut, PitDes, Pit, PitOut`, no FMTU).
    Copter33,
}

/// The flight mode written around SystemID runs (ALT_HOLD, where SystemID is usually entered).
const BASE_MODE: u8 = 2;
/// Zero runs shorter than this inside one excitation are bridged (METHOD §4).
const BRIDGE_S: f64 = 0.5;

/// (type, name, format, columns, unit ids, multiplier ids), ArduCopter 4.6 layouts.
const TYPES: [(u8, &str, &str, &str, &str, &str); 9] = [
    (UNIT, "UNIT", "QbZ", "TimeUS,Id,Label", "s--", "F--"),
    (MULT, "MULT", "Qbd", "TimeUS,Id,Mult", "s--", "F--"),
    (
        FMTU,
        "FMTU",
        "QBNN",
        "TimeUS,FmtType,UnitIds,MultIds",
        "s---",
        "F---",
    ),
    (
        PARM,
        "PARM",
        "QNff",
        "TimeUS,Name,Value,Default",
        "s---",
        "F---",
    ),
    (
        MODE,
        "MODE",
        "QMBB",
        "TimeUS,Mode,ModeNum,Rsn",
        "s---",
        "F---",
    ),
    (
        ATT,
        "ATT",
        "QffffffB",
        "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,AEKF",
        "sddddhh-",
        "F000000-",
    ),
    (
        RATE,
        "RATE",
        "Qfffffffffffff",
        "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut,AOutSlew",
        "skk-kk-kk-oo--",
        "F?????????BB--",
    ),
    (
        SIDD,
        "SIDD",
        "Qfffffffff",
        "TimeUS,Time,Targ,F,Gx,Gy,Gz,Ax,Ay,Az",
        "ss-zkkkooo",
        "F---------",
    ),
    (
        SIDS,
        "SIDS",
        "QBfffffff",
        "TimeUS,Ax,Mag,FSt,FSp,TFin,TC,TR,TFout",
        "s--ssssss",
        "F--------",
    ),
];

const UNITS: [(u8, &str); 7] = [
    (b'-', ""),
    (b's', "s"),
    (b'd', "deg"),
    (b'h', "degheading"),
    (b'k', "deg/s"),
    (b'o', "m/s/s"),
    (b'z', "Hz"),
];

const MULTS: [(u8, f64); 5] = [
    (b'-', 0.0),
    (b'?', 1.0),
    (b'0', 1.0),
    (b'B', 1e-2),
    (b'F', 1e-6),
];

/// One SystemID run: sample indices `first..=last` of excitation channel `exc`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Run {
    exc: Channel,
    first: usize,
    last: usize,
}

impl Run {
    /// The SID_AXIS of the run (mixer roll, pitch or yaw).
    fn sid_axis(self) -> u8 {
        match self.exc {
            Channel::RollExc => SID_AXIS_MIX_ROLL,
            Channel::PitchExc => SID_AXIS_MIX_PITCH,
            _ => SID_AXIS_MIX_YAW,
        }
    }

    /// `roll`, `pitch` or `yaw`.
    fn axis_name(self) -> &'static str {
        self.exc.name().trim_end_matches("_exc")
    }
}

/// The excitation spans of one excitation channel: first to last non-zero sample, zero runs
/// under 0.5 s bridged (none when the record lacks the channel).
fn runs_of(s: &Signals, axis: Channel) -> Vec<Run> {
    let x = s.get(axis);
    let mut runs: Vec<Run> = Vec::new();
    for (k, v) in x.iter().enumerate() {
        if *v == 0.0 {
            continue;
        }
        let t = s.time_s.get(k).copied().unwrap_or(0.0);
        match runs.last_mut() {
            Some(r)
                if t - s.time_s.get(r.last).copied().unwrap_or(f64::NEG_INFINITY) < BRIDGE_S =>
            {
                r.last = k
            }
            _ => runs.push(Run {
                exc: axis,
                first: k,
                last: k,
            }),
        }
    }
    runs
}

/// UNIT, MULT and FMTU: the units and multipliers of every field (ArduCopter 3.7 and later).
fn write_units<W: Write>(w: &mut DfWriter<W>, t0: u64) -> io::Result<()> {
    for (id, label) in UNITS {
        w.record(
            UNIT,
            &[Value::U(t0), Value::I(i64::from(id)), Value::S(label)],
        )?;
    }
    for (id, m) in MULTS {
        w.record(MULT, &[Value::U(t0), Value::I(i64::from(id)), Value::F(m)])?;
    }
    for (id, _, _, _, units, mults) in TYPES {
        w.record(
            FMTU,
            &[
                Value::U(t0),
                Value::U(u64::from(id)),
                Value::S(units),
                Value::S(mults),
            ],
        )?;
    }
    Ok(())
}

/// Writes a canonical record as a DataFlash SystemID log: FMT, UNIT, MULT, FMTU, the parameters
/// as PARM, MODE (ALT_HOLD, and SystemID = 25 around each excitation), one RATE and one ATT per
/// sample, and per excitation span a SIDS (axis 10 for roll, 11 for pitch, 12 for yaw) and one SIDD per
/// sample with `Targ` = the excitation. Angles are written in degrees and rates in deg/s as
/// ArduPilot logs them, values as f32, times as whole microseconds.
///
/// # Errors
/// `InvalidInput` when a time is negative or not finite, channel lengths differ from `time_s`,
/// or two axes' excitations overlap (a SystemID run excites one axis; write CSV instead);
/// otherwise whatever `out` returns.
pub fn write<W: Write>(s: &Signals, params: &BTreeMap<String, f64>, out: W) -> io::Result<()> {
    write_named(s, params, out, FieldNames::Modern)
}

/// [`write()`] with the field names of `names` (see the module doc).
///
/// # Errors
/// As [`write()`].
pub fn write_named<W: Write>(
    s: &Signals,
    params: &BTreeMap<String, f64>,
    out: W,
    names: FieldNames,
) -> io::Result<()> {
    let t_us = checked_times(s)?;
    let runs = excitation_runs(s)?;
    let mut w = DfWriter::new(BufWriter::with_capacity(1 << 16, out))?;
    let old = names == FieldNames::Copter33;
    write_head(&mut w, &t_us, params, old)?;
    let mut next_run = runs.iter().peekable();
    let mut active: Option<Run> = None;
    for (k, &t) in t_us.iter().enumerate() {
        if let Some(r) = active {
            if k > r.last {
                write_mode(&mut w, t, BASE_MODE)?;
                active = None;
            }
        }
        if let Some(r) = next_run.next_if(|r| r.first == k) {
            write_run_start(&mut w, s, r, t)?;
            active = Some(*r);
        }
        write_sample(&mut w, s, k, t, old, active)?;
    }
    w.into_inner().flush()
}

/// The times of `s` as whole microseconds, once every channel is checked to be as long.
fn checked_times(s: &Signals) -> io::Result<Vec<u64>> {
    let n = s.len();
    if let Some(c) = s.channels().find(|&c| s.get(c).len() != n) {
        return Err(invalid(format!(
            "channel {} has {} samples but time_s has {n}",
            c.name(),
            s.get(c).len()
        )));
    }
    let mut t_us = Vec::with_capacity(n);
    for &t in &s.time_s {
        if !(0.0..1.8e13).contains(&t) {
            return Err(invalid(format!(
                "time {t} s cannot be written as TimeUS (it must be finite and not negative)"
            )));
        }
        t_us.push((t * 1e6).round() as u64);
    }
    Ok(t_us)
}

/// The excitation runs of both axes in time order; an error when two overlap.
fn excitation_runs(s: &Signals) -> io::Result<Vec<Run>> {
    let mut runs = runs_of(s, Channel::RollExc);
    runs.extend(runs_of(s, Channel::PitchExc));
    runs.extend(runs_of(s, Channel::YawExc));
    runs.sort_by_key(|r| r.first);
    for w in runs.windows(2) {
        if let [a, b] = w {
            if b.first <= a.last {
                return Err(invalid(format!(
                    "{} excitation ({:.3}–{:.3} s) overlaps {} excitation ({:.3}–{:.3} s); a DataFlash SystemID run excites one axis at a time, so write this record as CSV",
                    a.axis_name(),
                    s.time_s.get(a.first).copied().unwrap_or(0.0),
                    s.time_s.get(a.last).copied().unwrap_or(0.0),
                    b.axis_name(),
                    s.time_s.get(b.first).copied().unwrap_or(0.0),
                    s.time_s.get(b.last).copied().unwrap_or(0.0),
                )));
            }
        }
    }
    Ok(runs)
}

/// FMT of every type, the units (not in the old layout), the parameters and the first MODE.
fn write_head<W: Write>(
    w: &mut DfWriter<W>,
    t_us: &[u64],
    params: &BTreeMap<String, f64>,
    old: bool,
) -> io::Result<()> {
    for (id, name, fmt, cols, _, _) in TYPES {
        match id {
            RATE if old => w.define(id, name, RATE_COPTER33.0, RATE_COPTER33.1)?,
            UNIT | MULT | FMTU if old => {}
            _ => w.define(id, name, fmt, cols)?,
        }
    }
    let t0 = t_us.first().copied().unwrap_or(0);
    if !old {
        write_units(w, t0)?;
    }
    for (name, v) in params {
        w.record(
            PARM,
            &[Value::U(t0), Value::S(name), Value::F(*v), Value::F(*v)],
        )?;
    }
    write_mode(w, t0, BASE_MODE)
}

/// A MODE record: mode `m` at `t` µs.
fn write_mode<W: Write>(w: &mut DfWriter<W>, t: u64, m: u8) -> io::Result<()> {
    w.record(
        MODE,
        &[
            Value::U(t),
            Value::U(u64::from(m)),
            Value::U(u64::from(m)),
            Value::U(1),
        ],
    )
}

/// The start of a SystemID run at `t` µs: its SIDS (axis, magnitude, duration) and MODE 25.
fn write_run_start<W: Write>(w: &mut DfWriter<W>, s: &Signals, r: &Run, t: u64) -> io::Result<()> {
    let ax = r.sid_axis();
    let span = r.first..=r.last;
    let mag = s
        .get(r.exc)
        .get(span.clone())
        .map_or(0.0, |x| x.iter().fold(0.0f64, |m, v| m.max(v.abs())));
    let dur = s.time_s.get(r.last).copied().unwrap_or(0.0)
        - s.time_s.get(r.first).copied().unwrap_or(0.0);
    w.record(
        SIDS,
        &[
            Value::U(t),
            Value::U(u64::from(ax)),
            Value::F(mag),
            Value::F(0.0),
            Value::F(0.0),
            Value::F(0.0),
            Value::F(0.0),
            Value::F(dur),
            Value::F(0.0),
        ],
    )?;
    write_mode(w, t, MODE_SYSTEMID)
}

/// Sample `k` at `t` µs: RATE and ATT, and SIDD inside the run `active`.
fn write_sample<W: Write>(
    w: &mut DfWriter<W>,
    s: &Signals,
    k: usize,
    t: u64,
    old: bool,
    active: Option<Run>,
) -> io::Result<()> {
    let deg = |x: f64| x.to_degrees();
    let ch = |c: Channel, k: usize| s.get(c).get(k).copied().unwrap_or(0.0);
    // ArduPilot logs headings in degrees, 0-360
    let heading = |c: Channel, k: usize| deg(ch(c, k)).rem_euclid(360.0);
    use Channel as C;
    let rate = [
        Value::U(t),
        Value::F(deg(ch(C::RollRateSp, k))),
        Value::F(deg(ch(C::RollRate, k))),
        Value::F(ch(C::RollCmd, k)),
        Value::F(deg(ch(C::PitchRateSp, k))),
        Value::F(deg(ch(C::PitchRate, k))),
        Value::F(ch(C::PitchCmd, k)),
        Value::F(deg(ch(C::YawRateSp, k))),
        Value::F(deg(ch(C::YawRate, k))),
        Value::F(ch(C::YawCmd, k)),
        Value::F(0.0),
        Value::F(0.0),
        Value::F(0.0),
        Value::F(0.0),
    ];
    let fields = rate.len() - if old { RATE_COPTER33_FEWER } else { 0 };
    w.record(RATE, &rate[..fields])?;
    w.record(
        ATT,
        &[
            Value::U(t),
            Value::F(deg(ch(C::RollSp, k))),
            Value::F(deg(ch(C::Roll, k))),
            Value::F(deg(ch(C::PitchSp, k))),
            Value::F(deg(ch(C::Pitch, k))),
            Value::F(heading(C::YawSp, k)),
            Value::F(heading(C::Yaw, k)),
            Value::U(3),
        ],
    )?;
    if let Some(r) = active {
        let since =
            s.time_s.get(k).copied().unwrap_or(0.0) - s.time_s.get(r.first).copied().unwrap_or(0.0);
        w.record(
            SIDD,
            &[
                Value::U(t),
                Value::F(since),
                Value::F(ch(r.exc, k)),
                Value::F(0.0),
                Value::F(deg(ch(C::RollRate, k))),
                Value::F(deg(ch(C::PitchRate, k))),
                Value::F(deg(ch(C::YawRate, k))),
                Value::F(0.0),
                Value::F(0.0),
                Value::F(0.0),
            ],
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_is_header_then_little_endian_fields() {
        let mut w = DfWriter::new(Vec::new()).unwrap();
        w.define(5, "XY", "QhfN", "TimeUS,A,B,C").unwrap();
        let before = w.get_mut().len();
        assert_eq!(before, 2 * 89);
        w.record(
            5,
            &[Value::U(258), Value::I(-2), Value::F(1.5), Value::S("ab")],
        )
        .unwrap();
        let out = w.into_inner();
        let rec = &out[before..];
        let mut want = vec![0xA3, 0x95, 5]; // header, type 5
        want.extend([2, 1, 0, 0, 0, 0, 0, 0]); // TimeUS = 258, u64 LE
        want.extend([0xFE, 0xFF]); // A = -2, i16 LE
        want.extend([0, 0, 0xC0, 0x3F]); // B = 1.5f32 LE
        want.extend(b"ab"); // C, char[16] NUL-padded
        want.extend([0; 14]);
        assert_eq!(rec, &want[..]);
    }

    #[test]
    fn values_that_do_not_fit_are_refused() {
        let mut w = DfWriter::new(Vec::new()).unwrap();
        w.define(5, "XY", "Bn", "A,B").unwrap();
        assert!(w.record(5, &[Value::I(256), Value::S("x")]).is_err());
        assert!(w.record(5, &[Value::I(1), Value::S("toolong")]).is_err());
        assert!(w.record(5, &[Value::I(1)]).is_err());
        assert!(w.record(6, &[]).is_err());
        assert!(w.define(7, "BAD", "Qx", "A,B").is_err());
        assert!(w.define(7, "BAD", "Q", "A,B").is_err());
    }

    #[test]
    fn overlapping_excitation_is_refused() {
        let mut s = Signals::zeros(10, 0.004, 1.0);
        s.get_mut(crate::signals::Channel::RollExc)[3] = 0.1;
        s.get_mut(crate::signals::Channel::PitchExc)[3] = 0.1;
        let e = write(&s, &BTreeMap::new(), Vec::new()).unwrap_err();
        assert!(e.to_string().contains("overlaps"), "{e}");
    }
}
