//! The MCAP reader and writer (docs/formats/mcap.md).
//!
//! Reading maps the file into memory (memmap2) and walks its top-level records once, in place
//! (zstd and lz4 chunks, every record length checked against the file size before anything is
//! allocated). The summary section, when the file has a readable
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
//!
//! Files: this one holds the entry points ([`read`], [`read_bytes`]) and the tests;
//! `reader.rs` the reader's state and per-message dispatch, `pipeline.rs` the walk and the
//! chunk-decompression thread, `split.rs` the two-thread read (the chunks in two halves), `json.rs` JSON payloads, `mavlink_channels.rs` MAVLink channels,
//! `writer.rs` the writer.

use std::collections::{BTreeMap, HashMap};
use std::io::{Seek, Write};
use std::path::Path;
use std::sync::{mpsc, Arc};

use mcap::records::{op, MessageHeader, Record};
use mcap::{Compression, McapError, WriteOptions};

use super::px4::{base_topic, Fields, Px4Mapper, Px4Topic};
use super::ros2msg::{FlatBody, FlatPlan, Primitive, Schema, Wire};
use super::{Autopilot, LogData, LogError, Marker, ReadOptions, StreamInfo};
use crate::signals::{Axis, Channel, Signals};
use crate::warning::{details, Warning};

mod json;
mod mavlink_channels;
mod pipeline;
mod reader;
mod split;
mod writer;

pub use self::json::json_fields;
use self::mavlink_channels::*;
use self::pipeline::*;
use self::reader::*;
pub use self::writer::{write, write_json, write_with};

const FORMAT: &str = "MCAP";

/// Bytes read between two progress reports, at least.
const FEED: usize = 1 << 18;

/// The topic (after [`base_topic`]) that carries the injected excitation.
pub const EXCITATION_TOPIC: &str = "vrft_excitation";

/// PX4's autotune status topic, whose `state` gives the identification windows.
const AUTOTUNE_TOPIC: &str = "autotune_attitude_control_status";

fn corrupt(path: &Path, offset: u64, message: String) -> LogError {
    LogError::Corrupt {
        path: path.to_path_buf(),
        format: FORMAT,
        offset,
        message,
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
    let map = crate::log::mapped::Mapped::open(path)?;
    if map.len() < mcap::MAGIC.len() {
        return Err(corrupt(
            path,
            0,
            format!(
                "the file has {} bytes, fewer than the 8-byte MCAP magic",
                map.len()
            ),
        ));
    }
    let release = |from: usize, len: usize| map.release(from, len);
    read_inner(path, &map, opts, &release, Mode::default()).map(|(d, _)| d)
}

/// [`read`] on bytes already in memory (`path` only names them in messages).
///
/// # Errors
/// As [`read`].
pub fn read_bytes(data: &[u8], path: &Path, opts: &ReadOptions) -> Result<LogData, LogError> {
    read_inner(path, data, opts, &|_, _| {}, Mode::default()).map(|(d, _)| d)
}

/// [`read_bytes`] on two threads split before chunk `chunk` (its number in the summary's chunk
/// index), whatever the file's size; None: in one pass. Also returns the byte offset of the
/// split, None when the read was not split (asked, or the file does not allow it: it was then
/// read in one pass). For tests and benchmarks.
///
/// # Errors
/// As [`read`].
#[doc(hidden)]
pub fn read_bytes_split(
    data: &[u8],
    path: &Path,
    opts: &ReadOptions,
    chunk: Option<usize>,
) -> Result<(LogData, Option<usize>), LogError> {
    let one = Mode {
        one_pass: true,
        ..Mode::default()
    };
    if chunk.is_some() && data.starts_with(mcap::MAGIC) {
        let mode = Mode {
            split_at: chunk,
            ..Mode::default()
        };
        let summary = mcap::Summary::read(data);
        if let Some((d, _, at)) = split::read_split(path, data, opts, &|_, _| {}, mode, &summary) {
            return Ok((d, Some(at)));
        }
    }
    read_inner(path, data, opts, &|_, _| {}, one).map(|(d, _)| (d, None))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::mcap::writer::Cdr;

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
        read_bytes(&bytes, Path::new("progress"), &opts).unwrap();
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
                    one_pass: true,
                    split_at: None,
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
    fn a_bad_channel_record_is_named_with_its_kind_and_offset() {
        let record = |out: &mut Vec<u8>, op: u8, body: &[u8]| {
            out.push(op);
            out.extend_from_slice(&(body.len() as u64).to_le_bytes());
            out.extend_from_slice(body);
        };
        let mut f = mcap::MAGIC.to_vec();
        record(&mut f, op::HEADER, &[0; 8]); // empty profile and library
        let at = f.len();
        record(&mut f, op::CHANNEL, &[1, 0, 0]); // cut inside its fields
        record(&mut f, op::DATA_END, &[0; 4]);
        record(&mut f, op::FOOTER, &[0; 20]);
        f.extend_from_slice(mcap::MAGIC);
        let d = read_bytes(&f, Path::new("bad.mcap"), &ReadOptions::default()).unwrap();
        let texts = crate::warning::texts(&d.warnings);
        let want = format!("the channel record at byte {at} could not be parsed");
        assert!(
            texts
                .iter()
                .any(|t| t.contains(&want) && t.contains("mcap recover")),
            "{texts:?}"
        );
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
