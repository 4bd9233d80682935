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

/// Autocovariances σ_j, j = 0..=lags, of z within each segment, divided by the total length:
/// `σ_j = Σ_segments (Σ_t z(t + j) z(t)) / N`, each inner sum taken in t order. The lags are
/// summed four at a time (four independent running sums) and spread over the threads, which
/// leaves every σ_j's own order of additions as it is.
fn autocovariances(z: &[f64], segments: &[usize], lags: usize) -> Vec<f64> {
    let n = z.len() as f64;
    let groups: Vec<usize> = (0..=lags).step_by(LANES).collect();
    let per_group = crate::parallel::map(&groups, |&j0| {
        let width = LANES.min(lags + 1 - j0);
        let mut sigma = [0.0; LANES];
        let mut start = 0;
        for &len in segments {
            let seg = &z[start..start + len];
            let sums = lagged_sums(seg, j0, width);
            for (l, s) in sigma.iter_mut().enumerate().take(width) {
                if j0 + l < len {
                    *s += sums[l] / n;
                }
            }
            start += len;
        }
        sigma
    });
    let mut sigma: Vec<f64> = per_group.iter().flatten().copied().collect();
    sigma.truncate(lags + 1);
    sigma
}

/// Lanes of the interleaved sums (independent running sums kept side by side).
const LANES: usize = 4;

