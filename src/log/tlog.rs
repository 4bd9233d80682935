//! MAVLink telemetry logs (.tlog): the framing, a reader that maps them onto the canonical
//! channels (through [`super::mavlink_map`]) and a writer for `vrft sim --format tlog`.
//!
//! A tlog is what a ground station records: each MAVLink frame as it came off the link, preceded
//! by an 8-byte big-endian timestamp in microseconds (the recording computer's clock, Unix time
//! for QGroundControl and MAVProxy). The `mavlink` crate decodes payloads but has no tlog
//! framing, so it is here, in [`FrameReader`]:
//!
//! ```text
//! record   = timestamp_us:u64be  frame
//! frame v1 = 0xFE len seq sysid compid msgid:u8            payload[len] crc:u16le
//! frame v2 = 0xFD len incompat compat seq sysid compid msgid:u24le payload[len] crc:u16le [signature:13]
//! ```
//!
//! The CRC is X.25 (MCRF4XX) over every byte after the magic up to the payload's end, then the
//! message's CRC_EXTRA byte from the ardupilotmega dialect. MAVLink 2 senders trim trailing zero
//! bytes of the payload; the decoder pads them back. Signed frames (incompat bit 0) carry 13
//! more bytes; the signature is not checked (the key is not in the log).
//!
//! Resynchronisation: where a record does not parse (no magic after the timestamp, a bad CRC,
//! a frame that runs past the end of the file) the reader looks for the next byte that can be
//! a magic eight bytes into a record and tries again there (in constant time per byte: the
//! scan's CRCs come from a window of running CRC states, and a failed candidate inside a run of
//! one byte value decides the run; [`WindowCrc`], [`FrameReader::past_run`]). Every byte passed over is counted,
//! as is every bad CRC seen at a position where a record was expected (a bad CRC on a candidate
//! found while scanning garbage is just garbage). Frames whose id is outside the dialect have no
//! known CRC_EXTRA: they are accepted, as `UNKNOWN_<id>`, when one of the 256 possible extras
//! gives the CRC and the next record starts right after them, and not decoded.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::Path;

use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};
use mavlink::{MavlinkVersion, Message};

use super::mavlink_map::{self, MavlinkMapper, RateNeeds};
use super::{LogData, LogError, ReadOptions, StreamInfo};
use crate::signals::{Channel, Signals};
use crate::warning::Warning;

/// MAVLink 1 frame start.
pub const MAGIC_V1: u8 = 0xFE;
/// MAVLink 2 frame start.
pub const MAGIC_V2: u8 = 0xFD;
/// Bytes of the record timestamp before each frame.
pub const TIMESTAMP_LEN: usize = 8;
const V1_HEADER: usize = 6; // magic, len, seq, sysid, compid, msgid
const V2_HEADER: usize = 10; // magic, len, incompat, compat, seq, sysid, compid, msgid ×3
const CRC_LEN: usize = 2;
/// Length of a MAVLink 2 signature block.
pub const SIGNATURE_LEN: usize = 13;
/// The incompat flag that says a MAVLink 2 frame is signed.
pub const INCOMPAT_SIGNED: u8 = 0x01;

const fn crc_tables() -> [[u16; 256]; 4] {
    // T[0] is the table form of the MCRF4XX byte step MAVLink uses (reflected poly 0x8408);
    // T[k][i] is the state after byte i then k zero bytes, for four bytes per step.
    let mut t = [[0u16; 256]; 4];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u16;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0x8408
            } else {
                c >> 1
            };
            k += 1;
        }
        t[0][i] = c;
        i += 1;
    }
    let mut k = 1;
    while k < 4 {
        let mut i = 0;
        while i < 256 {
            let prev = t[k - 1][i];
            t[k][i] = (prev >> 8) ^ t[0][(prev & 0xFF) as usize];
            i += 1;
        }
        k += 1;
    }
    t
}

static CRC_TABLES: [[u16; 256]; 4] = crc_tables();

/// Bit `v` is set when `v` is an entry of `CRC_TABLES[0]`: the last CRC step
/// `(c >> 8) ^ T0[(c as u8) ^ extra]` can give `stored` for some CRC_EXTRA exactly when
/// `stored ^ (c >> 8)` is an entry (the index runs over all 256 values as the extra does).
const fn table_image() -> [u64; 1024] {
    let t = crc_tables();
    let mut bits = [0u64; 1024];
    let mut i = 0;
    while i < 256 {
        let v = t[0][i] as usize;
        bits[v / 64] |= 1 << (v % 64);
        i += 1;
    }
    bits
}

static TABLE_IMAGE: [u64; 1024] = table_image();

/// True when some CRC_EXTRA byte, added to the running CRC `partial`, gives `stored`.
#[inline]
fn some_extra_matches(partial: u16, stored: u16) -> bool {
    let v = usize::from(stored ^ (partial >> 8));
    TABLE_IMAGE
        .get(v / 64)
        .is_some_and(|w| w >> (v % 64) & 1 != 0)
}

/// The longest span a frame's CRC covers: a MAVLink 2 header after the magic, 255 payload bytes.
const MAX_CRC_SPAN: usize = V2_HEADER - 1 + 255;

/// `SHIFT[n]` is the CRC register map of `n` zero-state steps, split by byte: the state `x`
/// after `n` more bytes, with those bytes' own effect left out, is
/// `SHIFT[n][0][x & 0xFF] ^ SHIFT[n][1][x >> 8]` (the byte step is linear in the state).
fn shift_tables() -> &'static [[[u16; 256]; 2]] {
    static SHIFT: std::sync::OnceLock<Vec<[[u16; 256]; 2]>> = std::sync::OnceLock::new();
    SHIFT.get_or_init(|| {
        let step = |c: u16| (c >> 8) ^ CRC_TABLES[0][usize::from(c as u8)];
        let mut out = Vec::with_capacity(MAX_CRC_SPAN + 1);
        let mut cur = [[0u16; 256]; 2];
        for i in 0..256u16 {
            cur[0][usize::from(i)] = i;
            cur[1][usize::from(i)] = i << 8;
        }
        out.push(cur);
        for _ in 0..MAX_CRC_SPAN {
            for half in &mut cur {
                for v in half.iter_mut() {
                    *v = step(*v);
                }
            }
            out.push(cur);
        }
        out
    })
}

/// Positions of running CRC states kept by [`WindowCrc`] (a power of two above the longest
/// frame record).
const RING: usize = 512;

