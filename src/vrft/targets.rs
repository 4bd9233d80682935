//! The outer fits of the choice of reference models (METHOD §13) from what every inner candidate
//! shares. For one outer model M_o the regressor (I − M_o) y_o and the instrument (M_o ū, or
//! M_o r_o) of each window do not depend on the inner fit, so the moments Σ ζ ψᵀ and the
//! column-scaled QR of R = (Σ ζ ψᵀ ⊗ I)/N are computed once ([`SharedOuter::new`]); each
//! candidate's virtual rate set-point r_i then needs only Σ y ζᵀ (y = M_o r_i), the triangular
//! solve and the residual, in one pass over each window in cache-sized chunks, without building
//! its blocks ([`SharedOuter::fit`]). R, its QR, the condition number and y are those of
//! [`super::solver::solve_iv`] on the candidate's blocks bit for bit; Σ y ζᵀ and the residual
//! are summed in another order (the estimate agrees to rounding, ≤ 1e-12 relative). For the
//! identity weight with an instrument that does not depend on r_i (excitation, set-point).

use nalgebra::DMatrix;

use super::reference::ReferenceModel;
use super::solver::{equations, iv_moments, unvec, Block, Fit, ScaledQr, SolveError};

/// Samples filtered and summed at a time (the chunk of y and of the instrument stay in L1).
const CHUNK: usize = 512;

/// Largest reference-model order the chunked filter takes (M_o of the grid: 2 plus its delay).
const MAX_ORDER: usize = 6;

/// The parts of the outer fits of one outer model that every inner candidate shares, for one
/// regression (MIMO: both axes on every window; SISO: one axis on its own windows).
pub(super) struct SharedOuter {
    /// ψ, the instrument and the equation range of each window (no targets).
    blocks: Vec<Block>,
    /// The first record sample of each block's window.
    starts: Vec<usize>,
    /// The index into r_i of each output.
    lanes: Vec<usize>,
    model: ReferenceModel,
    steady: bool,
    lag: usize,
    n: usize,
    p: usize,
    /// Σ ψ_j ψ_k over every equation.
    pp: Vec<Vec<f64>>,
    /// Per block, whether each instrument channel is nonzero somewhere in its equations' ζ
    /// (a flight that excites one axis at a time leaves the other's zero).
    live: Vec<Vec<bool>>,
    qr: ScaledQr,
}

impl SharedOuter {
    /// Whether `mo` can be filtered in chunks.
    pub(super) fn takes(mo: &ReferenceModel) -> bool {
        (1..=MAX_ORDER).contains(&(mo.coefficients().0.len() - 1))
    }

