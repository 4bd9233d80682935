//! The plant model of METHOD §11: a 2x2 ARX of the rate loop,
//! `y(k+1) = A1 y(k) + A2 y(k−1) + B1 u(k−d) + B2 u(k−1−d)`, fitted by IV on the tuning's windows
//! with the instrument `ζ(k) = [ū(k); ū(k−1); …; ū(k−11)]` (the logged excitation, consistent on
//! closed-loop data), d = 0..3 chosen by the smallest one-step residual. It is used only to
//! predict a gain set (§12), never to tune.

use std::ops::Range;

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
    // set of moments over the shared instrument: accumulated once, the four models solved from
    // them and their residuals summed in one pass
    match instrument_of(s, instrument) {
        Some(src) => {
            let m = SharedMoments::new(s, windows, discard, src);
            let fits: Vec<Result<PlantModel, PlantError>> = (0..=MAX_DELAY)
                .map(|d| solve_model(s.ts, instrument, d, m.of_delay(d)))
                .collect();
            let rms = residual_rms_all(&fits, s, windows, discard);
            let fits = fits.into_iter().zip(rms).map(|(f, rms)| {
                f.map(|mut model| {
                    model.residual_rms = rms;
                    model
                })
            });
            pick_best(fits, |m| m.residual_rms)
        }
        None => best_delay(
            |d| fit_delay(s, windows, discard, instrument, d),
            |m| m.residual_rms,
        ),
    }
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

/// Instants of a run gathered at a time for [`SharedMoments`] (their rows stay in the L1 cache
/// while each pair of instrument rows is added over them).
const GATHER: usize = 128;

impl SharedMoments {
    fn new(s: &Signals, windows: &[Window], discard: usize, src: [&[f64]; 2]) -> SharedMoments {
        let y = [s.get(Channel::RollRate), s.get(Channel::PitchRate)];
        let u = [s.get(Channel::RollCmd), s.get(Channel::PitchCmd)];
        let mut acc = vec![[0.0f64; SHARED]; 2 * INSTRUMENT_LAGS];
        let mut v = vec![[0.0f64; SHARED]; GATHER];
        let mut n = 0usize;
        for run in instant_runs(windows, discard) {
            let mut k0 = run.start;
            while k0 < run.end {
                let l = GATHER.min(run.end - k0);
                for (r, row) in v[..l].iter_mut().enumerate() {
                    *row = shared_row(y, u, k0 + r);
                }
                // ζ(k) row 2j + a is src[a][k − j]: over the gathered instants, a slice of src
                let zeta = |i: usize| &src[i % 2][k0 - i / 2..k0 - i / 2 + l];
                add_products(&mut acc, zeta, &v[..l]);
                n += l;
                k0 += l;
            }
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

/// `v(k) = [y(k); y(k−1); u(k); …; u(k−1−MAX_DELAY); y(k+1)]`, the columns of [`SharedMoments`].
fn shared_row(y: [&[f64]; 2], u: [&[f64]; 2], k: usize) -> [f64; SHARED] {
    let mut v = [0.0f64; SHARED];
    v[..4].copy_from_slice(&[y[0][k], y[1][k], y[0][k - 1], y[1][k - 1]]);
    for j in 0..MAX_DELAY + 2 {
        v[4 + 2 * j] = u[0][k - j];
        v[5 + 2 * j] = u[1][k - j];
    }
    v[SHARED - 2] = y[0][k + 1];
    v[SHARED - 1] = y[1][k + 1];
    v
}

/// `acc[i][c] += zeta(i)[r] · v[r][c]` for r in order: each entry the same products added in
/// the same order as one instant at a time (a multiply, then an add, never fused), so the same
/// bits; two rows of `acc` are held in registers over all of `v`.
fn add_products<'a>(
    acc: &mut [[f64; SHARED]],
    zeta: impl Fn(usize) -> &'a [f64],
    v: &[[f64; SHARED]],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the processor has AVX2.
        unsafe { add_products_avx2(acc, zeta, v) };
        return;
    }
    add_products_any(acc, zeta, v);
}

/// [`add_products_any`] compiled for AVX2 (four columns to a register).
///
/// # Safety
/// The processor has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn add_products_avx2<'a>(
    acc: &mut [[f64; SHARED]],
    zeta: impl Fn(usize) -> &'a [f64],
    v: &[[f64; SHARED]],
) {
    add_products_any(acc, zeta, v);
}

/// [`add_products`] on any processor.
#[inline(always)]
fn add_products_any<'a>(
    acc: &mut [[f64; SHARED]],
    zeta: impl Fn(usize) -> &'a [f64],
    v: &[[f64; SHARED]],
) {
    for (i, rows) in acc.chunks_exact_mut(2).enumerate() {
        let (za, zb) = (zeta(2 * i), zeta(2 * i + 1));
        let (mut a, mut b) = (rows[0], rows[1]);
        for ((vr, &x), &w) in v.iter().zip(za).zip(zb) {
            for c in 0..SHARED {
                a[c] += x * vr[c];
                b[c] += w * vr[c];
            }
        }
        rows[0] = a;
        rows[1] = b;
    }
}