/// The CRC of any span of the buffer in constant time, for the scan through garbage, where
/// every byte can start a candidate frame: the CRC step is affine in (state, byte), so with
/// `S(i)` the state after the bytes from some origin up to `i` starting from zero,
/// `crc(a..b) = A^(b-a)(0xFFFF ^ S(a)) ^ S(b)` where `A^n` is `n` zero-state steps
/// ([`shift_tables`]). `S` is kept for the last [`RING`] positions and extended byte by byte,
/// so each byte of the file is stepped once however many candidates cover it.
struct WindowCrc {
    states: Box<[u16; RING]>,
    /// `S` is known for `lo..=hi`.
    lo: usize,
    hi: usize,
}

impl WindowCrc {
    fn new() -> WindowCrc {
        WindowCrc {
            states: Box::new([0; RING]),
            lo: 0,
            hi: 0,
        }
    }

    /// The MAVLink CRC (from 0xFFFF) of `buf[a..b]`; `b - a` at most [`MAX_CRC_SPAN`] and `a`
    /// not before the `a` of an earlier call (else it is recomputed from `a`).
    fn crc(&mut self, buf: &[u8], a: usize, b: usize) -> Option<u16> {
        let shift = shift_tables().get(b.checked_sub(a)?)?;
        if b > buf.len() {
            return None;
        }
        if a > self.hi || a < self.lo.max((self.hi + 1).saturating_sub(RING)) {
            self.lo = a;
            self.hi = a;
            self.states[a % RING] = 0;
        }
        if b > self.hi {
            let mut s = self.states[self.hi % RING];
            for &byte in buf.get(self.hi..b)? {
                s = crc_accumulate(s, byte);
                self.hi += 1;
                self.states[self.hi % RING] = s;
            }
        }
        // a and b are both within the last RING positions (b - a < RING).
        let x = 0xFFFF ^ self.states[a % RING];
        Some(shift[0][usize::from(x as u8)] ^ shift[1][usize::from(x >> 8)] ^ self.states[b % RING])
    }
}

/// Adds one byte to a running MAVLink (X.25 / MCRF4XX) CRC.
#[inline]
pub fn crc_accumulate(crc: u16, b: u8) -> u16 {
    (crc >> 8) ^ CRC_TABLES[0][usize::from((crc as u8) ^ b)]
}

/// The MAVLink CRC of `bytes` (without CRC_EXTRA), starting from 0xFFFF. Four bytes per step:
/// the 16-bit state folds into the first two, and each byte's effect is looked up by how many
/// bytes follow it in the step.
pub fn crc16(bytes: &[u8]) -> u16 {
    let [t0, t1, t2, t3] = &CRC_TABLES;
    let mut crc: u16 = 0xFFFF;
    let mut chunks = bytes.chunks_exact(4);
    for c in &mut chunks {
        if let &[b0, b1, b2, b3] = c {
            let x = crc ^ u16::from_le_bytes([b0, b1]);
            crc = t3[usize::from(x as u8)]
                ^ t2[usize::from(x >> 8)]
                ^ t1[usize::from(b2)]
                ^ t0[usize::from(b3)];
        }
    }
    chunks
        .remainder()
        .iter()
        .fold(crc, |c, &b| crc_accumulate(c, b))
}

/// CRC_EXTRA and name of a message id in the ardupilotmega dialect, cached.
struct Dialect {
    // 0 = not looked up, 1 = not in the dialect, 2 = known
    state: Vec<u8>,
    extra: Vec<u8>,
    name: Vec<&'static str>,
    wide: HashMap<u32, Option<(u8, &'static str)>>,
    /// The last id looked up in `wide` (the scan through garbage asks for one id again and again).
    last_wide: Option<(u32, Option<(u8, &'static str)>)>,
}

const DENSE_IDS: usize = 1 << 16;

fn look_up(id: u32) -> Option<(u8, &'static str)> {
    MavMessage::default_message_from_id(id).map(|m| (MavMessage::extra_crc(id), m.message_name()))
}

impl Dialect {
    fn new() -> Dialect {
        Dialect {
            state: vec![0; DENSE_IDS],
            extra: vec![0; DENSE_IDS],
            name: vec![""; DENSE_IDS],
            wide: HashMap::new(),
            last_wide: None,
        }
    }

    #[inline]
    fn info(&mut self, id: u32) -> Option<(u8, &'static str)> {
        let i = id as usize;
        match self.state.get(i).copied() {
            Some(2) => Some((*self.extra.get(i)?, *self.name.get(i)?)),
            Some(1) => None,
            Some(_) => {
                let r = look_up(id);
                if let (Some(s), Some(e), Some(n)) = (
                    self.state.get_mut(i),
                    self.extra.get_mut(i),
                    self.name.get_mut(i),
                ) {
                    match r {
                        Some((x, name)) => {
                            *s = 2;
                            *e = x;
                            *n = name;
                        }
                        None => *s = 1,
                    }
                }
                r
            }
            None => match self.last_wide {
                Some((last, r)) if last == id => r,
                _ => {
                    let r = *self.wide.entry(id).or_insert_with(|| look_up(id));
                    self.last_wide = Some((id, r));
                    r
                }
            },
        }
    }
}

/// One frame found in a tlog.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame<'a> {
    /// Byte offset of the record (its timestamp) in the file.
    pub offset: usize,
    /// Record timestamp, µs (recording computer's clock).
    pub time_us: u64,
    /// MAVLink 1 or 2.
    pub version: MavlinkVersion,
    /// MAVLink 2 incompat flags (0 for MAVLink 1).
    pub incompat_flags: u8,
    /// Packet sequence number.
    pub seq: u8,
    /// Sender system id.
    pub sysid: u8,
    /// Sender component id.
    pub compid: u8,
    /// Message id.
    pub msgid: u32,
    /// Payload as sent (MAVLink 2: trailing zeros trimmed).
    pub payload: &'a [u8],
    /// Message name, None for an id outside the ardupilotmega dialect.
    pub name: Option<&'static str>,
    /// Bytes of the whole record, timestamp and signature included.
    pub record_len: usize,
}

impl Frame<'_> {
    /// True when the frame carries a MAVLink 2 signature.
    pub fn signed(&self) -> bool {
        self.incompat_flags & INCOMPAT_SIGNED != 0
    }
}

/// What the framing noticed, for the warnings.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameStats {
    /// Frames with a valid CRC.
    pub frames: u64,
    /// Records at an expected position whose CRC did not match.
    pub bad_crc: u64,
    /// Bytes passed over while resynchronising.
    pub skipped_bytes: u64,
    /// Runs of skipped bytes.
    pub skipped_runs: u64,
    /// Offset of the first skipped byte.
    pub first_skip: Option<usize>,
    /// Valid frames with an id outside the dialect.
    pub unknown_id_frames: u64,
    /// Signed MAVLink 2 frames.
    pub signed_frames: u64,
    /// Frames with incompat flags other than signing (not decoded).
    pub unsupported_flags: u64,
    /// Where the file ends inside a record that was expected there: (offset, bytes present).
    pub cut: Option<(usize, usize)>,
}

