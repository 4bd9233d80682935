//! The two-thread read of a large MCAP file: its chunks in two halves, each walked (and, when
//! compressed, unpacked) by its own thread into its own [`Reader`], the halves joined so that
//! the result is the one pass's exactly.
//!
//! The split is at the chunk record nearest the middle of the chunks' bytes, found in the
//! summary's chunk index. Both readers start from the summary's schemas and channels, so each
//! knows every channel before its first message. What a reader learns from the messages
//! (a channel's field names, its clock, the streams' counts and first and last times, the
//! errors) is joined as the one pass would have continued from the head's state; the topics
//! that feed no series (status, landing, autotune) are kept by the tail as the answers the
//! mapper had, and given again to the head's mapper in order. The series of the tail are put
//! behind the head's ([`Px4Mapper::append_series`]).
//!
//! Where the tail's fresh start could have read something otherwise than the continuation
//! (a schema or channel defined in the walk, a channel read with XCDR2 alignment, an unwanted
//! channel whose first message in the tail decoded to another time, a stream whose first
//! time in the tail is NaN), where either walk did not end cleanly, or the file has MAVLink
//! channels (their mapper is not joined), the halves are dropped and the file is read in one
//! pass. So are files without a summary or whose chunk index is not in file order.

use super::*;
use crate::log::px4::LentPart;

/// Files below this size are read in one pass (a second thread would not pay for itself).
const SPLIT_MIN: usize = 4 << 20;

/// The byte offset of the chunk record a two-thread read splits before and the share of the
/// chunks' bytes after it, or None when the file is read in one pass (see the module doc).
fn split_offset(data: &[u8], summary: &SummaryRead, mode: Mode) -> Option<(usize, Share)> {
    if mode.one_pass {
        return None;
    }
    if mode.split_at.is_none() && (data.len() < SPLIT_MIN || crate::parallel::threads() < 2) {
        return None;
    }
    let summary = summary.as_ref().ok()?.as_ref()?;
    if summary.stats.is_none()
        || summary
            .channels
            .values()
            .any(|c| c.message_encoding == "mavlink")
    {
        return None;
    }
    let chunks = &summary.chunk_indexes;
    let mut end = 0u64;
    for c in chunks {
        if c.chunk_start_offset < end.max(8) {
            return None;
        }
        end = c.chunk_start_offset.checked_add(c.chunk_length)?;
    }
    if end > data.len() as u64 {
        return None;
    }
    let k = match mode.split_at {
        Some(k) => k,
        None => {
            let first = chunks.first()?.chunk_start_offset;
            let mid = first + (end - first) / 2;
            chunks.iter().position(|c| c.chunk_start_offset >= mid)?
        }
    };
    let at = usize::try_from(chunks.get(k)?.chunk_start_offset).ok()?;
    let (opcode, _) = record_header(data.get(at..at.checked_add(9)?)?);
    let first = chunks.first()?.chunk_start_offset;
    let share = Share {
        num: end.saturating_sub(at as u64),
        den: end.saturating_sub(first),
    };
    (opcode == op::CHUNK).then_some((at, share))
}

