//! Resampling of a log's irregular channel series onto the uniform grid of METHOD §1: linear
//! interpolation for measurements, zero-order hold for commands and set-points. Ts defaults to
//! the median interval of the rate-controller output stream (the moment commands), and the grid
//! starts at that stream's first sample, so a log whose messages sit on one grid is reproduced
//! exactly.

use super::{Channel, Interpolation, RawSignals, Series, Signals};
use crate::units::Seconds;

/// Why a set of series cannot be put on a grid.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ResampleError {
    /// The stream that defines the grid is missing or too short.
    #[error("the log has no usable moment-command stream (roll_cmd or pitch_cmd; {channel} holds {samples} samples, at least 2 are needed), and vrft needs the rate controller's output: ArduPilot RATE.ROut/POut, PX4 vehicle_torque_setpoint or actuator_controls_0, MAVLink ACTUATOR_CONTROL_TARGET or PID_TUNING; `vrft inspect` shows what the log holds")]
    NoGridStream {
        /// Channel that defines the grid.
        channel: &'static str,
        /// Samples it holds.
        samples: usize,
    },
    /// A sample time given by the user is not usable.
    #[error("sample time {0} s is not a positive finite number")]
    BadSampleTime(f64),
}

/// The uniform record and what was noticed on the way.
#[derive(Debug)]
pub struct Gridded {
    /// The record.
    pub signals: Signals,
    /// Channels the log did not have (filled with zeros).
    pub missing: Vec<Channel>,
    /// Human-readable warnings.
    pub warnings: Vec<String>,
}

/// Rounds a sample time to the nanosecond, so that `t0 + k * ts` does not drift on long records.
pub fn snap_ts(ts: Seconds) -> Seconds {
    let snapped = (ts * 1e9).round() / 1e9;
    if snapped > 0.0 {
        snapped
    } else {
        ts
    }
}

/// Puts every channel of `raw` on one uniform grid.
///
/// The grid is defined by the roll moment command (or the pitch one when roll is absent): it
/// starts at that stream's first sample and ends at its last, with `ts` (or the stream's median
/// interval) as the step. Channels the log lacks are filled with zeros and listed in `missing`.
///
/// # Errors
/// [`ResampleError::NoGridStream`] when neither command stream has two samples.
pub fn to_grid(raw: &RawSignals, ts: Option<Seconds>) -> Result<Gridded, ResampleError> {
    let grid_ch = if raw.get(Channel::RollCmd).map_or(0, Series::len) >= 2 {
        Channel::RollCmd
    } else {
        Channel::PitchCmd
    };
    let grid = match raw.get(grid_ch) {
        Some(s) if s.len() >= 2 => s,
        other => {
            return Err(ResampleError::NoGridStream {
                channel: grid_ch.name(),
                samples: other.map_or(0, Series::len),
            })
        }
    };
    let ts = match ts {
        Some(ts) if ts.is_finite() && ts > 0.0 => ts,
        Some(ts) => return Err(ResampleError::BadSampleTime(ts)),
        None => snap_ts(grid.median_interval().unwrap_or(0.0)),
    };
    if !(ts.is_finite() && ts > 0.0) {
        return Err(ResampleError::BadSampleTime(ts));
    }
    let t0 = grid.t[0];
    let t_end = grid.t[grid.t.len() - 1];
    let n = ((t_end - t0) / ts + 1e-6).floor() as usize + 1;
    let time_s: Vec<Seconds> = (0..n).map(|k| t0 + k as f64 * ts).collect();
    let mut warnings = Vec::new();
    let mut missing = Vec::new();
    let data = std::array::from_fn(|i| {
        let c = Channel::ALL[i];
        match raw.get(c) {
            None => {
                missing.push(c);
                vec![0.0; n]
            }
            Some(s) => {
                if s.t[0] > t0 + 0.5 {
                    warnings.push(format!(
                        "{} starts {:.3} s after the grid; its first value is held before that",
                        c.name(),
                        s.t[0] - t0
                    ));
                }
                if s.t[s.len() - 1] < t_end - 0.5 {
                    warnings.push(format!(
                        "{} ends {:.3} s before the grid; its last value is held after that",
                        c.name(),
                        t_end - s.t[s.len() - 1]
                    ));
                }
                sample_series(s, &time_s, ts, c.interpolation())
            }
        }
    });
    Ok(Gridded {
        signals: Signals {
            ts,
            time_s,
            data,
            flight: raw.flight.clone(),
        },
        missing,
        warnings,
    })
}

/// Samples one series at the grid instants. Outside its span the nearest value is held.
pub fn sample_series(s: &Series, grid: &[Seconds], ts: Seconds, how: Interpolation) -> Vec<f64> {
    let tol = 1e-3 * ts;
    let mut out = Vec::with_capacity(grid.len());
    let mut i = 0usize; // s.t[i] <= g (+tol) once past the start
    let last = s.len() - 1;
    for &g in grid {
        while i < last && s.t[i + 1] <= g + tol {
            i += 1;
        }
        let v = if g + tol < s.t[0] {
            s.y[0]
        } else if i == last || (s.t[i] - g).abs() <= tol {
            s.y[i]
        } else {
            match how {
                Interpolation::Hold => s.y[i],
                Interpolation::Linear => {
                    let (ta, tb) = (s.t[i], s.t[i + 1]);
                    if tb > ta {
                        s.y[i] + (s.y[i + 1] - s.y[i]) * (g - ta) / (tb - ta)
                    } else {
                        s.y[i + 1]
                    }
                }
            }
        };
        out.push(v);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(t: &[f64], y: &[f64]) -> Series {
        Series {
            t: t.to_vec(),
            y: y.to_vec(),
        }
    }

    #[test]
    fn a_log_on_the_grid_is_reproduced_exactly() {
        let mut raw = RawSignals::default();
        let t: Vec<f64> = (0..100).map(|k| 12.0 + k as f64 * 0.004).collect();
        let y: Vec<f64> = (0..100).map(|k| (k as f64 * 0.37).sin()).collect();
        *raw.series_mut(Channel::RollCmd) = series(&t, &y);
        *raw.series_mut(Channel::RollRate) = series(&t, &y);
        let g = to_grid(&raw, None).unwrap();
        assert_eq!(g.signals.ts, 0.004);
        assert_eq!(g.signals.len(), 100);
        assert_eq!(g.signals.get(Channel::RollCmd), &y[..]);
        for (a, b) in g.signals.get(Channel::RollRate).iter().zip(&y) {
            assert!((a - b).abs() < 1e-12);
        }
        assert!(g.missing.contains(&Channel::PitchExc));
    }

    #[test]
    fn hold_and_linear_differ_between_samples() {
        let s = series(&[0.0, 1.0], &[0.0, 10.0]);
        let grid = [0.0, 0.25, 0.5, 1.0, 2.0];
        assert_eq!(
            sample_series(&s, &grid, 0.25, Interpolation::Hold),
            vec![0.0, 0.0, 0.0, 10.0, 10.0]
        );
        assert_eq!(
            sample_series(&s, &grid, 0.25, Interpolation::Linear),
            vec![0.0, 2.5, 5.0, 10.0, 10.0]
        );
    }

    #[test]
    fn no_command_stream_is_an_error() {
        let raw = RawSignals::default();
        assert!(matches!(
            to_grid(&raw, None),
            Err(ResampleError::NoGridStream { .. })
        ));
    }
}
