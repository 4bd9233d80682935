//! Validation in the simulator (issue 3): fly the doublet experiment with a controller and score
//! it the way the paper's Fig. 6 and Table 5 do: J_M, J_r and the coupling per axis (METHOD §8),
//! plus how close the rate loop is to the inner reference model.

use super::{simulate_with, Experiment, SimError, Vehicle};
use crate::signals::Axis;
use crate::vrft::eval::{evaluate, AxisScore};
use crate::vrft::{ControllerClass, Gains, ReferenceModel};

/// A controller's scores on the simulated doublets.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Validation {
    /// What flew (`baseline`, a file name, `SISO`, `MIMO`).
    pub label: String,
    /// Per-axis doublet scores.
    pub axes: Vec<AxisScore>,
    /// Per axis (roll, pitch): `Σ (p − M_i p_sp)² / Σ p_sp²` over the flight, the normalised
    /// distance of the rate loop from M_i.
    pub rate_loop_error: [f64; 2],
}

impl Validation {
    /// The coupling RMS of the doublet on `axis` (the other axis's angle), rad.
    pub fn coupling(&self, axis: Axis) -> Option<f64> {
        self.axes
            .iter()
            .find(|a| a.axis == axis)
            .map(|a| a.coupling_rms)
    }
}

/// Flies the doublets with `gains` and scores them against `mi` and `mo`.
///
/// # Errors
/// [`SimError`] when the gains do not fly the vehicle (divergence) or a parameter is invalid.
pub fn validate(
    label: &str,
    vehicle: &Vehicle,
    gains: &Gains,
    class: ControllerClass,
    mi: &ReferenceModel,
    mo: &ReferenceModel,
    seed: u64,
) -> Result<Validation, SimError> {
    let s = simulate_with(vehicle, gains, class, &Experiment::doublet(), seed)?;
    let axes = evaluate(&s, mo, 0.0).map_err(|e| SimError::InvalidExperiment(e.to_string()))?;
    let mut rate_loop_error = [0.0; 2];
    for ax in Axis::BOTH {
        let sp = s.get(ax.rate_sp());
        let model = mi.filter(sp, 0.0);
        let y = s.get(ax.rate());
        let num: f64 = y.iter().zip(&model).map(|(a, b)| (a - b).powi(2)).sum();
        let den: f64 = sp.iter().map(|v| v * v).sum();
        rate_loop_error[ax.index()] = if den > 0.0 { num / den } else { f64::NAN };
    }
    Ok(Validation {
        label: label.to_string(),
        axes,
        rate_loop_error,
    })
}

/// The side-by-side comparison table of several validations.
pub fn comparison_table(rows: &[Validation]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "  {:<12} {:>11} {:>11} {:>11} {:>11} {:>13} {:>13} {:>11} {:>11}",
        "controller",
        "J_M roll",
        "J_M pitch",
        "J_r roll",
        "J_r pitch",
        "coupling r→p",
        "coupling p→r",
        "rate err r",
        "rate err p"
    );
    for v in rows {
        let get = |ax: Axis, f: fn(&AxisScore) -> f64| {
            v.axes.iter().find(|a| a.axis == ax).map_or(f64::NAN, f)
        };
        let _ = writeln!(
            s,
            "  {:<12} {:>11.3e} {:>11.3e} {:>11.3e} {:>11.3e} {:>13.3e} {:>13.3e} {:>11.3e} {:>11.3e}",
            v.label,
            get(Axis::Roll, |a| a.j_m),
            get(Axis::Pitch, |a| a.j_m),
            get(Axis::Roll, |a| a.j_r),
            get(Axis::Pitch, |a| a.j_r),
            get(Axis::Roll, |a| a.coupling_rms),
            get(Axis::Pitch, |a| a.coupling_rms),
            v.rate_loop_error[0],
            v.rate_loop_error[1]
        );
    }
    let _ = writeln!(
        s,
        "  (J in rad²; coupling r→p = pitch RMS during the roll doublet, rad; rate err = Σ(p − M_i p_sp)²/Σ p_sp²)"
    );
    s
}
