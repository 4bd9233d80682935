//! The DataFlash read on two threads, with the one-thread read's result exactly.
//!
//! A first walk over the record headers sizes the series and finds the split: the first record
//! at or after the chosen byte, provided every record up to there is framed as the one-thread
//! walk would frame it (header, known length, followed by another header), so that both walks
//! see the same records. That walk applies the FMT, FMTU, UNIT and MULT records it passes and
//! hands their state at the split to the second part's walk.
//!
//! The second part's walk takes only what does not depend on what came before: the records it
//! merely counts, and the `ATT`, `ANG`, `RATE` samples (appended after the first part's) and
//! the `SIDD` values (decoded there, handed over). Everything else (FMT and the unit records,
//! PARM, MSG, MODE, SIDS, EV, ARM, PIDR/PIDP/PIDY, untimed records) it leaves, with the
//! points where the first `RATE` record and each resolution of a type's scales fall, as events
//! in file order; the first part's walk takes them after its own records, so its state
//! (SystemID runs, modes, arming, parameters and their changes, warnings in order) is the one
//! pass's. Counts, skipped bytes and the truncation are then added up.

use super::fill::{Rooms, Sink};
use super::format::{HEAD1, HEAD2, HEADER_LEN};
use super::{followed, walk, Cut, Handler, Walk, Watch};
use crate::log::ardupilot::Message;
use crate::signals::Samples;

/// Files shorter than this are read on one thread.
pub(super) const MIN_BYTES: usize = 1 << 20;

/// What the second part's walk leaves for the first part's, in file order.
pub(super) enum Event {
    /// The record at byte `pos`, `len` bytes long, to be taken as the one-thread walk takes it.
    Record { pos: usize, len: usize },
    /// The decode steps of type id (and the unit notes their resolution gives) are resolved
    /// here.
    Steps(usize),
    /// The second part's first `RATE` record.
    RateSeen,
    /// A `SIDD` record's time (s) and its `Time` and `Targ` fields (both finite: the mapper
    /// leaves the others out), to be taken as the one-thread walk takes it.
    Sidd { t: f64, time: f64, targ: f64 },
    /// The next `n` samples of [`Deferred`]'s `SIDD` columns, each a record right after the
    /// one before (no event between) whose `Time` does not run back, so that each joins the
    /// run the one before is in; `last` is the last one's `Time`.
    More { n: usize, last: f64 },
}

/// What the second part's walk leaves for the first part's: the events in file order, and the
/// `SIDD` samples (time, `Targ`) of their [`Event::More`] runs.
#[derive(Default)]
pub(super) struct Deferred {
    events: Vec<Event>,
    sidd: Samples<1>,
    /// True while the last event is a `SIDD` sample or run, so that the next one may join it.
    open: bool,
    /// The `Time` of the last `SIDD` sample taken.
    last: f64,
    /// Samples of the open run not yet in an [`Event::More`].
    pending: usize,
}

impl Deferred {
    /// One more event.
    pub(super) fn push(&mut self, event: Event) {
        self.flush();
        self.open = false;
        self.events.push(event);
    }

    /// A `SIDD` record at `t` (s) with fields `time` and `targ`: left out when either is not
    /// finite (as the mapper leaves it out), added to the run of samples before it when it
    /// comes right after them and its `Time` does not run back (the mapper would add it to
    /// their run), else an event of its own.
    #[inline]
    pub(super) fn sidd(&mut self, t: f64, time: f64, targ: f64) {
        if !(time.is_finite() && targ.is_finite()) {
            return;
        }
        if self.open && time + 1e-6 >= self.last {
            self.pending += 1;
            self.sidd.push(t, [targ]);
        } else {
            self.flush();
            self.events.push(Event::Sidd { t, time, targ });
            self.open = true;
        }
        self.last = time;
    }

    /// Ends the open run's [`Event::More`] (the walk calls it when it ends, too).
    pub(super) fn flush(&mut self) {
        if self.pending > 0 {
            self.events.push(Event::More {
                n: self.pending,
                last: self.last,
            });
            self.pending = 0;
        }
    }
}