    /// The shared parts of the blocks `blocks` (whose targets are placeholders of the right
    /// shape: their moments are not used), block k from record sample `starts[k]`, output a the
    /// M_o output of `r_i[lanes[a]]`.
    ///
    /// # Errors
    /// The [`SolveError`] every fit of this regression would give (no equations, rank).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn new(
        mut blocks: Vec<Block>,
        starts: Vec<usize>,
        lanes: Vec<usize>,
        model: &ReferenceModel,
        steady: bool,
        lag: usize,
        p: usize,
        names: &dyn Fn(usize) -> String,
    ) -> Result<SharedOuter, SolveError> {
        let m = lanes.len();
        let n = equations(&blocks)?;
        let (big_r, _) = iv_moments(&blocks, m, p, lag, n);
        let qr = ScaledQr::new(&big_r, names)?;
        let mut pp = vec![vec![0.0f64; p]; p];
        let live = blocks
            .iter()
            .map(|b| {
                let r = b.first..b.first + b.count + 2 * lag;
                b.s.iter()
                    .map(|s| s[r.clone()].iter().any(|v| *v != 0.0))
                    .collect()
            })
            .collect();
        for b in &mut blocks {
            b.y = Vec::new();
            let r = b.first..b.first + b.count;
            for (j, pj) in b.psi.iter().enumerate() {
                for (k, pk) in b.psi.iter().enumerate() {
                    let mut o = [0.0];
                    correlate(&[&pj[r.clone()]], &pk[r.clone()], &mut [&mut o]);
                    pp[j][k] += o[0];
                }
            }
        }
        Ok(SharedOuter {
            blocks,
            starts,
            lanes,
            model: model.clone(),
            steady,
            lag,
            n,
            p,
            pp,
            live,
            qr,
        })
    }

    /// The outer fit on the virtual rate set-point `ri`, its residual from the moments
    /// (Σ y², Σ ψ y and Σ ψ ψᵀ) in the same pass.
    ///
    /// # Errors
    /// [`SolveError::NotFinite`] for a non-finite r_i, or the triangular solve's failure.
    pub(super) fn fit(&self, ri: &[Vec<f64>; 2]) -> Result<Fit, SolveError> {
        let mut fits = SharedOuter::fit_many(&[self], ri);
        fits.pop().unwrap_or(Err(SolveError::NoEquations))
    }

    /// [`SharedOuter::fit`] of each of `shared` on `ri`, in one pass over each window when they
    /// share their windows and model order (the outer models of one grid: their recursions are
    /// then interleaved, which hides the latency of each).
    pub(super) fn fit_many(
        shared: &[&SharedOuter],
        ri: &[Vec<f64>; 2],
    ) -> Vec<Result<Fit, SolveError>> {
        let Some(first) = shared.first() else {
            return Vec::new();
        };
        let same = |o: &&SharedOuter| {
            o.starts == first.starts
                && o.lanes == first.lanes
                && o.steady == first.steady
                && o.order() == first.order()
                && o.blocks.len() == first.blocks.len()
                && o.blocks
                    .iter()
                    .zip(&first.blocks)
                    .all(|(x, y)| (x.first, x.count) == (y.first, y.count))
        };
        if !shared.iter().all(same) {
            return shared
                .iter()
                .map(|o| SharedOuter::fit_many(&[o], ri).remove(0))
                .collect();
        }
        let m = first.lanes.len();
        let mut sums: Vec<Sums> = shared.iter().map(|o| Sums::new(o)).collect();
        let models: Vec<&ReferenceModel> = shared.iter().map(|o| &o.model).collect();
        for (k, b) in first.blocks.iter().enumerate() {
            let (start, hi) = (first.starts[k], b.first + b.count);
            let xs: Vec<&[f64]> = first
                .lanes
                .iter()
                .map(|&l| &ri[l][start..start + hi])
                .collect();
            let mut each = |t0: usize, ys: &[&[f64]]| {
                for ((o, sum), y) in shared.iter().zip(sums.iter_mut()).zip(ys.chunks(m)) {
                    o.add_chunk(k, t0, y, sum);
                }
            };
            filtered(&models, first.order(), &xs, first.steady, &mut each);
        }
        shared
            .iter()
            .zip(sums)
            .map(|(o, sum)| o.solved(sum))
            .collect()
    }

    fn order(&self) -> usize {
        self.model.coefficients().0.len() - 1
    }

    /// The sums of block `k`'s equations among samples t0..t0 + ys[a].len() (ys: M_o r_i of
    /// each output there).
    fn add_chunk(&self, k: usize, t0: usize, ys: &[&[f64]], sums: &mut Sums) {
        let b = &self.blocks[k];
        let (lo, hi) = (b.first, b.first + b.count);
        let (a0, a1) = (lo.max(t0), hi.min(t0 + ys[0].len()));
        if a0 >= a1 {
            return;
        }
        let x: Vec<&[f64]> = ys.iter().map(|y| &y[a0 - t0..a1 - t0]).collect();
        for (ch, s) in b.s.iter().enumerate() {
            if !self.live[k][ch] {
                continue; // Σ y ζᵀ of a zero instrument is 0 (a non-finite y shows in yy)
            }
            let mut outs: Vec<&mut [f64]> =
                sums.acc.iter_mut().map(|o| o[ch].as_mut_slice()).collect();
            correlate(&x, &s[a0..a1 + 2 * self.lag], &mut outs);
        }
        for (psi, pyj) in b.psi.iter().zip(sums.py.iter_mut()) {
            let mut outs: Vec<&mut [f64]> = pyj.iter_mut().map(|v| &mut v[..]).collect();
            correlate(&x, &psi[a0..a1], &mut outs);
        }
        for (xa, yya) in x.iter().zip(sums.yy.iter_mut()) {
            correlate(&[xa], xa, &mut [&mut yya[..]]);
        }
    }

    /// Θ, the condition number and the residual RMS from the sums of every block.
    fn solved(&self, sums: Sums) -> Result<Fit, SolveError> {
        let (m, p, lag) = (self.lanes.len(), self.p, self.lag);
        let lags = 2 * lag + 1;
        let ms = sums.acc.first().map_or(0, Vec::len);
        let inv_n = 1.0 / self.n as f64;
        let mut r = DMatrix::<f64>::zeros(ms * lags * m, 1);
        for li in 0..lags {
            for ch in 0..ms {
                for (a, acc_a) in sums.acc.iter().enumerate() {
                    r[((li * ms + ch) * m + a, 0)] = acc_a[ch][2 * lag - li] * inv_n;
                }
            }
        }
        if r.iter()
            .chain(sums.yy.iter().flatten())
            .any(|v| !v.is_finite())
        {
            return Err(SolveError::NotFinite);
        }
        let x = self.qr.solve(&r)?;
        let free: Vec<usize> = (0..m * p).collect();
        let theta = unvec(&x, &free, m, p);
        // Σ (y_a − Σ_j θ_aj ψ_j)² = Σ y_a² − 2 Σ_j θ_aj Σ ψ_j y_a + Σ_jk θ_aj θ_ak Σ ψ_j ψ_k
        let mut ss = 0.0;
        for a in 0..m {
            let mut sa = sums.yy[a][0];
            for j in 0..p {
                sa -= 2.0 * theta[(a, j)] * sums.py[j][a][0];
                for k in 0..p {
                    sa += theta[(a, j)] * theta[(a, k)] * self.pp[j][k];
                }
            }
            ss += sa.max(0.0);
        }
        Ok(Fit {
            theta,
            equations: self.n,
            condition: self.qr.condition,
            residual_rms: (ss / (self.n * m) as f64).sqrt(),
        })
    }
}

