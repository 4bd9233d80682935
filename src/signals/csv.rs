//! The canonical CSV of METHOD §1, read and written.
//!
//! Reading is strict where a mistake would silently change the tuning (a missing or duplicated
//! column, text or NaN in a number field, time that goes backwards) and lenient where it cannot
//! (extra columns are ignored with a warning). A grid with small jitter is resampled with a
//! warning; one too irregular to trust is refused.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::resample::{snap_ts, to_grid};
use super::{Channel, RawSignals, Signals};
use crate::warning::Warning;

mod fast;

/// Why a canonical CSV could not be read. Every variant names the file; those about a value name
/// the line (1-based, the header is line 1) and the column.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CsvError {
    /// Open/read failure.
    #[error("cannot read `{path}`")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// No header, or a header and no rows.
    #[error("`{path}` is empty{detail}: a canonical CSV needs the header `time_s,roll,…,pitch_exc` and at least 2 rows")]
    Empty {
        /// File.
        path: PathBuf,
        /// ": no header" or ": header only".
        detail: &'static str,
    },
    /// A required column is absent.
    #[error(
        "`{path}` line 1: column `{column}` is missing; the header must hold all of {expected}{hint}"
    )]
    MissingColumn {
        /// File.
        path: PathBuf,
        /// Missing column.
        column: &'static str,
        /// The full expected header.
        expected: String,
        /// What the header looks like instead (`; ` and a sentence), or empty.
        hint: String,
    },
    /// A column name appears twice.
    #[error(
        "`{path}` line 1: column `{column}` appears twice (columns {first} and {second}); keep one"
    )]
    DuplicateColumn {
        /// File.
        path: PathBuf,
        /// Name.
        column: String,
        /// 1-based position of the first.
        first: usize,
        /// 1-based position of the second.
        second: usize,
    },
    /// A row is shorter than the header.
    #[error("`{path}` line {line}: the row has {found} fields, the header {expected}")]
    ShortRow {
        /// File.
        path: PathBuf,
        /// Line.
        line: u64,
        /// Fields found.
        found: usize,
        /// Fields in the header.
        expected: usize,
    },
    /// A field is not a number.
    #[error("`{path}` line {line}, column `{column}` ({col_no}): `{text}` is not a number")]
    BadNumber {
        /// File.
        path: PathBuf,
        /// Line.
        line: u64,
        /// Column name.
        column: &'static str,
        /// 1-based column number.
        col_no: usize,
        /// The text found.
        text: String,
    },
    /// A field is NaN or infinite.
    #[error("`{path}` line {line}, column `{column}` ({col_no}): `{text}` is not a finite number; fill or cut the gap before tuning")]
    NotFinite {
        /// File.
        path: PathBuf,
        /// Line.
        line: u64,
        /// Column name.
        column: &'static str,
        /// 1-based column number.
        col_no: usize,
        /// The text found.
        text: String,
    },
    /// A value so large that the regression's sums of products would overflow.
    #[error("`{path}` line {line}, column `{column}` ({col_no}): `{text}` is too large to tune with (magnitude over {limit:e}, where the regression's sums of squares overflow); is the column in its METHOD §1 unit, or the field damaged?")]
    TooLarge {
        /// File.
        path: PathBuf,
        /// Line.
        line: u64,
        /// Column name.
        column: &'static str,
        /// 1-based column number.
        col_no: usize,
        /// The text found.
        text: String,
        /// The largest magnitude accepted.
        limit: f64,
    },
    /// time_s does not increase.
    #[error("`{path}` line {line}, column `time_s`: time goes from {prev} s to {t} s; rows must be in increasing time order (sort the file, or remove the repeated rows)")]
    TimeNotIncreasing {
        /// File.
        path: PathBuf,
        /// Line.
        line: u64,
        /// Previous time.
        prev: f64,
        /// This time.
        t: f64,
    },
    /// The grid is too irregular to resample.
    #[error("`{path}` line {line}, column `time_s`: an interval of {dt:.6} s against a median of {ts} s; the grid is too irregular to resample (gaps over 2.5 samples); cut the file at the gap and tune each part with --window")]
    Irregular {
        /// File.
        path: PathBuf,
        /// Line of the worst interval's second row.
        line: u64,
        /// The interval.
        dt: f64,
        /// The median interval.
        ts: f64,
    },
    /// A malformed CSV record (quoting, encoding).
    #[error("`{path}` line {line}: {message}")]
    Malformed {
        /// File.
        path: PathBuf,
        /// Line.
        line: u64,
        /// The parser's message.
        message: String,
    },
}