/// The head's and the tail's parts of each series topic's final columns
/// ([`crate::log::px4::lend`]), sized by the messages of its channels in the chunks before and
/// from byte `at`, as the chunks' message index records count them (a topic with a record
/// that is not where the chunk index says, or whose counts add up to more than the file's
/// bytes could hold, gets none: its series have the room the summary's statistics give). The counts are only
/// claims: a part that is too small takes the rest behind it, one too large leaves a gap the
/// join closes; all of them together are bounded by the messages the file's bytes could hold.
#[allow(clippy::type_complexity)]
fn lend_columns(
    data: &[u8],
    summary: &SummaryRead,
    at: usize,
) -> (Vec<(Px4Topic, LentPart)>, Vec<(Px4Topic, LentPart)>) {
    let (mut heads, mut tails) = (Vec::new(), Vec::new());
    let Ok(Some(summary)) = summary else {
        return (heads, tails);
    };
    // messages before and from `at` per series topic
    let mut counts: Vec<(Px4Topic, usize, usize)> = Vec::new();
    let mut unknown: Vec<Px4Topic> = Vec::new();
    for c in &summary.chunk_indexes {
        let before = c.chunk_start_offset < at as u64;
        for (id, &off) in &c.message_index_offsets {
            let topic = summary.channels.get(id).map(|ch| ch.topic.as_str());
            let Some(t) = topic.and_then(Px4Mapper::topic).filter(|t| t.is_series()) else {
                continue;
            };
            let n = usize::try_from(off)
                .ok()
                .and_then(|o| indexed(data, o, *id));
            let Some(n) = n else {
                unknown.push(t);
                continue;
            };
            let k = match counts.iter().position(|c| c.0 == t) {
                Some(k) => k,
                None => {
                    counts.push((t, 0, 0));
                    counts.len() - 1
                }
            };
            if let Some(e) = counts.get_mut(k) {
                match before {
                    true => e.1 = e.1.saturating_add(n),
                    false => e.2 = e.2.saturating_add(n),
                }
            }
        }
    }
    counts.retain(|c| !unknown.contains(&c.0));
    let mut budget = data.len() / 31;
    counts.retain(
        |&(_, h, n)| match h.checked_add(n).filter(|&s| s <= budget) {
            Some(sum) => {
                budget -= sum;
                true
            }
            None => false,
        },
    );
    // Making a column faults in the huge page at its end (the allocator's mark of the block
    // after it): half the columns' pages. Two threads make half the columns each.
    let make = |counts: &[(Px4Topic, usize, usize)]| {
        let parts = counts
            .iter()
            .filter_map(|&(t, h, n)| Some((t, crate::log::px4::lend(h, n)?)));
        parts.collect::<Vec<_>>()
    };
    let (first, second) = counts.split_at(counts.len() / 2);
    let (mut made, more) = std::thread::scope(|sc| {
        let other = sc.spawn(|| make(first));
        let more = make(second);
        (other.join().unwrap_or_default(), more)
    });
    made.extend(more);
    for (t, (hp, tp)) in made {
        heads.push((t, hp));
        tails.push((t, tp));
    }
    (heads, tails)
}

/// The entries of the message index record of channel `id` at byte `at` (16 bytes each);
/// None when there is no such record there.
fn indexed(data: &[u8], at: usize, id: u16) -> Option<usize> {
    let head = data.get(at..at.checked_add(15)?)?;
    let &[opcode, _, _, _, _, _, _, _, _, c0, c1, l0, l1, l2, l3] = head else {
        return None;
    };
    let len = u32::from_le_bytes([l0, l1, l2, l3]) as usize;
    (opcode == op::MESSAGE_INDEX && u16::from_le_bytes([c0, c1]) == id).then_some(len / 16)
}

/// What the tail's reader held before its walk: its warnings (the summary's, which the head
/// has too) and the schemas and channels it knew.
struct Start {
    warnings: usize,
    defs: usize,
}

/// Reads `data` in two halves on two threads where the file allows it (see the module doc);
/// None: the caller reads it in one pass. Also returns how many messages took the fast path
/// and the offset of the chunk record the read was split before.
pub(super) fn read_split(
    path: &Path,
    data: &[u8],
    opts: &ReadOptions,
    release: &(dyn Fn(usize, usize) + Sync),
    mode: Mode,
    summary: &SummaryRead,
) -> Option<(LogData, u64, usize)> {
    let (at, tail_share) = split_offset(data, summary, mode)?;
    let (head_parts, tail_parts) = lend_columns(data, summary, at);
    let reader = |progress, share, parts: Vec<(Px4Topic, LentPart)>| {
        let mut rd = Reader::new(&ReadOptions {
            progress,
            ..opts.clone()
        });
        rd.general_only = mode.general_only;
        for (t, part) in parts {
            rd.mapper.take_part(t, part);
        }
        let stats = read_summary(&mut rd, data, summary, share);
        (rd, stats)
    };
    // The head reports the progress, scaled to the whole (its half goes at the pace of the
    // tail's). Each writes its series into its part of their final columns where the chunks'
    // message indexes counted them, and has room otherwise (the head for every message).
    let (mut head, stats_count) = reader(
        opts.progress.as_ref().map(|p| p.head(at as u64)),
        Share::ALL,
        head_parts,
    );
    let (mut tail, _) = reader(None, tail_share, tail_parts);
    let start = Start {
        warnings: tail.warnings.len(),
        defs: tail.defs,
    };
    tail.deferred = Some(Vec::new());
    // Each half unpacks its own chunks: the two threads are the two cores.
    let mode = Mode {
        serial: true,
        ..mode
    };
    let (head_end, tail_end) = std::thread::scope(|sc| {
        let head_walk = std::thread::Builder::new()
            .name("mcap-head".into())
            .spawn_scoped(sc, || {
                let span = Span {
                    from: 8,
                    stop: at,
                    keep: RELEASE_STEP / 2,
                };
                walk(&mut head, data, span, release, mode)
            })
            .ok();
        let span = Span {
            from: at,
            stop: usize::MAX,
            keep: RELEASE_STEP / 2,
        };
        let tail_end = walk(&mut tail, data, span, release, mode);
        (head_walk.and_then(|h| h.join().ok()), tail_end)
    });
    let (Some(WalkEnd::Stopped), WalkEnd::Done) = (head_end, tail_end) else {
        return None;
    };
    let joined = join(head, tail, &start)?;
    if let Some(p) = &opts.progress {
        p.set(data.len() as u64);
    }
    let fast = joined.fast_messages;
    let done = finish_walk(joined, path, data, WalkEnd::Done, stats_count).ok()?;
    Some((done, fast, at))
}