/// What one candidate's outer fit sums over the equations.
struct Sums {
    /// acc[a][ch][k] = Σ y_a(t) s_ch(t + k) (ζ lag index 2l − k).
    acc: Vec<Vec<Vec<f64>>>,
    /// yy[a] = Σ y_a².
    yy: Vec<Vec<f64>>,
    /// py[j][a] = Σ ψ_j y_a.
    py: Vec<Vec<Vec<f64>>>,
}

impl Sums {
    fn new(o: &SharedOuter) -> Sums {
        let m = o.lanes.len();
        let ms = o.blocks.first().map_or(0, |b| b.s.len());
        Sums {
            acc: vec![vec![vec![0.0; 2 * o.lag + 1]; ms]; m],
            yy: vec![vec![0.0; 1]; m],
            py: vec![vec![vec![0.0; 1]; m]; o.p],
        }
    }
}

/// Each of `models` (all of order `order`) applied to each of `xs`, the outputs side by side
/// (model j's of x a at j·xs.len() + a), handed to `each` chunk by chunk with the chunk's
/// first sample.
fn filtered(
    models: &[&ReferenceModel],
    order: usize,
    xs: &[&[f64]],
    steady: bool,
    each: &mut dyn FnMut(usize, &[&[f64]]),
) {
    match order {
        1 => chunked::<1>(models, xs, steady, each),
        2 => chunked::<2>(models, xs, steady, each),
        3 => chunked::<3>(models, xs, steady, each),
        4 => chunked::<4>(models, xs, steady, each),
        5 => chunked::<5>(models, xs, steady, each),
        _ => chunked::<MAX_ORDER>(models, xs, steady, each),
    }
}