enum Miss {
    NotAFrame,
    Incomplete,
}

/// Iterates over the frames of an in-memory tlog, resynchronising after garbage (module doc).
/// Does no I/O.
pub struct FrameReader<'a> {
    buf: &'a [u8],
    pos: usize,
    in_sync: bool,
    in_run: bool,
    stats: FrameStats,
    dialect: Dialect,
    window: WindowCrc,
    /// The last run of one byte value measured by [`FrameReader::past_run`]: (value, end).
    run: (u8, usize),
    /// Accept a frame of a known id at an expected position without its CRC: only for a file
    /// another reader has found to be one unbroken chain of valid frames ([`read_bytes`]).
    trust_crc: bool,
}

/// Bytes that decide whether a record starts at a position: the longest record (signed
/// MAVLink 2, 255 payload bytes) and the magic of the next one (which an unknown id needs).
const DECIDING_SPAN: usize =
    TIMESTAMP_LEN + V2_HEADER + 255 + CRC_LEN + SIGNATURE_LEN + TIMESTAMP_LEN + 1;

impl<'a> FrameReader<'a> {
    /// A reader over a whole tlog.
    pub fn new(buf: &'a [u8]) -> FrameReader<'a> {
        FrameReader {
            buf,
            pos: 0,
            in_sync: true,
            in_run: false,
            stats: FrameStats::default(),
            dialect: Dialect::new(),
            window: WindowCrc::new(),
            run: (0, 0),
            trust_crc: false,
        }
    }

    /// A reader that takes the CRC of every frame of a known id at an expected position as
    /// right (see `trust_crc`): the frames of [`FrameReader::new`] on a clean file.
    fn trusting(buf: &'a [u8]) -> FrameReader<'a> {
        FrameReader {
            trust_crc: true,
            ..FrameReader::new(buf)
        }
    }

    /// True when the frames are one unbroken chain from the first byte to the last: no bad
    /// CRC, no byte passed over, no cut record (so a trusting reader gives the same frames).
    fn clean(&self) -> bool {
        let s = &self.stats;
        s.bad_crc == 0 && s.skipped_bytes == 0 && s.cut.is_none() && self.pos >= self.buf.len()
    }

    /// What the framing has noticed so far.
    pub fn stats(&self) -> &FrameStats {
        &self.stats
    }

    /// The first start after `p` that a failed candidate at `p` does not decide: a candidate is
    /// decided by the [`DECIDING_SPAN`] bytes from it, so inside a run of one byte value every
    /// start whose span lies in the run fails as `p` did (all-0xFD or all-0xFE input is one
    /// such run). Elsewhere `p + 1`.
    fn past_run(&mut self, p: usize) -> usize {
        let buf = self.buf;
        let Some(&v) = buf.get(p) else {
            return p + 1;
        };
        if buf.get(p + DECIDING_SPAN - 1) != Some(&v) {
            return p + 1;
        }
        let end = if self.run.0 == v && p < self.run.1 {
            self.run.1
        } else {
            let rest = buf.get(p..).unwrap_or_default();
            let end = p + rest.iter().position(|&b| b != v).unwrap_or(rest.len());
            self.run = (v, end);
            end
        };
        // The candidates p..=end - DECIDING_SPAN see the same bytes.
        (end + 1).saturating_sub(DECIDING_SPAN).max(p + 1)
    }

    fn is_magic(b: u8) -> bool {
        b == MAGIC_V1 || b == MAGIC_V2
    }

    fn try_frame(&mut self, p: usize) -> Result<Frame<'a>, Miss> {
        let buf = self.buf;
        let b = buf.get(p..).ok_or(Miss::NotAFrame)?;
        let magic = *b.get(TIMESTAMP_LEN).ok_or(Miss::Incomplete)?;
        let v2 = match magic {
            MAGIC_V1 => false,
            MAGIC_V2 => true,
            _ => return Err(Miss::NotAFrame),
        };
        let hdr = if v2 { V2_HEADER } else { V1_HEADER };
        let h = b
            .get(TIMESTAMP_LEN..TIMESTAMP_LEN + hdr)
            .ok_or(Miss::Incomplete)?;
        // v2: magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes); v1: magic, len,
        // seq, sysid, compid, msgid
        let (len, incompat, seq, sysid, compid, msgid) = match *h {
            [_, len, incompat, _, seq, sysid, compid, a, b, c] => {
                let id = u32::from(a) | u32::from(b) << 8 | u32::from(c) << 16;
                (len, incompat, seq, sysid, compid, id)
            }
            [_, len, seq, sysid, compid, id] => (len, 0, seq, sysid, compid, u32::from(id)),
            _ => return Err(Miss::NotAFrame),
        };
        let len = usize::from(len);
        let signed = incompat & INCOMPAT_SIGNED != 0;
        let body_end = TIMESTAMP_LEN + hdr + len;
        let total = body_end + CRC_LEN + if signed { SIGNATURE_LEN } else { 0 };
        if b.len() < total {
            return Err(Miss::Incomplete);
        }
        let crc_body = b.get(TIMESTAMP_LEN + 1..body_end).ok_or(Miss::Incomplete)?;
        let stored = match b.get(body_end..body_end + CRC_LEN) {
            Some(&[lo, hi]) => u16::from_le_bytes([lo, hi]),
            _ => return Err(Miss::Incomplete),
        };
        // Where a record is expected, the CRC straight; in a scan, every position is a
        // candidate, and the window CRC costs one step per byte of the file instead of one per
        // byte of every candidate.
        let partial = |me: &mut Self| {
            if me.in_sync {
                Ok(crc16(crc_body))
            } else {
                me.window
                    .crc(buf, p + TIMESTAMP_LEN + 1, p + body_end)
                    .ok_or(Miss::Incomplete)
            }
        };
        let name = match self.dialect.info(msgid) {
            Some((_, name)) if self.trust_crc && self.in_sync => Some(name),
            Some((extra, name)) => {
                if crc_accumulate(partial(self)?, extra) != stored {
                    if self.in_sync {
                        self.stats.bad_crc += 1;
                    }
                    return Err(Miss::NotAFrame);
                }
                Some(name)
            }
            None => {
                let next_ok = match buf.get(p + total..) {
                    Some([]) | None => true,
                    Some(rest) => rest.get(TIMESTAMP_LEN).is_some_and(|&m| Self::is_magic(m)),
                };
                // the cheap test first: most candidates in garbage have an unknown id
                if !(next_ok && some_extra_matches(partial(self)?, stored)) {
                    if self.in_sync {
                        self.stats.bad_crc += 1;
                    }
                    return Err(Miss::NotAFrame);
                }
                self.stats.unknown_id_frames += 1;
                None
            }
        };
        let ts: [u8; 8] = b
            .get(..TIMESTAMP_LEN)
            .and_then(|s| s.try_into().ok())
            .ok_or(Miss::Incomplete)?;
        let payload = b
            .get(TIMESTAMP_LEN + hdr..body_end)
            .ok_or(Miss::Incomplete)?;
        Ok(Frame {
            offset: p,
            time_us: u64::from_be_bytes(ts),
            version: if v2 {
                MavlinkVersion::V2
            } else {
                MavlinkVersion::V1
            },
            incompat_flags: incompat,
            seq,
            sysid,
            compid,
            msgid,
            payload,
            name,
            record_len: total,
        })
    }
}

impl<'a> Iterator for FrameReader<'a> {
    type Item = Frame<'a>;

