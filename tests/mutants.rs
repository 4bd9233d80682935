//! The whole pipeline against damaged files: small valid logs in the five formats, written by
//! vrft's own writers from the fixture flight, are mutated (bit flips, truncations, byte runs,
//! wild time stamps and values; deterministic seeds) and each mutant goes through read → grid →
//! windows → tune in this process. Every mutant must end in a decided result (the gains or a
//! typed error), never a panic (caught and counted as a failure), within a memory cap enforced
//! by this binary's allocator, and the whole campaign within about a minute on 2 cores.
//! A sample of the mutants also goes through the `vrft` binary (exit 0 or 1, never a signal).
//!
//! The fuzz targets' seed corpus (`fuzz/corpus/`) is read through the same reader entry points
//! here, so the suite runs it (docs/formats.md, "Limits").

use std::alloc::{GlobalAlloc, Layout, System};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use vrft::log::ReadOptions;
use vrft::signals::{csv, resample, Signals};
use vrft::vrft::{tune, TuneOptions};
use vrft::window::select;

/// Live heap bytes this process may hold at once: far above what a mutant of a ~100 KB log
/// should need (the signals it keeps are under a megabyte), far below what an unbounded grid or
/// chunk would take. Over it, the allocation fails and the test aborts.
const HEAP_CAP: usize = 1 << 30;

struct Capped;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
static OVER: AtomicBool = AtomicBool::new(false);

// SAFETY: every call is forwarded to the system allocator; the counters only decide whether to
// forward an allocation at all.
unsafe impl GlobalAlloc for Capped {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let now = LIVE.fetch_add(l.size(), Ordering::Relaxed) + l.size();
        if now > HEAP_CAP {
            LIVE.fetch_sub(l.size(), Ordering::Relaxed);
            OVER.store(true, Ordering::Relaxed);
            return std::ptr::null_mut();
        }
        PEAK.fetch_max(now, Ordering::Relaxed);
        // SAFETY: as the caller's contract.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size(), Ordering::Relaxed);
        // SAFETY: as the caller's contract.
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static ALLOC: Capped = Capped;

/// The formats, by extension.
const FORMATS: [&str; 5] = ["ulg", "bin", "tlog", "mcap", "csv"];

/// Rows `rows` of the fixture flight (its roll excitation runs over rows 501-3000, its pitch
/// excitation over 3751-6250).
fn flight(rows: std::ops::Range<usize>) -> Signals {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/id_prbs.csv");
    let s = csv::read_path(&p).unwrap().signals;
    let mut buf = Vec::new();
    csv::write(&s, &mut buf).unwrap();
    let text = String::from_utf8(buf).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let cut: String = std::iter::once(lines[0])
        .chain(lines[rows].iter().copied())
        .flat_map(|l| [l, "\n"])
        .collect();
    csv::read(cut.as_bytes(), Path::new("cut.csv"))
        .unwrap()
        .signals
}

/// `s` in format `ext`, by vrft's writer.
fn written(s: &Signals, ext: &str) -> Vec<u8> {
    let mut buf = Vec::new();
    match ext {
        "ulg" => vrft::log::ulog::write(s, &BTreeMap::new(), &mut buf).unwrap(),
        "bin" => vrft::log::dataflash::write(s, &BTreeMap::new(), &mut buf).unwrap(),
        "tlog" => vrft::log::tlog::write(s, &mut buf).unwrap(),
        "mcap" => {
            let mut c = std::io::Cursor::new(Vec::new());
            vrft::log::mcap::write(s, &mut c).unwrap();
            buf = c.into_inner();
        }
        "csv" => csv::write(s, &mut buf).unwrap(),
        _ => unreachable!(),
    }
    buf
}

/// How a mutant ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum End {
    ReadError,
    GridError,
    NoWindow,
    TuneError,
    Gains,
}

/// What a reader gave: a log's raw series, or a CSV's record (already on its grid).
enum Read {
    Raw(Box<vrft::signals::RawSignals>),
    Gridded(Box<Signals>),
}