/// One recursion of [`chunked`]: its coefficients, state and input.
struct Chain<const N: usize> {
    b: [f64; 8],
    a: [f64; 8],
    st: [f64; N],
    x: usize,
}

/// The transposed direct-form II filter of order N of [`ReferenceModel::filter_many`] (the same
/// arithmetic, so the same outputs) of each model on each of `xs`, the recursions interleaved,
/// in chunks of [`CHUNK`] samples.
fn chunked<const N: usize>(
    models: &[&ReferenceModel],
    xs: &[&[f64]],
    steady: bool,
    each: &mut dyn FnMut(usize, &[&[f64]]),
) {
    let mut chains: Vec<Chain<N>> = Vec::new();
    for mo in models {
        let (num, den) = mo.coefficients();
        for (k, x) in xs.iter().enumerate() {
            let mut c = Chain {
                b: [0.0; 8],
                a: [0.0; 8],
                st: [0.0; N],
                x: k,
            };
            c.b[..=N].copy_from_slice(&num[..=N]);
            c.a[..=N].copy_from_slice(&den[..=N]);
            let xb = if steady {
                x.first().copied().unwrap_or(0.0)
            } else {
                0.0
            };
            let yb = mo.output_before(xb);
            // the state of an input constant at xb forever before, as ReferenceModel's
            c.st = std::array::from_fn(|i| (i + 1..=N).map(|j| num[j] * xb - den[j] * yb).sum());
            chains.push(c);
        }
    }
    let step = |c: &mut Chain<N>, x: f64| -> f64 {
        let (b, a, st) = (&c.b, &c.a, &mut c.st);
        let y = b[0] * x + st[0];
        for i in 0..N - 1 {
            st[i] = st[i + 1] + b[i + 1] * x - a[i + 1] * y;
        }
        st[N - 1] = b[N] * x - a[N] * y;
        y
    };
    let len = xs.first().map_or(0, |x| x.len());
    let mut bufs = vec![vec![0.0f64; CHUNK]; chains.len()];
    let mut t0 = 0;
    while t0 < len {
        let l = CHUNK.min(len - t0);
        for r in 0..l {
            for (c, o) in chains.iter_mut().zip(bufs.iter_mut()) {
                o[r] = step(c, xs[c.x][t0 + r]);
            }
        }
        let views: Vec<&[f64]> = bufs.iter().map(|o| &o[..l]).collect();
        each(t0, &views);
        t0 += l;
    }
}

/// `outs[a][k] += Σ_t xs[a][t] · w[t + k]` for k in 0..K (one or two outputs, each K long,
/// the xs all of one length; `w` holds xs[a].len() + K − 1 samples): four partial sums per
/// lag (t mod 4), with AVX2 fused multiply-adds where the processor has them.
fn correlate(xs: &[&[f64]], w: &[f64], outs: &mut [&mut [f64]]) {
    let len = xs.first().map_or(0, |x| x.len());
    let lags = outs.first().map_or(0, |o| o.len());
    assert!(
        (1..=2).contains(&xs.len())
            && xs.len() == outs.len()
            && xs.iter().all(|x| x.len() == len)
            && outs.iter().all(|o| o.len() == lags)
            && w.len() + 1 >= len + lags,
        "correlate: shapes"
    );
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the processor has the features these are compiled for, and the shapes
            // are those asserted above, which every load stays within.
            unsafe {
                match xs {
                    [x0, x1] => correlate_fma::<2>([x0, x1], w, outs),
                    _ => correlate_fma::<1>([xs[0]], w, outs),
                }
            }
            return;
        }
    }
    for (x, o) in xs.iter().zip(outs.iter_mut()) {
        for (k, ok) in o.iter_mut().enumerate() {
            let mut acc = [0.0f64; 4];
            let n4 = len / 4 * 4;
            for t in (0..n4).step_by(4) {
                for l in 0..4 {
                    acc[l] += x[t + l] * w[t + k + l];
                }
            }
            let mut sum = (acc[0] + acc[1]) + (acc[2] + acc[3]);
            for t in n4..len {
                sum += x[t] * w[t + k];
            }
            *ok += sum;
        }
    }
}

