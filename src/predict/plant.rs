//! The plant model of METHOD §11: a 2x2 ARX of the rate loop,
//! `y(k+1) = A1 y(k) + A2 y(k−1) + B1 u(k−d) + B2 u(k−1−d)`, fitted by IV on the tuning's windows
//! with the instrument `ζ(k) = [ū(k); ū(k−1); …; ū(k−11)]` (the logged excitation, consistent on
//! closed-loop data), d = 0..3 chosen by the smallest one-step residual. It is used only to
//! predict a gain set (§12), never to tune.

use nalgebra::{DMatrix, Matrix2};

use crate::signals::{Axis, Channel, Signals};
use crate::units::Seconds;
use crate::vrft::controller::{mat_to_rows, Mat2};
use crate::vrft::Instrument;
use crate::window::Window;

/// Instrument lags of the plant fit: ū(k) … ū(k−11).
pub const INSTRUMENT_LAGS: usize = 12;
/// The largest extra input delay tried, samples.
pub const MAX_DELAY: usize = 3;

/// The identified rate-loop model (METHOD §11).
#[derive(Clone, Debug, PartialEq)]
pub struct PlantModel {
    /// Sample time, s.
    pub ts: Seconds,
    /// A1 (rate per rate).
    pub a1: Mat2,
    /// A2 (rate per rate).
    pub a2: Mat2,
    /// B1 (rate per normalised moment).
    pub b1: Mat2,
    /// B2 (rate per normalised moment).
    pub b2: Mat2,
    /// Extra input delay d, samples.
    pub delay: usize,
    /// One-step residual RMS, rad/s.
    pub residual_rms: f64,
    /// Equations of the fit.
    pub equations: usize,
    /// The signal the instrument was built from.
    pub instrument: Instrument,
}

/// Why no plant model could be fitted.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum PlantError {
    /// Too few equations in the windows.
    #[error("the windows give {equations} equations for the plant model's 8 unknowns per axis")]
    TooFewEquations {
        /// Equations.
        equations: usize,
    },
    /// The instrument does not determine the model.
    #[error("the plant model is not determined by the data (condition {condition:.2e}): excite both axes")]
    Singular {
        /// Condition number of the scaled system.
        condition: f64,
    },
}

impl PlantModel {
    /// Per axis (roll, pitch), the time constants of the diagonal model's two poles, slowest
    /// first, s: `τ = −Ts / ln p`; None when the poles are complex or not in (0, 1).
    pub fn time_constants(&self) -> [Option<[f64; 2]>; 2] {
        Axis::BOTH.map(|ax| {
            let i = ax.index();
            let (a1, a2) = (self.a1[(i, i)], self.a2[(i, i)]);
            // z² − a1 z − a2 = 0
            let disc = a1 * a1 + 4.0 * a2;
            if disc < 0.0 {
                return None;
            }
            let (p1, p2) = ((a1 + disc.sqrt()) / 2.0, (a1 - disc.sqrt()) / 2.0);
            let tau = |p: f64| (p > 0.0 && p < 1.0).then(|| -self.ts / p.ln());
            Some([tau(p1)?, tau(p2)?])
        })
    }

    /// Per axis, the motor lag: the fast time constant plus the extra delay (s), the lag that
    /// bounds the reference model (METHOD §13: K_D ≥ 0 needs about `2 ζ_i ω_i τ > 1`).
    pub fn motor_lag(&self) -> [Option<f64>; 2] {
        let d = self.delay as f64 * self.ts;
        self.time_constants().map(|t| t.map(|[_, fast]| fast + d))
    }

    /// One-step prediction `y(k+1)` from the two last rates and the inputs `u(k−d)`, `u(k−1−d)`.
    pub fn step(&self, y0: [f64; 2], y1: [f64; 2], u0: [f64; 2], u1: [f64; 2]) -> [f64; 2] {
        let v = |m: &Mat2, x: [f64; 2], i: usize| m[(i, 0)] * x[0] + m[(i, 1)] * x[1];
        [0, 1].map(|i| {
            v(&self.a1, y0, i) + v(&self.a2, y1, i) + v(&self.b1, u0, i) + v(&self.b2, u1, i)
        })
    }
}