    fn next(&mut self) -> Option<Frame<'a>> {
        loop {
            let p = self.pos;
            let len = self.buf.len();
            if p >= len {
                return None;
            }
            match self.try_frame(p) {
                Ok(f) => {
                    self.pos = p + f.record_len;
                    self.in_sync = true;
                    self.in_run = false;
                    self.stats.frames += 1;
                    if f.signed() {
                        self.stats.signed_frames += 1;
                    }
                    if f.incompat_flags & !INCOMPAT_SIGNED != 0 {
                        self.stats.unsupported_flags += 1;
                    }
                    return Some(f);
                }
                Err(Miss::Incomplete) if self.in_sync => {
                    self.stats.cut = Some((p, len - p));
                    self.pos = len;
                    return None;
                }
                Err(_) => {
                    self.in_sync = false;
                    // The next place where a magic byte sits right after a timestamp.
                    let from = self.past_run(p) + TIMESTAMP_LEN;
                    let q = self
                        .buf
                        .get(from..)
                        .and_then(|rest| rest.iter().position(|&b| Self::is_magic(b)))
                        .map_or(len, |i| from + i - TIMESTAMP_LEN);
                    if !self.in_run {
                        self.in_run = true;
                        self.stats.skipped_runs += 1;
                        self.stats.first_skip.get_or_insert(p);
                    }
                    self.stats.skipped_bytes += (q - p) as u64;
                    self.pos = q;
                }
            }
        }
    }
}

#[derive(Clone, Copy)]
struct Count {
    n: u64,
    first_us: u64,
    last_us: u64,
    name: Option<&'static str>,
}

/// Reads a tlog file.
///
/// # Errors
/// [`LogError::Io`] when the file cannot be read; [`LogError::Corrupt`] when it holds no valid
/// frame at all; [`LogError::Unsupported`] when `opts.sysid` names a system that is not in it.
pub fn read(path: &Path, opts: &ReadOptions) -> Result<LogData, LogError> {
    let map = super::mapped::Mapped::open(path)?;
    read_bytes(&map, path, opts)
}

/// Reads a tlog held in memory; `path` is only used in errors.
///
/// # Errors
/// As [`read`], without the I/O error.
pub fn read_bytes(bytes: &[u8], path: &Path, opts: &ReadOptions) -> Result<LogData, LogError> {
    let split = (crate::parallel::threads() > 1 && bytes.len() >= CHECKED_MIN_BYTES)
        .then_some(bytes.len() / 2);
    read_split(bytes, path, opts, split).map(|(log, _)| log)
}

/// [`read_bytes`] in two parts side by side, the second from a record found at or after byte
/// `split_at` (one pass when it is None, or when the parts cannot be joined); the result is the
/// one-pass read's, whatever `split_at`, with the byte the second part started at (None: one
/// pass read it all). For tests and benchmarks.
///
/// # Errors
/// As [`read_bytes`].
#[doc(hidden)]
pub fn read_bytes_split(
    bytes: &[u8],
    path: &Path,
    opts: &ReadOptions,
    split_at: Option<usize>,
) -> Result<(LogData, Option<usize>), LogError> {
    read_split(bytes, path, opts, split_at)
}

fn read_split(
    bytes: &[u8],
    path: &Path,
    opts: &ReadOptions,
    split_at: Option<usize>,
) -> Result<(LogData, Option<usize>), LogError> {
    let corrupt = |offset: usize, message: String| LogError::Corrupt {
        path: path.to_path_buf(),
        format: "tlog",
        offset: offset as u64,
        message,
    };
    if bytes.is_empty() {
        return Err(corrupt(0, "the file is empty".into()));
    }
    let mut second = None;
    let split = split_at.map_or(Split::Whole, |from| take_split(bytes, from, opts));
    let (taken, stats) = match split {
        Split::Read(taken, stats, at) => {
            second = Some(at);
            (taken, stats)
        }
        Split::Clean => {
            let mut frames = FrameReader::trusting(bytes);
            let taken = take_frames(&mut frames, opts, None);
            (taken, frames.stats().clone())
        }
        Split::Unclean => take_one_thread(bytes, opts),
        Split::Whole => take_checked(bytes, opts).unwrap_or_else(|| take_one_thread(bytes, opts)),
    };
    Ok((log_data(bytes, path, opts, taken, &stats)?, second))
}

/// What reading a file in two parts side by side gave.
enum Split {
    /// The frames taken, as one pass gives them, and where the second part started.
    Read(Taken, FrameStats, usize),
    /// Both parts are unbroken chains of valid frames, one after the other, but the mappers'
    /// parts could not be joined: one pass without the CRCs gives the frames of a checked one.
    Clean,
    /// A part holds a bad CRC, skipped bytes or a cut record (or its thread failed): the file
    /// is read again in one checked pass.
    Unclean,
    /// Not split (one thread, a small file, no frame found near the middle).
    Whole,
}

/// Bytes past the middle searched for the frame the second part starts at.
const SPLIT_SEARCH: usize = 1 << 20;
/// Frames in an unbroken chain that make a found frame the second part's start.
const SPLIT_CHAIN: usize = 4;