/// [`correlate`] with AVX2 and FMA: four lags at a time (then one), each output's four
/// partial sums of each lag in one register, `w` loaded once for the M outputs.
///
/// # Safety
/// The processor has AVX2 and FMA, and the shapes are those [`correlate`] asserts.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn correlate_fma<const M: usize>(xs: [&[f64]; M], w: &[f64], outs: &mut [&mut [f64]]) {
    let lags = outs[0].len();
    let mut k = 0;
    while k < lags {
        if lags - k >= 4 {
            // SAFETY: as this function's
            let sums = unsafe { lag_block::<M, 4>(xs, w, k) };
            add_sums(outs, k, &sums);
            k += 4;
        } else {
            // SAFETY: as this function's
            let sums = unsafe { lag_dot::<M>(xs, w, k) };
            add_sums(outs, k, &sums);
            k += 1;
        }
    }
}

/// `outs[a][k + j] += sums[a][j]`.
fn add_sums<const M: usize, const G: usize>(
    outs: &mut [&mut [f64]],
    k: usize,
    sums: &[[f64; G]; M],
) {
    for (o, s) in outs.iter_mut().zip(sums) {
        for (j, v) in s.iter().enumerate() {
            o[k + j] += v;
        }
    }
}

/// `Σ_t xs[a][t] · w[t + k + j]` for j in 0..G, each output.
///
/// # Safety
/// As [`correlate_fma`], with k + G ≤ the number of lags.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
#[allow(clippy::needless_range_loop)] // the lanes of several arrays by one index
unsafe fn lag_block<const M: usize, const G: usize>(
    xs: [&[f64]; M],
    w: &[f64],
    k: usize,
) -> [[f64; G]; M] {
    use std::arch::x86_64::{
        _mm256_fmadd_pd, _mm256_loadu_pd, _mm256_setzero_pd, _mm256_storeu_pd,
    };
    let len = xs[0].len();
    let n4 = len / 4 * 4;
    let wp = w.as_ptr();
    let mut acc = [[_mm256_setzero_pd(); G]; M];
    let mut t = 0;
    while t < n4 {
        // SAFETY (every load): t + 4 ≤ len and k + j + 1 ≤ lags, so t + k + j + 4 ≤ w.len()
        let xv: [_; M] = std::array::from_fn(|a| unsafe { _mm256_loadu_pd(xs[a].as_ptr().add(t)) });
        for j in 0..G {
            let wv = unsafe { _mm256_loadu_pd(wp.add(t + k + j)) };
            for a in 0..M {
                acc[a][j] = _mm256_fmadd_pd(xv[a], wv, acc[a][j]);
            }
        }
        t += 4;
    }
    let mut out = [[0.0f64; G]; M];
    for a in 0..M {
        for j in 0..G {
            let mut l = [0.0f64; 4];
            // SAFETY: l holds four doubles
            unsafe { _mm256_storeu_pd(l.as_mut_ptr(), acc[a][j]) };
            let mut sum = (l[0] + l[1]) + (l[2] + l[3]);
            for tt in n4..len {
                sum = xs[a][tt].mul_add(w[tt + k + j], sum);
            }
            out[a][j] = sum;
        }
    }
    out
}