/// True when the tail's fresh start read its messages as the one pass, continuing from the
/// head's state, would have (see the module doc).
fn joinable(head: &Reader, tail: &Reader, start: &Start) -> bool {
    if head.defs != start.defs
        || tail.defs != start.defs
        || head.channels.len() != tail.channels.len()
        || head.streams.len() != tail.streams.len()
    {
        return false;
    }
    let channels_fit = head.channels.iter().zip(&tail.channels).all(|(h, t)| {
        !(h.align4 || t.align4 || (!h.wanted && h.names_known && t.unnamed_diverged))
    });
    // A stream the head has named keeps its fields; one whose channel learnt its names in the
    // head without giving any may not take the tail's.
    let fields_fit = head.streams.iter().enumerate().all(|(i, h)| {
        !h.fields.is_empty()
            || tail.streams.get(i).is_none_or(|t| t.fields.is_empty())
            || !head.channels.iter().any(|c| c.stream == i && c.names_known)
    });
    let times_fit = tail
        .streams
        .iter()
        .all(|t| !t.first_s.is_some_and(f64::is_nan) && !t.last_s.is_some_and(f64::is_nan));
    channels_fit && fields_fit && times_fit
}

/// The tail's reader joined behind the head's (None: they cannot be, see [`joinable`]).
fn join(mut head: Reader, mut tail: Reader, start: &Start) -> Option<Reader> {
    if !joinable(&head, &tail, start) {
        return None;
    }
    for d in tail.deferred.take().unwrap_or_default() {
        let answer = |i: usize| d.answers.iter().find(|a| a.0 == i).and_then(|a| a.1);
        head.mapper.push_fields(d.topic, d.t_s, answer);
    }
    if !head.mapper.append_series(std::mem::take(&mut tail.mapper)) {
        return None;
    }
    for &(i, own_stamp) in &tail.notings {
        let Some((h, t)) = head
            .channels
            .get(i as usize)
            .zip(tail.channels.get(i as usize))
        else {
            continue;
        };
        if h.clock_noted {
            continue;
        }
        let list = if own_stamp {
            &mut head.clock_timestamp
        } else {
            &mut head.clock_log_time
        };
        if !list.contains(&t.topic) {
            list.push(t.topic.clone());
        }
        head.notings.push((i, own_stamp));
    }
    for (h, t) in head.channels.iter_mut().zip(&mut tail.channels) {
        h.errors += t.errors;
        if h.first_error.is_none() {
            h.first_error = t.first_error.take();
        }
        h.clock_noted |= t.clock_noted;
        h.names_known |= t.names_known;
    }
    join_streams(&mut head.streams, std::mem::take(&mut tail.streams));
    head.warnings.extend(
        std::mem::take(&mut tail.warnings)
            .into_iter()
            .skip(start.warnings),
    );
    for (id, n) in &tail.unknown_channel {
        *head.unknown_channel.entry(*id).or_insert(0) += n;
    }
    head.chunk_errors.append(&mut tail.chunk_errors);
    head.autotune.append(&mut tail.autotune);
    head.short_messages += tail.short_messages;
    head.messages += tail.messages;
    head.fast_messages += tail.fast_messages;
    Some(head)
}

/// Each stream's count, first and last times and fields as the one pass gives them: the
/// tail's messages taken after the head's (the first time replaced only by a smaller one, the
/// last only by a larger one, as [`Reader`] does per message).
fn join_streams(head: &mut [StreamInfo], tail: Vec<StreamInfo>) {
    for (h, t) in head.iter_mut().zip(tail) {
        h.count += t.count;
        h.first_s = match (h.first_s, t.first_s) {
            (Some(a), Some(b)) if b < a => Some(b),
            (None, b) => b,
            (a, _) => a,
        };
        h.last_s = match (h.last_s, t.last_s) {
            (Some(a), Some(b)) if b > a => Some(b),
            (None, b) => b,
            (a, _) => a,
        };
        if h.fields.is_empty() {
            h.fields = t.fields;
        }
    }
}
