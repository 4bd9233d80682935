//! The `ATT`, `ANG` and `RATE` samples of a DataFlash read, written where they end up.
//!
//! Each message's columns (time and fields) are made once ([`Rooms::new`]) with room for the
//! samples the sizing walk counted before the split and estimated after it. On two threads the
//! room is cut in two ([`Rooms::parts`]): the first part's walk writes from the start, the
//! second part's from the first part's count on, each through a cursor ([`Fill`]). A walk that
//! finds more samples than its part holds keeps the rest aside, and [`Rooms::join`] puts them
//! in file order. When the counts hold (the first part's count is exact, the estimate has a
//! margin) the join only sets the columns' lengths: no second copy of the second part's
//! columns is made, touched or copied. The values are those of [`column_row`], as the mapper's
//! own columns hold them, so the result is the one-thread read's whatever the counts.

use std::mem::MaybeUninit;

use crate::log::ardupilot::{column_row_gaps, column_scale, Message, MessageColumns};
use crate::signals::Samples;

/// A cursor over one part of a message's room: the same number of free slots in each of its
/// `N + 1` columns, filled front to back, and the samples beyond them kept aside.
pub(super) struct Fill<'a, const N: usize> {
    t: &'a mut [MaybeUninit<f64>],
    y: [&'a mut [MaybeUninit<f64>]; N],
    /// Slots every column has (the shortest column's length).
    len: usize,
    /// Slots written, in every column.
    n: usize,
    /// The samples that found no slot, in order.
    more: Samples<N>,
    /// Bit k set once a NaN went to column k (the mapper then leaves those samples out).
    gaps: u32,
}

impl<const N: usize> Default for Fill<'_, N> {
    /// No slot: every sample is kept aside.
    fn default() -> Self {
        Fill {
            t: Default::default(),
            y: std::array::from_fn(|_| Default::default()),
            len: 0,
            n: 0,
            more: Samples::default(),
            gaps: 0,
        }
    }
}

impl<'a, const N: usize> Fill<'a, N> {
    fn new(t: &'a mut [MaybeUninit<f64>], y: [&'a mut [MaybeUninit<f64>]; N]) -> Self {
        let len = y.iter().map(|c| c.len()).fold(t.len(), usize::min);
        Fill {
            t,
            y,
            len,
            n: 0,
            more: Samples::default(),
            gaps: 0,
        }
    }

    /// One sample: into the next slot of every column while there is one, else aside.
    #[inline(always)]
    fn push(&mut self, t: f64, (row, gaps): ([f64; N], u32)) {
        self.gaps |= gaps;
        let n = self.n;
        if n >= self.len {
            self.more.push(t, row);
            return;
        }
        // every column has slot n (n < len): each is written before the slot is counted
        if let Some(s) = self.t.get_mut(n) {
            s.write(t);
        }
        for (c, v) in self.y.iter_mut().zip(row) {
            if let Some(s) = c.get_mut(n) {
                s.write(v);
            }
        }
        self.n = n + 1;
    }

    /// The slots written and the samples kept aside.
    fn done(self) -> Done<N> {
        Done {
            n: self.n,
            more: self.more,
            gaps: self.gaps,
        }
    }
}

/// What one walk wrote into one message's part of the room.
pub(super) struct Done<const N: usize> {
    n: usize,
    more: Samples<N>,
    gaps: u32,
}

/// Where one walk puts its `ATT`, `ANG` and `RATE` samples.
#[derive(Default)]
pub(super) struct Sink<'a> {
    att: Fill<'a, 6>,
    ang: Fill<'a, 6>,
    rate: Fill<'a, 9>,
}

/// What one walk wrote ([`Sink::done`]).
pub(super) struct Written {
    att: Done<6>,
    ang: Done<6>,
    rate: Done<9>,
}

impl Written {
    /// True when the walk wrote no sample.
    pub(super) fn is_empty(&self) -> bool {
        self.att.n + self.ang.n + self.rate.n == 0
            && self.att.more.is_empty()
            && self.ang.more.is_empty()
            && self.rate.more.is_empty()
    }
}

impl Sink<'_> {
    /// Takes a record of `msg` at `t` (seconds) with fields `f` when `msg` is `ATT`, `ANG` or
    /// `RATE` (true); false for every other message.
    #[inline(always)]
    pub(super) fn push(&mut self, msg: Message, t: f64, f: impl Fn(usize) -> Option<f64>) -> bool {
        match msg {
            Message::Att => self.att.push(t, column_row_gaps(msg, f)),
            Message::Ang => self.ang.push(t, column_row_gaps(msg, f)),
            Message::Rate => self.rate.push(t, column_row_gaps(msg, f)),
            _ => return false,
        }
        true
    }

    /// [`Sink::push`] of a record `rec` of `msg` whose fields are f32s: field k at byte
    /// `offsets[k]` (absent where it does not fit) times `scales[k]`, decoded straight into
    /// the row (the same values as `push` of those fields).
    #[inline(always)]
    pub(super) fn push_f32s(
        &mut self,
        msg: Message,
        t: f64,
        rec: &[u8],
        (offsets, scales): (&[usize; 9], &[f64; 9]),
    ) -> bool {
        match msg {
            Message::Att => self.att.push(t, f32_row(msg, rec, offsets, scales)),
            Message::Ang => self.ang.push(t, f32_row(msg, rec, offsets, scales)),
            Message::Rate => self.rate.push(t, f32_row(msg, rec, offsets, scales)),
            _ => return false,
        }
        true
    }

    /// What the walk wrote, which ends the sink's hold on the room.
    pub(super) fn done(self) -> Written {
        Written {
            att: self.att.done(),
            ang: self.ang.done(),
            rate: self.rate.done(),
        }
    }
}