/// The fit of `fit(d)` with the smallest one-step residual `rms` over d = 0..=[`MAX_DELAY`] (the
/// first on a tie); without any, the last error.
pub(super) fn best_delay<M: Send>(
    fit: impl Fn(usize) -> Result<M, PlantError> + Sync,
    rms: impl Fn(&M) -> f64,
) -> Result<M, PlantError> {
    // the delays are independent fits: on up to four threads, judged in the order of d
    let delays: Vec<usize> = (0..=MAX_DELAY).collect();
    pick_best(crate::parallel::map(&delays, |&d| fit(d)), rms)
}

/// Of `fits` (in the order of d), the one with the smallest `rms` (the first on a tie); without
/// any, the last error.
fn pick_best<M>(
    fits: impl IntoIterator<Item = Result<M, PlantError>>,
    rms: impl Fn(&M) -> f64,
) -> Result<M, PlantError> {
    let mut best: Option<M> = None;
    let mut last_err = None;
    for fitted in fits {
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
    instant_runs(windows, discard).flatten()
}

/// [`instants`] as one run of consecutive instants per window (empty runs included).
fn instant_runs(
    windows: &[Window],
    discard: usize,
) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
    windows
        .iter()
        .map(move |w| (w.first + discard).max(MAX_DELAY + INSTRUMENT_LAGS)..w.last)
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
    moments: (DMatrix<f64>, DMatrix<f64>, usize),
) -> Result<PlantModel, PlantError> {
    let mut model = solve_model(s.ts, instrument, d, moments)?;
    model.residual_rms = residual_rms(&model, s, windows, discard);
    Ok(model)
}

