//! The walk over the file: its top-level records read in place from the memory map (nothing
//! copied), with compressed chunks unpacked on a worker thread (a bounded pipeline) while the
//! main thread dispatches messages.
//!
//! The walk checks what the `mcap` crate's linear reader checks at the top level: the start
//! magic, every record length against the bytes that are there, the data-end and footer
//! records, and the end magic after the footer; a failure stops the walk and is located at the
//! record it happened in.

use super::*;

/// Where [`unpack`] left a chunk's records.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Unpacked {
    /// Uncompressed: the chunk's data are its records.
    InPlace,
    /// Decompressed into the buffer.
    Buffer,
    /// No records (unsupported compression).
    Nothing,
}

/// What a thread keeps across the chunks it decompresses: the zstd context (made at the first
/// zstd chunk).
#[derive(Default)]
pub(super) struct Unpacker {
    zstd: Option<zstd::bulk::Decompressor<'static>>,
}

/// The frame window the streaming decoder accepts (zstd's default `windowLogMax`, 2^27 bytes):
/// a frame that asks more is left to it, so that it refuses it as before.
const ZSTD_WINDOW_MAX: u64 = 1 << 27;

impl Unpacker {
    /// Decompresses `data` in one call into `buf` (cleared; room for `limit` bytes reserved
    /// first, which the cap on a chunk's declared size bounds) when it is exactly one zstd frame
    /// that the streaming decoder would accept; true when that gave exactly `limit` bytes, the
    /// streaming decoder's result for such a frame. Anything else (another layout of frames, a
    /// fault, another size, no memory) returns false with `buf` empty: the streaming decoder
    /// then reads it and says what is wrong, as before. No copy out of a window and no zeroing
    /// of the output, and the context is reused.
    fn zstd_whole(&mut self, data: &[u8], limit: u64, buf: &mut Vec<u8>) -> bool {
        use zstd::zstd_safe::{find_frame_compressed_size, get_frame_header, FrameHeaderStatus};
        buf.clear();
        let Ok(want) = usize::try_from(limit) else {
            return false;
        };
        let one_frame = match get_frame_header(data) {
            Ok(FrameHeaderStatus::Complete(h)) => {
                h.windowSize <= ZSTD_WINDOW_MAX
                    && find_frame_compressed_size(data) == Ok(data.len())
            }
            _ => false,
        };
        if !one_frame || buf.try_reserve(want).is_err() {
            return false;
        }
        if self.zstd.is_none() {
            self.zstd = zstd::bulk::Decompressor::new().ok();
        }
        let Some(d) = self.zstd.as_mut() else {
            return false;
        };
        let whole = matches!(d.decompress_to_buffer(data, buf), Ok(n) if n == want);
        if !whole {
            buf.clear();
        }
        whole
    }
}

/// Decompresses one chunk's data into `buf` (cleared first). The streaming decoder's output
/// grows with the bytes that really come out, up to the size the header claims; the one-call
/// zstd decoder ([`Unpacker::zstd_whole`]) reserves the claim, which the caller has held to
/// the cap on one chunk. Returns where the records are and what went wrong (the records before
/// a fault are kept).
pub(super) fn unpack(
    header: &mcap::records::ChunkHeader,
    data: &[u8],
    buf: &mut Vec<u8>,
    unpacker: &mut Unpacker,
) -> (Unpacked, Option<String>) {
    buf.clear();
    match header.compression.as_str() {
        "" => (Unpacked::InPlace, None),
        "zstd" if unpacker.zstd_whole(data, header.uncompressed_size, buf) => {
            (Unpacked::Buffer, None)
        }
        "zstd" | "lz4" => (Unpacked::Buffer, streamed(header, data, buf)),
        other => (
            Unpacked::Nothing,
            Some(format!(
                "chunk compression `{other}` is not supported (zstd, lz4 and none are)"
            )),
        ),
    }
}

