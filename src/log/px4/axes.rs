//! A PX4 topic's (roll, pitch) pair and its yaw component: kept on one time vector while every
//! message gives all three (the usual case), and as two series, each with its own instants,
//! from the first message that gives only some of them. A split read may have a topic's joint
//! samples written in place into windows of its final columns ([`Lent`], see [`super::lent`]).

use super::lent::{self, Window};
use crate::signals::{Samples, Series};

/// The pair and the yaw of one topic (or `vehicle_attitude`'s older body rates).
#[derive(Debug)]
pub(super) enum Axes {
    /// Every message so far gave the pair and a finite yaw: roll, pitch, yaw on one time vector.
    Joint(Samples<3>),
    /// The pair and the yaw apart.
    Apart(Samples<2>, Samples<1>),
    /// Joint samples written into windows lent from the final columns, then what did not go
    /// there.
    Lent(Box<Lent>),
}

/// A part of a topic's columns (time, roll, pitch, yaw) lent to one thread of a split read,
/// and what that thread's messages gave beyond it: from the first message that does not fit
/// (the window full, or not all three values given) every message goes to `rest`, so the
/// samples stay in order.
#[derive(Debug)]
pub(crate) struct Lent {
    cols: [Window; 4],
    rest: Axes,
    spilled: bool,
}

/// The head's and the tail's parts of a topic's columns of `head + tail` samples; None when
/// the memory cannot be had.
pub(crate) fn lend(head: usize, tail: usize) -> Option<(Box<Lent>, Box<Lent>)> {
    let [(h0, t0), (h1, t1), (h2, t2), (h3, t3)] = [
        lent::split(head, tail)?,
        lent::split(head, tail)?,
        lent::split(head, tail)?,
        lent::split(head, tail)?,
    ];
    let part = |cols| {
        Box::new(Lent {
            cols,
            rest: Axes::default(),
            spilled: false,
        })
    };
    Some((part([h0, h1, h2, h3]), part([t0, t1, t2, t3])))
}

impl Lent {
    /// Samples written into the windows (all four hold as many).
    fn len(&self) -> usize {
        let [t, ..] = &self.cols;
        t.len()
    }

    /// True when the windows are full.
    #[inline(always)]
    fn full(&self) -> bool {
        let [t, ..] = &self.cols;
        t.is_full()
    }

    /// [`Axes::push`] into the window while it takes the message, else into `rest`.
    #[inline(always)]
    fn push(&mut self, t: f64, pair: Option<[f64; 2]>, yaw: Option<f64>) {
        if !self.spilled {
            match (pair, yaw) {
                (Some([a, b]), Some(y)) if !self.full() => {
                    let [c0, c1, c2, c3] = &mut self.cols;
                    // the four windows have one size and one fill: each takes the value
                    let _ = c0.put(t) & c1.put(a) & c2.put(b) & c3.put(y);
                    return;
                }
                (None, None) => return,
                _ => self.spilled = true,
            }
        }
        self.rest.push(t, pair, yaw);
    }

    /// The samples written, as owned vectors, followed by `rest`.
    fn owned(self) -> Option<Axes> {
        let [t, a, b, c] = self.cols.each_ref().map(|w| w.written().to_vec());
        let s = Samples { t, y: [a, b, c] };
        Axes::joined(Axes::Joint(s), self.rest)
    }

    /// The head's and the tail's part of one topic's columns joined in place (see
    /// [`lent::rejoin`]), followed by the tail's rest; None when they are not the two parts of
    /// the same columns or the head has a rest (the caller then copies).
    fn rejoined(head: Box<Lent>, tail: Box<Lent>) -> Result<Option<Axes>, (Box<Lent>, Box<Lent>)> {
        let fits = head.rest.is_empty()
            && head
                .cols
                .iter()
                .zip(&tail.cols)
                .all(|(h, t)| lent::fits(h, t));
        if !fits {
            return Err((head, tail));
        }
        let (Lent { cols: h, .. }, Lent { cols: t, rest, .. }) = (*head, *tail);
        let [c0, c1, c2, c3] = h;
        let [d0, d1, d2, d3] = t;
        let joint = (|| {
            let t = lent::rejoin(c0, d0).ok()??;
            let y = [
                lent::rejoin(c1, d1).ok()??,
                lent::rejoin(c2, d2).ok()??,
                lent::rejoin(c3, d3).ok()??,
            ];
            Some(Samples { t, y })
        })();
        Ok(joint.and_then(|s| Axes::joined(Axes::Joint(s), rest)))
    }
}

impl Clone for Axes {
    /// A lent part is cloned as the owned samples it holds.
    fn clone(&self) -> Self {
        match self {
            Axes::Joint(s) => Axes::Joint(s.clone()),
            Axes::Apart(p, w) => Axes::Apart(p.clone(), w.clone()),
            Axes::Lent(l) => {
                let [t, a, b, c] = l.cols.each_ref().map(|w| w.written().to_vec());
                let s = Axes::Joint(Samples { t, y: [a, b, c] });
                Axes::joined(s, l.rest.clone()).unwrap_or_default()
            }
        }
    }
}