/// A canonical CSV read into a uniform record.
#[derive(Debug)]
pub struct CsvRecord {
    /// The record.
    pub signals: Signals,
    /// Warnings (extra columns ignored, resampling done).
    pub warnings: Vec<Warning>,
}

/// The largest magnitude a CSV value may have: far past any physical signal in METHOD §1's
/// units, and small enough that the products and sums of the regression (squares of filtered
/// signals over millions of rows) stay finite.
pub const MAX_MAGNITUDE: f64 = 1e100;

/// Why the header lacks `missing`, when it can be seen: one field holding `;` or tabs (another
/// separator, likely with decimal commas), or the name in another case. Empty when nothing
/// explains it.
fn header_hint(head: &csv::StringRecord, missing: &str) -> String {
    let fields: Vec<&str> = head
        .iter()
        .map(|f| f.trim_start_matches('\u{feff}'))
        .collect();
    let one = |sep: char| fields.len() <= 2 && fields.iter().any(|f| f.contains(sep));
    if one(';') {
        return "; the header is split by `;`, not `,`: the file looks written with `;` separators (and likely decimal commas, as spreadsheets in many locales write); the canonical CSV uses `,` between fields and `.` in numbers (convert with e.g. `sed 's/,/./g; s/;/,/g'`)".into();
    }
    if one('\t') {
        return "; the header is split by tabs, not `,`: convert the file to `,` separators (e.g. `tr '\\t' ','`)".into();
    }
    if let Some(found) = fields
        .iter()
        .find(|f| f.eq_ignore_ascii_case(missing) || f.trim().eq_ignore_ascii_case(missing))
    {
        return format!("; found `{found}`: headers are lower case (`{missing}`)");
    }
    String::new()
}

/// The canonical header line of the required columns (the optional yaw columns follow it when a
/// record has them).
pub fn header() -> String {
    std::iter::once("time_s")
        .chain(Channel::PAIR.iter().map(|c| c.name()))
        .collect::<Vec<_>>()
        .join(",")
}

/// The header line of a record: the required columns and the yaw columns it holds.
pub fn header_of(s: &Signals) -> String {
    std::iter::once("time_s")
        .chain(s.channels().map(|c| c.name()))
        .collect::<Vec<_>>()
        .join(",")
}

/// Reads a canonical CSV file.
///
/// # Errors
/// A [`CsvError`] naming the file, line and column of the first problem.
pub fn read_path(path: &Path) -> Result<CsvRecord, CsvError> {
    read_path_with_progress(path, &|_| {})
}

