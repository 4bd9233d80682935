//! The simulator's own stability verdict and gain margin, independent of the prediction
//! (METHOD §12 checked against the simulator): the vehicle is released, noise-free and with no
//! set-point, from a small disturbance (rates and attitude of 1e-4), and flown for
//! [`FREE_S`] s. By then the slowest mode dominates the response, and the ratio of its energy
//! over the last 2 s to that over the 2 s before is ρ_sim^(2W) (W samples): the simulator's
//! dominant |pole|, measured. Stable when ρ_sim < 1; unstable when ρ_sim ≥ 1, when a moment
//! command reaches half the limit (the disturbance grew 1000-fold) or when the vehicle is lost.
//! At 1e-4 the response stays far inside the linear range (no saturation, negligible
//! gyroscopic and Euler-kinematics terms), so this is the small-signal stability the
//! prediction's spectral radius speaks of. The gain margin scales both moment
//! effectivenesses (`moment_scale`) by k and bisects, as METHOD §12 does on the model.
#![allow(dead_code)]

use vrft::signals::Channel;
use vrft::sim::vehicle::Initial;
use vrft::sim::{Experiment, ExperimentKind, Noise, Vehicle};
use vrft::vrft::{ControllerClass, Gains};

/// Seconds of the free response.
pub const FREE_S: f64 = 24.0;

/// The free response's verdict: stable, and the dominant |pole| measured from the decay of the
/// energy over the last two seconds (None when the vehicle was lost or the response saturated).
#[derive(Clone, Copy, Debug)]
pub struct Free {
    /// The response decays.
    pub stable: bool,
    /// `(E_last / E_before)^(1 / 2W)` over windows of W samples: the slowest mode's |pole|.
    pub rho: Option<f64>,
}

/// A stiff P-only yaw loop (the simulator's yaw hold before yaw was tuned) for the roll/pitch
/// prediction checks: the prediction is of the roll/pitch loop, and the slower poles of the
/// untuned yaw baseline would otherwise dominate the late free response.
pub fn stiff_yaw() -> vrft::vrft::YawGains {
    vrft::vrft::YawGains {
        outer_p: 2.0,
        inner_p: 1.0,
        inner_i: 0.0,
        inner_d: 0.0,
    }
}

/// The free response of `v` with gains `g`, moment effectiveness scaled by `k` on roll and pitch.
pub fn free_response(v: &Vehicle, g: &Gains, class: ControllerClass, k: f64) -> Free {
    let mut v = v.clone();
    v.noise = Noise {
        angle: 0.0,
        rate: 0.0,
    };
    v.moment_scale[0] *= k;
    v.moment_scale[1] *= k;
    v.initial = Initial {
        attitude: [1e-4, -1e-4, 0.0],
        rates: [1e-4, 1e-4, 0.0],
    };
    let e = Experiment {
        lead_in: 0.0,
        rest: 0.0,
        ..Experiment::new(ExperimentKind::Hover(FREE_S))
    };
    let ap = vrft::sim::Autopilot::new(*g, class).with_yaw(stiff_yaw());
    let flight = e
        .inputs(v.ts, &mut vrft::sim::experiment_rng(1))
        .and_then(|inp| vrft::sim::simulate_autopilot(&v, &ap, &inp, e.start_time, 1));
    let Ok(sig) = flight else {
        return Free {
            stable: false,
            rho: None,
        };
    };
    let w = (2.0 / v.ts).round() as usize;
    let n = sig.len();
    let energy = |r: std::ops::Range<usize>| {
        [
            Channel::Roll,
            Channel::Pitch,
            Channel::RollRate,
            Channel::PitchRate,
        ]
        .iter()
        .map(|c| sig.get(*c)[r.clone()].iter().map(|x| x * x).sum::<f64>())
        .sum::<f64>()
    };
    let saturated = [Channel::RollCmd, Channel::PitchCmd]
        .iter()
        .any(|c| sig.get(*c).iter().any(|x| x.abs() >= 0.5 * v.moment_limit));
    if saturated {
        return Free {
            stable: false,
            rho: None,
        };
    }
    let (before, last) = (energy(n - 2 * w..n - w), energy(n - w..n));
    // decayed below what a double can hold: stable
    let rho = if before > 0.0 {
        (last / before).powf(0.5 / w as f64)
    } else {
        0.0
    };
    Free {
        stable: rho < 1.0,
        rho: Some(rho),
    }
}

