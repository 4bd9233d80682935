//! A pilot in the loop: what makes a simulated flight look like a hand-flown
//! one. [`Pilot`] turns an experiment's exact set-points into a pilot's: each step ramped over
//! `ramp_s` (a stick is not a switch), plus a trim, a slow wander of the stick and stick noise.
//! [`Script`] flies a custom sequence of manoeuvres (several doublets per axis, pulses,
//! 3-2-1-1s, PRBS at the mixer, several axes at once) that the fixed [`super::Experiment`]
//! timeline cannot, and says where each one truly is, so tests can check a detector against it.

use crate::signals::Axis;

use super::experiment::{Experiment, ExperimentKind, Inputs, Prbs, Segment};
use super::{Rng, SimError};

/// How the pilot flies the set-points; angles in rad.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pilot {
    /// Set-point trim `[roll, pitch]`, rad: the stick is never exactly centred. Default
    /// (1.5°, −2°).
    pub trim: [f64; 2],
    /// Amplitude of the slow stick wander, rad: three sinusoids of periods 8-20 s with random
    /// phases per axis. Default 1°.
    pub wander: f64,
    /// Standard deviation of the stick noise, rad (white, per sample). Default 0.05°.
    pub noise: f64,
    /// Time a hand-flown step takes, s: each set-point change becomes a linear ramp over this
    /// time. Default 0.04.
    pub ramp_s: f64,
}

impl Default for Pilot {
    fn default() -> Self {
        Pilot {
            trim: [1.5_f64.to_radians(), (-2.0_f64).to_radians()],
            wander: 1.0_f64.to_radians(),
            noise: 0.05_f64.to_radians(),
            ramp_s: 0.04,
        }
    }
}

/// The random stream of the pilot (independent of the noise and the experiment's PRBS).
const PILOT_STREAM: u64 = 3;

impl Pilot {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`SimError::InvalidExperiment`] naming the parameter out of range.
    pub fn validate(&self) -> Result<(), SimError> {
        let ok = |x: f64, max: f64| x.is_finite() && x >= 0.0 && x <= max;
        if !self.trim.iter().all(|t| t.is_finite() && t.abs() <= 0.5) {
            return Err(SimError::InvalidExperiment(format!(
                "pilot trim ({:.2}°, {:.2}°) must be finite and within ±28.6° (0.5 rad)",
                self.trim[0].to_degrees(),
                self.trim[1].to_degrees()
            )));
        }
        if !ok(self.wander, 0.3) || !ok(self.noise, 0.05) || !ok(self.ramp_s, 1.0) {
            return Err(SimError::InvalidExperiment(format!(
                "pilot wander {:.3}° must be in [0, 17.2°], noise {:.3}° in [0, 2.9°], ramp {} s in [0, 1] s",
                self.wander.to_degrees(),
                self.noise.to_degrees(),
                self.ramp_s
            )));
        }
        Ok(())
    }

    /// Flies `inputs`' set-points as this pilot: ramps every step over `ramp_s`, then adds the
    /// trim, the wander and the noise (drawn from `seed`'s pilot stream). Returns the ramped
    /// manoeuvre alone (`[roll, pitch]`, before trim, wander and noise): the truth a detector
    /// should find. Excitations are left alone.
    ///
    /// # Errors
    /// As [`Pilot::validate`].
    pub fn apply(
        &self,
        inputs: &mut Inputs,
        ts: f64,
        seed: u64,
    ) -> Result<[Vec<f64>; 2], SimError> {
        self.validate()?;
        let mut rng = Rng::stream(seed, PILOT_STREAM);
        let ramp = if ts > 0.0 {
            ((self.ramp_s / ts).round() as usize).max(1)
        } else {
            1
        };
        let mut truth = [Vec::new(), Vec::new()];
        for ax in Axis::BOTH {
            let a = ax.index();
            let sp = &mut inputs.att_sp[a];
            // causal box filter of `ramp` samples: a step becomes a ramp that starts on it
            let mut ramped = Vec::with_capacity(sp.len());
            let mut acc = 0.0;
            for k in 0..sp.len() {
                acc += sp[k];
                if k >= ramp {
                    acc -= sp[k - ramp];
                }
                // exact zeros stay exact where the window holds only zeros
                let window_zero = sp[k.saturating_sub(ramp - 1)..=k].iter().all(|v| *v == 0.0);
                ramped.push(if window_zero { 0.0 } else { acc / ramp as f64 });
            }
            let periods = [
                8.0 + 12.0 * rng.uniform(),
                8.0 + 12.0 * rng.uniform(),
                8.0 + 12.0 * rng.uniform(),
            ];
            let phases =
                [rng.uniform(), rng.uniform(), rng.uniform()].map(|p| p * std::f64::consts::TAU);
            for (k, v) in sp.iter_mut().enumerate() {
                let t = k as f64 * ts;
                let wander: f64 = periods
                    .iter()
                    .zip(phases)
                    .map(|(p, ph)| (std::f64::consts::TAU * t / p + ph).sin())
                    .sum::<f64>()
                    * self.wander
                    / 3.0;
                *v = self.trim[a] + wander + ramped[k] + self.noise * rng.normal();
            }
            truth[a] = ramped;
        }
        Ok(truth)
    }
}