/// [`read_path`], calling `progress` with the bytes read so far (for a progress line).
///
/// The file is memory-mapped and, in the plain case (module `fast`), parsed in parallel; a file
/// that cannot be mapped (a pipe) or is not plain is read by the general path.
///
/// # Errors
/// As [`read_path`].
pub fn read_path_with_progress(path: &Path, progress: &dyn Fn(u64)) -> Result<CsvRecord, CsvError> {
    let file = std::fs::File::open(path).map_err(|source| CsvError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let len = file.metadata().map(|m| m.len()).unwrap_or(0);
    // SAFETY: a read-only private map; if another process truncates the file while it is read
    // the bytes may change under us (or a page fault raise SIGBUS), the documented limit of
    // reading by memory map, as for the logs (`log::mapped`).
    let map = (len > 0 && file.metadata().is_ok_and(|m| m.is_file()))
        .then(|| unsafe { memmap2::Mmap::map(&file) }.ok())
        .flatten();
    match map {
        Some(map) => read_bytes(&map, path, progress),
        None => read_observed(std::io::BufReader::new(file), path, progress),
    }
}

/// Reads a canonical CSV from any reader; `path` is used in messages only.
///
/// # Errors
/// See [`read_path`].
pub fn read<R: std::io::Read>(input: R, path: &Path) -> Result<CsvRecord, CsvError> {
    read_observed(input, path, &|_| {})
}

/// Reads a canonical CSV held in memory: the plain case in parallel, else the general path.
///
/// # Errors
/// See [`read_path`].
pub fn read_bytes(
    bytes: &[u8],
    path: &Path,
    progress: &dyn Fn(u64),
) -> Result<CsvRecord, CsvError> {
    progress(0);
    let plain_start = !matches!(
        bytes.first(),
        None | Some(b'#' | b'\n' | b'\r' | b' ' | b'\t')
    );
    let header_end = bytes.iter().position(|&b| b == b'\n');
    if let (true, Some(end)) = (plain_start, header_end) {
        let head_line = &bytes[..end];
        let plain_head = !head_line.contains(&b'"')
            && head_line.iter().filter(|&&b| b == b'\r').count()
                == usize::from(head_line.last() == Some(&b'\r'));
        if plain_head {
            let mut rdr = reader(head_line);
            if let Some(Ok(head)) = rdr.records().next() {
                let (pos, warnings) = columns(&head, path)?;
                let body = bytes.get(end + 1..).unwrap_or_default();
                if let Some(rows) = fast::parse(body, &pos, head.len()) {
                    progress(bytes.len() as u64);
                    if rows.time_s.len() >= 2 {
                        let line = |row| fast::line_of_row(body, 2, row);
                        return on_grid(rows.time_s, rows.data, &line, warnings, path);
                    }
                }
            }
        }
    }
    read_observed(bytes, path, progress)
}

/// The `csv` reader of the general path.
fn reader<R: std::io::Read>(input: R) -> csv::Reader<R> {
    csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(input)
}

/// (slot, column) pairs: slot 0 time, 1.. the channels.
type SlotColumns = Vec<(usize, usize)>;

/// The file's column of time and of each channel it holds, as [`SlotColumns`], from the header,
/// and the warning for the columns it ignores.
fn columns(head: &csv::StringRecord, path: &Path) -> Result<(SlotColumns, Vec<Warning>), CsvError> {
    let p = || path.to_path_buf();
    let mut pos: [Option<usize>; Channel::COUNT + 1] = [None; Channel::COUNT + 1];
    let mut ignored = Vec::new();
    for (i, name) in head.iter().enumerate() {
        let name = name.trim_start_matches('\u{feff}');
        let slot = if name == "time_s" {
            Some(0)
        } else {
            Channel::from_name(name).map(|c| c.index() + 1)
        };
        let first = match slot {
            Some(s) => pos[s].replace(i),
            None => {
                ignored.push(name.to_string());
                let twice = head.iter().filter(|h| *h == name).count() > 1;
                let first = head.iter().position(|h| h == name).unwrap_or(0);
                (twice && first != i).then_some(first)
            }
        };
        if let Some(first) = first {
            return Err(CsvError::DuplicateColumn {
                path: p(),
                column: name.to_string(),
                first: first + 1,
                second: i + 1,
            });
        }
    }
    for (s, c) in pos.iter().enumerate() {
        if c.is_none() && (s == 0 || !Channel::ALL[s - 1].is_yaw()) {
            let column = if s == 0 {
                "time_s"
            } else {
                Channel::ALL[s - 1].name()
            };
            return Err(CsvError::MissingColumn {
                path: p(),
                column,
                expected: header(),
                hint: header_hint(head, column),
            });
        }
    }
    let mut warnings = Vec::new();
    if !ignored.is_empty() {
        warnings.push(Warning::IgnoredColumns {
            path: path.display().to_string(),
            columns: ignored,
        });
    }
    // (slot, file column) of time and each channel the file holds
    let pos = pos
        .iter()
        .enumerate()
        .filter_map(|(s, c)| Some((s, (*c)?)))
        .collect();
    Ok((pos, warnings))
}

/// The names of the slots: `time_s`, then the channels.
fn slot_names() -> Vec<&'static str> {
    std::iter::once("time_s")
        .chain(Channel::ALL.iter().map(|c| c.name()))
        .collect()
}

/// A field's value, checked: a number, finite, not too large.
fn value(
    text: &str,
    line: u64,
    column: &'static str,
    col: usize,
    path: &Path,
) -> Result<f64, CsvError> {
    let (p, text_) = (|| path.to_path_buf(), || text.to_string());
    let v: f64 = text.parse().map_err(|_| CsvError::BadNumber {
        path: p(),
        line,
        column,
        col_no: col + 1,
        text: text_(),
    })?;
    if !v.is_finite() {
        return Err(CsvError::NotFinite {
            path: p(),
            line,
            column,
            col_no: col + 1,
            text: text_(),
        });
    }
    if v.abs() > MAX_MAGNITUDE {
        return Err(CsvError::TooLarge {
            path: p(),
            line,
            column,
            col_no: col + 1,
            text: text_(),
            limit: MAX_MAGNITUDE,
        });
    }
    Ok(v)
}