/// The simulator's gain margin by METHOD §12's definition: the largest k in [1, 20] (1 %
/// bisection) with every scale in [1, k] stable, 0 when unstable at k = 1.
pub fn gain_margin(v: &Vehicle, g: &Gains, class: ControllerClass) -> f64 {
    let stable = |k: f64| free_response(v, g, class, k).stable;
    if !stable(1.0) {
        return 0.0;
    }
    if stable(20.0) {
        return 20.0;
    }
    let (mut lo, mut hi) = (1.0f64, 20.0f64);
    while hi / lo > 1.01 {
        let mid = (lo * hi).sqrt();
        if stable(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// One manual pair: predicted against flown.
#[derive(Clone, Debug)]
pub struct PairCheck {
    /// `--inner ω,ζ,d --outer ω,ζ,d`.
    pub label: String,
    /// The tuned gains.
    pub gains: Gains,
    /// The prediction (margins and doublets).
    pub predicted: vrft::predict::Prediction,
    /// The simulator's free-response verdict.
    pub flown: Free,
    /// The outer reference model (J_M and the doublets' scoring).
    pub outer: vrft::vrft::ReferenceModel,
}

/// The manual reference pairs of the accuracy sweep: inner ω 10-60, ζ 0.4-1, delay 0-1;
/// outer ω 4-20, ζ 0.7-1 (360 pairs).
pub fn manual_pairs() -> Vec<([f64; 3], [f64; 2])> {
    let mut out = Vec::new();
    for wi in [10.0, 15.0, 20.0, 30.0, 40.0, 60.0] {
        for zi in [0.4, 0.7, 1.0] {
            for di in [0.0, 1.0] {
                for wo in [4.0, 7.0, 10.0, 15.0, 20.0] {
                    for zo in [0.7, 1.0] {
                        out.push(([wi, zi, di], [wo, zo]));
                    }
                }
            }
        }
    }
    out
}

/// Tunes every manual pair on `s` (the options' other settings; the paper's full estimate,
/// `--cross-terms all`), predicts it on the plant model fitted from the same windows and flies
/// its free response on `v`. Pairs whose outer loop is undefined are left out.
pub fn sweep(
    s: &vrft::signals::Signals,
    v: &Vehicle,
    pairs: &[([f64; 3], [f64; 2])],
) -> Vec<PairCheck> {
    use vrft::vrft::{CrossTerms, ReferenceModel, TuneOptions};
    let opts = TuneOptions {
        cross_terms: CrossTerms::All,
        ..TuneOptions::default()
    };
    let prepared = vrft::vrft::cascade::Prepared::new(s, &opts).unwrap();
    let m =
        vrft::predict::plant::fit(s, prepared.windows(), opts.discard, opts.instrument).unwrap();
    let class = ControllerClass::Px4;
    pairs
        .iter()
        .filter_map(|&([wi, zi, di], [wo, zo])| {
            let mi = ReferenceModel::second_order(wi, zi, di as usize, s.ts).ok()?;
            let mo = ReferenceModel::second_order(wo, zo, 0, s.ts).ok()?;
            let inner = prepared.inner(&mi).ok()?;
            let outer = prepared.outer_loop(&inner, &mo).ok()?;
            let r = prepared.finish(inner, outer, mo);
            let g = r.gains.to_gains()?;
            Some(PairCheck {
                label: format!("--inner {wi},{zi},{di} --outer {wo},{zo},0"),
                gains: g,
                predicted: vrft::predict::predict(&m, &g, class, &r.outer, 0),
                flown: free_response(v, &g, class, 1.0),
                outer: r.outer,
            })
        })
        .collect()
}