/// True for the records the second part's walk takes itself (`time` is the record's stamp).
pub(super) fn own(handler: Handler, time: Option<f64>) -> bool {
    match handler {
        Handler::Plain => true,
        Handler::Mapped(Message::Att | Message::Ang | Message::Rate | Message::Sidd) => {
            time.is_some()
        }
        _ => false,
    }
}

/// True for the records that change how later records are framed or scaled: every walk
/// applies them.
pub(super) fn defines(handler: Handler) -> bool {
    matches!(
        handler,
        Handler::Fmt | Handler::Fmtu | Handler::Unit | Handler::Mult
    )
}

/// On the second part's walk, a mapped record of type `id` decoded into `values` (its steps
/// resolved just now when `fresh`): records the events it gives; true when it is handed over
/// whole (`SIDD`), false when the walk pushes it to its own mapper.
pub(super) fn later(
    events: &mut Deferred,
    mapper: &crate::log::ardupilot::ArdupilotMapper,
    id: usize,
    fresh: bool,
    msg: Message,
    t: f64,
    values: &[Option<f64>],
) -> bool {
    if fresh {
        events.push(Event::Steps(id));
    }
    let value = |i: usize| values.get(i).copied().flatten().unwrap_or(f64::NAN);
    match msg {
        Message::Sidd => {
            events.sidd(t, value(0), value(1));
            true
        }
        Message::Rate if !mapper.rate_seen() => {
            events.push(Event::RateSeen);
            false
        }
        _ => false,
    }
}

/// What the first walk found: the mapped records before the split (all of them, when there is
/// no split) and an estimate of those after it (from the records before and the bytes on
/// either side: the walk stops at the split), and the split with the definitions in force
/// there.
struct Plan {
    before: Vec<(Message, usize)>,
    after: Vec<(Message, usize)>,
    split: Option<(usize, Walk)>,
}

/// Adds `n` records of `m` to `tally`.
fn add(tally: &mut Vec<(Message, usize)>, m: Option<Message>, n: usize) {
    let Some(m) = m.filter(|_| n > 0) else {
        return;
    };
    match tally.iter_mut().find(|(o, _)| *o == m) {
        Some(e) => e.1 += n,
        None => tally.push((m, n)),
    }
}

/// The handler of each type id `w` knows.
fn handlers(w: &Walk) -> [Option<Handler>; 256] {
    let mut h = [None; 256];
    for (slot, t) in h.iter_mut().zip(&w.types) {
        *slot = t.as_ref().map(|t| t.handler);
    }
    h
}

/// Moves the counts of every type id into `tally`, by the message each id now maps to.
fn flush(tally: &mut Vec<(Message, usize)>, count: &mut [usize; 256], h: &[Option<Handler>; 256]) {
    for (n, h) in count.iter_mut().zip(h) {
        if let Some(Handler::Mapped(m)) = h {
            add(tally, Some(*m), *n);
        }
        *n = 0;
    }
}

/// The first walk: follows the records while each is framed as the one-thread walk frames it
/// (it stops at the first that is not; a short count only means the series grow past it),
/// applying the records that define formats and units, counting the mapped ones; the split is
/// the first record at or after `split_at`, where the walk ends.
fn plan(data: &[u8], split_at: Option<usize>) -> Plan {
    let mut w = Walk::new();
    let mut h = handlers(&w);
    let mut count = [0usize; 256];
    let mut tally = [Vec::new(), Vec::new()];
    let mut split = None;
    let mut pos = 0usize;
    loop {
        if split_at.is_some_and(|a| pos >= a) && pos < data.len() {
            let [before, after] = &mut tally;
            flush(before, &mut count, &h);
            split = Some((pos, fork(&w)));
            *after = estimate(before, pos, data.len() - pos);
            break;
        }
        let Some(&[h1, h2, id]) = data.get(pos..pos + HEADER_LEN) else {
            break;
        };
        let Some(len) = w.length_of(id).filter(|_| h1 == HEAD1 && h2 == HEAD2) else {
            break;
        };
        let Some(rec) = data.get(pos..pos + len) else {
            break;
        };
        let end = pos + len;
        if !followed(data, end) {
            break;
        }
        let i = usize::from(id);
        match h.get(i).copied().flatten() {
            Some(Handler::Mapped(_)) => {
                if let Some(n) = count.get_mut(i) {
                    *n += 1;
                }
            }
            Some(d) if defines(d) => {
                let part = usize::from(split.is_some());
                if let Some(t) = tally.get_mut(part) {
                    // a FMT record may give an id another message: its records so far count
                    // as the one it had
                    flush(t, &mut count, &h);
                }
                w.meta(i, d, rec, None);
                h = handlers(&w);
            }
            _ => {}
        }
        pos = end;
    }
    let part = usize::from(split.is_some());
    if let Some(t) = tally.get_mut(part) {
        flush(t, &mut count, &h);
    }
    let [before, after] = tally;
    Plan {
        before,
        after,
        split,
    }
}