/// The row [`column_row_gaps`] makes of the f32 fields of `rec` at `offsets` times `scales`
/// (NaN and a gap where a field does not fit the record or is not finite).
#[inline(always)]
fn f32_row<const N: usize>(
    msg: Message,
    rec: &[u8],
    offsets: &[usize; 9],
    scales: &[f64; 9],
) -> ([f64; N], u32) {
    let (mut row, mut gaps) = ([f64::NAN; N], 0u32);
    for (k, ((r, &at), &scale)) in row.iter_mut().zip(offsets).zip(scales).enumerate() {
        let bytes = rec
            .get(at..at.wrapping_add(4))
            .and_then(|b| b.try_into().ok());
        match bytes.map(|b| f64::from(f32::from_le_bytes(b)) * scale) {
            Some(v) if v.is_finite() => *r = v * column_scale(msg, k),
            _ => gaps |= 1 << k,
        }
    }
    (row, gaps)
}

/// The final columns of one message, with room for `cap` samples in each.
struct Room<const N: usize> {
    s: Samples<N>,
    /// Free slots in every column (none when a reservation was refused).
    cap: usize,
    /// Where the second part's slots start.
    at: usize,
}

impl<const N: usize> Room<N> {
    /// Room for `n` samples; none when the allocator refuses any column (the samples are then
    /// kept aside and the columns grow as they would without a room).
    fn new(n: usize) -> Self {
        let mut s = Samples::<N>::default();
        let ok = s.t.try_reserve_exact(n).is_ok()
            && s.y.iter_mut().all(|c| c.try_reserve_exact(n).is_ok());
        if !ok {
            s = Samples::default();
        }
        let free =
            s.y.iter()
                .map(|c| c.capacity())
                .fold(s.t.capacity(), usize::min);
        Room {
            s,
            cap: free.min(n),
            at: 0,
        }
    }

    /// The room cut after `head` slots (at most all of it): the first part's cursor and the
    /// second's.
    fn parts(&mut self, head: usize) -> (Fill<'_, N>, Fill<'_, N>) {
        let (cap, at) = (self.cap, head.min(self.cap));
        self.at = at;
        let Samples { t, y } = &mut self.s;
        let (t0, t1) = cut(t, cap, at);
        let mut tails: [&mut [MaybeUninit<f64>]; N] = std::array::from_fn(|_| Default::default());
        let mut tail = tails.iter_mut();
        let heads = y.each_mut().map(|c| {
            let (a, b) = cut(c, cap, at);
            if let Some(slot) = tail.next() {
                *slot = b;
            }
            a
        });
        (Fill::new(t0, heads), Fill::new(t1, tails))
    }

    /// The columns with the first part's samples and then the second's, in file order; None
    /// when what the parts say they wrote does not fit the room (it cannot).
    fn join(self, first: Done<N>, second: Done<N>) -> Option<(Samples<N>, u32)> {
        let Room { mut s, at, .. } = self;
        let gaps = first.gaps | second.gaps;
        let (
            Done {
                n: hn, more: hm, ..
            },
            Done {
                n: tn, more: tm, ..
            },
        ) = (first, second);
        let Samples { t, y } = &mut s;
        let mut ok = join_column(t, at, (hn, &hm.t), (tn, &tm.t));
        for ((c, h), m) in y.iter_mut().zip(&hm.y).zip(&tm.y) {
            ok &= join_column(c, at, (hn, h), (tn, m));
        }
        ok.then_some((s, gaps))
    }
}

/// The free slots `[0, cap)` of column `c` (its spare capacity) cut at `at`; two empty parts
/// where the column has fewer (it cannot: [`Room::new`] made them).
#[allow(clippy::type_complexity)]
fn cut(
    c: &mut Vec<f64>,
    cap: usize,
    at: usize,
) -> (&mut [MaybeUninit<f64>], &mut [MaybeUninit<f64>]) {
    c.spare_capacity_mut()
        .get_mut(..cap)
        .and_then(|free| free.split_at_mut_checked(at))
        .unwrap_or_default()
}

