//! Excitation windows from the logged excitation (METHOD §4): per axis, from the first to the
//! last sample where `*_exc != 0`, with runs of zeros shorter than 0.5 s bridged (a chirp or a
//! PRBS crosses zero).

use super::Window;
use crate::signals::{Axis, Signals};
use crate::units::Seconds;

/// Zero runs shorter than this are bridged (METHOD §4).
pub const BRIDGE_S: Seconds = 0.5;

/// The excitation windows of one axis, in time order.
pub fn find_axis(s: &Signals, axis: Axis) -> Vec<Window> {
    find_in(s.get(axis.exc()), s.ts, Some(axis))
}

/// The yaw excitation windows (`yaw_exc != 0`, the same rules), in time order; a window's
/// `axis` is None (yaw is no roll/pitch [`Axis`]). Empty when the record has no yaw channels.
pub fn find_yaw(s: &Signals) -> Vec<Window> {
    find_in(s.get(crate::signals::Channel::YawExc), s.ts, None)
}

fn find_in(exc: &[f64], ts: Seconds, axis: Option<Axis>) -> Vec<Window> {
    let mut out = Vec::new();
    let mut k = 0;
    let n = exc.len();
    while k < n {
        if exc[k] == 0.0 {
            k += 1;
            continue;
        }
        let first = k;
        let mut last = k;
        let mut j = k + 1;
        while j < n {
            if exc[j] != 0.0 {
                last = j;
                j += 1;
                continue;
            }
            // a run of zeros starting at j
            let mut z = j;
            while z < n && exc[z] == 0.0 {
                z += 1;
            }
            let gap = (z - j) as f64 * ts;
            if z < n && gap < BRIDGE_S - 1e-9 {
                last = z;
                j = z + 1;
            } else {
                j = z;
                break;
            }
        }
        out.push(Window {
            axis,
            first,
            last,
            source: "excitation".into(),
        });
        k = j.max(last + 1);
    }
    out
}

/// The excitation windows of both axes, roll first, each in time order.
pub fn find(s: &Signals) -> Vec<Window> {
    let mut w = find_axis(s, Axis::Roll);
    w.extend(find_axis(s, Axis::Pitch));
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signals::Channel;

    #[test]
    fn short_gaps_are_bridged_long_ones_split() {
        let mut s = Signals::zeros(1000, 0.004, 0.0);
        let e = s.get_mut(Channel::RollExc);
        e[100..200].fill(0.1);
        // gap of 100 samples = 0.4 s: bridged
        e[300..400].fill(-0.1);
        // gap of 200 samples = 0.8 s: split
        e[600..650].fill(0.1);
        let w = find_axis(&s, Axis::Roll);
        assert_eq!(w.len(), 2);
        assert_eq!((w[0].first, w[0].last), (100, 399));
        assert_eq!((w[1].first, w[1].last), (600, 649));
        assert!(find_axis(&s, Axis::Pitch).is_empty());
    }

    #[test]
    fn a_gap_of_exactly_half_a_second_splits() {
        let mut s = Signals::zeros(600, 0.004, 0.0);
        let e = s.get_mut(Channel::PitchExc);
        e[10] = 1.0;
        e[10 + 126] = 1.0; // 125 zeros between = 0.5 s
        e[400] = 1.0;
        e[400 + 125] = 1.0; // 124 zeros = 0.496 s
        let w = find_axis(&s, Axis::Pitch);
        assert_eq!(w.len(), 3);
        assert_eq!((w[2].first, w[2].last), (400, 525));
    }
}
