//! The safety gate of METHOD §13: every check a gain
//! set must pass before vrft writes it. A failed check is a [`Check`] that says what failed with
//! the numbers; `tune` refuses to write unless `--allow-unsafe`.

use std::fmt;

use super::closed_loop::Margins;
use super::doublets::Prediction;
use super::plant::PlantModel;
use crate::signals::Axis;
use crate::vrft::controller::Mat2;
use crate::vrft::{Gains, TunedGains};

/// Smallest admissible gain margin.
pub const MIN_GAIN_MARGIN: f64 = 2.5;
/// Smallest admissible delay margin, samples.
pub const MIN_DELAY_MARGIN: usize = 5;
/// Largest admissible peak |u|, as a fraction of the moment limit (1).
pub const MAX_PEAK_U: f64 = 0.9;
/// A tuned gain more than this many times the log's (or less than its inverse) is implausible.
pub const PLAUSIBLE_RATIO: f64 = 20.0;

/// A failed check.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "check", rename_all = "snake_case")]
pub enum Check {
    /// A diagonal gain is negative (PX4 and ArduPilot take none).
    NegativeGain {
        /// `K_D^I[roll<-roll]`.
        gain: String,
        /// Its value.
        value: f64,
    },
    /// The outer loop is undefined (METHOD §7).
    OuterUndefined {
        /// Why.
        reason: String,
    },
    /// No plant model could be fitted, so nothing can be predicted.
    NoPrediction {
        /// Why.
        reason: String,
    },
    /// The predicted closed loop is unstable.
    Unstable {
        /// Spectral radius.
        rho: f64,
    },
    /// The gain margin is below 2.5.
    GainMargin {
        /// Predicted GM.
        gain_margin: f64,
    },
    /// The delay margin is below 5 samples.
    DelayMargin {
        /// Predicted DM, samples.
        delay_margin: usize,
    },
    /// The predicted doublets drive the moment command past 0.9 of its limit.
    Saturation {
        /// Predicted peak |u|.
        peak_u: f64,
    },
    /// A tuned gain is more than 20x, or less than 1/20, of the log's own.
    Implausible {
        /// The gain.
        gain: String,
        /// Tuned value.
        tuned: f64,
        /// The log's value.
        logged: f64,
    },
    /// A cross term is larger than its row's diagonal.
    CrossTerm {
        /// The cross term.
        gain: String,
        /// Its value.
        value: f64,
        /// The diagonal entry of its row.
        diagonal: f64,
    },
    /// Predicted J_r_tail not below the log's controller's (only for the choice).
    NotBetter {
        /// Predicted J_r_tail of the candidate, rad².
        tuned: f64,
        /// The log's controller's, rad².
        baseline: f64,
    },
}

impl Check {
    /// A short stable name (`negative_gain`, `gain_margin`, …).
    pub fn name(&self) -> &'static str {
        match self {
            Check::NegativeGain { .. } => "negative_gain",
            Check::OuterUndefined { .. } => "outer_undefined",
            Check::NoPrediction { .. } => "no_prediction",
            Check::Unstable { .. } => "unstable",
            Check::GainMargin { .. } => "gain_margin",
            Check::DelayMargin { .. } => "delay_margin",
            Check::Saturation { .. } => "saturation",
            Check::Implausible { .. } => "implausible",
            Check::CrossTerm { .. } => "cross_term",
            Check::NotBetter { .. } => "not_better",
        }
    }
}