/// Makes column `c` hold, in order, the `hn` values written in its free slots from 0, the
/// values `hm`, the `tn` values written in its free slots from `at`, and the values `tm`. `c`
/// is empty and no slot but those was written since [`cut`] handed them out; false (and `c`
/// left empty) when `hn` or `tn` do not fit the slots there are.
fn join_column(
    c: &mut Vec<f64>,
    at: usize,
    (hn, hm): (usize, &[f64]),
    (tn, tm): (usize, &[f64]),
) -> bool {
    if !c.is_empty() {
        return false;
    }
    let free = c.spare_capacity_mut();
    if hn > at || at.checked_add(tn).is_none_or(|e| e > free.len()) {
        return false;
    }
    if hn < at {
        // the first part wrote fewer samples than it was given slots: the second's move down
        free.copy_within(at..at + tn, hn);
    }
    // SAFETY: `c` is empty, so its free slots are its whole buffer, and the two cursors that
    // [`cut`] made of them have written slots [0, hn) and [at, at + tn) (a `Fill` writes a slot
    // of every column before it counts it, and `hn`/`tn` are its counts); with hn == at these
    // are [0, hn + tn), and otherwise the second run was just copied to [hn, hn + tn). Every
    // one of the first hn + tn elements is therefore an initialised f64, within the capacity.
    unsafe { c.set_len(hn + tn) };
    if !hm.is_empty() {
        c.splice(hn..hn, hm.iter().copied());
    }
    c.extend_from_slice(tm);
    true
}

/// The rooms of the three messages kept in columns.
pub(super) struct Rooms {
    att: Room<6>,
    ang: Room<6>,
    rate: Room<9>,
}

/// The count of `msg` in `tally` (0 where it is absent).
fn count(tally: &[(Message, usize)], msg: Message) -> usize {
    tally
        .iter()
        .filter(|(m, _)| *m == msg)
        .map(|(_, n)| n)
        .sum()
}

impl Rooms {
    /// Room for the samples of every message in `tally` (counts, summed by message).
    pub(super) fn new(tally: &[(Message, usize)]) -> Rooms {
        Rooms {
            att: Room::new(count(tally, Message::Att)),
            ang: Room::new(count(tally, Message::Ang)),
            rate: Room::new(count(tally, Message::Rate)),
        }
    }

    /// The rooms cut after the first part's counts `head`: the first part's sink and the
    /// second's.
    pub(super) fn parts(&mut self, head: &[(Message, usize)]) -> (Sink<'_>, Sink<'_>) {
        let (att0, att1) = self.att.parts(count(head, Message::Att));
        let (ang0, ang1) = self.ang.parts(count(head, Message::Ang));
        let (rate0, rate1) = self.rate.parts(count(head, Message::Rate));
        let first = Sink {
            att: att0,
            ang: ang0,
            rate: rate0,
        };
        let second = Sink {
            att: att1,
            ang: ang1,
            rate: rate1,
        };
        (first, second)
    }

    /// The columns with what the first part's sink wrote and then the second's; None when
    /// they do not fit the rooms (they cannot).
    pub(super) fn join(self, first: Written, second: Written) -> Option<MessageColumns> {
        Some(MessageColumns::new(
            self.att.join(first.att, second.att)?,
            self.ang.join(first.ang, second.ang)?,
            self.rate.join(first.rate, second.rate)?,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Room for `cap` samples cut at `at`, `h` samples pushed into the first part and `t` into
    /// the second (sample k is (k, -k), NaN in field 1 at k = 5): the joined columns, which
    /// must be the samples in order whatever the counts.
    fn run(cap: usize, at: usize, h: usize, t: usize) {
        let row = |k: usize| {
            let v = k as f64;
            let w = if k == 5 { f64::NAN } else { -v };
            ([v, w], u32::from(k == 5) << 1)
        };
        let mut room = Room::<2>::new(cap);
        let (mut first, mut second) = room.parts(at);
        (0..h).for_each(|k| first.push(k as f64 * 0.5, row(k)));
        (h..h + t).for_each(|k| second.push(k as f64 * 0.5, row(k)));
        let (first, second) = (first.done(), second.done());
        let (s, gaps) = room.join(first, second).unwrap();
        let want: Vec<f64> = (0..h + t).map(|k| k as f64).collect();
        assert_eq!(s.y[0], want, "cap {cap} at {at} h {h} t {t}");
        let times: Vec<f64> = want.iter().map(|k| k * 0.5).collect();
        assert_eq!(s.t, times);
        let neg: Vec<bool> = (0..h + t)
            .map(|k| k == 5 || s.y[1][k] == -(k as f64))
            .collect();
        assert!(neg.iter().all(|&b| b) && s.y[1].len() == h + t);
        assert_eq!(gaps, if h + t > 5 { 2 } else { 0 });
    }

    #[test]
    fn every_join_path_gives_the_samples_in_order() {
        // (room, cut, samples of the first part, of the second)
        let cases = [
            // both parts in their room, the second's full or not
            (100, 40, 40, 50),
            (100, 40, 40, 60),
            // the first part short of its count: the second's samples move down
            (100, 40, 33, 50),
            (100, 40, 0, 60),
            // past the first part's count, past the estimate, both
            (100, 40, 47, 20),
            (100, 40, 40, 75),
            (100, 40, 52, 90),
            (10, 10, 12, 3),
            // no room: everything kept aside
            (0, 0, 0, 0),
            (0, 0, 9, 4),
            (0, 30, 9, 4),
        ];
        for (cap, at, h, t) in cases {
            run(cap, at, h, t);
        }
    }
}