/// The offset of a record at or after `from` (within [`SPLIT_SEARCH`] bytes) that starts a
/// chain of [`SPLIT_CHAIN`] valid frames, each right after the one before. Whether it is where
/// one pass finds a record is known only when the first part's frames end exactly there.
fn split_point(bytes: &[u8], mid: usize) -> Option<usize> {
    let end = bytes.len().min(mid.saturating_add(SPLIT_SEARCH));
    let mut r = FrameReader {
        pos: mid,
        in_sync: false,
        ..FrameReader::new(bytes.get(..end)?)
    };
    let first = r.next()?;
    let bad = r.stats.bad_crc;
    let mut next = first.offset + first.record_len;
    for _ in 1..SPLIT_CHAIN {
        let f = r.next()?;
        if f.offset != next || r.stats.bad_crc != bad {
            return None;
        }
        next = f.offset + f.record_len;
    }
    Some(first.offset)
}

/// The frames of the file's two parts taken side by side, each on its own thread with every
/// CRC checked, the second from a record found at or after `from` ([`split_point`]); the result
/// is the one pass's when the first part's frames end exactly where the second's begin, both
/// are unbroken chains and the two mappers join ([`MavlinkMapper::join`]).
fn take_split(bytes: &[u8], from: usize, opts: &ReadOptions) -> Split {
    let Some((at, head)) = split_point(bytes, from).and_then(|at| Some((at, bytes.get(..at)?)))
    else {
        return Split::Whole;
    };
    take_split_at(bytes, head, at, opts)
}

/// [`take_split`] with the second part from `at` (`head` = the bytes before it).
fn take_split_at(bytes: &[u8], head: &[u8], at: usize, opts: &ReadOptions) -> Split {
    use std::sync::atomic::{AtomicBool, Ordering};
    let failed = AtomicBool::new(false);
    let tail_opts = ReadOptions {
        progress: None,
        ..opts.clone()
    };
    let head_opts = ReadOptions {
        progress: opts.progress.as_ref().map(|p| p.head(at as u64)),
        ..opts.clone()
    };
    let (first, second) = std::thread::scope(|sc| {
        let tail = sc.spawn(|| {
            let mut r = FrameReader {
                pos: at,
                ..FrameReader::new(bytes)
            };
            let taken = take_frames(&mut r, &tail_opts, Some(&failed));
            if !r.clean() {
                failed.store(true, Ordering::Relaxed);
            }
            (taken, r.clean(), r.stats)
        });
        let mut r = FrameReader::new(head);
        let taken = take_frames(&mut r, &head_opts, Some(&failed));
        if !r.clean() {
            failed.store(true, Ordering::Relaxed);
        }
        ((taken, r.clean(), r.stats), tail.join().ok())
    });
    let (Some((b, true, sb)), (a, true, sa)) = (second, first) else {
        return Split::Unclean;
    };
    match join_taken(a, b) {
        Some(taken) => {
            let stats = FrameStats {
                frames: sa.frames + sb.frames,
                unknown_id_frames: sa.unknown_id_frames + sb.unknown_id_frames,
                signed_frames: sa.signed_frames + sb.signed_frames,
                unsupported_flags: sa.unsupported_flags + sb.unsupported_flags,
                ..sa
            };
            Split::Read(taken, stats, at)
        }
        None => Split::Clean,
    }
}

/// What one pass over the frames of `a` and then those of `b` would have taken; None when the
/// mappers cannot be joined.
fn join_taken(a: Taken, b: Taken) -> Option<Taken> {
    let mapper = a.mapper.join(b.mapper)?;
    let mut counts: BTreeMap<u32, Count> = a.counts.into_iter().collect();
    for (id, c) in b.counts {
        counts
            .entry(id)
            .and_modify(|x| {
                x.n += c.n;
                x.last_us = c.last_us;
            })
            .or_insert(c);
    }
    let mut undecodable = a.undecodable;
    for (name, n) in b.undecodable {
        *undecodable.entry(name).or_insert(0) += n;
    }
    Some(Taken {
        counts: counts.into_iter().collect(),
        mapper,
        undecodable,
    })
}

/// Every frame taken on this thread, each CRC checked.
fn take_one_thread(bytes: &[u8], opts: &ReadOptions) -> (Taken, FrameStats) {
    let mut frames = FrameReader::new(bytes);
    let taken = take_frames(&mut frames, opts, None);
    (taken, frames.stats().clone())
}

/// The read's result from what the pass over the frames gave.
fn log_data(
    bytes: &[u8],
    path: &Path,
    opts: &ReadOptions,
    taken: Taken,
    stats: &FrameStats,
) -> Result<LogData, LogError> {
    let corrupt = |offset: usize, message: String| LogError::Corrupt {
        path: path.to_path_buf(),
        format: "tlog",
        offset: offset as u64,
        message,
    };
    let Taken {
        counts,
        mapper,
        undecodable,
    } = taken;
    if stats.frames == 0 {
        return Err(corrupt(
            stats.first_skip.unwrap_or(0),
            format!(
                "no valid MAVLink frame in {} bytes (records are an 8-byte big-endian timestamp then a 0xFE or 0xFD frame); is this a tlog?",
                bytes.len()
            ),
        ));
    }
    let vehicle = mapper
        .finish(opts.sysid)
        .map_err(|message| LogError::Unsupported {
            path: path.to_path_buf(),
            message,
        })?;
    let streams = streams_of(&counts, &vehicle);
    let warnings = read_warnings(stats, &undecodable, &counts, &vehicle);
    let sources = vehicle
        .sources
        .map(|s| s.map(|src| format!("{}.{}", src.message, src.field)));
    Ok(LogData {
        sources,
        autopilot: vehicle.autopilot,
        streams,
        raw: vehicle.raw,
        markers: vehicle.markers,
        yaw_markers: Vec::new(),
        params: vehicle.params,
        warnings,
    })
}

/// What one pass over the frames gave: the count and time span of every message id (sorted by
/// id), the mapper fed with the wanted messages, and the wanted frames that did not decode.
struct Taken {
    counts: Vec<(u32, Count)>,
    mapper: MavlinkMapper,
    undecodable: BTreeMap<&'static str, u64>,
}

/// Files smaller than this are read on one thread (a second one costs more than it saves).
const CHECKED_MIN_BYTES: usize = 1 << 20;