/// `Σ_t seg[j + t] seg[t]` for j = j0..j0 + width (width ≤ [`LANES`]), each added in t order
/// from −0.0 as `Iterator::sum` does; the lags past the segment give −0.0.
fn lagged_sums(seg: &[f64], j0: usize, width: usize) -> [f64; LANES] {
    let len = seg.len();
    let mut acc = [-0.0f64; LANES];
    // t < len − (j0 + width − 1): every lane has its term
    let common = len.saturating_sub(j0 + width - 1);
    if width == LANES && common > 0 {
        let lanes: [&[f64]; LANES] = std::array::from_fn(|l| &seg[j0 + l..j0 + l + common]);
        for (t, &x) in seg[..common].iter().enumerate() {
            for (a, lane) in acc.iter_mut().zip(&lanes) {
                *a += lane[t] * x;
            }
        }
    } else {
        for t in 0..common {
            for (l, a) in acc.iter_mut().enumerate().take(width) {
                *a += seg[j0 + l + t] * seg[t];
            }
        }
    }
    for (l, a) in acc.iter_mut().enumerate().take(width) {
        let j = j0 + l;
        for t in common..len.saturating_sub(j) {
            *a += seg[j + t] * seg[t];
        }
    }
    acc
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
    let scale: Vec<f64> = crate::parallel::map(h, |col| {
        let norm2 = nalgebra::DVectorView::from_slice(col, n).norm_squared();
        let sd = (norm2 / n as f64).sqrt();
        if sd > 0.0 {
            1.0 / sd
        } else {
            0.0
        }
    });
    let z = standardized_sum(h, &scale, n);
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

/// `z(t) = Σ_j h(t, j) scale_j`, the columns added in order for each t (each a contiguous run),
/// the rows in contiguous shares over the threads; the first share's buffer holds the whole
/// of z, the others are appended to it.
fn standardized_sum(h: &[&[f64]], scale: &[f64], n: usize) -> Vec<f64> {
    let shares = row_shares(n, crate::parallel::threads());
    let parts = crate::parallel::map(&shares, |r| {
        let mut z = Vec::with_capacity(if r.start == 0 { n } else { r.len() });
        z.resize(r.len(), 0.0);
        for (col, sj) in h.iter().zip(scale) {
            for (zt, hv) in z.iter_mut().zip(&col[r.clone()]) {
                *zt += hv * sj;
            }
        }
        z
    });
    let mut parts = parts.into_iter();
    let mut z = parts.next().unwrap_or_default();
    for p in parts {
        z.extend_from_slice(&p);
    }
    z
}

/// `0..n` in `parts` contiguous ranges (at least one).
fn row_shares(n: usize, parts: usize) -> Vec<std::ops::Range<usize>> {
    let size = n.div_ceil(parts.max(1)).max(1);
    (0..n.max(1))
        .step_by(size)
        .map(|a| a..(a + size).min(n))
        .collect()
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
/// The moving sums c(t), t = 0..len + L of each window, go in batches of [`BATCH`] rows across
/// the windows, and each batch adds `Cᵀ C` to the sum: entry (i, j) gets the dot product of
/// columns i and j (nalgebra's `dot`, the kernel of its `gemm_tr`), so only the lower triangle
/// is formed and mirrored (the two dot products are the same bits). The columns j of the
/// triangle are split in contiguous shares over the threads ([`triangle_shares`]); each share
/// forms the moving sums of the columns it reads. Every entry is summed in the same order
/// whatever the split.
///
/// Preconditions: `segments` sum to N, every column is N long.
#[track_caller]
pub fn newey_west_of(h: &[&[f64]], n: usize, segments: &[usize], lags: usize) -> Covariance {
    let k = h.len();
    assert_eq!(segments.iter().sum::<usize>(), n, "segments and rows");
    assert!(h.iter().all(|c| c.len() == n), "columns of N rows");
    let batches = batches(segments, lags);
    let shares = triangle_shares(k, crate::parallel::threads());
    let parts = crate::parallel::map(&shares, |cols| lower_sums(h, &batches, lags, cols.clone()));
    let mut acc = DMatrix::<f64>::zeros(k, k);
    for (cols, part) in shares.iter().zip(&parts) {
        for j in cols.clone() {
            for i in j..k {
                let v = part[(i - cols.start, j - cols.start)];
                acc[(i, j)] = v;
                acc[(j, i)] = v;
            }
        }
    }
    let nf = n.max(1) as f64;
    Covariance {
        matrix: acc / (nf * nf * (lags + 1) as f64),
        bandwidth: lags,
        equations: n,
    }
}

/// Rows of one batch of moving sums.
const BATCH: usize = 512;

/// A stretch of one window's moving sums: (window start, window length, t from, t to).
type Run = (usize, usize, usize, usize);

/// The batches of [`BATCH`] rows (the last one shorter) of the moving sums c(t), t = 0..len + L
/// of each window in turn, each batch as its runs.
fn batches(segments: &[usize], lags: usize) -> Vec<Vec<Run>> {
    let mut out = Vec::new();
    let mut runs = Vec::new();
    let (mut filled, mut start) = (0, 0);
    for &len in segments {
        let mut t = 0;
        while t < len + lags {
            let take = (BATCH - filled).min(len + lags - t);
            runs.push((start, len, t, t + take));
            (filled, t) = (filled + take, t + take);
            if filled == BATCH {
                out.push(std::mem::take(&mut runs));
                filled = 0;
            }
        }
        start += len;
    }
    if filled > 0 {
        out.push(runs);
    }
    out
}

/// The columns j of the lower triangle of a k × k sum in `parts` contiguous shares of about
/// equal cost: column j costs k − j dot products, and a share starting at column a forms the
/// moving sums of columns a..k (weighted as two dot products each).
fn triangle_shares(k: usize, parts: usize) -> Vec<std::ops::Range<usize>> {
    if parts < 2 || k < 8 {
        return std::iter::once(0..k).collect();
    }
    let cost = |a: usize, b: usize| 2 * (k - a) + (a..b).map(|j| k - j).sum::<usize>();
    let split = (1..k)
        .min_by_key(|&s| cost(0, s).max(cost(s, k)))
        .unwrap_or(k / 2);
    vec![0..split, split..k]
}

/// The sum over the batches of `Cᵀ C` for the columns j in `cols` and rows i ≥ j: a
/// (k − a) × (k − a) matrix (a = cols.start) of which the entries (i − a, j − a) are set.
fn lower_sums(
    h: &[&[f64]],
    batches: &[Vec<Run>],
    lags: usize,
    cols: std::ops::Range<usize>,
) -> DMatrix<f64> {
    let (a, k) = (cols.start, h.len());
    let mut acc = DMatrix::<f64>::zeros(k - a, k - a);
    let mut batch = DMatrix::<f64>::zeros(BATCH, k - a);
    let mut c = vec![0.0; k - a];
    for runs in batches {
        let rows: usize = runs.iter().map(|r| r.3 - r.2).sum();
        moving_sums(&h[a..], runs, lags, &mut c, &mut batch);
        let b = batch.rows(0, rows);
        for j in 0..cols.len() {
            let bj = b.column(j);
            for i in j..k - a {
                // nalgebra's gemm_tr entry: 1 · dot + 1 · acc
                acc[(i, j)] += b.column(i).dot(&bj);
            }
        }
    }
    acc
}

/// Rows of `batch`: c(t) for each run in order, `c` carrying the running sums from the batch
/// before (reset where a window starts); the columns four at a time (independent running
/// sums), each column's additions in t order.
fn moving_sums(h: &[&[f64]], runs: &[Run], lags: usize, c: &mut [f64], batch: &mut DMatrix<f64>) {
    let mut outs: Vec<&mut [f64]> = batch.as_mut_slice().chunks_mut(BATCH).collect();
    let mut j = 0;
    while j < h.len() {
        if j + LANES <= h.len() {
            lane_sums::<LANES>(&h[j..j + LANES], runs, lags, &mut c[j..], &mut outs[j..]);
            j += LANES;
        } else {
            lane_sums::<1>(&h[j..j + 1], runs, lags, &mut c[j..], &mut outs[j..]);
            j += 1;
        }
    }
}

/// [`moving_sums`] of W columns side by side: at step t of a window of length len, c += h(t)
/// while t < len, then c −= h(t − L − 1) from t = L + 1.
fn lane_sums<const W: usize>(
    h: &[&[f64]],
    runs: &[Run],
    lags: usize,
    c: &mut [f64],
    outs: &mut [&mut [f64]],
) {
    let mut cv: [f64; W] = std::array::from_fn(|l| c[l]);
    let mut row = 0;
    for &(start, len, from, to) in runs {
        let w: [&[f64]; W] = std::array::from_fn(|l| &h[l][start..start + len]);
        if from == 0 {
            cv = [0.0; W];
        }
        let (lo, hi) = (len.min(lags + 1), len.max(lags + 1));
        let add_only = from..to.min(lo);
        let both = from.max(lo)..to.min(hi);
        let sub_only = from.max(hi)..to;
        for t in add_only {
            for l in 0..W {
                cv[l] += w[l][t];
                outs[l][row] = cv[l];
            }
            row += 1;
        }
        // between lo and hi: add and subtract when len > L + 1, neither when len ≤ L + 1
        let adds = len > lags + 1;
        for t in both {
            for l in 0..W {
                if adds {
                    cv[l] += w[l][t];
                    cv[l] -= w[l][t - lags - 1];
                }
                outs[l][row] = cv[l];
            }
            row += 1;
        }
        for t in sub_only {
            for l in 0..W {
                cv[l] -= w[l][t - lags - 1];
                outs[l][row] = cv[l];
            }
            row += 1;
        }
    }
    c[..W].copy_from_slice(&cv);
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
pub(crate) mod tests {
    use super::*;

    /// A pseudo-random sequence in [-1, 1).
    pub(crate) fn lcg(seed: u64) -> impl FnMut() -> f64 {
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

    /// The moving-sum form as one nalgebra `gemm_tr` per batch of the branchy per-t recursion
    /// (the form before the triangle, the lanes and the threads).
    fn by_batches(h: &DMatrix<f64>, segments: &[usize], lags: usize) -> DMatrix<f64> {
        let k = h.ncols();
        let mut acc = DMatrix::<f64>::zeros(k, k);
        for runs in batches(segments, lags) {
            let rows: usize = runs.iter().map(|r| r.3 - r.2).sum();
            let mut b = DMatrix::<f64>::zeros(rows, k);
            for j in 0..k {
                let (mut c, mut row) = (0.0, 0);
                for &(start, len, from, to) in &runs {
                    if from > 0 {
                        // carry: the sum up to `from`, recomputed
                        c = (0..from).fold(0.0, |c, t| {
                            let mut c = if t == 0 { 0.0 } else { c };
                            if t < len {
                                c += h[(start + t, j)];
                            }
                            if t > lags && t - lags - 1 < len {
                                c -= h[(start + t - lags - 1, j)];
                            }
                            c
                        });
                    }
                    for t in from..to {
                        if t == 0 {
                            c = 0.0;
                        }
                        if t < len {
                            c += h[(start + t, j)];
                        }
                        if t > lags && t - lags - 1 < len {
                            c -= h[(start + t - lags - 1, j)];
                        }
                        b[(row, j)] = c;
                        row += 1;
                    }
                }
            }
            acc.gemm_tr(1.0, &b, &b, 1.0);
        }
        let n = h.nrows() as f64;
        acc / (n * n * (lags + 1) as f64)
    }

    #[test]
    fn the_triangle_lanes_and_threads_keep_every_bit() {
        let mut r = lcg(5);
        // windows shorter than, equal to and longer than L + 1, across batch edges
        let segs = [700, 3, 41, 42, 43, 1200, 1];
        let n: usize = segs.iter().sum();
        for k in [1, 3, 4, 9, 16] {
            let h = DMatrix::from_fn(n, k, |_, _| r());
            for lags in [0, 1, 41, 42, 300] {
                let want = by_batches(&h, &segs, lags);
                let got = newey_west(&h, &segs, lags).matrix;
                let same = want
                    .iter()
                    .zip(got.iter())
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "k = {k}, L = {lags}");
                let cols = columns(&h);
                for parts in [1, 2] {
                    for cols_of in triangle_shares(k, parts) {
                        let part = lower_sums(&cols, &batches(&segs, lags), lags, cols_of.clone());
                        let a = cols_of.start;
                        for j in cols_of {
                            for i in j..k {
                                let scale = (n * n * (lags + 1)) as f64;
                                assert_eq!(
                                    (part[(i - a, j - a)] / scale).to_bits(),
                                    want[(i, j)].to_bits()
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn lagged_sums_are_iterator_sums() {
        let mut r = lcg(9);
        let z: Vec<f64> = (0..1000).map(|_| r()).collect();
        for len in [0, 1, 2, 5, 999] {
            let seg = &z[..len];
            for j0 in [0, 1, 3, 4, 997] {
                for width in 1..=LANES {
                    let got = lagged_sums(seg, j0, width);
                    for (l, g) in got.iter().enumerate().take(width) {
                        let j = j0 + l;
                        let want: f64 = if j < len {
                            seg[j..].iter().zip(seg).map(|(a, b)| a * b).sum()
                        } else {
                            -0.0
                        };
                        assert_eq!(g.to_bits(), want.to_bits(), "len {len} j {j}");
                    }
                }
            }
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
