//! A PX4 topic's (roll, pitch) pair and its yaw component: kept on one time vector while every
//! message gives all three (the usual case), and as two series, each with its own instants,
//! from the first message that gives only some of them.

use crate::signals::{Samples, Series};

/// The pair and the yaw of one topic (or `vehicle_attitude`'s older body rates).
#[derive(Clone, Debug)]
pub(super) enum Axes {
    /// Every message so far gave the pair and a finite yaw: roll, pitch, yaw on one time vector.
    Joint(Samples<3>),
    /// The pair and the yaw apart.
    Apart(Samples<2>, Samples<1>),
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
        }
    }

    /// True when no message gave the pair.
    pub(super) fn pair_is_empty(&self) -> bool {
        match self {
            Axes::Joint(s) => s.is_empty(),
            Axes::Apart(p, _) => p.is_empty(),
        }
    }

    /// True when no message gave a finite yaw.
    pub(super) fn yaw_is_empty(&self) -> bool {
        match self {
            Axes::Joint(s) => s.is_empty(),
            Axes::Apart(_, w) => w.is_empty(),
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
        }
    }

    /// `head`'s messages followed by `tail`'s, as one pass over both would have kept them; None
    /// when the memory for both cannot be had.
    pub(super) fn joined(head: Axes, tail: Axes) -> Option<Axes> {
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

    fn pushed(m: &[Message]) -> Axes {
        let mut a = Axes::default();
        for &(t, pair, yaw) in m {
            a.push(t, pair, yaw);
        }
        a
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

    #[test]
    fn joint_series_share_one_time_vector() {
        let ([r, p], y) = pushed(&messages()[..5]).into_series();
        assert!(r.t.same(&p.t) && r.t.same(&y.t));
        assert_eq!(y.y, vec![0.0, 0.5, 1.0, 1.5, 2.0]);
    }
}