/// The frames taken on this thread without their CRCs while a second thread checks them all:
/// when the check finds the file one unbroken chain of valid frames, what was taken is what
/// [`FrameReader::new`] gives, and it is returned; otherwise (or on one thread, or for a small
/// file) `None`, and the caller reads the file again with the CRCs. The check stops the
/// taking early when it fails.
fn take_checked(bytes: &[u8], opts: &ReadOptions) -> Option<(Taken, FrameStats)> {
    if crate::parallel::threads() < 2 || bytes.len() < CHECKED_MIN_BYTES {
        return None;
    }
    take_checked_now(bytes, opts)
}

/// [`take_checked`] whatever the file's size and the thread count.
fn take_checked_now(bytes: &[u8], opts: &ReadOptions) -> Option<(Taken, FrameStats)> {
    let failed = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|sc| {
        let check = sc.spawn(|| {
            let mut r = FrameReader::new(bytes);
            r.by_ref().for_each(drop);
            let clean = r.clean();
            failed.store(!clean, std::sync::atomic::Ordering::Relaxed);
            clean
        });
        let mut frames = FrameReader::trusting(bytes);
        let taken = take_frames(&mut frames, opts, Some(&failed));
        let clean = check.join().unwrap_or(false) && frames.clean();
        clean.then(|| (taken, frames.stats().clone()))
    })
}

/// Counts every frame by id and hands the wanted ones (of the system asked for) to the mapper;
/// stops early once `stop` is set.
fn take_frames(
    frames: &mut FrameReader<'_>,
    opts: &ReadOptions,
    stop: Option<&std::sync::atomic::AtomicBool>,
) -> Taken {
    let mut dense: Vec<Option<Count>> = vec![None; 1024];
    let mut wide: HashMap<u32, Count> = HashMap::new();
    let mut mapper = MavlinkMapper::new(opts.sysid);
    let mut undecodable: BTreeMap<&'static str, u64> = BTreeMap::new();
    for (n, f) in frames.by_ref().enumerate() {
        if n.is_multiple_of(8192) {
            if let Some(p) = &opts.progress {
                p.set(f.offset as u64);
            }
            if stop.is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed)) {
                break;
            }
        }
        let fresh = Count {
            n: 0,
            first_us: f.time_us,
            last_us: f.time_us,
            name: f.name,
        };
        let c = match dense.get_mut(f.msgid as usize) {
            Some(slot) => slot.get_or_insert(fresh),
            None => wide.entry(f.msgid).or_insert(fresh),
        };
        c.n += 1;
        c.last_us = f.time_us;
        let wanted = mavlink_map::wants(f.msgid)
            && f.incompat_flags & !INCOMPAT_SIGNED == 0
            && (f.msgid == 0 || opts.sysid.is_none_or(|s| s == f.sysid));
        if let (true, Some(name)) = (wanted, f.name) {
            let t = f.time_us as f64 / 1e6;
            // the frequent messages straight from their bytes, the rest through the crate
            if let Some(fields) = mavlink_map::Fields::from_payload(f.msgid, f.payload) {
                mapper.push_fields(f.sysid, f.compid, &fields, t);
            } else {
                match MavMessage::parse(f.version, f.msgid, f.payload) {
                    Ok(m) => mapper.push(f.sysid, f.compid, &m, t),
                    Err(_) => *undecodable.entry(name).or_insert(0) += 1,
                }
            }
        }
    }
    let mut counts: Vec<(u32, Count)> = dense
        .iter()
        .enumerate()
        .filter_map(|(i, c)| c.map(|c| (i as u32, c)))
        .chain(wide)
        .collect();
    counts.sort_by_key(|(id, _)| *id);
    Taken {
        counts,
        mapper,
        undecodable,
    }
}

/// One stream per message id, by name, with its span on the vehicle's clock.
fn streams_of(counts: &[(u32, Count)], vehicle: &mavlink_map::MappedVehicle) -> Vec<StreamInfo> {
    let mut streams: Vec<StreamInfo> = counts
        .iter()
        .map(|(id, c)| StreamInfo {
            name: c
                .name
                .map_or_else(|| format!("UNKNOWN_{id}"), str::to_string),
            count: c.n,
            first_s: Some(vehicle.to_vehicle_time(c.first_us as f64 / 1e6)),
            last_s: Some(vehicle.to_vehicle_time(c.last_us as f64 / 1e6)),
            schema: Some(format!("MAVLink message {id}")),
            fields: Vec::new(),
        })
        .collect();
    streams.sort_by(|a, b| a.name.cmp(&b.name));
    streams
}

/// The framing warnings, the mapper's notes, the flight modes and the rate report (or that no
/// canonical channel was found).
fn read_warnings(
    stats: &FrameStats,
    undecodable: &BTreeMap<&'static str, u64>,
    counts: &[(u32, Count)],
    vehicle: &mavlink_map::MappedVehicle,
) -> Vec<Warning> {
    let mut warnings = framing_warnings(stats, undecodable, counts);
    warnings.extend(crate::warning::details(
        "tlog",
        vehicle.notes.iter().cloned(),
    ));
    if !vehicle.modes.is_empty() {
        let modes = vehicle
            .modes
            .iter()
            .map(|m| format!("{} {:.1}-{:.1} s", m.name, m.start_s, m.end_s))
            .collect();
        warnings.push(Warning::FlightModes { modes });
    }
    if Channel::ALL.iter().any(|&c| vehicle.raw.get(c).is_some()) {
        let report = mavlink_map::rate_report(
            &vehicle.raw,
            vehicle.autopilot,
            RateNeeds::default(),
            Some(&vehicle.sources),
        );
        warnings.extend(
            report
                .warnings()
                .into_iter()
                .map(|detail| Warning::SlowStreams { detail }),
        );
    } else {
        warnings.push(Warning::NoCanonicalChannel);
    }
    warnings
}

fn framing_warnings(
    s: &FrameStats,
    undecodable: &BTreeMap<&'static str, u64>,
    counts: &[(u32, Count)],
) -> Vec<Warning> {
    let mut w = Vec::new();
    if let Some((at, n)) = s.cut {
        w.push(Warning::CutFrame {
            at_byte: at as u64,
            present: n as u64,
            frames_read: s.frames,
        });
    }
    if s.bad_crc > 0 {
        w.push(Warning::BadCrc { frames: s.bad_crc });
    }
    if s.skipped_bytes > 0 {
        w.push(Warning::UnframedBytes {
            bytes: s.skipped_bytes,
            runs: s.skipped_runs,
            first_at: s.first_skip.unwrap_or(0) as u64,
        });
    }
    if s.unknown_id_frames > 0 {
        let ids = counts
            .iter()
            .filter(|(_, c)| c.name.is_none())
            .map(|(id, _)| *id)
            .collect();
        w.push(Warning::UnknownMessageIds {
            frames: s.unknown_id_frames,
            ids,
        });
    }
    for (name, n) in undecodable {
        w.push(Warning::Undecodable {
            message: name,
            frames: *n,
        });
    }
    if s.signed_frames > 0 {
        w.push(Warning::SignedFrames {
            frames: s.signed_frames,
        });
    }
    if s.unsupported_flags > 0 {
        w.push(Warning::UnsupportedFlags {
            frames: s.unsupported_flags,
        });
    }
    w
}

