//! How sure each gain is (METHOD §14): the asymptotic covariance of an IV (or least-squares)
//! estimate from its per-equation influence rows h(t) ([`super::solver::influence`]), with the
//! long-run covariance of h by Newey-West (Bartlett kernel, automatic bandwidth of Newey & West
//! 1994), lags taken only within a window; and the 95 % intervals that follow.
//!
//! `θ̂ − θ ≈ (1/N) Σ h(t)`, so `Cov θ̂ = S / N` with
//! `S = Γ₀ + Σ_{k=1..L} (1 − k/(L+1)) (Γ_k + Γ_kᵀ)`, `Γ_k = (1/N) Σ_t h(t) h(t−k)ᵀ`. It is
//! computed exactly as `S = (1/(N (L+1))) Σ_t c(t) c(t)ᵀ` with the moving sums
//! `c(t) = Σ_{j=0..L} h(t−j)` (h = 0 outside its window), which costs O(N k²) whatever L.

use nalgebra::DMatrix;

/// The two-sided 95 % quantile of the standard normal distribution.
pub const Z95: f64 = 1.959_963_984_540_054;

/// The covariance of an estimate and how it was computed.
#[derive(Clone, Debug, PartialEq)]
pub struct Covariance {
    /// Cov θ̂ (k × k, the order of the influence rows).
    pub matrix: DMatrix<f64>,
    /// Newey-West bandwidth L (samples).
    pub bandwidth: usize,
    /// Equations N.
    pub equations: usize,
}

impl Covariance {
    /// The 95 % half-width of entry `k`: `1.96 √(Cov_kk)`.
    pub fn half_width(&self, k: usize) -> f64 {
        Z95 * self.matrix[(k, k)].max(0.0).sqrt()
    }
}

/// The preliminary bandwidth of Newey & West (1994) for the Bartlett kernel:
/// `n = ⌊4 (N/100)^(2/9)⌋`.
fn preliminary_lag(n: usize) -> usize {
    (4.0 * (n as f64 / 100.0).powf(2.0 / 9.0)).floor() as usize
}

/// Autocovariances σ_j, j = 0..=lags, of z within each segment, divided by the total length.
fn autocovariances(z: &[f64], segments: &[usize], lags: usize) -> Vec<f64> {
    let n = z.len() as f64;
    let mut sigma = vec![0.0; lags + 1];
    let mut start = 0;
    for &len in segments {
        let seg = &z[start..start + len];
        for (j, s) in sigma.iter_mut().enumerate() {
            if j < len {
                *s += seg[j..].iter().zip(seg).map(|(a, b)| a * b).sum::<f64>() / n;
            }
        }
        start += len;
    }
    sigma
}

/// The columns of `h`, each a contiguous run.
pub fn columns(h: &DMatrix<f64>) -> Vec<&[f64]> {
    let n = h.nrows();
    h.as_slice().chunks(n.max(1)).take(h.ncols()).collect()
}

/// The automatic bandwidth of Newey & West (1994), Bartlett kernel:
/// `L = ⌊1.1447 (α̂ N)^(1/3)⌋`, `α̂ = (s⁽¹⁾ / s⁽⁰⁾)²`, `s⁽⁰⁾ = σ₀ + 2 Σ_{j=1..n} σ_j`,
/// `s⁽¹⁾ = 2 Σ_{j=1..n} j σ_j`, from the autocovariances σ_j of the sum of the standardized
/// columns of h, with the preliminary lag n of [`preliminary_lag`]. Clamped to
/// `[1, longest segment − 1]`.
pub fn bandwidth(h: &DMatrix<f64>, segments: &[usize]) -> usize {
    bandwidth_of(&columns(h), h.nrows(), segments)
}