/// The records after the split, estimated from `before` (read in `head` bytes) for the `rest`
/// bytes after it, with a margin: room reserved and not filled is only address space, and a
/// short estimate only means the series grow.
fn estimate(before: &[(Message, usize)], head: usize, rest: usize) -> Vec<(Message, usize)> {
    let scale = |n: usize| {
        let n = (n as u128 * rest as u128 / head.max(1) as u128).min(usize::MAX as u128) as usize;
        n.saturating_add(n / 16).saturating_add(256)
    };
    before.iter().map(|&(m, n)| (m, scale(n))).collect()
}

/// A walk for the second part that starts with `w`'s definitions.
fn fork(w: &Walk) -> Walk {
    let mut f = Walk::new();
    f.types.clone_from(&w.types);
    f.lengths = w.lengths;
    f.fmtu_mults.clone_from(&w.fmtu_mults);
    f.fmtu_units.clone_from(&w.fmtu_units);
    f.mults = w.mults;
    f.units.clone_from(&w.units);
    f.streams.clone_from(&w.streams);
    f.stream_index.clone_from(&w.stream_index);
    for t in f.types.iter_mut().flatten() {
        t.steps = None;
    }
    f.defer = Some(Deferred::default());
    f
}

/// Makes room for the records of `tally` that the mapper keeps outside the columns
/// (PIDR/PIDP/PIDY) and for the `SIDD` events a walk over the later part hands over.
fn reserve(w: &mut Walk, tally: &[(Message, usize)]) {
    for &(m, n) in tally {
        if !matches!(m, Message::Att | Message::Ang | Message::Rate) {
            w.mapper.reserve(m, n);
        }
        // room for the SIDD samples made once (a refusal only means they grow)
        if let (Message::Sidd, Some(d)) = (m, w.defer.as_mut()) {
            let Samples { t, y: [y] } = &mut d.sidd;
            let _ = t.try_reserve_exact(n).and_then(|()| y.try_reserve_exact(n));
        }
    }
}

/// Walks all of `data` on this thread, the columns sized for `tally` (nothing sized when it
/// is empty; `plain`: every record on the full path): the walk, and where the file was cut
/// short.
pub(super) fn whole(
    data: &[u8],
    watch: Watch<'_>,
    tally: &[(Message, usize)],
    plain: bool,
) -> (Walk, Option<Cut>) {
    let mut w = Walk::new();
    w.plain = plain;
    reserve(&mut w, tally);
    let mut rooms = Rooms::new(tally);
    let (mut sink, rest) = rooms.parts(tally);
    let rest = rest.done();
    let cut = walk(&mut w, &mut sink, data, 0, watch);
    let written = sink.done();
    match rooms.join(written, rest) {
        Some(cols) => w.mapper.put_columns(cols),
        // the counts did not fit the room (they cannot): read again without one
        None if !tally.is_empty() => return whole(data, watch, &[], plain),
        None => {}
    }
    (w, cut)
}