impl Default for Axes {
    fn default() -> Self {
        Axes::Joint(Samples::default())
    }
}

impl Axes {
    /// Takes one message's pair (when it gave both) and yaw (when it gave a finite one).
    #[inline(always)]
    pub(super) fn push(&mut self, t: f64, pair: Option<[f64; 2]>, yaw: Option<f64>) {
        if let Axes::Lent(l) = self {
            return l.push(t, pair, yaw);
        }
        if let Axes::Joint(s) = self {
            match (pair, yaw) {
                (Some([a, b]), Some(y)) => return s.push(t, [a, b, y]),
                (None, None) => return,
                _ => self.part(),
            }
        }
        if let Axes::Apart(p, w) = self {
            if let Some(v) = pair {
                p.push(t, v);
            }
            if let Some(v) = yaw {
                w.push(t, [v]);
            }
        }
    }

    /// Takes a part of the topic's final columns when nothing was collected yet (else leaves
    /// the part, whose columns are then copied at the join); false when it was left.
    pub(super) fn take(&mut self, part: Box<Lent>) -> bool {
        if !matches!(self, Axes::Joint(s) if s.is_empty()) {
            return false;
        }
        *self = Axes::Lent(part);
        true
    }

    /// True when no message gave anything.
    pub(super) fn is_empty(&self) -> bool {
        self.pair_is_empty() && self.yaw_is_empty()
    }

    /// Turns a joint record into the pair and the yaw apart (the same samples).
    fn part(&mut self) {
        let (p, w) = std::mem::take(self).into_apart();
        *self = Axes::Apart(p, w);
    }

    /// The pair and the yaw apart.
    fn into_apart(self) -> (Samples<2>, Samples<1>) {
        match self {
            Axes::Joint(s) => {
                let Samples { t, y: [a, b, c] } = s;
                (
                    Samples {
                        t: t.clone(),
                        y: [a, b],
                    },
                    Samples { t, y: [c] },
                )
            }
            Axes::Apart(p, w) => (p, w),
            Axes::Lent(l) => l.owned().unwrap_or_default().into_apart(),
        }
    }

    /// True when no message gave the pair.
    pub(super) fn pair_is_empty(&self) -> bool {
        match self {
            Axes::Joint(s) => s.is_empty(),
            Axes::Apart(p, _) => p.is_empty(),
            Axes::Lent(l) => l.len() == 0 && l.rest.pair_is_empty(),
        }
    }

    /// True when no message gave a finite yaw.
    pub(super) fn yaw_is_empty(&self) -> bool {
        match self {
            Axes::Joint(s) => s.is_empty(),
            Axes::Apart(_, w) => w.is_empty(),
            Axes::Lent(l) => l.len() == 0 && l.rest.yaw_is_empty(),
        }
    }

    /// Room for `n` more messages.
    pub(super) fn reserve(&mut self, n: usize) {
        match self {
            Axes::Joint(s) => s.reserve(n),
            Axes::Apart(p, w) => {
                p.reserve(n);
                w.reserve(n);
            }
            Axes::Lent(_) => {}
        }
    }

    /// The roll and pitch series and the yaw series (joint ones hold one time vector).
    pub(super) fn into_series(self) -> ([Series; 2], Series) {
        match self {
            Axes::Joint(s) => {
                let [a, b, c] = s.into_series();
                ([a, b], c)
            }
            Axes::Apart(p, w) => {
                let [y] = w.into_series();
                (p.into_series(), y)
            }
            Axes::Lent(l) => l.owned().unwrap_or_default().into_series(),
        }
    }

    /// `head`'s messages followed by `tail`'s, as one pass over both would have kept them; None
    /// when the memory for both cannot be had.
    pub(super) fn joined(head: Axes, tail: Axes) -> Option<Axes> {
        let (head, tail) = match (head, tail) {
            (Axes::Lent(h), Axes::Lent(t)) => match Lent::rejoined(h, t) {
                Ok(j) => return j,
                Err((h, t)) => (h.owned()?, t.owned()?),
            },
            (Axes::Lent(h), t) => (h.owned()?, t),
            (h, Axes::Lent(t)) => (h, t.owned()?),
            pair => pair,
        };
        match (head, tail) {
            (Axes::Joint(h), Axes::Joint(t)) => Some(Axes::Joint(joined(h, t)?)),
            (h, t) => {
                let ((hp, hw), (tp, tw)) = (h.into_apart(), t.into_apart());
                Some(Axes::Apart(joined(hp, tp)?, joined(hw, tw)?))
            }
        }
    }
}