impl fmt::Display for Check {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self {
            Check::NegativeGain { gain, value } => write!(f, "{gain} is negative ({value:.4e}): PX4 and ArduPilot take no negative gains"),
            Check::OuterUndefined { reason } => write!(f, "the outer loop is undefined: {reason}"),
            Check::NoPrediction { reason } => write!(f, "the tuned loop cannot be predicted (no plant model: {reason})"),
            Check::Unstable { rho } => write!(f, "the tuned loop is predicted unstable (spectral radius {rho:.4} ≥ 1)"),
            Check::GainMargin { gain_margin } => write!(f, "predicted gain margin {gain_margin:.2} is below {MIN_GAIN_MARGIN}"),
            Check::DelayMargin { delay_margin } => write!(f, "predicted delay margin {delay_margin} samples is below {MIN_DELAY_MARGIN}"),
            Check::Saturation { peak_u } => write!(f, "the predicted doublets drive the moment command to {peak_u:.2} of its limit (more than {MAX_PEAK_U})"),
            Check::Implausible { gain, tuned, logged } => write!(f, "{gain} = {tuned:.4e} is {:.1}x the log's {logged:.4e} (outside 1/{PLAUSIBLE_RATIO}..{PLAUSIBLE_RATIO}x)", tuned / logged),
            Check::CrossTerm { gain, value, diagonal } => write!(f, "cross term {gain} = {value:.4e} is larger than its diagonal {diagonal:.4e}"),
            Check::NotBetter { tuned, baseline } => write!(f, "predicted J_r_tail {tuned:.4} is not below the log's controller's {baseline:.4}"),
        }
    }
}

/// What the gate reads of a prediction, the same for the roll/pitch and the yaw loop.
pub trait Predicted {
    /// ρ, GM, DM.
    fn margins(&self) -> &Margins;
    /// Predicted J_r, rad² (infinite when unstable).
    fn j_r(&self) -> f64;
    /// Predicted J_r_tail, rad² (infinite when unstable).
    fn j_r_tail(&self) -> f64;
    /// Predicted peak |u| (0 when unstable).
    fn peak_u(&self) -> f64;
}

/// [`Predicted`] by the predictions' own methods of the same names.
macro_rules! predicted_by_inherent {
    ($($t:ty),*) => {$(
        impl Predicted for $t {
            fn margins(&self) -> &Margins {
                &self.margins
            }
            fn j_r(&self) -> f64 {
                <$t>::j_r(self)
            }
            fn j_r_tail(&self) -> f64 {
                <$t>::j_r_tail(self)
            }
            fn peak_u(&self) -> f64 {
                <$t>::peak_u(self)
            }
        }
    )*};
}

predicted_by_inherent!(Prediction, super::yaw::YawPrediction);

/// The failed check of a negative diagonal gain `value` (named by `gain`), if it is.
pub fn negative(gain: impl FnOnce() -> String, value: f64) -> Option<Check> {
    (value < 0.0).then(|| Check::NegativeGain {
        gain: gain(),
        value,
    })
}

/// The failed check of a gain `tuned` outside 1/20..20x of the log's `logged` (both positive).
pub fn implausible(gain: impl FnOnce() -> String, tuned: f64, logged: f64) -> Option<Check> {
    let plausible = (1.0 / PLAUSIBLE_RATIO..=PLAUSIBLE_RATIO).contains(&(tuned / logged));
    (logged > 0.0 && tuned > 0.0 && !plausible).then(|| Check::Implausible {
        gain: gain(),
        tuned,
        logged,
    })
}

const NAMES: [&str; 4] = ["K_P^O", "K_P^I", "K_I^I", "K_D^I"];

fn matrices(g: &TunedGains) -> [Option<Mat2>; 4] {
    [g.outer_p, Some(g.inner_p), Some(g.inner_i), Some(g.inner_d)]
}

/// Checks on the gains alone: negative diagonal entries, the outer loop defined.
pub fn gain_checks(g: &TunedGains, outer_why: Option<&str>) -> Vec<Check> {
    let mut out = Vec::new();
    for (name, m) in NAMES.iter().zip(matrices(g)) {
        let Some(m) = m else { continue };
        for ax in Axis::BOTH {
            let value = m[(ax.index(), ax.index())];
            out.extend(negative(|| format!("{name}[{0}<-{0}]", ax.name()), value));
        }
    }
    out.extend(outer_undefined(g.outer_p.is_some(), outer_why));
    out
}

/// The failed check of an undefined outer loop (`defined` false), with why (`outer_why`).
pub fn outer_undefined(defined: bool, outer_why: Option<&str>) -> Option<Check> {
    (!defined).then(|| Check::OuterUndefined {
        reason: outer_why.unwrap_or("see the warnings").to_string(),
    })
}