/// [`bandwidth`] of the N × k matrix whose columns are `h` (k of them, each N long).
pub fn bandwidth_of(h: &[&[f64]], n: usize, segments: &[usize]) -> usize {
    let longest = segments.iter().copied().max().unwrap_or(0);
    if n < 2 || longest < 2 {
        return 0;
    }
    let scale: Vec<f64> = h
        .iter()
        .map(|col| {
            let norm2 = nalgebra::DVectorView::from_slice(col, n).norm_squared();
            let sd = (norm2 / n as f64).sqrt();
            if sd > 0.0 {
                1.0 / sd
            } else {
                0.0
            }
        })
        .collect();
    // Σ_j h(t, j) scale_j, the columns added in order (each a contiguous run)
    let mut z = vec![0.0; n];
    for (col, sj) in h.iter().zip(&scale) {
        for (zt, hv) in z.iter_mut().zip(col.iter()) {
            *zt += hv * sj;
        }
    }
    let lags = preliminary_lag(n).min(longest - 1);
    let sigma = autocovariances(&z, segments, lags);
    let s0 = sigma[0] + 2.0 * sigma[1..].iter().sum::<f64>();
    let s1 = 2.0
        * sigma[1..]
            .iter()
            .enumerate()
            .map(|(j, s)| (j + 1) as f64 * s)
            .sum::<f64>();
    if s0 <= 0.0 || !s1.is_finite() {
        return 1.min(longest - 1);
    }
    let alpha = (s1 / s0).powi(2);
    let l = (1.1447 * (alpha * n as f64).cbrt()).floor() as usize;
    l.clamp(1, longest - 1)
}

/// Cov θ̂ = S / N by Newey-West with bandwidth `lags` (see the module doc), the rows of `h`
/// split into windows of the lengths `segments` (no lag crosses a window's edge).
///
/// Preconditions: `segments` sum to the rows of `h`.
#[track_caller]
pub fn newey_west(h: &DMatrix<f64>, segments: &[usize], lags: usize) -> Covariance {
    newey_west_of(&columns(h), h.nrows(), segments, lags)
}

/// [`newey_west`] of the N × k matrix whose columns are `h` (k of them, each N long).
///
/// Preconditions: `segments` sum to N, every column is N long.
#[track_caller]
pub fn newey_west_of(h: &[&[f64]], n: usize, segments: &[usize], lags: usize) -> Covariance {
    let k = h.len();
    assert_eq!(segments.iter().sum::<usize>(), n, "segments and rows");
    assert!(h.iter().all(|c| c.len() == n), "columns of N rows");
    let mut acc = DMatrix::<f64>::zeros(k, k);
    const BATCH: usize = 512;
    let mut batch = DMatrix::<f64>::zeros(BATCH, k);
    let mut c = vec![0.0; k];
    // the moving sums c(t), t = 0..len + L of each window, in batches of BATCH rows across the
    // windows; a batch is runs (window start, window length, t from, t to), filled column by
    // column (contiguous runs of h and of the batch)
    let mut runs: Vec<(usize, usize, usize, usize)> = Vec::new();
    let mut filled = 0;
    let mut flush =
        |runs: &mut Vec<(usize, usize, usize, usize)>, rows: usize, acc: &mut DMatrix<f64>| {
            if rows > 0 {
                moving_sums(h, runs, lags, &mut c, &mut batch);
                let b = batch.rows(0, rows);
                acc.gemm_tr(1.0, &b, &b, 1.0);
            }
            runs.clear();
        };
    let mut start = 0;
    for &len in segments {
        let mut t = 0;
        while t < len + lags {
            let take = (BATCH - filled).min(len + lags - t);
            runs.push((start, len, t, t + take));
            (filled, t) = (filled + take, t + take);
            if filled == BATCH {
                flush(&mut runs, filled, &mut acc);
                filled = 0;
            }
        }
        start += len;
    }
    flush(&mut runs, filled, &mut acc);
    let nf = n.max(1) as f64;
    Covariance {
        matrix: acc / (nf * nf * (lags + 1) as f64),
        bandwidth: lags,
        equations: n,
    }
}