/// The model of delay `d` from its moments `R`, `r` over `n` equations, its residual not yet
/// summed (0).
fn solve_model(
    ts: Seconds,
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
    Ok(PlantModel {
        ts,
        a1: m(0),
        a2: m(2),
        b1: m(4),
        b2: m(6),
        delay: d,
        residual_rms: 0.0,
        equations: n,
        instrument,
    })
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

/// [`residual_rms`] of each fitted model of `fits` (index d, delay d; 0 for an error), in one
/// pass over the instants: each model's sum is its own, in the same order, so the same bits.
fn residual_rms_all(
    fits: &[Result<PlantModel, PlantError>],
    s: &Signals,
    windows: &[Window],
    discard: usize,
) -> [f64; MAX_DELAY + 1] {
    let y = [s.get(Channel::RollRate), s.get(Channel::PitchRate)];
    let u = [s.get(Channel::RollCmd), s.get(Channel::PitchCmd)];
    // a model that failed is summed as zeros and not read
    let zero = Mat2::zeros();
    let model = |d: usize| fits.get(d).and_then(|f| f.as_ref().ok());
    let coef = |pick: fn(&PlantModel) -> &Mat2, i: usize, j: usize| -> [f64; MAX_DELAY + 1] {
        std::array::from_fn(|d| model(d).map_or(&zero, pick)[(i, j)])
    };
    let lanes = Lanes {
        a1: [0, 1].map(|i| [0, 1].map(|j| coef(|m| &m.a1, i, j))),
        a2: [0, 1].map(|i| [0, 1].map(|j| coef(|m| &m.a2, i, j))),
        b1: [0, 1].map(|i| [0, 1].map(|j| coef(|m| &m.b1, i, j))),
        b2: [0, 1].map(|i| [0, 1].map(|j| coef(|m| &m.b2, i, j))),
    };
    let mut ss = [0.0f64; MAX_DELAY + 1];
    let mut n = 0usize;
    for run in instant_runs(windows, discard) {
        lanes.add_run(&mut ss, y, u, run.clone());
        n += 2 * run.len();
    }
    ss.map(|ss| if n == 0 { 0.0 } else { (ss / n as f64).sqrt() })
}

/// The coefficients of the models of every delay, lane d for delay d: `a1[i][j][d]` is entry
/// (i, j) of A1 of delay d.
struct Lanes {
    a1: [[[f64; L]; 2]; 2],
    a2: [[[f64; L]; 2]; 2],
    b1: [[[f64; L]; 2]; 2],
    b2: [[[f64; L]; 2]; 2],
}

/// The lanes of [`Lanes`]: one per delay.
const L: usize = MAX_DELAY + 1;

impl Lanes {
    /// Adds each delay's squared one-step errors over the instants `run` to `ss`.
    fn add_run(&self, ss: &mut [f64; L], y: [&[f64]; 2], u: [&[f64]; 2], run: Range<usize>) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor has AVX2.
            unsafe { self.add_run_avx2(ss, y, u, run) };
            return;
        }
        self.add_run_any(ss, y, u, run);
    }

    /// [`Lanes::add_run_any`] compiled for AVX2 (the four delays in one register).
    ///
    /// # Safety
    /// The processor has AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn add_run_avx2(
        &self,
        ss: &mut [f64; L],
        y: [&[f64]; 2],
        u: [&[f64]; 2],
        run: Range<usize>,
    ) {
        self.add_run_any(ss, y, u, run);
    }

    /// [`Lanes::add_run`] on any processor: each lane's error as [`PlantModel::step`] and
    /// [`residual_rms`] form it (multiplies and adds in the same order, never fused).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // the lanes of several arrays by one index
    fn add_run_any(&self, ss: &mut [f64; L], y: [&[f64]; 2], u: [&[f64]; 2], run: Range<usize>) {
        for k in run {
            let (y0, y1) = ([y[0][k], y[1][k]], [y[0][k - 1], y[1][k - 1]]);
            let next = [y[0][k + 1], y[1][k + 1]];
            // lane d: u(k − d) and u(k − 1 − d)
            let w = [0, 1].map(|c| &u[c][k - L..=k]);
            let mut u0 = [[0.0f64; L]; 2];
            let mut u1 = [[0.0f64; L]; 2];
            for c in 0..2 {
                for d in 0..L {
                    u0[c][d] = w[c][L - d];
                    u1[c][d] = w[c][L - 1 - d];
                }
            }
            let mut e = [[0.0f64; L]; 2];
            for i in 0..2 {
                for d in 0..L {
                    let (a1, a2, b1, b2) = (&self.a1[i], &self.a2[i], &self.b1[i], &self.b2[i]);
                    let p = (a1[0][d] * y0[0] + a1[1][d] * y0[1])
                        + (a2[0][d] * y1[0] + a2[1][d] * y1[1])
                        + (b1[0][d] * u0[0][d] + b1[1][d] * u0[1][d])
                        + (b2[0][d] * u1[0][d] + b2[1][d] * u1[1][d]);
                    e[i][d] = p - next[i];
                }
            }
            for d in 0..L {
                ss[d] += e[0][d].powi(2) + e[1][d].powi(2);
            }
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A record of `n` samples with pseudo-random rates, commands and excitation (an LCG).
    fn record(n: usize, seed: u64) -> Signals {
        let mut s = Signals::zeros(n, 0.004, 0.0);
        let mut x = seed;
        let mut next = move || {
            x = x
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for c in [
            Channel::RollRate,
            Channel::PitchRate,
            Channel::RollCmd,
            Channel::PitchCmd,
            Channel::RollExc,
            Channel::PitchExc,
            Channel::RollSp,
            Channel::PitchSp,
        ] {
            for v in s.get_mut(c).iter_mut() {
                *v = next();
            }
        }
        s
    }

    fn window(first: usize, last: usize) -> Window {
        Window {
            axis: None,
            first,
            last,
            source: "manual".into(),
        }
    }

    /// The moments as they were formed before the gathered form: one instant at a time.
    fn moments_one_at_a_time(
        s: &Signals,
        windows: &[Window],
        discard: usize,
        src: [&[f64]; 2],
    ) -> Vec<[f64; SHARED]> {
        let y = [s.get(Channel::RollRate), s.get(Channel::PitchRate)];
        let u = [s.get(Channel::RollCmd), s.get(Channel::PitchCmd)];
        let mut acc = vec![[0.0f64; SHARED]; 2 * INSTRUMENT_LAGS];
        let mut zeta = [0.0f64; 2 * INSTRUMENT_LAGS];
        for k in windows
            .iter()
            .flat_map(|w| (w.first + discard..w.last).filter(|&k| k >= MAX_DELAY + INSTRUMENT_LAGS))
        {
            // the row as gathered (each delay's own fit checks its columns against ψ)
            let v = shared_row(y, u, k);
            for j in 0..INSTRUMENT_LAGS {
                zeta[2 * j] = src[0][k - j];
                zeta[2 * j + 1] = src[1][k - j];
            }
            for (row, &z) in acc.iter_mut().zip(&zeta) {
                for (a, &p) in row.iter_mut().zip(&v) {
                    *a += z * p;
                }
            }
        }
        acc
    }

    fn bits(m: &PlantModel) -> Vec<u64> {
        [m.a1, m.a2, m.b1, m.b2]
            .iter()
            .flat_map(|x| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
            .chain([m.residual_rms.to_bits(), m.equations as u64, m.delay as u64])
            .collect()
    }

    /// Windows that start before the first usable instant, end on and off a gathered block,
    /// are shorter than the discard, and one that holds a single instant.
    fn windows_of(n: usize) -> Vec<Vec<Window>> {
        vec![
            vec![window(0, n - 2)],
            vec![
                window(3, 400),
                window(420, 420 + GATHER + 51),
                window(900, 960),
            ],
            vec![
                window(100, 100 + 2 * GATHER + 1),
                window(700, 705),
                window(800, 851),
            ],
        ]
    }

    #[test]
    fn the_gathered_moments_are_those_of_one_instant_at_a_time_bit_for_bit() {
        let s = record(1200, 7);
        for windows in windows_of(s.len()) {
            for discard in [0, 50] {
                let src = [s.get(Channel::RollExc), s.get(Channel::PitchExc)];
                let got = SharedMoments::new(&s, &windows, discard, src);
                let want = moments_one_at_a_time(&s, &windows, discard, src);
                let b = |a: &[[f64; SHARED]]| -> Vec<u64> {
                    a.iter().flatten().map(|v| v.to_bits()).collect()
                };
                assert_eq!(b(&got.acc), b(&want), "{windows:?} discard {discard}");
                assert_eq!(got.equations, instants(&windows, discard).count());
                // the AVX2 form and the plain one are the same code: the same bits
                let mut plain = vec![[0.0f64; SHARED]; 2 * INSTRUMENT_LAGS];
                let rows: Vec<[f64; SHARED]> = (MAX_DELAY + INSTRUMENT_LAGS..s.len() - 1)
                    .map(|k| shared_row([src[0], src[1]], [src[1], src[0]], k))
                    .collect();
                let k0 = MAX_DELAY + INSTRUMENT_LAGS;
                let zeta = |i: usize| &src[i % 2][k0 - i / 2..k0 - i / 2 + rows.len()];
                add_products_any(&mut plain, zeta, &rows);
                let mut auto = vec![[0.0f64; SHARED]; 2 * INSTRUMENT_LAGS];
                add_products(&mut auto, zeta, &rows);
                assert_eq!(b(&plain), b(&auto));
            }
        }
    }

    #[test]
    fn the_shared_fit_is_each_delays_own_fit_bit_for_bit() {
        let s = record(1500, 11);
        for windows in windows_of(s.len()) {
            for instrument in [
                Instrument::Excitation,
                Instrument::Setpoint,
                Instrument::Input,
            ] {
                let own: Vec<Result<PlantModel, PlantError>> = (0..=MAX_DELAY)
                    .map(|d| fit_delay(&s, &windows, 50, instrument, d))
                    .collect();
                let src = instrument_of(&s, instrument).unwrap();
                let m = SharedMoments::new(&s, &windows, 50, src);
                let solved: Vec<Result<PlantModel, PlantError>> = (0..=MAX_DELAY)
                    .map(|d| solve_model(s.ts, instrument, d, m.of_delay(d)))
                    .collect();
                let rms = residual_rms_all(&solved, &s, &windows, 50);
                for (d, (o, f)) in own.iter().zip(&solved).enumerate() {
                    let o = o.as_ref().unwrap();
                    let mut f = f.as_ref().unwrap().clone();
                    f.residual_rms = rms[d];
                    assert_eq!(bits(&f), bits(o), "{instrument:?} d {d}");
                }
                let best = fit(&s, &windows, 50, instrument).unwrap();
                let want = best_delay(
                    |d| fit_delay(&s, &windows, 50, instrument, d),
                    |m| m.residual_rms,
                )
                .unwrap();
                assert_eq!(bits(&best), bits(&want));
            }
        }
    }

    #[test]
    fn the_residual_of_every_delay_in_one_pass_is_each_ones_own() {
        // models with distinct coefficients per delay, one of them failed
        let s = record(900, 3);
        let windows = vec![window(20, 500), window(600, 880)];
        let fits: Vec<Result<PlantModel, PlantError>> = (0..=MAX_DELAY)
            .map(|d| {
                if d == 2 {
                    return Err(PlantError::Singular { condition: 1e13 });
                }
                let f = d as f64 + 1.0;
                let m = |a: f64| Matrix2::new(a, -0.1 * f, 0.05 * f, a * 0.9);
                Ok(PlantModel {
                    ts: s.ts,
                    a1: m(1.8 / f),
                    a2: m(-0.8 / f),
                    b1: m(0.06 * f),
                    b2: m(0.05 * f),
                    delay: d,
                    residual_rms: 0.0,
                    equations: 0,
                    instrument: Instrument::Excitation,
                })
            })
            .collect();
        let all = residual_rms_all(&fits, &s, &windows, 50);
        for (d, f) in fits.iter().enumerate() {
            if let Ok(m) = f {
                let own = residual_rms(m, &s, &windows, 50);
                assert_eq!(all[d].to_bits(), own.to_bits(), "d {d}");
            }
        }
    }
}