/// Fits the plant model on the windows (METHOD §11), each window's first `discard` samples left
/// out, for every d in 0..=3; returns the fit with the smallest one-step residual.
///
/// `instrument`: the tuning's; `excitation` uses ū, `setpoint` the attitude set-point, `input`
/// u itself, `none` ordinary least squares.
///
/// # Errors
/// [`PlantError`] when the windows are too short or the data do not determine the model.
pub fn fit(
    s: &Signals,
    windows: &[Window],
    discard: usize,
    instrument: Instrument,
) -> Result<PlantModel, PlantError> {
    // with an instrument other than ψ itself, the moments of every delay are columns of one
    // set of moments over the shared instrument: accumulated once
    let shared =
        instrument_of(s, instrument).map(|src| SharedMoments::new(s, windows, discard, src));
    best_delay(
        |d| match &shared {
            Some(m) => {
                let (big_r, r, n) = m.of_delay(d);
                model_of(s, windows, discard, instrument, d, (big_r, r, n))
            }
            None => fit_delay(s, windows, discard, instrument, d),
        },
        |m| m.residual_rms,
    )
}

/// The instrument's two channels (ū, the attitude set-point or u), or None for least squares.
fn instrument_of(s: &Signals, instrument: Instrument) -> Option<[&[f64]; 2]> {
    let u = [s.get(Channel::RollCmd), s.get(Channel::PitchCmd)];
    match instrument {
        Instrument::Excitation => Some([s.get(Channel::RollExc), s.get(Channel::PitchExc)]),
        Instrument::Setpoint => Some([s.get(Channel::RollSp), s.get(Channel::PitchSp)]),
        Instrument::Input => Some(u),
        Instrument::None => None,
    }
}

/// Columns of [`SharedMoments`]: y(k), y(k−1), u(k−j) for j = 0..=MAX_DELAY + 1, y(k+1).
const SHARED: usize = 4 + 2 * (MAX_DELAY + 2) + 2;

/// `Σ ζ vᵀ` over the equation instants with `v = [y(k); y(k−1); u(k); …; u(k−1−MAX_DELAY);
/// y(k+1)]`: every delay's `R = Σ ζ ψᵀ` and `r = Σ ζ y(k+1)ᵀ` are columns of it, each entry
/// the same sum in the same order as [`fit_delay`] forms it, so the same numbers.
struct SharedMoments {
    acc: Vec<[f64; SHARED]>,
    equations: usize,
}

impl SharedMoments {
    fn new(s: &Signals, windows: &[Window], discard: usize, src: [&[f64]; 2]) -> SharedMoments {
        let y = [s.get(Channel::RollRate), s.get(Channel::PitchRate)];
        let u = [s.get(Channel::RollCmd), s.get(Channel::PitchCmd)];
        let mut acc = vec![[0.0f64; SHARED]; 2 * INSTRUMENT_LAGS];
        let mut zeta = [0.0f64; 2 * INSTRUMENT_LAGS];
        let mut v = [0.0f64; SHARED];
        let mut n = 0usize;
        for k in instants(windows, discard) {
            v[..4].copy_from_slice(&[y[0][k], y[1][k], y[0][k - 1], y[1][k - 1]]);
            for j in 0..MAX_DELAY + 2 {
                v[4 + 2 * j] = u[0][k - j];
                v[5 + 2 * j] = u[1][k - j];
            }
            v[SHARED - 2] = y[0][k + 1];
            v[SHARED - 1] = y[1][k + 1];
            for j in 0..INSTRUMENT_LAGS {
                zeta[2 * j] = src[0][k - j];
                zeta[2 * j + 1] = src[1][k - j];
            }
            for (row, &z) in acc.iter_mut().zip(&zeta) {
                for (a, &p) in row.iter_mut().zip(&v) {
                    *a += z * p;
                }
            }
            n += 1;
        }
        SharedMoments { acc, equations: n }
    }

    /// R (q × 8), r (q × 2) and the equations of delay `d`.
    fn of_delay(&self, d: usize) -> (DMatrix<f64>, DMatrix<f64>, usize) {
        let cols = [0, 1, 2, 3, 4 + 2 * d, 5 + 2 * d, 6 + 2 * d, 7 + 2 * d];
        let q = self.acc.len();
        let big_r = DMatrix::<f64>::from_fn(q, 8, |i, j| self.acc[i][cols[j]]);
        let r = DMatrix::<f64>::from_fn(q, 2, |i, j| self.acc[i][SHARED - 2 + j]);
        (big_r, r, self.equations)
    }
}