/// Rows of `batch`: c(t) for each run (window start, window length, t from, t to) in order,
/// `c` carrying the running sums from the batch before (reset where a window starts).
fn moving_sums(
    h: &[&[f64]],
    runs: &[(usize, usize, usize, usize)],
    lags: usize,
    c: &mut [f64],
    batch: &mut DMatrix<f64>,
) {
    for (j, cj) in c.iter_mut().enumerate() {
        let hj = h[j];
        let mut out = batch.column_mut(j);
        let out = out.as_mut_slice();
        let mut row = 0;
        for &(start, len, from, to) in runs {
            let w = &hj[start..start + len];
            if from == 0 {
                *cj = 0.0;
            }
            for t in from..to {
                if t < len {
                    *cj += w[t];
                }
                if t > lags && t - lags - 1 < len {
                    *cj -= w[t - lags - 1];
                }
                out[row] = *cj;
                row += 1;
            }
        }
    }
}

/// [`newey_west`] with the automatic [`bandwidth`].
pub fn covariance(h: &DMatrix<f64>, segments: &[usize]) -> Covariance {
    covariance_of(&columns(h), h.nrows(), segments)
}

/// [`covariance`] of the N × k matrix whose columns are `h`.
pub fn covariance_of(h: &[&[f64]], n: usize, segments: &[usize]) -> Covariance {
    newey_west_of(h, n, segments, bandwidth_of(h, n, segments))
}

/// Per regression: the Newey-West bandwidth and the equations behind the intervals.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct IntervalFit {
    /// `both` (MIMO), `roll` or `pitch` (SISO).
    pub axis: &'static str,
    /// Newey-West bandwidth L, samples.
    pub bandwidth: usize,
    /// Equations N.
    pub equations: usize,
}

/// The 95 % intervals of every gain of a tuned cascade, from their joint covariance.
///
/// Gains are indexed as g = [vec K_P^I; vec K_I^I; vec K_D^I; vec K_P^O] (vec stacks columns:
/// [K11, K21, K12, K22]). A held, dropped or (SISO) absent entry has zero variance.
#[derive(Clone, Debug, PartialEq)]
pub struct GainIntervals {
    /// The gains the intervals are centred on.
    pub gains: [f64; 16],
    /// Cov g (16 × 16); the outer rows include the inner gains' uncertainty (delta method).
    pub covariance: DMatrix<f64>,
    /// Cov g with the inner gains taken as exact (outer block only), to show what the
    /// propagation adds; None when the outer loop is undefined.
    pub outer_given_inner: Option<DMatrix<f64>>,
    /// One entry per regression.
    pub fits: Vec<IntervalFit>,
}

/// Names of the four gain matrices in g's order.
pub const MATRICES: [&str; 4] = ["K_P^I", "K_I^I", "K_D^I", "K_P^O"];

impl GainIntervals {
    /// The 95 % half-width of gain `k` (0..16).
    pub fn half_width(&self, k: usize) -> f64 {
        Z95 * self.covariance[(k, k)].max(0.0).sqrt()
    }

    /// The half-widths of matrix `c` (0 K_P^I, 1 K_I^I, 2 K_D^I, 3 K_P^O), entry (a, b).
    pub fn half_widths(&self, c: usize) -> [[f64; 2]; 2] {
        let h = |a: usize, b: usize| self.half_width(4 * c + 2 * b + a);
        [[h(0, 0), h(0, 1)], [h(1, 0), h(1, 1)]]
    }

    /// K_P^O's half-widths with the inner gains taken as exact.
    pub fn outer_half_widths_given_inner(&self) -> Option<[[f64; 2]; 2]> {
        let c = self.outer_given_inner.as_ref()?;
        let h = |a: usize, b: usize| {
            let k = 12 + 2 * b + a;
            Z95 * c[(k, k)].max(0.0).sqrt()
        };
        Some([[h(0, 0), h(0, 1)], [h(1, 0), h(1, 1)]])
    }