// ---------------------------------------------------------------------------------------------
// Writer

/// System id the writer sends as.
pub const WRITER_SYSID: u8 = 1;
/// Component id the writer sends as (MAV_COMP_ID_AUTOPILOT1).
pub const WRITER_COMPID: u8 = 1;
/// Record time of vehicle time 0 in written files: 2026-01-01T00:00:00Z, µs.
pub const WRITER_EPOCH_US: u64 = 1_767_225_600_000_000;

struct FrameWriter<W: Write> {
    out: W,
    seq: u8,
}

impl<W: Write> FrameWriter<W> {
    fn put(&mut self, t_us: u64, msg: &MavMessage) -> std::io::Result<()> {
        let mut payload = [0u8; 255];
        let n = msg.ser(MavlinkVersion::V2, &mut payload).min(255);
        let id = msg.message_id();
        let header = [
            MAGIC_V2,
            n as u8,
            0, // incompat flags
            0, // compat flags
            self.seq,
            WRITER_SYSID,
            WRITER_COMPID,
            (id & 0xFF) as u8,
            ((id >> 8) & 0xFF) as u8,
            ((id >> 16) & 0xFF) as u8,
        ];
        let body = &payload[..n];
        let crc = body
            .iter()
            .fold(crc16(&header[1..]), |c, &b| crc_accumulate(c, b));
        let crc = crc_accumulate(crc, MavMessage::extra_crc(id));
        self.out
            .write_all(&(WRITER_EPOCH_US + t_us).to_be_bytes())?;
        self.out.write_all(&header)?;
        self.out.write_all(body)?;
        self.out.write_all(&crc.to_le_bytes())?;
        self.seq = self.seq.wrapping_add(1);
        Ok(())
    }
}

fn named(t_ms: u32, c: Channel, v: f64) -> MavMessage {
    MavMessage::NAMED_VALUE_FLOAT(apm::NAMED_VALUE_FLOAT_DATA {
        time_boot_ms: t_ms,
        value: v as f32,
        name: mavlink_map::named_value_name(c).into(),
    })
}

/// Quaternion (w, x, y, z) of a roll, pitch and yaw (ZYX Euler).
fn quat_of(roll: f64, pitch: f64, yaw: f64) -> [f32; 4] {
    super::px4::roll_pitch_yaw_to_quat(roll, pitch, yaw).map(|x| x as f32)
}

