//! Identification windows (METHOD §4) and doublet segments (METHOD §8): which samples of a
//! record each estimate uses, and why a span was rejected. [`excitation`] finds the logged
//! excitation, [`broadband`] excitation without a logged signal, [`detect`] the pilot's doublets,
//! pulses and 3-2-1-1s, [`select`] chooses what a tuning uses, [`doublet`] is METHOD §8's zero
//! set-point rule.

pub mod broadband;
pub mod detect;
pub mod doublet;
pub mod excitation;
pub mod select;

pub use select::{select, InstrumentAdvice, Origin, Selection};

use crate::signals::{Axis, Signals};
use crate::units::Seconds;

/// A span of samples used by one estimate.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Window {
    /// Axis the span belongs to; None serves both axes.
    pub axis: Option<Axis>,
    /// First sample index (inclusive).
    pub first: usize,
    /// Last sample index (inclusive).
    pub last: usize,
    /// What found it: `excitation`, `manual`, `broadband`, or the log marker's source.
    pub source: String,
}

impl Window {
    /// Number of samples.
    pub fn samples(&self) -> usize {
        self.last + 1 - self.first
    }

    /// True when the window serves `axis` (its own, or a window without an axis).
    pub fn serves(&self, axis: Axis) -> bool {
        self.axis.is_none_or(|a| a == axis)
    }
}

/// Why a manual span is not usable.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum WindowError {
    /// The text is not `[AXIS:]START:END`.
    #[error(
        "--window `{0}` is not [roll:|pitch:]START:END in seconds (e.g. 12.5:32 or pitch:40:60)"
    )]
    Syntax(String),
    /// The span holds no samples of the record.
    #[error("--window `{text}` holds no samples: the record spans {t0} s to {t1} s (the log's own clock)")]
    Empty {
        /// What the user wrote.
        text: String,
        /// Record start.
        t0: Seconds,
        /// Record end.
        t1: Seconds,
    },
}

/// Parses a `--window [AXIS:]START:END` span and finds its samples (START ≤ t ≤ END).
///
/// # Errors
/// [`WindowError`] when the text is malformed or the span holds no sample.
pub fn parse_manual(text: &str, s: &Signals) -> Result<Window, WindowError> {
    let parts: Vec<&str> = text.split(':').map(str::trim).collect();
    let (axis, a, b) = match parts.as_slice() {
        [a, b] => (None, *a, *b),
        [ax, a, b] => {
            let axis = match ax.to_ascii_lowercase().as_str() {
                "roll" => Axis::Roll,
                "pitch" => Axis::Pitch,
                _ => return Err(WindowError::Syntax(text.to_string())),
            };
            (Some(axis), *a, *b)
        }
        _ => return Err(WindowError::Syntax(text.to_string())),
    };
    let parse = |v: &str| v.parse::<f64>().ok().filter(|x| x.is_finite());
    let (Some(t_a), Some(t_b)) = (parse(a), parse(b)) else {
        return Err(WindowError::Syntax(text.to_string()));
    };
    if t_b < t_a {
        return Err(WindowError::Syntax(text.to_string()));
    }
    let first = s.index_at_or_after(t_a - 1e-9);
    let end = s.time_s.partition_point(|&t| t <= t_b + 1e-9);
    if s.is_empty() || end <= first {
        let (t0, t1) = match (s.time_s.first(), s.time_s.last()) {
            (Some(a), Some(b)) => (*a, *b),
            _ => (0.0, 0.0),
        };
        return Err(WindowError::Empty {
            text: text.to_string(),
            t0,
            t1,
        });
    }
    Ok(Window {
        axis,
        first,
        last: end - 1,
        source: "manual".into(),
    })
}