/// Walks `data`, on two threads when `split_at` gives a split (see the module comment):
/// the walk with everything the one-thread walk gathers, where the file was cut short, and
/// the byte the second thread started at (None: one thread).
pub(super) fn read(
    data: &[u8],
    watch: Watch<'_>,
    split_at: Option<usize>,
) -> (Walk, Option<Cut>, Option<usize>) {
    let Plan {
        before,
        after,
        split,
    } = plan(data, split_at);
    let mut all = before.clone();
    for &(m, n) in &after {
        add(&mut all, Some(m), n);
    }
    let one = || {
        let (w, cut) = whole(data, watch, &all, false);
        (w, cut, None)
    };
    let Some((split, mut later)) = split else {
        return one();
    };
    reserve(&mut later, &after);
    let mut first = Walk::new();
    reserve(&mut first, &all);
    // the columns, sized once: the first part's samples from the start, the second part's
    // after the first part's count
    let mut rooms = Rooms::new(&all);
    let (mut sink, mut other_sink) = rooms.parts(&before);
    let head = data.get(..split).unwrap_or(data);
    let head_progress = watch.progress.map(|p| p.head(split as u64));
    let head_watch = Watch {
        progress: head_progress.as_ref(),
        map: watch.map,
    };
    let other_watch = Watch {
        progress: None,
        map: watch.map,
    };
    let (cut, done) = std::thread::scope(|s| {
        let other = s.spawn(move || {
            let cut = walk(&mut later, &mut other_sink, data, split, other_watch);
            (later, other_sink.done(), cut)
        });
        let cut = walk(&mut first, &mut sink, head, 0, head_watch);
        (cut, other.join())
    });
    let written = sink.done();
    if let (None, Ok((later, other_written, cut))) = (cut, done) {
        let cols = rooms.join(written, other_written);
        if let (Some(cols), true) = (cols, take(&mut first, data, later)) {
            first.mapper.put_columns(cols);
            return (first, cut, Some(split));
        }
    }
    // the first part ends mid-record (it cannot: the first walk framed it), another thread
    // failed or the parts did not fit their room: read on this one
    one()
}

/// Takes the second part's walk `later` into `first`, which has walked the records before it:
/// the events in order, then the counts and skipped bytes. False when a record the events
/// hand back gave a column sample (none does: those go to the second part's own columns).
fn take(first: &mut Walk, data: &[u8], mut later: Walk) -> bool {
    if let Some(d) = later.defer.as_mut() {
        d.flush();
    }
    let mut scratch = Sink::default();
    replay(first, &mut scratch, data, &later);
    if !scratch.done().is_empty() {
        return false;
    }
    first.records += later.records;
    for s in later.streams.into_iter().filter(|s| s.count > 0) {
        let Some(o) = (first.stream_index.get(&s.name)).and_then(|&i| first.streams.get_mut(i))
        else {
            (first.stream_index).insert(s.name.clone(), first.streams.len());
            first.streams.push(s);
            continue;
        };
        o.count += s.count;
        o.first_s = o.first_s.or(s.first_s);
        o.last_s = s.last_s.or(o.last_s);
    }
    first.garbage_regions += later.garbage_regions;
    first.garbage_bytes += later.garbage_bytes;
    first.first_garbage = first.first_garbage.or(later.first_garbage);
    true
}

/// The events of `later` taken by `first`, in order.
fn replay(first: &mut Walk, sink: &mut Sink<'_>, data: &[u8], later: &Walk) {
    let Some(deferred) = &later.defer else {
        return;
    };
    let Samples {
        t: sidd_t,
        y: [sidd_y],
    } = &deferred.sidd;
    let mut taken = 0usize;
    for event in &deferred.events {
        match *event {
            Event::Record { pos, len } => {
                let id = data.get(pos + 2).copied();
                if let (Some(id), Some(rec)) = (id, data.get(pos..pos + len)) {
                    first.record(sink, usize::from(id), pos, rec);
                }
            }
            Event::Steps(id) => first.ensure_steps(id),
            Event::RateSeen => first.mapper.saw_rate(),
            Event::Sidd { t, time, targ } => first.mapper.sidd(t, time, targ),
            Event::More { n, last } => {
                let to = taken.saturating_add(n);
                if let (Some(t), Some(y)) = (sidd_t.get(taken..to), sidd_y.get(taken..to)) {
                    first.mapper.more_sidd(t, y, last);
                }
                taken = to;
            }
        }
    }
}