/// The general path: every record through the `csv` reader, each field checked.
fn read_observed<R: std::io::Read>(
    input: R,
    path: &Path,
    progress: &dyn Fn(u64),
) -> Result<CsvRecord, CsvError> {
    let p = || path.to_path_buf();
    let mut rdr = reader(input);
    let mut records = rdr.records();
    let malformed = |e: csv::Error| match e.kind() {
        csv::ErrorKind::Io(_) => CsvError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::other(e.to_string()),
        },
        _ => CsvError::Malformed {
            path: path.to_path_buf(),
            line: e.position().map_or(0, |p| p.line()),
            message: e.to_string(),
        },
    };
    let head = match records.next() {
        None => {
            return Err(CsvError::Empty {
                path: p(),
                detail: ": no header",
            })
        }
        Some(r) => r.map_err(malformed)?,
    };
    let (pos, warnings) = columns(&head, path)?;
    let names = slot_names();
    let mut time_s: Vec<f64> = Vec::new();
    let mut lines: Vec<u64> = Vec::new();
    let mut data: [Vec<f64>; Channel::COUNT] = Default::default();
    for (n, rec) in records.enumerate() {
        let rec = rec.map_err(malformed)?;
        let line = rec.position().map_or(0, |p| p.line());
        if n.is_multiple_of(4096) {
            progress(rec.position().map_or(0, |p| p.byte()));
        }
        if rec.len() == 1 && rec.get(0) == Some("") {
            continue; // blank line
        }
        if rec.len() < head.len() {
            return Err(CsvError::ShortRow {
                path: p(),
                line,
                found: rec.len(),
                expected: head.len(),
            });
        }
        for &(s, col) in &pos {
            let v = value(rec.get(col).unwrap_or(""), line, names[s], col, path)?;
            if s > 0 {
                data[s - 1].push(v);
                continue;
            }
            if let Some(&prev) = time_s.last() {
                if v <= prev {
                    return Err(CsvError::TimeNotIncreasing {
                        path: p(),
                        line,
                        prev,
                        t: v,
                    });
                }
            }
            time_s.push(v);
            lines.push(line);
        }
    }
    if time_s.len() < 2 {
        return Err(CsvError::Empty {
            path: p(),
            detail: if time_s.is_empty() {
                ": header only"
            } else {
                ": one row only"
            },
        });
    }
    on_grid(
        time_s,
        data,
        &|row| lines.get(row).copied().unwrap_or(0),
        warnings,
        path,
    )
}

/// A record from columns already in memory (the Python package's signals): the same grid rule as
/// a CSV file (the median interval snapped, resampled when the jitter exceeds 1 %), rows
/// counted as the lines of a CSV with a header would be (row 0 is line 2). The columns must be
/// finite, `time_s` increasing, each as long as `time_s` (at least 2 rows); a yaw column may be
/// empty (absent).
///
/// # Errors
/// [`CsvError::Empty`] for fewer than 2 rows, [`CsvError::Irregular`] for a gap over 2.5
/// samples.
pub fn from_columns(
    time_s: Vec<f64>,
    data: [Vec<f64>; Channel::COUNT],
    label: &Path,
) -> Result<CsvRecord, CsvError> {
    assert!(
        Channel::ALL.iter().all(|c| {
            let len = data[c.index()].len();
            len == time_s.len() || (c.is_yaw() && len == 0)
        }),
        "every column as long as time_s"
    );
    if time_s.len() < 2 {
        return Err(CsvError::Empty {
            path: label.to_path_buf(),
            detail: ": one row only",
        });
    }
    on_grid(time_s, data, &|row| row as u64 + 2, Vec::new(), label)
}