/// `Σ_t xs[a][t] · w[t + k]`, each output: sixteen partial sums (t mod 16, four registers, so
/// that the additions do not wait on each other), added pairwise, then the last `len mod 16`.
///
/// # Safety
/// As [`correlate_fma`], with k < the number of lags.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
#[allow(clippy::needless_range_loop)] // the lanes of several arrays by one index
unsafe fn lag_dot<const M: usize>(xs: [&[f64]; M], w: &[f64], k: usize) -> [[f64; 1]; M] {
    use std::arch::x86_64::{
        _mm256_add_pd, _mm256_fmadd_pd, _mm256_loadu_pd, _mm256_setzero_pd, _mm256_storeu_pd,
    };
    let len = xs[0].len();
    let n16 = len / 16 * 16;
    let wp = w.as_ptr();
    let mut acc = [[_mm256_setzero_pd(); 4]; M];
    let mut t = 0;
    while t < n16 {
        for q in 0..4 {
            // SAFETY (every load): t + 4q + 4 ≤ len and k + 1 ≤ lags, so within x and w
            let wv = unsafe { _mm256_loadu_pd(wp.add(t + 4 * q + k)) };
            for a in 0..M {
                let xv = unsafe { _mm256_loadu_pd(xs[a].as_ptr().add(t + 4 * q)) };
                acc[a][q] = _mm256_fmadd_pd(xv, wv, acc[a][q]);
            }
        }
        t += 16;
    }
    let mut out = [[0.0f64; 1]; M];
    for a in 0..M {
        let v = _mm256_add_pd(
            _mm256_add_pd(acc[a][0], acc[a][1]),
            _mm256_add_pd(acc[a][2], acc[a][3]),
        );
        let mut l = [0.0f64; 4];
        // SAFETY: l holds four doubles
        unsafe { _mm256_storeu_pd(l.as_mut_ptr(), v) };
        let mut sum = (l[0] + l[1]) + (l[2] + l[3]);
        for tt in n16..len {
            sum = xs[a][tt].mul_add(w[tt + k], sum);
        }
        out[a][0] = sum;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn correlate_is_the_lagged_sum() {
        let x0: Vec<f64> = (0..37).map(|i| (i as f64 * 0.37).sin()).collect();
        let x1: Vec<f64> = (0..37).map(|i| (i as f64 * 0.11).cos()).collect();
        let w: Vec<f64> = (0..37 + 20).map(|i| (i as f64 * 0.7).sin() + 0.1).collect();
        let (mut o0, mut o1) = (vec![0.0; 21], vec![0.0; 21]);
        correlate(&[&x0, &x1], &w, &mut [&mut o0, &mut o1]);
        let mut one = vec![0.0; 21];
        correlate(&[&x1], &w, &mut [&mut one]);
        for k in 0..21 {
            let e0: f64 = (0..37).map(|t| x0[t] * w[t + k]).sum();
            let e1: f64 = (0..37).map(|t| x1[t] * w[t + k]).sum();
            assert!((o0[k] - e0).abs() <= 1e-13 * e0.abs().max(1.0), "{k}");
            assert!((o1[k] - e1).abs() <= 1e-13 * e1.abs().max(1.0), "{k}");
            assert!((one[k] - e1).abs() <= 1e-13 * e1.abs().max(1.0), "{k}");
        }
    }

    #[test]
    fn the_chunked_filter_is_filter_many() {
        let ts = 0.004;
        let x0: Vec<f64> = (0..1300).map(|i| (i as f64 * 0.05).sin() + 0.3).collect();
        let x1: Vec<f64> = (0..1300).map(|i| (i as f64 * 0.013).cos()).collect();
        for (delay, omegas) in [(0, [10.0, 5.0]), (1, [7.0, 15.0])] {
            let models: Vec<ReferenceModel> = omegas
                .iter()
                .map(|&w| ReferenceModel::second_order(w, 0.8, delay, ts).unwrap())
                .collect();
            let refs: Vec<&ReferenceModel> = models.iter().collect();
            for steady in [true, false] {
                // both models on both signals at once, model-major
                let mut got = vec![Vec::new(); 4];
                let mut each = |_: usize, ys: &[&[f64]]| {
                    for (g, y) in got.iter_mut().zip(ys) {
                        g.extend_from_slice(y);
                    }
                };
                filtered(&refs, 2 + delay, &[&x0, &x1], steady, &mut each);
                let want: Vec<Vec<f64>> = models
                    .iter()
                    .flat_map(|mo| mo.filter_many(&[&x0, &x1], steady))
                    .collect();
                assert_eq!(got, want, "delay {delay}, steady {steady}");
            }
        }
    }
}