/// The fit of `fit(d)` with the smallest one-step residual `rms` over d = 0..=[`MAX_DELAY`] (the
/// first on a tie); without any, the last error.
pub(super) fn best_delay<M: Send>(
    fit: impl Fn(usize) -> Result<M, PlantError> + Sync,
    rms: impl Fn(&M) -> f64,
) -> Result<M, PlantError> {
    let mut best: Option<M> = None;
    let mut last_err = None;
    // the delays are independent fits: on up to four threads, judged in the order of d
    let delays: Vec<usize> = (0..=MAX_DELAY).collect();
    for fitted in crate::parallel::map(&delays, |&d| fit(d)) {
        match fitted {
            Ok(m) => {
                if best.as_ref().is_none_or(|b| rms(&m) < rms(b)) {
                    best = Some(m);
                }
            }
            Err(e) => last_err = Some(e),
        }
    }
    best.ok_or(last_err.unwrap_or(PlantError::TooFewEquations { equations: 0 }))
}

/// The equation instants of the windows: k with k+1 in the window, after the discard.
pub(super) fn instants(windows: &[Window], discard: usize) -> impl Iterator<Item = usize> + '_ {
    windows.iter().flat_map(move |w| {
        (w.first + discard..w.last).filter(|&k| k >= MAX_DELAY + INSTRUMENT_LAGS)
    })
}

/// ψ(k) = [y(k); y(k−1); u(k−d); u(k−1−d)].
fn regressor(y: [&[f64]; 2], u: [&[f64]; 2], k: usize, d: usize) -> [f64; 8] {
    [
        y[0][k],
        y[1][k],
        y[0][k - 1],
        y[1][k - 1],
        u[0][k - d],
        u[1][k - d],
        u[0][k - 1 - d],
        u[1][k - 1 - d],
    ]
}

fn fit_delay(
    s: &Signals,
    windows: &[Window],
    discard: usize,
    instrument: Instrument,
    d: usize,
) -> Result<PlantModel, PlantError> {
    let y = [s.get(Channel::RollRate), s.get(Channel::PitchRate)];
    let u = [s.get(Channel::RollCmd), s.get(Channel::PitchCmd)];
    let src = instrument_of(s, instrument);
    let q = if src.is_some() {
        2 * INSTRUMENT_LAGS
    } else {
        8
    };
    // R = Σ ζ ψᵀ (q × 8) and r = Σ ζ y(k+1)ᵀ (q × 2), row i of `acc` = [R_i | r_i]
    let mut acc = [[0.0f64; 10]; 2 * INSTRUMENT_LAGS];
    let mut zeta = [0.0f64; 2 * INSTRUMENT_LAGS];
    let mut n = 0usize;
    for k in instants(windows, discard) {
        let psi = regressor(y, u, k, d);
        match src {
            Some(sv) => {
                for j in 0..INSTRUMENT_LAGS {
                    zeta[2 * j] = sv[0][k - j];
                    zeta[2 * j + 1] = sv[1][k - j];
                }
            }
            None => zeta[..8].copy_from_slice(&psi),
        }
        let next = [y[0][k + 1], y[1][k + 1]];
        for (row, &z) in acc[..q].iter_mut().zip(&zeta[..q]) {
            for (a, &p) in row.iter_mut().zip(&psi) {
                *a += z * p;
            }
            row[8] += z * next[0];
            row[9] += z * next[1];
        }
        n += 1;
    }
    let big_r = DMatrix::<f64>::from_fn(q, 8, |i, j| acc[i][j]);
    let r = DMatrix::<f64>::from_fn(q, 2, |i, j| acc[i][8 + j]);
    model_of(s, windows, discard, instrument, d, (big_r, r, n))
}