/// Writes a record as a tlog, one set of messages per sample: `ATTITUDE` (angles and rates, yaw
/// included; 0 where the record has no yaw),
/// `ATTITUDE_TARGET` (attitude and rate set-points), `ACTUATOR_CONTROL_TARGET` group 0 (the
/// moment commands, µs timestamps: the grid), `NAMED_VALUE_FLOAT` `VRFT_EXR` / `VRFT_EXP` (the
/// excitation, for which no standard message exists; `VRFT_EXY` too when the record has
/// `yaw_exc`) and a `HEARTBEAT` (quadrotor, generic
/// autopilot, sysid 1) every second. Record timestamps are [`WRITER_EPOCH_US`] plus the vehicle
/// time; `time_boot_ms` fields round the vehicle time to the millisecond.
///
/// # Errors
/// Any error of `out`; `InvalidInput` when a time is negative, not finite or past the 49.7 days
/// `time_boot_ms` can hold.
pub fn write<W: Write>(s: &Signals, out: W) -> std::io::Result<()> {
    let mut w = FrameWriter {
        out: std::io::BufWriter::new(out),
        seq: 0,
    };
    let bad = |t: f64| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("time {t} s cannot be written to a tlog (0 ≤ t < 4294967 s)"),
        )
    };
    let mut next_beat = f64::NEG_INFINITY;
    for (k, &t) in s.time_s.iter().enumerate() {
        if !(t.is_finite() && (0.0..4_294_967.0).contains(&t)) {
            return Err(bad(t));
        }
        let t_us = (t * 1e6).round() as u64;
        let t_ms = (t * 1e3).round() as u32;
        let v = |c: Channel| s.get(c).get(k).copied().unwrap_or(0.0);
        if t >= next_beat {
            next_beat = if next_beat.is_finite() {
                next_beat + 1.0
            } else {
                t + 1.0
            };
            // the record's flight state (METHOD §15): a record without one flew throughout
            let during = |l: &Option<Vec<crate::signals::flight::TimeSpan>>| {
                l.as_ref().is_none_or(|v| v.iter().any(|x| x.contains(t)))
            };
            let mut base_mode = apm::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
            if during(&s.flight.armed) {
                base_mode |= apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            w.put(
                t_us,
                &MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
                    custom_mode: 0,
                    mavtype: apm::MavType::MAV_TYPE_QUADROTOR,
                    autopilot: apm::MavAutopilot::MAV_AUTOPILOT_GENERIC,
                    base_mode,
                    system_status: apm::MavState::MAV_STATE_ACTIVE,
                    mavlink_version: 3,
                }),
            )?;
            w.put(
                t_us,
                &MavMessage::EXTENDED_SYS_STATE(apm::EXTENDED_SYS_STATE_DATA {
                    vtol_state: apm::MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                    landed_state: if during(&s.flight.airborne) {
                        apm::MavLandedState::MAV_LANDED_STATE_IN_AIR
                    } else {
                        apm::MavLandedState::MAV_LANDED_STATE_ON_GROUND
                    },
                }),
            )?;
        }
        w.put(
            t_us,
            &MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
                time_boot_ms: t_ms,
                roll: v(Channel::Roll) as f32,
                pitch: v(Channel::Pitch) as f32,
                yaw: v(Channel::Yaw) as f32,
                rollspeed: v(Channel::RollRate) as f32,
                pitchspeed: v(Channel::PitchRate) as f32,
                yawspeed: v(Channel::YawRate) as f32,
            }),
        )?;
        let target = apm::ATTITUDE_TARGET_DATA {
            time_boot_ms: t_ms,
            q: quat_of(v(Channel::RollSp), v(Channel::PitchSp), v(Channel::YawSp)),
            body_roll_rate: v(Channel::RollRateSp) as f32,
            body_pitch_rate: v(Channel::PitchRateSp) as f32,
            body_yaw_rate: v(Channel::YawRateSp) as f32,
            type_mask: if s.has(Channel::YawRateSp) {
                apm::AttitudeTargetTypemask::empty()
            } else {
                apm::AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
            },
            ..apm::ATTITUDE_TARGET_DATA::default()
        };
        w.put(t_us, &MavMessage::ATTITUDE_TARGET(target))?;
        let mut controls = [0f32; 8];
        controls[0] = v(Channel::RollCmd) as f32;
        controls[1] = v(Channel::PitchCmd) as f32;
        controls[2] = v(Channel::YawCmd) as f32;
        w.put(
            t_us,
            &MavMessage::ACTUATOR_CONTROL_TARGET(apm::ACTUATOR_CONTROL_TARGET_DATA {
                time_usec: t_us,
                controls,
                group_mlx: 0,
            }),
        )?;
        w.put(t_us, &named(t_ms, Channel::RollExc, v(Channel::RollExc)))?;
        w.put(t_us, &named(t_ms, Channel::PitchExc, v(Channel::PitchExc)))?;
        if s.has(Channel::YawExc) {
            w.put(t_us, &named(t_ms, Channel::YawExc, v(Channel::YawExc)))?;
        }
    }
    w.out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The read as one thread makes it, and as the checked pass makes it (None when the check
    /// refuses the file), both as their Debug text.
    fn both_reads(bytes: &[u8]) -> (String, Option<String>) {
        let (path, opts) = (Path::new("t.tlog"), ReadOptions::default());
        let (taken, stats) = take_one_thread(bytes, &opts);
        let one = format!("{:?}", log_data(bytes, path, &opts, taken, &stats));
        let checked = take_checked_now(bytes, &opts)
            .map(|(taken, stats)| format!("{:?}", log_data(bytes, path, &opts, taken, &stats)));
        (one, checked)
    }

    #[test]
    fn the_checked_pass_gives_the_one_thread_read_or_refuses() {
        let mut s = Signals::zeros(6000, 0.004, 30.0);
        for c in Channel::ALL {
            for (k, y) in s.get_mut(c).iter_mut().enumerate() {
                *y = 0.1 * (k as f64 * 0.01 * (1.0 + c.index() as f64)).sin();
            }
        }
        let mut clean = Vec::new();
        write(&s, &mut clean).unwrap();
        assert!(clean.len() > CHECKED_MIN_BYTES);
        let (one, checked) = both_reads(&clean);
        assert_eq!(checked.as_deref(), Some(one.as_str()));
        // a payload byte changed (a bad CRC), a byte inserted (a skip), the end cut, a length
        // byte changed: refused, so the file is read again with the CRCs
        let mid = clean.len() / 2;
        let frame = FrameReader::new(&clean).find(|f| f.offset > mid).unwrap();
        let at = frame.offset + TIMESTAMP_LEN; // its magic
        let mut bad_crc = clean.clone();
        bad_crc[at + 12] ^= 0x40;
        let mut inserted = clean.clone();
        inserted.insert(at - TIMESTAMP_LEN, 0x55);
        let cut = clean[..clean.len() - 3].to_vec();
        let mut length = clean.clone();
        length[at + 1] = length[at + 1].wrapping_add(3);
        for bad in [bad_crc, inserted, cut, length] {
            let (one, checked) = both_reads(&bad);
            assert_eq!(checked, None);
            assert_ne!(Some(one), both_reads(&clean).1);
        }
    }

    #[test]
    fn crc_matches_the_mavlink_check_value() {
        // CRC-16/MCRF4XX of "123456789" is 0x6F91 (the catalogue's check value).
        assert_eq!(crc16(b"123456789"), 0x6F91);
        assert_eq!(crc16(b""), 0xFFFF);
        // Four bytes at a time equals one at a time, at every length and alignment.
        let data: Vec<u8> = (0..300u32).map(|i| (i * 37 + 11) as u8).collect();
        for len in 0..data.len() {
            let one = data[..len]
                .iter()
                .fold(0xFFFF, |c, &b| crc_accumulate(c, b));
            assert_eq!(crc16(&data[..len]), one, "length {len}");
        }
    }

    #[test]
    fn window_crc_equals_the_straight_crc_on_every_span() {
        let data: Vec<u8> = (0..3000u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        let mut w = WindowCrc::new();
        // Candidates in increasing order, with jumps past the ring and back-to-back spans.
        let mut a = 0;
        while a + MAX_CRC_SPAN < data.len() {
            for n in [0, 1, 2, 5, 17, 100, MAX_CRC_SPAN] {
                assert_eq!(
                    w.crc(&data, a, a + n),
                    Some(crc16(&data[a..a + n])),
                    "{a} {n}"
                );
            }
            a += if a % 7 == 0 { 600 } else { 1 + a % 5 };
        }
        assert_eq!(w.crc(&data, 10, 10 + MAX_CRC_SPAN + 1), None);
        assert_eq!(w.crc(&data, data.len() - 3, data.len() + 1), None);
    }

    #[test]
    fn the_extra_image_equals_trying_every_extra() {
        for partial in (0..=u16::MAX).step_by(97) {
            for stored in (0..=u16::MAX).step_by(61) {
                let any = (0..=255u8).any(|e| crc_accumulate(partial, e) == stored);
                assert_eq!(some_extra_matches(partial, stored), any);
            }
        }
    }

    #[test]
    fn dialect_knows_heartbeat_and_not_an_unused_id() {
        let mut d = Dialect::new();
        assert_eq!(d.info(0), Some((50, "HEARTBEAT")));
        assert_eq!(d.info(30), Some((39, "ATTITUDE")));
        assert_eq!(d.info(65_000), None);
        assert_eq!(d.info(0xFF_FFFF), None);
    }

    #[test]
    fn quaternion_round_trips_roll_pitch_and_yaw() {
        for yaw in [0.0, 1.2, -3.1, std::f64::consts::PI] {
            let q = quat_of(0.3, -0.2, yaw).map(f64::from);
            let (r, p) = crate::log::px4::quat_to_roll_pitch(q);
            assert!((r - 0.3).abs() < 1e-6 && (p + 0.2).abs() < 1e-6);
            let y = crate::log::px4::quat_to_yaw(q);
            assert!(
                crate::signals::angle_error(y, yaw).abs() < 1e-6,
                "{yaw} -> {y}"
            );
        }
    }
}