/// The uniform record of checked columns: the median interval snapped to the grid, resampled
/// when the jitter exceeds 1 %.
fn on_grid(
    time_s: Vec<f64>,
    mut data: [Vec<f64>; Channel::COUNT],
    line_of_row: &dyn Fn(usize) -> u64,
    mut warnings: Vec<Warning>,
    path: &Path,
) -> Result<CsvRecord, CsvError> {
    let p = || path.to_path_buf();
    let dts = time_s.windows(2).map(|w| w[1] - w[0]);
    let (worst_i, worst_dt) =
        dts.clone().enumerate().fold(
            (0, 0.0),
            |(bi, bd), (i, d)| if d > bd { (i, d) } else { (bi, bd) },
        );
    let min_dt = dts.clone().fold(f64::INFINITY, f64::min);
    // the middle of the sorted intervals, counted in one pass (no copy, no sort)
    let Some(mid) = crate::signals::timebase::middle(dts) else {
        return Err(CsvError::Empty {
            path: p(),
            detail: ": one row only",
        });
    };
    let ts = snap_ts(mid);
    let jitter = (worst_dt - ts).abs().max((min_dt - ts).abs()) / ts;
    if jitter <= 0.01 {
        return Ok(CsvRecord {
            signals: Signals {
                ts,
                time_s,
                data,
                flight: Default::default(),
            },
            warnings,
        });
    }
    if worst_dt > 2.5 * ts {
        return Err(CsvError::Irregular {
            path: p(),
            line: line_of_row(worst_i + 1),
            dt: worst_dt,
            ts,
        });
    }
    warnings.push(Warning::NonUniformGrid {
        path: path.display().to_string(),
        min_dt,
        max_dt: worst_dt,
        ts,
    });
    let mut raw = RawSignals::default();
    let t = super::Stamps::from(time_s);
    for c in Channel::ALL {
        if data[c.index()].is_empty() {
            continue;
        }
        let s = raw.series_mut(c);
        s.t = t.clone();
        s.y = std::mem::take(&mut data[c.index()]);
    }
    let g = to_grid(&raw, Some(ts)).map_err(|e| CsvError::Malformed {
        path: p(),
        line: 0,
        message: e.to_string(),
    })?;
    warnings.extend(g.warnings);
    Ok(CsvRecord {
        signals: g.signals,
        warnings,
    })
}

