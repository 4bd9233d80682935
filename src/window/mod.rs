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
#[non_exhaustive]
pub enum WindowError {
    /// The text is not `[AXIS:]START:END`.
    #[error(
        "--window `{0}` is not [roll:|pitch:]START:END in seconds (e.g. 12.5:32 or pitch:40:60)"
    )]
    Syntax(String),
    /// END before START: the two ends are swapped.
    #[error("--window `{text}` ends ({end} s) before it starts ({start} s): give START before END (`{swapped}`)")]
    Reversed {
        /// What the user wrote.
        text: String,
        /// START, seconds.
        start: Seconds,
        /// END, seconds.
        end: Seconds,
        /// The span with its ends in order.
        swapped: String,
    },
    /// The span reaches where the vehicle was not flying (METHOD §15).
    #[error("--window `{text}` reaches {at:.3} s, where {why}; the vehicle flew {flying} (see `vrft inspect`)")]
    NotFlying {
        /// What the user wrote.
        text: String,
        /// First instant of the span outside flight, seconds.
        at: Seconds,
        /// Why the vehicle was not flying there.
        why: &'static str,
        /// The flying spans, as text.
        flying: String,
    },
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

/// Splits samples `first..=last` of `s` into the runs where the vehicle flew (METHOD §15) and
/// the runs where it did not, each of those with why. A record without flight state flew
/// throughout.
pub fn flying_runs(s: &Signals, first: usize, last: usize) -> FlyingRuns {
    let mut out = FlyingRuns::default();
    let last = last.min(s.len().saturating_sub(1));
    if first > last || s.is_empty() {
        return out;
    }
    if s.flight.unknown() {
        out.flying.push((first, last));
        return out;
    }
    let why = |k: usize| s.time_s.get(k).and_then(|&t| s.flight.not_flying_at(t));
    let mut k = first;
    while k <= last {
        let w = why(k);
        let a = k;
        while k <= last && why(k) == w {
            k += 1;
        }
        match w {
            None => out.flying.push((a, k - 1)),
            Some(reason) => out.grounded.push((a, k - 1, reason)),
        }
    }
    out
}

/// What [`flying_runs`] found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FlyingRuns {
    /// Sample runs (first, last) where the vehicle flew.
    pub flying: Vec<(usize, usize)>,
    /// Sample runs (first, last) where it did not, with why.
    pub grounded: Vec<(usize, usize, &'static str)>,
}

impl FlyingRuns {
    /// A refusal for each grounded run of a span found by `rule` on `axis`.
    pub fn refusals(
        &self,
        s: &Signals,
        axis: Option<Axis>,
        rule: &'static str,
    ) -> Vec<detect::Rejected> {
        self.grounded
            .iter()
            .map(|&(a, b, why)| detect::Rejected {
                axis,
                first: a,
                last: b,
                rule,
                why: format!(
                    "{why} there ({:.3}–{:.3} s): only samples where the vehicle was armed and airborne are used (METHOD §15)",
                    s.time_s.get(a).copied().unwrap_or(0.0),
                    s.time_s.get(b).copied().unwrap_or(0.0)
                ),
            })
            .collect()
    }
}

/// The flying spans of a record as text for messages (`112.5–181.5 s, …`).
pub fn flying_text(s: &Signals) -> String {
    let (Some(&t0), Some(&t1)) = (s.time_s.first(), s.time_s.last()) else {
        return "never".into();
    };
    match s.flight.flying() {
        None => format!("throughout ({t0:.3}–{t1:.3} s)"),
        Some(sp) => {
            let sp = crate::signals::flight::clip(&sp, t0, t1);
            if sp.is_empty() {
                return "never in this record".into();
            }
            sp.iter()
                .map(|x| format!("{:.3}–{:.3} s", x.start_s, x.end_s))
                .collect::<Vec<_>>()
                .join(", ")
        }
    }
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
        let axis_part = parts
            .len()
            .checked_sub(3)
            .map_or(String::new(), |_| format!("{}:", parts[0]));
        return Err(WindowError::Reversed {
            text: text.to_string(),
            start: t_a,
            end: t_b,
            swapped: format!("{axis_part}{b}:{a}"),
        });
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
    let runs = flying_runs(s, first, end - 1);
    if let Some(&(a, _, why)) = runs.grounded.first() {
        return Err(WindowError::NotFlying {
            text: text.to_string(),
            at: s.time_s.get(a).copied().unwrap_or(0.0),
            why,
            flying: flying_text(s),
        });
    }
    Ok(Window {
        axis,
        first,
        last: end - 1,
        source: "manual".into(),
    })
}