/// Decompresses a zstd or lz4 chunk's data through the streaming decoder into `buf` (empty),
/// at most the size the header claims; returns what went wrong (the bytes before a fault are
/// kept).
fn streamed(header: &mcap::records::ChunkHeader, data: &[u8], buf: &mut Vec<u8>) -> Option<String> {
    use std::io::Read;
    let limit = header.uncompressed_size;
    let r = if header.compression == "zstd" {
        zstd::stream::read::Decoder::with_buffer(data)
            .and_then(|d| d.single_frame().take(limit).read_to_end(buf))
    } else {
        lz4::Decoder::new(data).and_then(|d| d.take(limit).read_to_end(buf))
    };
    match r {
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
    }
}

/// The message refusing a compressed chunk whose declared size is over `cap` bytes (None: within
/// it). The decompression itself is bounded by the declared size ([`unpack`]), so no chunk ever
/// takes more than the cap, whatever its bytes really hold.
pub(super) fn over_cap(
    header: &mcap::records::ChunkHeader,
    compressed: usize,
    offset: u64,
    cap: u64,
) -> Option<String> {
    if header.compression.is_empty() || header.uncompressed_size <= cap {
        return None;
    }
    let mib = |b: u64| b.div_ceil(1 << 20);
    Some(format!(
        "the {} chunk record at byte {offset} declares {} bytes ({} MiB) of records from {compressed} compressed bytes, more than the limit of {cap} bytes ({} MiB) on one decompressed chunk; if the file is genuine, raise the limit with --max-chunk-mib {}",
        header.compression,
        header.uncompressed_size,
        mib(header.uncompressed_size),
        mib(cap),
        mib(header.uncompressed_size)
    ))
}

/// How [`read_inner`] reads (the defaults are the fast ones; the others are the references
/// the tests compare them with).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Mode {
    /// Every CDR payload through the general decoder.
    pub(super) general_only: bool,
    /// Compressed chunks decompressed on the reading thread.
    pub(super) serial: bool,
    /// One pass only (no two-thread read, whatever the file's size).
    pub(super) one_pass: bool,
    /// Split the read before this chunk (its number in the summary's chunk index), whatever
    /// the file's size and the thread count (the tests' way to split small files).
    pub(super) split_at: Option<usize>,
}

/// Compressed chunks in the decompression pipeline at once (bounds its memory to a few chunk
/// buffers).
pub(super) const IN_FLIGHT: usize = 2;

/// A compressed chunk on its way through the decompression thread (its bytes stay in the map).
pub(super) struct Job<'a> {
    pub(super) header: mcap::records::ChunkHeader,
    pub(super) compressed: &'a [u8],
    pub(super) out: Vec<u8>,
    pub(super) offset: u64,
    pub(super) unpacked: Unpacked,
    pub(super) fault: Option<String>,
}

/// The reading thread's end of the decompression pipeline: chunks go out in file order and
/// come back in the same order (one worker, FIFO channels).
pub(super) struct Pipeline<'a> {
    pub(super) to: mpsc::Sender<Job<'a>>,
    pub(super) from: mpsc::Receiver<Job<'a>>,
    pub(super) pending: usize,
    /// Output buffers of finished jobs, reused.
    pub(super) spare: Vec<Vec<u8>>,
}