/// `head`'s samples followed by `tail`'s, in `head`'s room where it has it; None when the
/// memory for both cannot be had.
fn joined<const N: usize>(mut head: Samples<N>, tail: Samples<N>) -> Option<Samples<N>> {
    if head.is_empty() {
        return Some(tail);
    }
    if tail.is_empty() {
        return Some(head);
    }
    head.t.try_reserve(tail.t.len()).ok()?;
    head.t.extend_from_slice(&tail.t);
    for (h, t) in head.y.iter_mut().zip(&tail.y) {
        h.try_reserve(t.len()).ok()?;
        h.extend_from_slice(t);
    }
    Some(head)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One message: its time, pair and yaw.
    type Message = (f64, Option<[f64; 2]>, Option<f64>);

    /// Messages as (time, pair, yaw): all three, then a NaN-free pair without a yaw, a yaw
    /// without a pair, nothing, and all three again.
    fn messages() -> Vec<Message> {
        let mut m: Vec<_> = (0..6)
            .map(|i| {
                (
                    f64::from(i),
                    Some([f64::from(i), -f64::from(i)]),
                    Some(0.5 * f64::from(i)),
                )
            })
            .collect();
        m.push((6.0, Some([6.0, -6.0]), None));
        m.push((7.0, None, Some(3.5)));
        m.push((8.0, None, None));
        m.extend((9..12).map(|i| (f64::from(i), Some([1.0, 2.0]), Some(f64::from(i)))));
        m
    }

    /// The series as two independent collections would keep them: the pair where it was given,
    /// the yaw where it was given.
    fn apart(m: &[Message]) -> ([Series; 2], Series) {
        let (mut p, mut w) = (Samples::<2>::default(), Samples::<1>::default());
        for &(t, pair, yaw) in m {
            if let Some(v) = pair {
                p.push(t, v);
            }
            if let Some(v) = yaw {
                w.push(t, [v]);
            }
        }
        let [y] = w.into_series();
        (p.into_series(), y)
    }

    /// `m` pushed, into a lent part when one is given.
    fn pushed_to(part: Option<Box<Lent>>, m: &[Message]) -> Axes {
        let mut a = Axes::default();
        if let Some(p) = part {
            assert!(a.take(p));
        }
        for &(t, pair, yaw) in m {
            a.push(t, pair, yaw);
        }
        a
    }

    fn pushed(m: &[Message]) -> Axes {
        pushed_to(None, m)
    }

    #[test]
    fn joint_axes_keep_what_separate_series_keep_and_join_as_one_pass() {
        let m = messages();
        for n in 0..=m.len() {
            let one = pushed(&m[..n]);
            // all three in every message so far: one time vector
            assert_eq!(matches!(one, Axes::Joint(_)), n <= 6, "prefix {n}");
            assert_eq!(one.pair_is_empty(), n == 0);
            assert_eq!(one.into_series(), apart(&m[..n]), "prefix {n}");
            for k in 0..=n {
                let j = Axes::joined(pushed(&m[..k]), pushed(&m[k..n])).expect("memory");
                assert_eq!(j.into_series(), apart(&m[..n]), "split {k} of {n}");
            }
        }
    }

    /// Messages pushed into a lent part.
    fn pushed_into(part: Box<Lent>, m: &[Message]) -> Axes {
        pushed_to(Some(part), m)
    }

    #[test]
    fn lent_parts_join_as_one_pass_whatever_their_room() {
        let m = messages();
        for n in 0..=m.len() {
            for k in 0..=n {
                // room as counted, one short and one over on either side
                for (dh, dt) in [(0, 0), (1, 0), (0, 1), (-1, 0), (0, -1), (-1, -1)] {
                    let room = |c: usize, d: isize| c.saturating_add_signed(d);
                    let (h, t) = lend(room(k, dh), room(n - k, dt)).expect("memory");
                    let (h, t) = (pushed_into(h, &m[..k]), pushed_into(t, &m[k..n]));
                    assert_eq!(h.pair_is_empty(), apart(&m[..k]).0[0].is_empty());
                    let j = Axes::joined(h, t).expect("memory");
                    assert!(!matches!(j, Axes::Lent(_)));
                    assert_eq!(j.into_series(), apart(&m[..n]), "{k} of {n}, {dh} {dt}");
                }
            }
        }
    }

    #[test]
    fn lent_parts_filled_as_counted_join_in_their_block() {
        let m = &messages()[..6];
        for k in 0..=6 {
            let (h, t) = lend(k, 6 - k).expect("memory");
            let (h, t) = (pushed_into(h, &m[..k]), pushed_into(t, &m[k..]));
            let Axes::Lent(l) = &h else {
                panic!("a part taken")
            };
            let block = l.cols.each_ref().map(|w| w.written().as_ptr());
            let Some(Axes::Joint(s)) = Axes::joined(h, t) else {
                panic!("joint messages stay joint")
            };
            let cols = [&s.t, &s.y[0], &s.y[1], &s.y[2]].map(|c| c.as_ptr());
            assert!(k == 0 || cols == block, "split {k}: the columns were moved");
            assert_eq!(Axes::Joint(s).into_series(), apart(m));
        }
    }

    #[test]
    fn joint_series_share_one_time_vector() {
        let ([r, p], y) = pushed(&messages()[..5]).into_series();
        assert!(r.t.same(&p.t) && r.t.same(&y.t));
        assert_eq!(y.y, vec![0.0, 0.5, 1.0, 1.5, 2.0]);
    }
}