/// The model of delay `d` from its moments `R`, `r` over `n` equations, with its residual.
fn model_of(
    s: &Signals,
    windows: &[Window],
    discard: usize,
    instrument: Instrument,
    d: usize,
    (big_r, r, n): (DMatrix<f64>, DMatrix<f64>, usize),
) -> Result<PlantModel, PlantError> {
    if n < 8 * 4 {
        return Err(PlantError::TooFewEquations { equations: n });
    }
    let theta_t = scaled_solve(&big_r, &r)?;
    let m = |c: usize| {
        Matrix2::new(
            theta_t[(c, 0)],
            theta_t[(c + 1, 0)],
            theta_t[(c, 1)],
            theta_t[(c + 1, 1)],
        )
    };
    let mut model = PlantModel {
        ts: s.ts,
        a1: m(0),
        a2: m(2),
        b1: m(4),
        b2: m(6),
        delay: d,
        residual_rms: 0.0,
        equations: n,
        instrument,
    };
    model.residual_rms = residual_rms(&model, s, windows, discard);
    Ok(model)
}

/// `min ‖R x − r‖` with R's columns scaled to unit norm, by SVD (R is q × 8, small).
pub(super) fn scaled_solve(
    big_r: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, PlantError> {
    let norms: Vec<f64> = big_r.column_iter().map(|c| c.norm()).collect();
    let mut scaled = big_r.clone();
    for (j, &nj) in norms.iter().enumerate() {
        if nj > 0.0 {
            scaled.column_mut(j).scale_mut(1.0 / nj);
        }
    }
    let svd = scaled.svd(true, true);
    let sv = &svd.singular_values;
    let condition = if sv.min() > 0.0 {
        sv.max() / sv.min()
    } else {
        f64::INFINITY
    };
    if !condition.is_finite() || condition > 1e12 || norms.contains(&0.0) {
        return Err(PlantError::Singular { condition });
    }
    let mut x = svd
        .solve(r, 0.0)
        .map_err(|_| PlantError::Singular { condition })?;
    for (j, &nj) in norms.iter().enumerate() {
        x.row_mut(j).scale_mut(1.0 / nj);
    }
    Ok(x)
}

fn residual_rms(m: &PlantModel, s: &Signals, windows: &[Window], discard: usize) -> f64 {
    let y = [s.get(Channel::RollRate), s.get(Channel::PitchRate)];
    let u = [s.get(Channel::RollCmd), s.get(Channel::PitchCmd)];
    let d = m.delay;
    let (mut ss, mut n) = (0.0, 0usize);
    for k in instants(windows, discard) {
        let at = |x: [&[f64]; 2], i: usize| [x[0][i], x[1][i]];
        let p = m.step(at(y, k), at(y, k - 1), at(u, k - d), at(u, k - 1 - d));
        ss += (p[0] - y[0][k + 1]).powi(2) + (p[1] - y[1][k + 1]).powi(2);
        n += 2;
    }
    if n == 0 {
        0.0
    } else {
        (ss / n as f64).sqrt()
    }
}

/// The model as the JSON carries it (`plant`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PlantReport {
    /// A1, row-major.
    pub a1: [[f64; 2]; 2],
    /// A2.
    pub a2: [[f64; 2]; 2],
    /// B1.
    pub b1: [[f64; 2]; 2],
    /// B2.
    pub b2: [[f64; 2]; 2],
    /// Extra input delay, samples.
    pub delay_samples: usize,
    /// Per axis, the two time constants (slow, fast), s; NaN (JSON null) when the poles are
    /// complex or outside (0, 1).
    pub time_constants_s: [[f64; 2]; 2],
    /// Per axis, the motor lag (fast time constant plus delay), s; NaN (null) when unknown.
    pub motor_lag_s: [f64; 2],
    /// One-step residual RMS, rad/s.
    pub residual_rms: f64,
    /// Equations of the fit.
    pub equations: usize,
    /// Instrument.
    pub instrument: &'static str,
}

impl PlantReport {
    /// The report of a model.
    pub fn new(m: &PlantModel) -> PlantReport {
        PlantReport {
            a1: mat_to_rows(&m.a1),
            a2: mat_to_rows(&m.a2),
            b1: mat_to_rows(&m.b1),
            b2: mat_to_rows(&m.b2),
            delay_samples: m.delay,
            time_constants_s: m.time_constants().map(|t| t.unwrap_or([f64::NAN; 2])),
            motor_lag_s: m.motor_lag().map(|t| t.unwrap_or(f64::NAN)),
            residual_rms: m.residual_rms,
            equations: m.equations,
            instrument: m.instrument.name(),
        }
    }
}
