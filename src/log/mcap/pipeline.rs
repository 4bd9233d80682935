//! The walk over the file: the linear reader fed from the memory map, with compressed chunks
//! unpacked on a worker thread (a bounded pipeline) while the main thread dispatches messages.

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

/// Decompresses one chunk's data into `buf` (cleared first; it grows with the bytes that
/// really come out, up to the size the header claims, never allocated from the claim itself).
/// Returns where the records are and what went wrong (the records before a fault are kept).
pub(super) fn unpack(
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
}

/// Compressed chunks in the decompression pipeline at once (bounds its memory to a few chunk
/// buffers).
pub(super) const IN_FLIGHT: usize = 2;

/// A compressed chunk on its way through the decompression thread.
pub(super) struct Job {
    pub(super) header: mcap::records::ChunkHeader,
    pub(super) compressed: Vec<u8>,
    pub(super) out: Vec<u8>,
    pub(super) offset: u64,
    pub(super) unpacked: Unpacked,
    pub(super) fault: Option<String>,
}

/// The reading thread's end of the decompression pipeline: chunks go out in file order and
/// come back in the same order (one worker, FIFO channels).
pub(super) struct Pipeline {
    pub(super) to: mpsc::Sender<Job>,
    pub(super) from: mpsc::Receiver<Job>,
    pub(super) pending: usize,
    /// Buffers of finished jobs, reused.
    pub(super) spare: Vec<(Vec<u8>, Vec<u8>)>,
}

impl Pipeline {
    pub(super) fn submit(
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
    pub(super) fn finish_one(&mut self, rd: &mut Reader) -> bool {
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

    pub(super) fn drain(&mut self, rd: &mut Reader) {
        while self.pending > 0 && self.finish_one(rd) {}
    }
}

/// Bytes of the map kept resident behind the read position before they are released.
pub(super) const RELEASE_STEP: usize = 32 << 20;

/// [`read_bytes`], calling `release(offset, len)` on spans of `data` it has finished with (so a
/// memory map's pages do not accumulate: memory stays bounded by the signals kept). Also
/// returns how many messages took the fast path.
pub(super) fn read_inner(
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
    let mut refused: Option<String> = None;
    // Where the next record starts: the linear reader yields every record after the magic, in
    // file order (header, data end and footer included).
    let mut at = mcap::MAGIC.len() as u64;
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
                    let n = need.max(FEED).min(data.len().saturating_sub(fed));
                    let src = data.get(fed..fed + n).unwrap_or_default();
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
                    let offset = at;
                    at += 9 + body.len() as u64;
                    let chunk = mcap::parse_record(op::CHUNK, body);
                    if let Ok(Record::Chunk { header, data }) = &chunk {
                        if let Some(m) = over_cap(header, data.len(), offset, opts.chunk_cap()) {
                            refused = Some(m);
                            break;
                        }
                    }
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
                    let here = at;
                    at += 9 + body.len() as u64;
                    // Only these records change what the reader knows (message indexes and
                    // the like between chunks do not wait for the pipeline).
                    if matches!(opcode, op::MESSAGE | op::SCHEMA | op::CHANNEL) {
                        if let Some(p) = &mut pipe {
                            p.drain(&mut rd);
                        }
                        rd.record(opcode, body, &|| format!("at byte {here}"));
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

    if let Some(message) = refused {
        return Err(LogError::Unsupported {
            path: path.to_path_buf(),
            message,
        });
    }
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