/// Reads `bytes` as format `ext` through the reader entry point the fuzz target uses; the
/// logs' raw series (None for a CSV, read straight onto its grid) or the CSV's record.
fn read(ext: &str, bytes: &[u8]) -> Result<Read, String> {
    let path = Path::new("mutant");
    let opts = ReadOptions::default();
    let data = match ext {
        "ulg" => vrft::log::ulog::read_bytes(bytes, path, &opts),
        "bin" => vrft::log::dataflash::read_bytes(bytes, path, &opts),
        "tlog" => vrft::log::tlog::read_bytes(bytes, path, &opts),
        "mcap" => vrft::log::mcap::read_bytes(bytes, path, &opts),
        "csv" => {
            return csv::read(bytes, path)
                .map(|r| Read::Gridded(Box::new(r.signals)))
                .map_err(|e| e.to_string())
        }
        _ => unreachable!(),
    };
    data.map(|d| Read::Raw(Box::new(d.raw)))
        .map_err(|e| e.to_string())
}

/// read → grid → windows → tune.
fn pipeline(ext: &str, bytes: &[u8]) -> End {
    let s = match read(ext, bytes) {
        Err(_) => return End::ReadError,
        Ok(Read::Gridded(s)) => *s,
        Ok(Read::Raw(raw)) => match resample::to_grid(&raw, None) {
            Ok(g) => g.signals,
            Err(_) => return End::GridError,
        },
    };
    let Ok(sel) = select::select(&s, &[], &[]) else {
        return End::NoWindow;
    };
    if sel.windows.is_empty() {
        return End::NoWindow;
    }
    let opts = TuneOptions {
        windows: Some(sel.windows),
        ..TuneOptions::default()
    };
    match tune(&s, &opts) {
        Ok(r) if r.gains.inner_p.iter().all(|v| v.is_finite()) => End::Gains,
        Ok(_) => panic!("{ext}: tune gave non-finite gains without an error"),
        Err(e) => {
            if std::env::var_os("VRFT_MUTANTS_DEBUG").is_some() {
                eprintln!("{ext}: {e}");
            }
            End::TuneError
        }
    }
}

/// A deterministic xorshift generator.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Wild values for a time stamp or a number: the extremes of each width, far jumps, zero.
const WILD_U64: [u64; 6] = [u64::MAX, 0, 1 << 63, u64::MAX / 2, 1 << 40, 100_000_000_000];
const WILD_TEXT: [&str; 8] = [
    "1e308", "-1e308", "1e100", "nan", "inf", "-0", "1e-320", "9e15",
];

/// Mutant `k` of `base` (format `ext`).
fn mutate(ext: &str, base: &[u8], k: u64) -> Vec<u8> {
    let mut r = Rng(0x9E37_79B9_7F4A_7C15 ^ (k.wrapping_mul(0xD1B5_4A32_D192_ED03) | 1));
    let mut b = base.to_vec();
    let n = b.len();
    match k % 5 {
        0 => {
            for _ in 0..1 + r.below(8) {
                let i = r.below(n);
                b[i] ^= 1 << r.below(8);
            }
        }
        1 => b.truncate(r.below(n)),
        2 => {
            let at = r.below(n);
            let len = (1 + r.below(512)).min(n - at);
            let v = [0x00, 0xFF, 0xFD, 0xFE, r.next() as u8][r.below(5)];
            b[at..at + len].fill(v);
        }
        3 if ext == "csv" => {
            // a wild number in a random field of a random row
            let text = String::from_utf8_lossy(&b).into_owned();
            let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
            let row = 1 + r.below(lines.len() - 1);
            let mut fields: Vec<String> = lines[row].split(',').map(str::to_string).collect();
            let f = r.below(fields.len());
            fields[f] = WILD_TEXT[r.below(WILD_TEXT.len())].to_string();
            lines[row] = fields.join(",");
            b = lines.join("\n").into_bytes();
        }
        3 => {
            // a wild 8-byte value (a time stamp where one sits) at a random place
            let at = r.below(n.saturating_sub(8));
            let v = WILD_U64[r.below(WILD_U64.len())];
            let bytes = if r.below(2) == 0 {
                v.to_le_bytes()
            } else {
                v.to_be_bytes()
            };
            b[at..at + 8].copy_from_slice(&bytes);
        }
        _ => {
            // a span repeated or dropped (records out of order, duplicated, missing)
            let at = r.below(n);
            let len = (1 + r.below(4096)).min(n - at);
            let span = b[at..at + len].to_vec();
            if r.below(2) == 0 {
                b.splice(at..at, span);
            } else {
                b.drain(at..at + len);
            }
        }
    }
    b
}