    /// "Is the flight enough?": for each axis whose diagonal gains are known
    /// to worse than ±10 %, how much more of that axis's excitation gives ±5 % (intervals shrink
    /// as 1/√N), or what to change. `seconds` is the length of the windows serving each axis.
    pub fn advice(&self, seconds: [f64; 2]) -> Vec<String> {
        let mut out = Vec::new();
        for (a, axis) in ["roll", "pitch"].iter().enumerate() {
            let mut worst: Option<(f64, String)> = None;
            for (c, name) in MATRICES.iter().enumerate() {
                let k = 4 * c + 3 * a;
                let (v, h) = (self.gains[k], self.half_width(k));
                if v == 0.0 || h <= 0.1 * v.abs() {
                    continue;
                }
                let factor = (h / (0.05 * v.abs())).powi(2);
                let pct = 100.0 * h / v.abs();
                let what = format!("{name}[{axis}] = {v:.4e} ± {h:.2e} (±{pct:.0} %)");
                if worst.as_ref().is_none_or(|(f, _)| factor > *f) {
                    worst = Some((factor, what));
                }
            }
            let Some((factor, what)) = worst else {
                continue;
            };
            let extra = (factor - 1.0) * seconds[a];
            out.push(format!(
                "{what}: the flight is too short to know the {axis} gains to ±5 %; fly about {factor:.1}x as much {axis} excitation (about {extra:.0} s more than the {:.0} s used; intervals shrink as 1/√N), or excite {axis} harder or over a wider band",
                seconds[a]
            ));
        }
        out
    }
}

/// Which MIMO cross terms a result keeps (`--cross-terms`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CrossTermChoice {
    /// `significant` or `all`.
    pub mode: super::cascade::CrossTerms,
    /// Cross terms kept, e.g. `K_P^O[roll<-pitch]` (the gain from the pitch error to the roll
    /// command).
    pub kept: Vec<String>,
    /// Cross terms fixed at 0 because their interval held 0.
    pub dropped: Vec<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: u64) -> impl FnMut() -> f64 {
        let mut x = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
        move || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        }
    }

    /// Newey-West by its definition: Γ₀ + Σ (1 − k/(L+1)) (Γ_k + Γ_kᵀ), lags within segments.
    fn by_definition(h: &DMatrix<f64>, segments: &[usize], lags: usize) -> DMatrix<f64> {
        let (n, k) = h.shape();
        let mut s = DMatrix::<f64>::zeros(k, k);
        let mut start = 0;
        for &len in segments {
            for lag in 0..=lags.min(len.saturating_sub(1)) {
                let w = 1.0 - lag as f64 / (lags + 1) as f64;
                let mut g = DMatrix::<f64>::zeros(k, k);
                for t in lag..len {
                    g += h.row(start + t).transpose() * h.row(start + t - lag);
                }
                s += if lag == 0 {
                    g
                } else {
                    (&g + g.transpose()) * w
                };
            }
            start += len;
        }
        s / (n as f64 * n as f64)
    }

    #[test]
    fn the_moving_sum_form_equals_the_definition() {
        let mut r = lcg(3);
        let h = DMatrix::from_fn(300, 3, |_, _| r());
        let segs = [120, 7, 173];
        for lags in [0, 1, 5, 40] {
            let fast = newey_west(&h, &segs, lags).matrix;
            let slow = by_definition(&h, &segs, lags);
            assert!((&fast - &slow).norm() < 1e-12 * slow.norm(), "L = {lags}");
        }
    }

    /// The mean of an AR(1) series, x(t) = a x(t−1) + e(t): its variance is
    /// σ_e² / (N (1 − a)²) asymptotically; the interval must come within 15 % of it.
    #[test]
    fn an_ar1_mean_gets_its_long_run_variance() {
        let a = 0.8;
        let n = 200_000;
        let mut r = lcg(11);
        let mut x = 0.0;
        let h = DMatrix::from_fn(n, 1, |_, _| {
            x = a * x + r();
            x
        });
        let cov = covariance(&h, &[n]);
        let truth = (1.0 / 3.0) / (n as f64 * (1.0 - a) * (1.0 - a));
        let ratio = cov.matrix[(0, 0)] / truth;
        assert!(
            (0.85..1.15).contains(&ratio),
            "ratio {ratio}, L = {}",
            cov.bandwidth
        );
        // white noise needs no lags: the plain variance
        let w = DMatrix::from_fn(n, 1, |_, _| r());
        let cw = covariance(&w, &[n]);
        let ratio = cw.matrix[(0, 0)] * n as f64 / (1.0 / 3.0);
        assert!((0.95..1.05).contains(&ratio), "white ratio {ratio}");
    }
}