impl<'a> Pipeline<'a> {
    /// Starts the decompression thread in `sc` (None when it cannot be started).
    fn start<'scope>(sc: &'scope std::thread::Scope<'scope, 'a>) -> Option<Pipeline<'a>> {
        let (to, work) = mpsc::channel::<Job<'a>>();
        let (done, from) = mpsc::channel::<Job<'a>>();
        std::thread::Builder::new()
            .name("mcap-unpack".into())
            .spawn_scoped(sc, move || {
                let mut unpacker = Unpacker::default();
                for mut job in work {
                    let (unpacked, fault) =
                        unpack(&job.header, job.compressed, &mut job.out, &mut unpacker);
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
    }

    pub(super) fn submit(
        &mut self,
        rd: &mut Reader,
        header: mcap::records::ChunkHeader,
        data: &'a [u8],
        offset: u64,
    ) {
        while self.pending >= IN_FLIGHT {
            if !self.finish_one(rd) {
                break;
            }
        }
        let job = Job {
            header,
            compressed: data,
            out: self.spare.pop().unwrap_or_default(),
            offset,
            unpacked: Unpacked::Nothing,
            fault: None,
        };
        match self.to.send(job) {
            Ok(()) => self.pending += 1,
            // The worker is gone: read this chunk here.
            Err(mpsc::SendError(job)) => {
                self.drain(rd);
                rd.chunk_data(&job.header, job.compressed, job.offset);
            }
        }
    }

    /// Reads the oldest chunk in flight; false when the worker has stopped.
    pub(super) fn finish_one(&mut self, rd: &mut Reader) -> bool {
        match self.from.recv() {
            Ok(job) => {
                self.pending = self.pending.saturating_sub(1);
                let records: &[u8] = match job.unpacked {
                    Unpacked::Buffer => &job.out,
                    Unpacked::InPlace => job.compressed,
                    Unpacked::Nothing => &[],
                };
                rd.chunk_records(records, job.fault, job.offset);
                if self.spare.len() <= IN_FLIGHT {
                    self.spare.push(job.out);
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

    pub(super) fn drain(&mut self, rd: &mut Reader) {
        while self.pending > 0 && self.finish_one(rd) {}
    }
}

/// Bytes of the map kept resident behind the read position before they are released.
pub(super) const RELEASE_STEP: usize = 32 << 20;

/// Where the walk stopped: the record (or the end magic) it stopped in.
pub(super) struct Located {
    pub(super) start: u64,
    /// The record's opcode; None at the end magic or where the file ends between records.
    pub(super) opcode: Option<u8>,
    pub(super) claimed: Option<u64>,
    /// The record runs past the end of the file.
    pub(super) cut: bool,
}

/// Why the walk stopped early: the error, and the record it happened in.
pub(super) struct Failure {
    pub(super) error: McapError,
    pub(super) at: Located,
}

/// How the walk ended.
pub(super) enum WalkEnd {
    /// The footer and the end magic were read (or the walk stopped where the file says it
    /// ends): no failure.
    Done,
    /// The walk stopped at a record that is cut, too long or does not parse.
    Failed(Failure),
    /// A chunk was refused before decompression (the message says why).
    Refused(String),
    /// The walk reached the record its span stops at (the head of a two-thread read).
    Stopped,
}

/// The top-level record at `pos`: its opcode and body, or why there is none.
fn record_at(data: &[u8], pos: usize) -> Result<(u8, &[u8]), Failure> {
    let Some(head) = data.get(pos..pos.saturating_add(9)) else {
        // The file ends at or inside a record header.
        return Err(ends_at(data, pos));
    };
    let (opcode, len) = record_header(head);
    let at = Located {
        start: pos as u64,
        opcode: Some(opcode),
        claimed: Some(len),
        cut: true,
    };
    let body = usize::try_from(len)
        .ok()
        .and_then(|n| (pos + 9).checked_add(n))
        .and_then(|end| data.get(pos + 9..end));
    match body {
        Some(body) => Ok((opcode, body)),
        None if len > data.len() as u64 => Err(Failure {
            error: McapError::RecordTooLarge { opcode, len },
            at,
        }),
        None => Err(Failure {
            error: McapError::UnexpectedEof,
            at,
        }),
    }
}

/// The end of the file after the footer record at `pos` (`body` its body): the footer must
/// parse and the end magic follow it.
fn after_footer(data: &[u8], pos: usize, body: &[u8]) -> WalkEnd {
    let here = |cut| Located {
        start: pos as u64,
        opcode: Some(op::FOOTER),
        claimed: Some(body.len() as u64),
        cut,
    };
    if let Err(error) = mcap::parse_record(op::FOOTER, body) {
        return WalkEnd::Failed(Failure {
            error,
            at: here(false),
        });
    }
    let end = pos + 9 + body.len();
    match data.get(end..end + mcap::MAGIC.len()) {
        Some(m) if m == mcap::MAGIC => WalkEnd::Done,
        Some(_) => WalkEnd::Failed(Failure {
            error: McapError::BadMagic,
            at: Located {
                start: end as u64,
                opcode: None,
                claimed: None,
                cut: false,
            },
        }),
        None => WalkEnd::Failed(ends_at(data, end)),
    }
}

/// The file ends at `pos`, or inside what starts there: no whole record header is left.
fn ends_at(data: &[u8], pos: usize) -> Failure {
    Failure {
        error: McapError::UnexpectedEof,
        at: Located {
            start: pos as u64,
            opcode: data.get(pos).copied(),
            claimed: None,
            cut: pos < data.len(),
        },
    }
}

/// The chunk record at `offset` (`body` its body): refused when it declares more than the cap,
/// else decompressed on the pipeline (started at the first compressed chunk) or read here.
fn on_chunk<'a, 'scope>(
    rd: &mut Reader,
    pipe: &mut LazyPipe<'a, 'scope>,
    body: &'a [u8],
    offset: u64,
) -> Result<(), String> {
    let chunk = mcap::parse_record(op::CHUNK, body);
    let (header, data) = match chunk {
        Ok(Record::Chunk {
            header,
            data: std::borrow::Cow::Borrowed(data),
        }) => (header, data),
        Ok(_) => return Ok(()),
        Err(e) => {
            pipe.drain(rd);
            rd.chunk_errors.push(format!("near byte {offset}: {e}"));
            return Ok(());
        }
    };
    if let Some(m) = over_cap(&header, data.len(), offset, rd.opts.chunk_cap()) {
        return Err(m);
    }
    match pipe.get(matches!(header.compression.as_str(), "zstd" | "lz4")) {
        Some(p) => p.submit(rd, header, data, offset),
        None => {
            pipe.drain(rd);
            rd.chunk_data(&header, data, offset);
        }
    }
    Ok(())
}

/// The decompression pipeline, started at the first compressed chunk (none for uncompressed
/// files or a serial read).
struct LazyPipe<'a, 'scope> {
    scope: &'scope std::thread::Scope<'scope, 'a>,
    pipe: Option<Pipeline<'a>>,
    may_spawn: bool,
}

impl<'a, 'scope> LazyPipe<'a, 'scope> {
    /// The pipeline, when `compressed` asks for it and it runs.
    fn get(&mut self, compressed: bool) -> Option<&mut Pipeline<'a>> {
        if compressed && std::mem::take(&mut self.may_spawn) {
            self.pipe = Pipeline::start(self.scope);
        }
        self.pipe.as_mut().filter(|_| compressed)
    }

    fn drain(&mut self, rd: &mut Reader) {
        if let Some(p) = &mut self.pipe {
            p.drain(rd);
        }
    }
}

/// The part of the file one walk reads: from the record at `from` to the footer, or to the
/// record at `stop` (the split of a two-thread read: the walk then ends there).
#[derive(Clone, Copy, Debug)]
pub(super) struct Span {
    pub(super) from: usize,
    pub(super) stop: usize,
    /// Bytes of the map kept resident behind the read position before they are released
    /// (two walks at once keep half as much each).
    pub(super) keep: usize,
}

impl Span {
    /// The whole file: from after the magic to the footer.
    pub(super) const WHOLE: Span = Span {
        from: 8,
        stop: usize::MAX,
        keep: RELEASE_STEP,
    };
}

/// Walks the top-level records of `data` in `span`, feeding `rd` (messages outside chunks,
/// chunks through the pipeline), reporting progress and releasing the map behind the read
/// position (from the first whole MiB of the span on).
pub(super) fn walk(
    rd: &mut Reader,
    data: &[u8],
    span: Span,
    release: &(dyn Fn(usize, usize) + Sync),
    mode: Mode,
) -> WalkEnd {
    let progress = rd.opts.progress.clone();
    let parallel = !mode.serial && std::thread::available_parallelism().is_ok_and(|n| n.get() > 1);
    std::thread::scope(|sc| {
        // Compressed chunks are decompressed on a second thread while this one decodes the
        // previous chunk's messages; the records are still read here, in file order, so the
        // result is the serial one exactly (tested).
        let mut pipe = LazyPipe {
            scope: sc,
            pipe: None,
            may_spawn: parallel,
        };
        let mut pos = span.from;
        let mut shown = pos;
        let mut released = if pos <= mcap::MAGIC.len() {
            0
        } else {
            pos.div_ceil(1 << 20) << 20
        };
        let end = loop {
            if pos >= span.stop {
                // The stop must be a record's start: a walk that steps over it is not the
                // part it was asked for.
                break match pos == span.stop {
                    true => WalkEnd::Stopped,
                    false => WalkEnd::Refused(format!("no record starts at byte {}", span.stop)),
                };
            }
            if pos - shown >= FEED {
                shown = pos;
                if let Some(p) = &progress {
                    p.set(pos as u64);
                }
            }
            if pos.saturating_sub(released) >= 2 * span.keep {
                let upto = (pos - span.keep) & !((1 << 20) - 1);
                release(released, upto - released);
                released = upto;
            }
            let (opcode, body) = match record_at(data, pos) {
                Ok(r) => r,
                Err(f) => break WalkEnd::Failed(f),
            };
            let offset = pos as u64;
            match opcode {
                op::CHUNK => {
                    if let Err(m) = on_chunk(rd, &mut pipe, body, offset) {
                        break WalkEnd::Refused(m);
                    }
                }
                op::FOOTER => break after_footer(data, pos, body),
                op::DATA_END => {
                    if let Err(error) = mcap::parse_record(op::DATA_END, body) {
                        let at = Located {
                            start: offset,
                            opcode: Some(opcode),
                            claimed: Some(body.len() as u64),
                            cut: false,
                        };
                        break WalkEnd::Failed(Failure { error, at });
                    }
                }
                // Only these records change what the reader knows (message indexes and the
                // like between chunks do not wait for the pipeline).
                op::MESSAGE | op::SCHEMA | op::CHANNEL => {
                    pipe.drain(rd);
                    rd.record(opcode, body, &|| format!("at byte {offset}"));
                }
                _ => {}
            }
            pos += 9 + body.len();
        };
        pipe.drain(rd);
        end
    })
}

/// The file's summary section, as [`mcap::Summary::read`] gives it.
pub(super) type SummaryRead = Result<Option<mcap::Summary>, McapError>;

/// The part of a file's messages one walk reads, as a fraction `num / den` of the chunks'
/// bytes (the room reserved for its series: a little over that part of the counts).
#[derive(Clone, Copy, Debug)]
pub(super) struct Share {
    pub(super) num: u64,
    pub(super) den: u64,
}

impl Share {
    pub(super) const ALL: Share = Share { num: 1, den: 1 };

    /// `n` messages of the whole file scaled to this share (1/64 over, when a part).
    fn of(self, n: usize) -> usize {
        if self.num >= self.den {
            return n;
        }
        let part = (n as u128 * u128::from(self.num) / u128::from(self.den.max(1))) as usize;
        part.saturating_add(n / 64).min(n)
    }
}

/// Takes the summary section's schemas and channels, reserves room for the mapped series from
/// its per-channel counts (the `share` of them this walk reads) and returns its message count
/// (None without statistics); without a readable summary, a warning.
pub(super) fn read_summary(
    rd: &mut Reader,
    data: &[u8],
    summary: &SummaryRead,
    share: Share,
) -> Option<u64> {
    let summary = match summary {
        Ok(Some(summary)) => summary,
        Ok(None) => {
            rd.warnings.push(Warning::NoSummary { error: None });
            return None;
        }
        Err(e) => {
            rd.warnings.push(Warning::NoSummary {
                error: Some(e.to_string()),
            });
            return None;
        }
    };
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
    let stats = summary.stats.as_ref()?;
    // A count is only a claim, so all of them together are bounded by the messages the file's
    // bytes could hold (a message record takes at least 31 bytes).
    let mut budget = data.len() / 31;
    for (id, &n) in &stats.channel_message_counts {
        let ch = rd.by_id.get(usize::from(*id)).copied().unwrap_or(u32::MAX);
        if let Some(t) = rd.channels.get(ch as usize).and_then(|c| c.px4) {
            let n = usize::try_from(n).unwrap_or(usize::MAX).min(budget);
            rd.mapper.reserve(t, share.of(n));
            budget -= n;
        }
    }
    Some(stats.message_count)
}

/// [`read_bytes`], calling `release(offset, len)` on spans of `data` it has finished with (so a
/// memory map's pages do not accumulate: memory stays bounded by the signals kept). Also
/// returns how many messages took the fast path.
pub(super) fn read_inner(
    path: &Path,
    data: &[u8],
    opts: &ReadOptions,
    release: &(dyn Fn(usize, usize) + Sync),
    mode: Mode,
) -> Result<(LogData, u64), LogError> {
    if !data.starts_with(mcap::MAGIC) {
        return Err(corrupt(
            path,
            0,
            "the file does not start with the MCAP magic `\\x89MCAP0\\r\\n`".into(),
        ));
    }
    if let Some(p) = &opts.progress {
        p.set_total(data.len() as u64);
        p.set(0);
    }
    let summary = mcap::Summary::read(data);
    if let Some((d, fast, _)) = super::split::read_split(path, data, opts, release, mode, &summary)
    {
        return Ok((d, fast));
    }
    let mut rd = Reader::new(opts);
    rd.general_only = mode.general_only;
    let stats_count = read_summary(&mut rd, data, &summary, Share::ALL);
    let end = walk(&mut rd, data, Span::WHOLE, release, mode);
    if let Some(p) = &opts.progress {
        p.set(data.len() as u64);
    }
    let fast = rd.fast_messages;
    finish_walk(rd, path, data, end, stats_count).map(|d| (d, fast))
}

/// The result of a walk that ended with `end`: the reader's summary, with the warnings of how
/// the walk ended (a count that differs from the statistics' `stats_count`, a cut), or the
/// error that ended it.
pub(super) fn finish_walk(
    mut rd: Reader,
    path: &Path,
    data: &[u8],
    end: WalkEnd,
    stats_count: Option<u64>,
) -> Result<LogData, LogError> {
    match end {
        WalkEnd::Refused(message) => Err(LogError::Unsupported {
            path: path.to_path_buf(),
            message,
        }),
        WalkEnd::Failed(f) => {
            stopped_at(&mut rd, path, data, f)?;
            Ok(rd.finish())
        }
        WalkEnd::Done | WalkEnd::Stopped => {
            if let Some(n) = stats_count.filter(|&n| n != rd.messages) {
                rd.warnings.push(Warning::CountMismatch {
                    counted: n,
                    read: rd.messages,
                });
            }
            Ok(rd.finish())
        }
    }
}

/// A walk that stopped early: the complete records of a cut chunk are read, and the stop is
/// an error when no message precedes it, else a warning.
fn stopped_at(rd: &mut Reader, path: &Path, data: &[u8], f: Failure) -> Result<(), LogError> {
    let Failure { error, at } = f;
    if at.cut && at.opcode == Some(op::CHUNK) {
        let from = usize::try_from(at.start)
            .unwrap_or(usize::MAX)
            .saturating_add(9);
        if let Some(partial) = data.get(from..) {
            rd.salvage_chunk(partial, at.start);
        }
    }
    let (len, start) = (data.len(), at.start);
    let claim = at
        .claimed
        .map(|c| format!(", claiming {c} bytes"))
        .unwrap_or_default();
    let place = match (at.opcode.map(opcode_name), at.cut) {
        (None, _) if start >= len as u64 => {
            format!(
                "the file ({len} bytes) ends between two records, without a footer and end magic"
            )
        }
        (None, true) => format!("the file ({len} bytes) ends inside the end magic at byte {start}"),
        (None, false) => format!("the end magic at byte {start} is wrong: {error}"),
        (Some(what), true) => {
            format!("the file ({len} bytes) ends inside the {what} record at byte {start}{claim}")
        }
        (Some(what), false) => {
            format!("reading stopped in the {what} record at byte {start}{claim}: {error}")
        }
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
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(limit: u64) -> mcap::records::ChunkHeader {
        mcap::records::ChunkHeader {
            message_start_time: 0,
            message_end_time: 0,
            uncompressed_size: limit,
            uncompressed_crc: 0,
            compression: "zstd".into(),
            compressed_size: 0,
        }
    }

    /// Compressible bytes that are not all alike.
    fn records(n: usize) -> Vec<u8> {
        (0..n)
            .map(|i| (((i * 7919) % 251) ^ (i / 1000)) as u8)
            .collect()
    }

    #[test]
    fn a_zstd_chunk_unpacks_as_the_streaming_decoder_gives_it() {
        let raw = records(300_000);
        let frame = zstd::bulk::compress(&raw, 3).unwrap();
        let mut checked = zstd::stream::write::Encoder::new(Vec::new(), 3).unwrap();
        checked.include_checksum(true).unwrap();
        std::io::Write::write_all(&mut checked, &raw).unwrap();
        let mut bad_sum = checked.finish().unwrap();
        let last = bad_sum.len() - 1;
        bad_sum[last] ^= 0x55;
        let mut flipped = frame.clone();
        flipped[frame.len() / 2] ^= 0xff;
        let n = raw.len() as u64;
        let cases: Vec<(&str, Vec<u8>, u64)> = vec![
            ("one frame", frame.clone(), n),
            ("a claim short of the frame", frame.clone(), n - 10),
            ("a claim past the frame", frame.clone(), n + 10),
            ("two frames", [frame.clone(), frame.clone()].concat(), 2 * n),
            (
                "bytes after the frame",
                [frame.clone(), vec![1, 2, 3]].concat(),
                n,
            ),
            ("a flipped byte", flipped, n),
            ("a wrong checksum", bad_sum, n),
            ("a cut frame", frame[..frame.len() - 100].to_vec(), n),
            ("no frame", vec![0; 64], n),
            ("nothing", Vec::new(), 0),
        ];
        // One context over every case, as a thread keeps it across chunks.
        let mut unpacker = Unpacker::default();
        let mut buf = records(5);
        let (mut whole, mut faults) = (Vec::new(), 0);
        for (name, data, limit) in &cases {
            let h = header(*limit);
            let mut one_call = Vec::new();
            if unpacker.zstd_whole(data, *limit, &mut one_call) {
                whole.push(*name);
            }
            let (at, fault) = unpack(&h, data, &mut buf, &mut unpacker);
            let mut want = Vec::new();
            let want_fault = streamed(&h, data, &mut want);
            assert_eq!(at, Unpacked::Buffer, "{name}");
            assert_eq!(fault, want_fault, "{name}");
            assert!(
                buf == want,
                "{name}: {} bytes, not {}",
                buf.len(),
                want.len()
            );
            faults += usize::from(fault.is_some());
        }
        // The cases reach both ways: only the good frame takes the one call (a wrong checksum
        // goes to the streaming decoder, which stops at the claimed size before it); five
        // faults.
        assert_eq!((whole, faults), (vec!["one frame"], 5));
        assert!(unpacker.zstd.is_some());
    }
}