/// One manoeuvre of a [`Script`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Move {
    /// A doublet on the set-point: +amplitude for half the period, then −amplitude.
    Doublet {
        /// Full period, s.
        period: f64,
        /// Amplitude, rad.
        amplitude: f64,
    },
    /// A single pulse on the set-point.
    Pulse {
        /// Width, s.
        width: f64,
        /// Amplitude, rad (signed).
        amplitude: f64,
    },
    /// A 3-2-1-1 on the set-point: +, −, +, − for 3, 2, 1 and 1 units.
    M3211 {
        /// Unit, s.
        unit: f64,
        /// Amplitude, rad.
        amplitude: f64,
    },
    /// A PRBS at the mixer (the paper's identification input).
    Prbs(Prbs),
}

/// A manoeuvre at a time on an axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scripted {
    /// The axis.
    pub axis: Axis,
    /// Start, s from the first sample.
    pub at: f64,
    /// What is flown.
    pub what: Move,
}

/// A custom flight: manoeuvres at given times (they may overlap, on one axis or both), for a
/// given total time.
#[derive(Clone, Debug, PartialEq)]
pub struct Script {
    /// The manoeuvres.
    pub moves: Vec<Scripted>,
    /// Flight time, s.
    pub duration: f64,
}

impl Script {
    /// The script sampled at `ts`; `segments` lists where each manoeuvre truly is (before any
    /// pilot ramp), in the order of `moves`.
    ///
    /// # Errors
    /// [`SimError::InvalidExperiment`] when the duration or a manoeuvre is out of range.
    pub fn inputs(&self, ts: f64, rng: &mut Rng) -> Result<Inputs, SimError> {
        let bad = |m: String| Err(SimError::InvalidExperiment(m));
        if !(ts.is_finite() && (1e-5..=0.1).contains(&ts)) {
            return bad(format!("sample time {ts} s must be in [1e-5, 0.1] s"));
        }
        if !(self.duration.is_finite()
            && self.duration > 0.0
            && self.duration / ts <= super::experiment::MAX_SAMPLES as f64)
        {
            return bad(format!(
                "script duration {} s must be positive and at most {} samples",
                self.duration,
                super::experiment::MAX_SAMPLES
            ));
        }
        let n = (self.duration / ts).round() as usize;
        let samples = |s: f64| (s / ts).round() as usize;
        let mut att_sp = [vec![0.0; n], vec![0.0; n]];
        let mut exc = [vec![0.0; n], vec![0.0; n]];
        let mut segments = Vec::new();
        for m in &self.moves {
            if !(m.at.is_finite() && m.at >= 0.0) {
                return bad(format!("manoeuvre start {} s must be ≥ 0", m.at));
            }
            let start = samples(m.at);
            let a = m.axis.index();
            let values: Vec<f64> = match m.what {
                Move::Doublet { period, amplitude } => {
                    let half = samples(period / 2.0);
                    (0..2 * half)
                        .map(|j| if j < half { amplitude } else { -amplitude })
                        .collect()
                }
                Move::Pulse { width, amplitude } => vec![amplitude; samples(width)],
                Move::M3211 { unit, amplitude } => {
                    let u = samples(unit);
                    [(3, 1.0), (2, -1.0), (1, 1.0), (1, -1.0)]
                        .iter()
                        .flat_map(|&(k, sg)| std::iter::repeat_n(sg * amplitude, k * u))
                        .collect()
                }
                Move::Prbs(p) => {
                    let e = Experiment {
                        axes: vec![m.axis],
                        lead_in: 0.0,
                        rest: 0.0,
                        ..Experiment::new(ExperimentKind::Prbs(p))
                    };
                    let inp = e.inputs(ts, rng)?;
                    inp.exc[a].clone()
                }
            };
            if values.iter().any(|v| !v.is_finite()) || values.len() < 2 {
                return bad(format!(
                    "manoeuvre at {} s is shorter than 2 samples or not finite",
                    m.at
                ));
            }
            let Some(out) = (match m.what {
                Move::Prbs(_) => exc[a].get_mut(start..start + values.len()),
                _ => att_sp[a].get_mut(start..start + values.len()),
            }) else {
                return bad(format!(
                    "manoeuvre at {} s on {} runs past the end of the {} s script",
                    m.at,
                    m.axis.name(),
                    self.duration
                ));
            };
            for (o, v) in out.iter_mut().zip(&values) {
                *o += v;
            }
            segments.push(Segment {
                axis: m.axis,
                start,
                len: values.len(),
            });
        }
        Ok(Inputs::pair(att_sp, exc, segments))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pilot_ramps_steps_and_keeps_the_truth() {
        let mut inp = Experiment::doublet()
            .inputs(0.004, &mut Rng::new(0))
            .unwrap();
        let exact = inp.att_sp[0].clone();
        let p = Pilot::default();
        let truth = p.apply(&mut inp, 0.004, 1).unwrap();
        let nz: Vec<usize> = (0..truth[0].len())
            .filter(|&k| truth[0][k] != 0.0)
            .collect();
        // the 106-sample doublet, ramped over 10 samples, ends 9 samples later
        assert_eq!((nz[0], *nz.last().unwrap()), (500, 605 + 9));
        assert!((truth[0][520] - exact[520]).abs() < 1e-12);
        // trim, wander and noise on the set-point: never exactly the exact one
        let mean: f64 = inp.att_sp[1][..400].iter().sum::<f64>() / 400.0;
        assert!((mean - p.trim[1]).abs() < p.wander + 1e-3, "{mean}");
        assert!(inp.att_sp[0].iter().all(|v| *v != 0.0));
        let bad = Pilot {
            noise: f64::NAN,
            ..Pilot::default()
        };
        assert!(bad.apply(&mut inp, 0.004, 1).is_err());
    }

    #[test]
    fn a_script_places_its_manoeuvres() {
        let s = Script {
            moves: vec![
                Scripted {
                    axis: Axis::Roll,
                    at: 1.0,
                    what: Move::M3211 {
                        unit: 0.1,
                        amplitude: 0.1,
                    },
                },
                Scripted {
                    axis: Axis::Pitch,
                    at: 2.0,
                    what: Move::Prbs(Prbs {
                        duration: 1.0,
                        ..Prbs::default()
                    }),
                },
            ],
            duration: 4.0,
        };
        let inp = s.inputs(0.004, &mut Rng::new(1)).unwrap();
        assert_eq!(inp.len(), 1000);
        assert_eq!(
            inp.segments[0],
            Segment {
                axis: Axis::Roll,
                start: 250,
                len: 175
            }
        );
        assert_eq!(
            inp.segments[1],
            Segment {
                axis: Axis::Pitch,
                start: 500,
                len: 250
            }
        );
        assert!(inp.exc[1][500..750].iter().all(|v| v.abs() == 0.15));
        assert_eq!(inp.att_sp[0][250 + 74], 0.1);
        assert_eq!(inp.att_sp[0][250 + 75], -0.1);
        let late = Script { duration: 1.5, ..s };
        assert!(late.inputs(0.004, &mut Rng::new(1)).is_err());
    }
}
