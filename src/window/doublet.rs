//! Doublet segments for evaluation (METHOD §8): per axis, from the first to the last sample
//! where that axis's attitude set-point is non-zero, optionally plus a tail.

use super::Window;
use crate::signals::{Axis, Signals};
use crate::units::Seconds;

/// The doublet segment of one axis, or None when its set-point is zero throughout.
pub fn find_axis(s: &Signals, axis: Axis, tail: Seconds) -> Option<Window> {
    let sp = s.get(axis.angle_sp());
    let first = sp.iter().position(|v| *v != 0.0)?;
    let last = sp.iter().rposition(|v| *v != 0.0)?;
    let extra = if tail > 0.0 {
        (tail / s.ts).round() as usize
    } else {
        0
    };
    let last = (last + extra).min(s.len() - 1);
    Some(Window {
        axis: Some(axis),
        first,
        last,
        source: "set-point".into(),
    })
}
