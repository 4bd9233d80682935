//! Doublet evaluation (METHOD §8, paper eqs. 28-29): per axis, over the doublet segment,
//! `J_M = mean((φ − M_o φ_o)²)` and `J_r = mean((φ − φ_o)²)` (rad²), with `M_o φ_o` filtered
//! over the whole record from a zero state, and the coupling: the RMS of the other axis's angle
//! over the same segment (rad).

use super::reference::ReferenceModel;
use crate::signals::{Axis, Signals};
use crate::units::Seconds;
use crate::window::doublet;

/// Scores of one axis's doublet.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct AxisScore {
    /// Axis whose set-point moved.
    pub axis: Axis,
    /// Segment start, s.
    pub start_s: Seconds,
    /// Segment end, s.
    pub end_s: Seconds,
    /// Samples in the segment.
    pub samples: usize,
    /// Model-matching cost, rad².
    pub j_m: f64,
    /// Tracking cost, rad².
    pub j_r: f64,
    /// RMS of the other axis's angle over the segment, rad.
    pub coupling_rms: f64,
}

/// Why a record cannot be scored.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EvalError {
    /// Neither set-point moves.
    #[error("no doublet: roll_sp and pitch_sp are zero throughout the record; evaluation scores the response to a non-zero attitude set-point (fly or simulate a doublet)")]
    NoDoublet,
    /// Non-finite data.
    #[error("the record has non-finite values in {0}")]
    NotFinite(&'static str),
}

/// Scores every axis whose set-point moves.
///
/// # Errors
/// [`EvalError::NoDoublet`] when neither set-point is non-zero anywhere.
pub fn evaluate(
    s: &Signals,
    mo: &ReferenceModel,
    tail: Seconds,
) -> Result<Vec<AxisScore>, EvalError> {
    let mut out = Vec::new();
    for ax in Axis::BOTH {
        for c in [ax.angle(), ax.angle_sp()] {
            if s.get(c).iter().any(|v| !v.is_finite()) {
                return Err(EvalError::NotFinite(c.name()));
            }
        }
        let Some(w) = doublet::find_axis(s, ax, tail) else {
            continue;
        };
        let y = s.get(ax.angle());
        let sp = s.get(ax.angle_sp());
        let other = s.get(ax.other().angle());
        let model = mo.filter(sp, 0.0);
        let r = w.first..w.last + 1;
        let n = w.samples() as f64;
        let j_m = r.clone().map(|k| (y[k] - model[k]).powi(2)).sum::<f64>() / n;
        let j_r = r.clone().map(|k| (y[k] - sp[k]).powi(2)).sum::<f64>() / n;
        let coupling_rms = (r.clone().map(|k| other[k] * other[k]).sum::<f64>() / n).sqrt();
        out.push(AxisScore {
            axis: ax,
            start_s: s.time_s[w.first],
            end_s: s.time_s[w.last],
            samples: w.samples(),
            j_m,
            j_r,
            coupling_rms,
        });
    }
    if out.is_empty() {
        return Err(EvalError::NoDoublet);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signals::Channel;

    #[test]
    fn a_response_equal_to_the_model_has_zero_j_m() {
        let mo = ReferenceModel::second_order(10.0, 0.7, 0, 0.004).unwrap();
        let mut s = Signals::zeros(500, 0.004, 3.0);
        for k in 100..150 {
            s.get_mut(Channel::RollSp)[k] = 0.3;
        }
        for k in 150..200 {
            s.get_mut(Channel::RollSp)[k] = -0.3;
        }
        let resp = mo.filter(s.get(Channel::RollSp), 0.0);
        *s.get_mut(Channel::Roll) = resp.clone();
        s.get_mut(Channel::Pitch)[120] = 0.1;
        let sc = evaluate(&s, &mo, 0.0).unwrap();
        assert_eq!(sc.len(), 1);
        assert_eq!(sc[0].axis, Axis::Roll);
        assert_eq!(sc[0].samples, 100);
        assert!(sc[0].j_m < 1e-30);
        let jr: f64 = (100..200)
            .map(|k| (resp[k] - s.get(Channel::RollSp)[k]).powi(2))
            .sum::<f64>()
            / 100.0;
        assert!((sc[0].j_r - jr).abs() < 1e-15);
        assert!((sc[0].coupling_rms - (0.01f64 / 100.0).sqrt()).abs() < 1e-15);
        // a tail extends the segment
        let sc = evaluate(&s, &mo, 0.2).unwrap();
        assert_eq!(sc[0].samples, 150);
        assert!(evaluate(&Signals::zeros(10, 0.004, 0.0), &mo, 0.0).is_err());
    }
}