#[test]
fn two_thousand_mutants_end_decided_without_panic_in_bounded_memory() {
    let start = Instant::now();
    let s = flight(2600..4000);
    let bases: Vec<(&str, Vec<u8>)> = FORMATS.iter().map(|e| (*e, written(&s, e))).collect();
    for (ext, b) in &bases {
        assert_eq!(pipeline(ext, b), End::Gains, "{ext}: the undamaged log");
    }
    const PER_FORMAT: u64 = 410;
    let work: Vec<(usize, u64)> = (0..bases.len())
        .flat_map(|f| (0..PER_FORMAT).map(move |k| (f, k)))
        .collect();
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get().min(4));
    let results: Vec<(usize, u64, Result<End, String>)> = std::thread::scope(|sc| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let (work, bases) = (&work, &bases);
                sc.spawn(move || {
                    let mut out = Vec::new();
                    for &(f, k) in work.iter().skip(t).step_by(threads) {
                        let (ext, base) = &bases[f];
                        let m = mutate(ext, base, k);
                        let end = std::panic::catch_unwind(|| pipeline(ext, &m)).map_err(|p| {
                            p.downcast_ref::<String>()
                                .cloned()
                                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                                .unwrap_or_default()
                        });
                        out.push((f, k, end));
                    }
                    out
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap())
            .collect()
    });
    assert!(results.len() >= 2000);
    let mut tally: BTreeMap<(&str, End), usize> = BTreeMap::new();
    let mut panics = Vec::new();
    for (f, k, end) in &results {
        match end {
            Ok(e) => *tally.entry((bases[*f].0, *e)).or_default() += 1,
            Err(msg) => panics.push(format!("{} mutant {k}: {msg}", bases[*f].0)),
        }
    }
    let secs = start.elapsed().as_secs_f64();
    eprintln!(
        "{} mutants in {secs:.1} s, peak heap {:.0} MB: {tally:?}",
        results.len(),
        PEAK.load(Ordering::Relaxed) as f64 / 1e6
    );
    assert!(panics.is_empty(), "{} panics: {panics:#?}", panics.len());
    assert!(!OVER.load(Ordering::Relaxed), "a mutant hit the heap cap");
    // Each format has mutants that still tune and mutants that are refused: the campaign
    // reaches both ends of the pipeline.
    for ext in FORMATS {
        let got = |e: End| tally.get(&(ext, e)).copied().unwrap_or(0);
        assert!(got(End::Gains) > 0, "{ext}: no mutant reached the gains");
        assert!(
            got(End::ReadError) + got(End::GridError) + got(End::NoWindow) + got(End::TuneError)
                > 0,
            "{ext}: no mutant was refused"
        );
    }
}

#[test]
fn a_sample_of_mutants_through_the_binary_exits_0_or_1() {
    let s = flight(2600..4000);
    let dir = tempfile::tempdir().unwrap();
    for ext in FORMATS {
        let base = written(&s, ext);
        for k in (0..60).step_by(6) {
            let p = dir.path().join(format!("m{k}.{ext}"));
            std::fs::write(&p, mutate(ext, &base, k)).unwrap();
            for cmd in ["inspect", "tune"] {
                let out = std::process::Command::new(env!("CARGO_BIN_EXE_vrft"))
                    .arg(cmd)
                    .arg(&p)
                    .args(
                        ["-q", "--allow-unsafe"]
                            .iter()
                            .take(if cmd == "tune" { 2 } else { 1 }),
                    )
                    .output()
                    .unwrap();
                let code = out.status.code();
                assert!(
                    matches!(code, Some(0 | 1)),
                    "{cmd} {ext} mutant {k}: {:?}\n{}",
                    out.status,
                    String::from_utf8_lossy(&out.stderr)
                );
            }
        }
    }
}

/// The seed corpus of the fuzz targets, read through the same entry points.
#[test]
fn the_fuzz_seed_corpus_reads_through_every_reader() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    let mut seen = 0;
    for ext in FORMATS {
        let dir: PathBuf = root.join(ext);
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        assert!(!files.is_empty(), "{}: no seed", dir.display());
        for f in files {
            let bytes = std::fs::read(&f).unwrap();
            let r = std::panic::catch_unwind(|| read(ext, &bytes));
            assert!(r.is_ok(), "{}: the reader panicked", f.display());
            seen += 1;
        }
    }
    eprintln!("{seen} seeds read");
}