/// Writes a record as canonical CSV, every value at full (round-trip) precision; the yaw
/// columns only when the record has them.
///
/// # Errors
/// The writer's I/O error.
pub fn write<W: Write>(s: &Signals, out: W) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(out);
    writeln!(out, "{}", header_of(s))?;
    let channels: Vec<Channel> = s.channels().collect();
    for k in 0..s.len() {
        write!(out, "{}", s.time_s[k])?;
        for &c in &channels {
            write!(out, ",{}", s.get(c)[k])?;
        }
        writeln!(out)?;
    }
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(n: usize) -> Signals {
        let mut s = Signals::zeros_with_yaw(n, 0.004, 100.0);
        for c in Channel::ALL {
            for (k, v) in s.get_mut(c).iter_mut().enumerate() {
                *v = ((k * (c.index() + 1)) as f64 * 0.013).sin() / 3.0;
            }
        }
        s
    }

    #[test]
    fn write_then_read_is_exact() {
        let s = sample(50);
        let mut buf = Vec::new();
        write(&s, &mut buf).unwrap();
        let r = read(&buf[..], Path::new("mem.csv")).unwrap();
        assert_eq!(r.signals.data, s.data);
        assert_eq!(r.signals.time_s, s.time_s);
        assert_eq!(r.signals.ts, 0.004);
        assert!(r.warnings.is_empty());
    }

    #[test]
    fn columns_in_any_order_and_extra_ones() {
        let s = sample(5);
        let mut buf = Vec::new();
        write(&s, &mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        // move time_s to the end and add an extra column
        let moved: String = text
            .lines()
            .map(|l| {
                let (a, b) = l.split_once(',').unwrap();
                format!("{b},{a},x\n")
            })
            .collect();
        let moved = moved.replacen(",x\n", ",extra\n", 1);
        let r = read(moved.as_bytes(), Path::new("m.csv")).unwrap();
        assert_eq!(r.signals.data, s.data);
        assert_eq!(r.warnings.len(), 1);
    }

    #[test]
    fn yaw_columns_are_optional() {
        let mut s = sample(6);
        let mut buf = Vec::new();
        write(&s, &mut buf).unwrap();
        assert!(String::from_utf8_lossy(&buf).starts_with(&format!(
            "{},yaw,yaw_sp,yaw_rate,yaw_rate_sp,yaw_cmd,yaw_exc\n",
            header()
        )));
        for c in Channel::YAW {
            s.get_mut(c).clear();
        }
        *s.get_mut(Channel::YawRate) = vec![0.5; 6];
        let mut buf = Vec::new();
        write(&s, &mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        assert_eq!(
            text.lines().next(),
            Some(&*format!("{},yaw_rate", header()))
        );
        let r = read(text.as_bytes(), Path::new("m.csv")).unwrap();
        assert_eq!(r.signals.data, s.data);
        assert!(r.signals.has(Channel::YawRate) && !r.signals.has_yaw());
        // without any yaw column: the yaw channels are absent
        let plain: String = text
            .lines()
            .map(|l| format!("{}\n", l.rsplit_once(',').unwrap().0))
            .collect();
        let r = read(plain.as_bytes(), Path::new("p.csv")).unwrap();
        assert!(Channel::YAW.iter().all(|&c| !r.signals.has(c)));
        assert!(r.warnings.is_empty());
    }

    /// Both paths on the same bytes: the same record, or the same error message.
    fn same_as_general(bytes: &[u8]) {
        let path = Path::new("f.csv");
        let fast = read_bytes(bytes, path, &|_| {});
        let general = read(bytes, path);
        match (fast, general) {
            (Ok(a), Ok(b)) => {
                assert_eq!(a.signals.time_s, b.signals.time_s);
                assert_eq!(a.signals.data, b.signals.data);
                assert_eq!(a.signals.ts, b.signals.ts);
                assert_eq!(format!("{:?}", a.warnings), format!("{:?}", b.warnings));
            }
            (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
            (a, b) => panic!("fast {:?} general {:?}", a.map(|_| ()), b.map(|_| ())),
        }
    }

    #[test]
    fn the_parallel_path_reads_what_the_general_path_reads() {
        let s = sample(3000); // about 600 kB: several pieces
        let mut buf = Vec::new();
        write(&s, &mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let r = read_bytes(text.as_bytes(), Path::new("f.csv"), &|_| {}).unwrap();
        assert_eq!(r.signals.data, s.data);
        let lines: Vec<&str> = text.lines().collect();
        // the plain file goes by the parallel path, a quoted field by the general one
        let body = &text.as_bytes()[lines[0].len() + 1..];
        let w = Channel::COUNT + 1;
        let pos: Vec<(usize, usize)> = (0..w).map(|c| (c, c)).collect();
        assert!(fast::parse(body, &pos, w).is_some());
        assert!(fast::parse(text.replacen(",0", ",\"0\"", 1).as_bytes(), &pos, w).is_none());
        let with = |k: usize, f: &dyn Fn(&str) -> String| {
            let mut v: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
            v[k] = f(&v[k]);
            v.join("\n") + "\n"
        };
        // a gap of 11 samples after a comment and an empty line: the error names the line of
        // the row after the gap (line 1001 of the file: 1012 before the 11 lines were cut)
        let gap: String = with(900, &|l| format!("# c\n\n{l}"))
            .lines()
            .enumerate()
            .filter(|(i, _)| !(1000..1011).contains(i))
            .map(|(_, l)| l.to_string() + "\n")
            .collect();
        let e = read_bytes(gap.as_bytes(), Path::new("f.csv"), &|_| {})
            .err()
            .unwrap();
        assert!(e.to_string().contains("line 1001, column `time_s`"), "{e}");
        let cases: Vec<String> = vec![
            text.clone(),
            text.replace('\n', "\r\n"),
            with(1500, &|l| format!("# a comment\n{l}")),
            with(1500, &|l| format!("\n{l}")),
            with(1500, &|l| format!("   \n{l}")),
            with(2999, &|l| l.replacen(',', ", ", 3)),
            with(2000, &|l| l.replacen(',', ",\"1\",", 1)),
            with(2000, &|l| l.replacen(',', ",x,", 1)),
            with(2000, &|l| l.rsplit_once(',').unwrap().0.to_string()),
            with(2000, &|l| l.replacen(',', ",NaN,", 1).replacen(",", "", 1)),
            with(2000, &|l| format!("{l},extra")),
            with(2000, &|l| {
                l.replacen(',', ",1e200,", 1).replacen(",", "", 1)
            }),
            with(2000, &|l| {
                l.replacen(',', ",1e-400,", 1).replacen(",", "", 1)
            }),
            with(2000, &|l| {
                l.replacen(',', ",\u{e9},", 1).replacen(",", "", 1)
            }),
            with(2001, &|_| lines[2000].to_string()),
            with(1, &|l| format!("{l}\r")),
            with(0, &|l| format!("{l},extra")),
            with(0, &|l| format!("\u{feff}{l}")),
            with(0, &|l| l.replace("roll,", "roll_x,")),
            format!("# head comment\n{text}"),
            gap.clone(),
            lines[..2].join("\n"),
            lines[0].to_string(),
        ];
        for (i, c) in cases.iter().enumerate() {
            eprintln!("case {i}");
            same_as_general(c.as_bytes());
        }
        // time going back across a piece edge (pieces are at least 64 KiB)
        let v: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        for k in [400, 800, 1600, 2400] {
            let mut w = v.clone();
            w.swap(k, k + 1);
            same_as_general((w.join("\n") + "\n").as_bytes());
        }
    }
}