/// Checks on a prediction (roll/pitch or yaw): stable, GM ≥ 2.5, DM ≥ 5, peak |u| ≤ 0.9.
pub fn prediction_checks<P: Predicted>(p: &P) -> Vec<Check> {
    let m = p.margins();
    if !m.stable {
        return vec![Check::Unstable { rho: m.rho }];
    }
    let mut out = Vec::new();
    if m.gain_margin < MIN_GAIN_MARGIN {
        out.push(Check::GainMargin {
            gain_margin: m.gain_margin,
        });
    }
    if let Some(dm) = m.delay_margin.filter(|&d| d < MIN_DELAY_MARGIN) {
        out.push(Check::DelayMargin { delay_margin: dm });
    }
    if p.peak_u() > MAX_PEAK_U {
        out.push(Check::Saturation { peak_u: p.peak_u() });
    }
    out
}

/// Plausibility against the log's own gains: each diagonal gain within
/// 1/20..20x of the log's (where the log's is positive), and no cross term larger than its
/// row's diagonal.
pub fn plausibility_checks(g: &TunedGains, logged: Option<&Gains>) -> Vec<Check> {
    let mut out = Vec::new();
    let log_m = logged.map(|l| {
        [
            Some(l.outer_p),
            Some(l.inner_p),
            Some(l.inner_i),
            Some(l.inner_d),
        ]
    });
    for (k, (name, m)) in NAMES.iter().zip(matrices(g)).enumerate() {
        let Some(m) = m else { continue };
        for ax in Axis::BOTH {
            let (i, o) = (ax.index(), ax.other().index());
            let tuned = m[(i, i)];
            if let Some(l) = log_m.and_then(|l| l[k]).map(|l| l[(i, i)]) {
                out.extend(implausible(
                    || format!("{name}[{0}<-{0}]", ax.name()),
                    tuned,
                    l,
                ));
            }
            let cross = m[(i, o)];
            if cross.abs() > tuned.abs() {
                out.push(Check::CrossTerm {
                    gain: format!("{name}[{}<-{}]", ax.name(), ax.other().name()),
                    value: cross,
                    diagonal: tuned,
                });
            }
        }
    }
    out
}

/// What to try, grounded in the identified plant: the motor lag and the ζ_i ω_i it implies.
pub fn advice(checks: &[Check], plant: Option<&PlantModel>) -> String {
    let lag = plant.and_then(|p| p.motor_lag().iter().flatten().copied().reduce(f64::max));
    let mut out = Vec::new();
    let neg = checks
        .iter()
        .any(|c| matches!(c, Check::NegativeGain { .. } | Check::OuterUndefined { .. }));
    if neg {
        match lag {
            Some(tau) => out.push(format!(
                "the identified motor lag is {:.0} ms: the PID class reaches the inner model with K_D ≥ 0 only when about 2 ζ_i ω_i τ > 1, i.e. ζ_i ω_i > {:.0} rad/s (e.g. --inner {:.0},1.0)",
                tau * 1e3,
                0.5 / tau,
                (0.6 / tau).ceil()
            )),
            None => out.push("a faster, better damped inner model (larger ζ_i ω_i) or a delay on it".into()),
        }
    }
    if checks.iter().any(|c| {
        matches!(
            c,
            Check::Unstable { .. }
                | Check::GainMargin { .. }
                | Check::DelayMargin { .. }
                | Check::Saturation { .. }
        )
    }) {
        out.push("a slower outer model (smaller ω_o) or a slower inner model".into());
    }
    if checks
        .iter()
        .any(|c| matches!(c, Check::Implausible { .. } | Check::CrossTerm { .. }))
    {
        out.push("check the windows (`vrft windows`) and the excitation of both axes; --siso when only one axis was excited".into());
    }
    out.push(
        "or leave --inner/--outer out and let vrft choose the reference models (METHOD §13)".into(),
    );
    format!("try {}", out.join("; "))
}
