//! The estimator of METHOD §6: the extended instrumental variable
//! `theta = (R^T W^-1 R)^-1 R^T W^-1 r`, `R = (1/N) Σ ζ(t) ⊗ φ(t)^T`, `r = (1/N) Σ ζ(t) ⊗ y(t)`,
//! solved as a column-scaled least-squares problem by QR (never by normal equations), and
//! ordinary least squares (a tall-skinny QR over the stacked regressors) for `--instrument none`.
//!
//! Every loop of the cascade is a linear model `y(t) = Θ ψ(t)`, `Θ` m × p, with
//! `φ(t)^T = ψ(t)^T ⊗ I_m` and `θ = vec Θ`; m = 2 for MIMO, 1 for SISO. With that structure
//! `ζ ⊗ φ^T = (ζ ψ^T) ⊗ I_m`, so only the q × p cross-moments `Σ ζ ψ^T` and the m × q moments
//! `Σ y ζ^T` are accumulated, blockwise for cache locality.

use nalgebra::DMatrix;

/// The weight W of the IV criterion (METHOD §6).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Weight {
    /// W = I.
    Identity,
    /// A second step with W = (1/N) Σ g g^T, g = ζ ⊗ (y − Θ̂₁ ψ).
    Residual,
}

/// Channels of a [`Block`] that its copies share (a copy that changes them gets its own by
/// `Arc::make_mut`).
pub type Shared = std::sync::Arc<Vec<Vec<f64>>>;

/// One window's regression data. All channels are indexed by the window's local sample index.
/// A clone copies the targets and shares the regressors and instruments.
#[derive(Clone, Debug, Default)]
pub struct Block {
    /// Target channels y (m of them).
    pub y: Vec<Vec<f64>>,
    /// Regressor channels ψ (p of them).
    pub psi: Shared,
    /// Filtered instrument channels (ms of them), each with `lag` pre-window samples prepended;
    /// empty for ordinary least squares.
    pub s: Shared,
    /// First local index that gives an equation.
    pub first: usize,
    /// Number of equations.
    pub count: usize,
}

/// Why a fit failed.
#[derive(Clone, Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum SolveError {
    /// No equations at all.
    #[error("no equations: every window is shorter than discard + lag + 1 samples")]
    NoEquations,
    /// Fewer equations than unknowns.
    #[error("{equations} equations for {params} unknowns: the windows are too short")]
    TooFewEquations {
        /// Equations.
        equations: usize,
        /// Unknowns.
        params: usize,
    },
    /// The scaled system is singular.
    #[error("the fit is rank-deficient (numerical rank {rank} of {params}, condition {condition:.3e}): {hint}")]
    RankDeficient {
        /// Numerical rank.
        rank: usize,
        /// Unknowns.
        params: usize,
        /// Condition number of the scaled system.
        condition: f64,
        /// Which parameter is least determined, and what to do.
        hint: String,
    },
    /// The residual weight is singular.
    #[error("the residual weight W is singular ({equations} equations for a {size}x{size} W); use --weight identity or a longer record")]
    WeightSingular {
        /// Equations.
        equations: usize,
        /// W's size.
        size: usize,
    },
    /// Non-finite numbers reached the solver.
    #[error("the regression holds non-finite numbers (NaN or infinity) — a signal overflowed or a reference model is unstable")]
    NotFinite,
}

/// The result of one fit.
#[derive(Clone, Debug)]
pub struct Fit {
    /// Θ, m × p.
    pub theta: DMatrix<f64>,
    /// Number of equations N (time instants).
    pub equations: usize,
    /// Condition number of the column-scaled (and whitened) system.
    pub condition: f64,
    /// RMS of y − Θψ over all equations and outputs.
    pub residual_rms: f64,
}

/// Rows of the instrument vector ζ: q = ms (2l + 1).
pub(super) fn instrument_rows(blocks: &[Block], lag: usize) -> usize {
    blocks.first().map_or(0, |b| b.s.len()) * (2 * lag + 1)
}

/// ζ_i(t) for block-local t: i = lag_index * ms + c, lag_index 0 ↔ s(t + l).
#[inline]
fn zeta_index(t: usize, lag: usize, lag_index: usize) -> usize {
    t + 2 * lag - lag_index
}

const CHUNK: usize = 1024;

/// Accumulates C = Σ ζ ψ^T (q × p) and E = Σ y ζ^T (m × q), blockwise as matrix products
/// (`[C | Eᵀ] += Zᵀ [Ψ | Y]` over chunks of rows) in faer's SIMD GEMM kernel.
fn moments(blocks: &[Block], lag: usize, m: usize, p: usize) -> (DMatrix<f64>, DMatrix<f64>) {
    // split the equations in two halves and run them on up to two threads
    let total: usize = blocks.iter().map(|b| b.count).sum();
    if total < 4 * CHUNK {
        return moments_seq(blocks, lag, m, p);
    }
    let half = total / 2;
    let (mut a, mut b): (Vec<BlockRef>, Vec<BlockRef>) = (Vec::new(), Vec::new());
    let mut seen = 0usize;
    for blk in blocks {
        let lo = seen;
        let hi = seen + blk.count;
        if hi <= half {
            a.push(view(blk, blk.first, blk.count));
        } else if lo >= half {
            b.push(view(blk, blk.first, blk.count));
        } else {
            let k = half - lo;
            a.push(view(blk, blk.first, k));
            b.push(view(blk, blk.first + k, blk.count - k));
        }
        seen = hi;
    }
    // always the same two halves, whatever the thread count, so the sums do not depend on it
    let mut halves = crate::parallel::map(&[a, b], |h| moments_seq(h, lag, m, p)).into_iter();
    match (halves.next(), halves.next()) {
        (Some(ra), Some(rb)) => (ra.0 + rb.0, ra.1 + rb.1),
        _ => moments_seq(blocks, lag, m, p),
    }
}

/// A block restricted to a range of its equations (the data are borrowed, not copied).
fn view<'a>(b: &'a Block, first: usize, count: usize) -> BlockRef<'a> {
    BlockRef { b, first, count }
}

struct BlockRef<'a> {
    b: &'a Block,
    first: usize,
    count: usize,
}

trait Equations {
    fn block(&self) -> &Block;
    fn first(&self) -> usize;
    fn count(&self) -> usize;
}

impl Equations for Block {
    fn block(&self) -> &Block {
        self
    }
    fn first(&self) -> usize {
        self.first
    }
    fn count(&self) -> usize {
        self.count
    }
}

impl Equations for BlockRef<'_> {
    fn block(&self) -> &Block {
        self.b
    }
    fn first(&self) -> usize {
        self.first
    }
    fn count(&self) -> usize {
        self.count
    }
}

fn moments_seq<E: Equations>(
    blocks: &[E],
    lag: usize,
    m: usize,
    p: usize,
) -> (DMatrix<f64>, DMatrix<f64>) {
    use faer::linalg::matmul::matmul;
    use faer::{Accum, Mat, MatRef, Par};
    let ms = blocks.first().map_or(0, |b| b.block().s.len());
    let lags = 2 * lag + 1;
    let q = ms * lags;
    // one accumulator per instrument channel: rows = lag index, columns = [ψ | y]
    let mut acc: Vec<Mat<f64>> = (0..ms).map(|_| Mat::<f64>::zeros(lags, p + m)).collect();
    let mut rhs = Mat::<f64>::zeros(CHUNK, p + m);
    for e in blocks {
        let b = e.block();
        let mut t0 = e.first();
        let end = e.first() + e.count();
        while t0 < end {
            let len = CHUNK.min(end - t0);
            for j in 0..p {
                rhs.col_as_slice_mut(j)[..len].copy_from_slice(&b.psi[j][t0..t0 + len]);
            }
            for a in 0..m {
                rhs.col_as_slice_mut(p + a)[..len].copy_from_slice(&b.y[a][t0..t0 + len]);
            }
            for (ch, acc_ch) in acc.iter_mut().enumerate() {
                let sc = &b.s[ch];
                // ζ rows for this channel: element (t, li) = s[t0 + 2l − li + t]
                let hi = zeta_index(t0, lag, 0) + len;
                assert!(
                    hi <= sc.len() && zeta_index(t0, lag, 2 * lag) <= sc.len(),
                    "instrument too short"
                );
                if sc[zeta_index(t0, lag, 2 * lag)..hi]
                    .iter()
                    .all(|v| *v == 0.0)
                {
                    // every product is ±0, which leaves the sums as they are: skipped (the
                    // other axis's excitation over a window that excites one axis)
                    continue;
                }
                // SAFETY: the view reads s[t0 + 2l − li + t] for li in 0..=2l, t in 0..len, which
                // lies in s[t0 .. t0 + 2l + len], inside `sc` by the assert above; it is only read.
                let zeta = unsafe {
                    MatRef::<f64>::from_raw_parts(
                        sc.as_ptr().add(zeta_index(t0, lag, 0)),
                        len,
                        lags,
                        1,
                        -1,
                    )
                };
                matmul(
                    acc_ch.as_mut(),
                    Accum::Add,
                    zeta.transpose(),
                    rhs.as_ref().subrows(0, len),
                    1.0,
                    Par::Seq,
                );
            }
            t0 += len;
        }
    }
    // ζ row i = li * ms + ch
    let c = DMatrix::from_fn(q, p, |i, j| acc[i % ms][(i / ms, j)]);
    let e = DMatrix::from_fn(m, q, |a, i| acc[i % ms][(i / ms, p + a)]);
    (c, e)
}

/// Residual RMS of Θ over the blocks' equations (two fixed halves, on up to two threads).
fn residual_rms(blocks: &[Block], theta: &DMatrix<f64>) -> f64 {
    if blocks.len() < 2 {
        return residual_rms_seq(blocks, theta);
    }
    let (a, b) = blocks.split_at(blocks.len() / 2);
    let weight = |bl: &[Block]| bl.iter().map(|x| x.count).sum::<usize>() as f64;
    let rms = crate::parallel::map(&[a, b], |h| residual_rms_seq(h, theta));
    let (ra, rb) = (rms[0], rms[1]);
    let (wa, wb) = (weight(a), weight(b));
    if wa + wb == 0.0 {
        return 0.0;
    }
    ((ra * ra * wa + rb * rb * wb) / (wa + wb)).sqrt()
}

fn residual_rms_seq(blocks: &[Block], theta: &DMatrix<f64>) -> f64 {
    let (m, p) = theta.shape();
    let mut ss = 0.0;
    let mut n = 0usize;
    for b in blocks {
        let r = b.first..b.first + b.count;
        let psi: Vec<&[f64]> = b.psi.iter().map(|x| &x[r.clone()]).collect();
        for a in 0..m {
            let th: Vec<f64> = (0..p).map(|j| theta[(a, j)]).collect();
            // one pass: each residual as y − θ₀ψ₀ − θ₁ψ₁ − …, in that order, then squared
            let mut part = 0.0;
            for (t, &y) in b.y[a][r.clone()].iter().enumerate() {
                let mut e = y;
                for (x, th) in psi.iter().zip(&th) {
                    e -= th * x[t];
                }
                part += e * e;
            }
            ss += part;
            n += b.count;
        }
    }
    if n == 0 {
        0.0
    } else {
        (ss / n as f64).sqrt()
    }
}

/// Solves `min ‖A x − rhs‖` by QR after scaling A's columns to unit norm; returns x, the
/// condition number of the scaled A, and its numerical rank.
fn scaled_lstsq(
    a: &DMatrix<f64>,
    rhs: &DMatrix<f64>,
    names: &dyn Fn(usize) -> String,
) -> Result<(DMatrix<f64>, f64), SolveError> {
    if rhs.iter().any(|v| !v.is_finite()) {
        return Err(SolveError::NotFinite);
    }
    let qr = ScaledQr::new(a, names)?;
    Ok((qr.solve(rhs)?, qr.condition))
}

/// The column-scaled QR of a matrix A, checked for rank ([`scaled_lstsq`] in two steps: the
/// checks and the factorisation once, then [`ScaledQr::solve`] for each right-hand side, with
/// the same arithmetic).
pub(super) struct ScaledQr {
    norms: Vec<f64>,
    qr: nalgebra::linalg::QR<f64, nalgebra::Dyn, nalgebra::Dyn>,
    /// Condition number of the scaled A.
    pub(super) condition: f64,
    rank: usize,
}

impl ScaledQr {
    /// The factorisation of `a`, or why it cannot give a unique solution.
    pub(super) fn new(
        a: &DMatrix<f64>,
        names: &dyn Fn(usize) -> String,
    ) -> Result<ScaledQr, SolveError> {
        let (rows, cols) = a.shape();
        if a.iter().any(|v| !v.is_finite()) {
            return Err(SolveError::NotFinite);
        }
        if rows < cols {
            return Err(SolveError::TooFewEquations {
                equations: rows,
                params: cols,
            });
        }
        let norms: Vec<f64> = (0..cols).map(|j| a.column(j).norm()).collect();
        let max_norm = norms.iter().copied().fold(0.0, f64::max);
        if let Some(j) = norms.iter().position(|&n| n <= max_norm * 1e-14) {
            return Err(SolveError::RankDeficient {
                rank: norms.iter().filter(|&&n| n > max_norm * 1e-14).count(),
                params: cols,
                condition: f64::INFINITY,
                hint: format!(
                    "{} has no data behind it (its regressor is zero); excite that axis or tune with --siso",
                    names(j)
                ),
            });
        }
        let mut scaled = a.clone();
        for (j, nj) in norms.iter().enumerate() {
            scaled.column_mut(j).scale_mut(1.0 / nj);
        }
        let svd = scaled.clone().svd(false, true);
        let sv = &svd.singular_values;
        let smax = sv.max();
        let smin = sv.min();
        let condition = if smin > 0.0 {
            smax / smin
        } else {
            f64::INFINITY
        };
        let rank = sv.iter().filter(|&&v| v > smax * 1e-12).count();
        if rank < cols {
            // the least-determined parameter: largest entry of the right singular vector of smin
            let hint = svd
                .v_t
                .as_ref()
                .map(|vt| {
                    let kmin = sv.imin();
                    let row = vt.row(kmin);
                    let j = (0..row.len())
                        .max_by(|&x, &y| row[x].abs().total_cmp(&row[y].abs()))
                        .unwrap_or(0);
                    format!(
                        "{} cannot be told apart from the others; excite both axes independently, lengthen the record, or tune with --siso",
                        names(j)
                    )
                })
                .unwrap_or_default();
            return Err(SolveError::RankDeficient {
                rank,
                params: cols,
                condition,
                hint,
            });
        }
        Ok(ScaledQr {
            norms,
            qr: scaled.qr(),
            condition,
            rank,
        })
    }

    /// x of `min ‖A x − rhs‖`.
    pub(super) fn solve(&self, rhs: &DMatrix<f64>) -> Result<DMatrix<f64>, SolveError> {
        let cols = self.norms.len();
        let mut qtb = rhs.clone();
        self.qr.q_tr_mul(&mut qtb);
        let r = self.qr.r();
        let top = qtb.rows(0, cols).into_owned();
        let z = r
            .solve_upper_triangular(&top)
            .ok_or(SolveError::RankDeficient {
                rank: self.rank,
                params: cols,
                condition: self.condition,
                hint: "the triangular factor is singular".into(),
            })?;
        let mut x = z;
        for (j, nj) in self.norms.iter().enumerate() {
            x.row_mut(j).scale_mut(1.0 / nj);
        }
        Ok(x)
    }
}

/// The extended-IV estimate of Θ (m × p) from the blocks (METHOD §6), with the entries marked in
/// `fixed` held at exactly 0: the IV problem `min ‖W^-1/2 (R_F θ_F − r)‖` with the columns of R
/// that belong to the fixed entries removed (column scaling and QR on what is left; with
/// `Weight::Residual` both steps are masked). `fixed` is indexed like θ = vec Θ, entry (a, j) of
/// Θ at `j * m + a`; it is empty (nothing fixed: the full problem) or m·p long. `names` is called
/// with the full θ index. With every entry fixed, Θ = 0 and the condition number is 1.
///
/// Preconditions: every block has m target and p regressor channels, ms instrument channels with
/// `lag` prepended samples, and `first ≥ 0`, `first + count + lag ≤ n`.
///
/// # Errors
/// [`SolveError`] when there are too few equations, the scaled system is rank-deficient, or W
/// is singular.
#[track_caller]
pub fn solve_iv(
    blocks: &[Block],
    m: usize,
    p: usize,
    lag: usize,
    weight: Weight,
    names: &dyn Fn(usize) -> String,
    fixed: &[bool],
) -> Result<Fit, SolveError> {
    let moments = IvMoments::new(blocks, m, p, lag, weight)?;
    let (theta, condition) = moments.theta(names, fixed)?;
    Ok(moments.fit(theta, condition))
}

/// Θ of [`solve_iv`] alone, bit for bit, without the residual RMS (the forward differences of
/// the intervals need only Θ).
///
/// # Errors
/// As [`solve_iv`].
#[track_caller]
pub fn solve_iv_theta(
    blocks: &[Block],
    (m, p): (usize, usize),
    (lag, weight): (usize, Weight),
    names: &dyn Fn(usize) -> String,
    fixed: &[bool],
) -> Result<DMatrix<f64>, SolveError> {
    let moments = IvMoments::new(blocks, m, p, lag, weight)?;
    moments.theta(names, fixed).map(|(theta, _)| theta)
}

/// The moments R and r of the IV problem of some blocks (METHOD §6), kept for several fits that
/// hold different entries of Θ at 0 (the active set of a constrained fit): each
/// [`IvMoments::theta`] is the estimate [`solve_iv`] gives for that mask, bit for bit, without
/// accumulating the moments again; [`IvMoments::fit`] adds the residual of the one kept.
pub struct IvMoments<'a> {
    blocks: &'a [Block],
    m: usize,
    p: usize,
    lag: usize,
    weight: Weight,
    n: usize,
    big_r: DMatrix<f64>,
    r: DMatrix<f64>,
}

impl<'a> IvMoments<'a> {
    /// The moments of `blocks` for Θ m × p (preconditions as [`solve_iv`]).
    ///
    /// # Errors
    /// [`SolveError::NoEquations`] when the blocks give none.
    #[track_caller]
    pub fn new(
        blocks: &'a [Block],
        m: usize,
        p: usize,
        lag: usize,
        weight: Weight,
    ) -> Result<IvMoments<'a>, SolveError> {
        let n = equations(blocks)?;
        for b in blocks {
            assert!(b.y.len() == m && b.psi.len() == p, "block shape");
        }
        let (big_r, r) = iv_moments(blocks, m, p, lag, n);
        Ok(IvMoments {
            blocks,
            m,
            p,
            lag,
            weight,
            n,
            big_r,
            r,
        })
    }

    /// Θ with the entries marked in `fixed` held at exactly 0 (as [`solve_iv`]), and the
    /// condition number of its (whitened) system.
    ///
    /// # Errors
    /// As [`solve_iv`].
    #[track_caller]
    pub fn theta(
        &self,
        names: &dyn Fn(usize) -> String,
        fixed: &[bool],
    ) -> Result<(DMatrix<f64>, f64), SolveError> {
        let (m, p, n) = (self.m, self.p, self.n);
        assert!(
            fixed.is_empty() || fixed.len() == m * p,
            "mask of {} entries for {m}x{p} gains",
            fixed.len()
        );
        let free = free_entries(m * p, fixed);
        let q = instrument_rows(self.blocks, self.lag);
        let big_r = keep_columns(self.big_r.clone(), &free);
        let r = &self.r;
        let theta_names = |k: usize| names(free[k]);
        let (x1, cond1) = masked_lstsq(&big_r, r, &theta_names)?;
        let theta1 = unvec(&x1, &free, m, p);
        Ok(match self.weight {
            Weight::Identity => (theta1, cond1),
            Weight::Residual => {
                let w = residual_weight(self.blocks, &theta1, self.lag, q) * (1.0 / n as f64);
                let (rw, bw) = whiten(&w, &big_r, r, n)?;
                let (x2, cond2) = masked_lstsq(&rw, &bw, &theta_names)?;
                (unvec(&x2, &free, m, p), cond2)
            }
        })
    }

    /// The fit of `theta` (from [`IvMoments::theta`]) with its residual RMS.
    pub fn fit(&self, theta: DMatrix<f64>, condition: f64) -> Fit {
        Fit::of(self.blocks, theta, self.n, condition)
    }
}

/// The number of equations the blocks give; none at all is an error.
pub(super) fn equations(blocks: &[Block]) -> Result<usize, SolveError> {
    match blocks.iter().map(|b| b.count).sum() {
        0 => Err(SolveError::NoEquations),
        n => Ok(n),
    }
}

/// The indices of θ = vec Θ (of `len` entries) that `fixed` does not hold at 0.
fn free_entries(len: usize, fixed: &[bool]) -> Vec<usize> {
    (0..len)
        .filter(|&k| !fixed.get(k).unwrap_or(&false))
        .collect()
}

impl Fit {
    /// The fit of Θ from `equations` equations of the blocks, with its residual RMS.
    fn of(blocks: &[Block], theta: DMatrix<f64>, equations: usize, condition: f64) -> Fit {
        let residual_rms = residual_rms(blocks, &theta);
        Fit {
            theta,
            equations,
            condition,
            residual_rms,
        }
    }
}

/// R = (C ⊗ I_m)/N (qm × pm) and r = vec(E)/N (qm × 1) of METHOD §6: rows (i, a) → i·m + a,
/// columns (j, b) → j·m + b.
pub(super) fn iv_moments(
    blocks: &[Block],
    m: usize,
    p: usize,
    lag: usize,
    n: usize,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let q = instrument_rows(blocks, lag);
    let (c, e) = moments(blocks, lag, m, p);
    let inv_n = 1.0 / n as f64;
    let mut big_r = DMatrix::<f64>::zeros(q * m, p * m);
    let mut r = DMatrix::<f64>::zeros(q * m, 1);
    for i in 0..q {
        for a in 0..m {
            for j in 0..p {
                big_r[(i * m + a, j * m + a)] = c[(i, j)] * inv_n;
            }
            r[(i * m + a, 0)] = e[(a, i)] * inv_n;
        }
    }
    (big_r, r)
}

/// The columns `free` of `a` (`a` itself when nothing is removed).
fn keep_columns(a: DMatrix<f64>, free: &[usize]) -> DMatrix<f64> {
    if free.len() == a.ncols() {
        a
    } else {
        a.select_columns(free)
    }
}

/// [`scaled_lstsq`], or the empty solution when every column was removed.
fn masked_lstsq(
    a: &DMatrix<f64>,
    rhs: &DMatrix<f64>,
    names: &dyn Fn(usize) -> String,
) -> Result<(DMatrix<f64>, f64), SolveError> {
    if a.ncols() == 0 {
        return Ok((DMatrix::zeros(0, rhs.ncols()), 1.0));
    }
    scaled_lstsq(a, rhs, names)
}

/// `L^-1 R` and `L^-1 r` with `W = L Lᵀ` (the second IV step).
fn whiten(
    w: &DMatrix<f64>,
    big_r: &DMatrix<f64>,
    r: &DMatrix<f64>,
    n: usize,
) -> Result<(DMatrix<f64>, DMatrix<f64>), SolveError> {
    let size = w.nrows();
    let singular = SolveError::WeightSingular { equations: n, size };
    let chol = w.clone().cholesky().ok_or(singular.clone())?;
    let l = chol.l();
    let rw = l.solve_lower_triangular(big_r).ok_or(singular.clone())?;
    let bw = l.solve_lower_triangular(r).ok_or(singular)?;
    Ok((rw, bw))
}

/// The influence of every equation on the estimate: rows h(t) (N × |F|, F the free entries of
/// θ = vec Θ in order; returned as its |F| columns, each N long) with `θ̂_F − θ_F ≈ (1/N) Σ h(t)`, so that the covariance of θ̂ follows
/// from the long-run covariance of h ([`super::intervals`]). For the IV estimate
/// `h(t) = A g(t)`, `g = ζ ⊗ (y − Θ̂ψ)`, `A = (R_Fᵀ W⁻¹ R_F)⁻¹ R_Fᵀ W⁻¹` (with
/// `Weight::Residual`, W is rebuilt from the final Θ̂, asymptotically the same); for ordinary
/// least squares (`ols`) ζ = ψ and `A = (R_FF)⁻¹` on the free rows. Rows follow the blocks'
/// equations in order.
///
/// # Errors
/// [`SolveError`] when the system is singular (it was not when `theta` was fitted).
#[track_caller]
pub fn influence(
    blocks: &[Block],
    theta: &DMatrix<f64>,
    lag: usize,
    weight: Weight,
    fixed: &[bool],
    ols: bool,
) -> Result<Vec<Vec<f64>>, SolveError> {
    let (m, p) = theta.shape();
    let n = equations(blocks)?;
    let free = free_entries(m * p, fixed);
    let a = if ols {
        ols_sensitivity(blocks, m, p, n, &free)?
    } else {
        iv_sensitivity(blocks, theta, lag, weight, n, &free)?
    };
    Ok(scores(blocks, theta, lag, ols, &a))
}

/// The columns of [`influence`] (each `n` long) as one N × |F| matrix.
pub fn rows_matrix(n: usize, cols: Vec<Vec<f64>>) -> DMatrix<f64> {
    let k = cols.len();
    DMatrix::from_iterator(n, k, cols.into_iter().flatten())
}

/// `A = (R_Fᵀ W⁻¹ R_F)⁻¹ R_Fᵀ W⁻¹` by the column-scaled QR of `L⁻¹ R_F` (W = L Lᵀ):
/// `A = D U⁻¹ Qᵀ L⁻¹`.
fn iv_sensitivity(
    blocks: &[Block],
    theta: &DMatrix<f64>,
    lag: usize,
    weight: Weight,
    n: usize,
    free: &[usize],
) -> Result<DMatrix<f64>, SolveError> {
    let (m, p) = theta.shape();
    let q = instrument_rows(blocks, lag);
    let (big_r, _) = iv_moments(blocks, m, p, lag, n);
    let mut rf = keep_columns(big_r, free);
    let size = q * m;
    let singular = SolveError::WeightSingular { equations: n, size };
    let chol = match weight {
        Weight::Identity => None,
        Weight::Residual => {
            let w = residual_weight(blocks, theta, lag, q) * (1.0 / n as f64);
            let chol = w.cholesky().ok_or(singular.clone())?;
            rf = chol
                .l()
                .solve_lower_triangular(&rf)
                .ok_or(singular.clone())?;
            Some(chol)
        }
    };
    let mut x = scaled_pseudo_inverse(rf, free.len())?;
    if let Some(chol) = chol {
        // A = X L⁻¹ ⇔ Lᵀ Aᵀ = Xᵀ
        let at = chol
            .l()
            .transpose()
            .solve_upper_triangular(&x.transpose())
            .ok_or(singular)?;
        x = at.transpose();
    }
    Ok(x)
}

/// The pseudo-inverse `D U⁻¹ Qᵀ` of a full-column-rank matrix from the QR of its
/// column-scaled copy.
fn scaled_pseudo_inverse(mut a: DMatrix<f64>, cols: usize) -> Result<DMatrix<f64>, SolveError> {
    let norms: Vec<f64> = (0..cols).map(|j| a.column(j).norm()).collect();
    for (j, nj) in norms.iter().enumerate() {
        if *nj > 0.0 {
            a.column_mut(j).scale_mut(1.0 / nj);
        }
    }
    let qr = a.qr();
    let singular = || SolveError::RankDeficient {
        rank: 0,
        params: cols,
        condition: f64::INFINITY,
        hint: "the triangular factor is singular".into(),
    };
    let mut x = qr
        .r()
        .solve_upper_triangular(&qr.q().transpose())
        .ok_or_else(singular)?;
    for (j, nj) in norms.iter().enumerate() {
        if *nj == 0.0 {
            return Err(singular());
        }
        x.row_mut(j).scale_mut(1.0 / nj);
    }
    Ok(x)
}

/// `A = (R_FF)⁻¹ S_F` for least squares, `R = (Σ ψψᵀ ⊗ I_m)/N`, S_F the free rows.
fn ols_sensitivity(
    blocks: &[Block],
    m: usize,
    p: usize,
    n: usize,
    free: &[usize],
) -> Result<DMatrix<f64>, SolveError> {
    let mut c = DMatrix::<f64>::zeros(p, p);
    for b in blocks {
        for t in b.first..b.first + b.count {
            for i in 0..p {
                for j in 0..p {
                    c[(i, j)] += b.psi[i][t] * b.psi[j][t];
                }
            }
        }
    }
    let k = free.len();
    let inv_n = 1.0 / n as f64;
    // R_FF: entries (a, i) × (b, j) with a = b
    let rff = DMatrix::from_fn(k, k, |x, y| {
        let (fx, fy) = (free[x], free[y]);
        if fx % m == fy % m {
            c[(fx / m, fy / m)] * inv_n
        } else {
            0.0
        }
    });
    let inv = scaled_pseudo_inverse(rff, k)?;
    let mut a = DMatrix::<f64>::zeros(k, p * m);
    for (x, &fx) in free.iter().enumerate() {
        a.set_column(fx, &inv.column(x));
    }
    Ok(a)
}

/// Rows h(t) = A (ζ(t) ⊗ ε(t)) = Σ_a ε_a(t) A_a ζ(t) over all equations, A_a the columns of A
/// of output a; ζ = ψ for least squares; as the columns of h. Chunk by chunk: ζ's columns
/// copied as contiguous runs, `Z A_aᵀ` as one product per output into a buffer kept across
/// chunks, and each column of h extended (the first output that reaches it) or updated (the
/// others) as one contiguous run: every entry is `0.0 + ε_a p` then `+ ε_b p` in output order,
/// the sums of a zeroed matrix added to, without the zeroing. The rows of A_a that are exactly
/// 0 (with W = I and for least squares, A is block-diagonal by output: the unknowns of output b
/// see only ε_b) are left out of the product and of the update, which would only add zeros.
fn scores(
    blocks: &[Block],
    theta: &DMatrix<f64>,
    lag: usize,
    ols: bool,
    a: &DMatrix<f64>,
) -> Vec<Vec<f64>> {
    let m = theta.nrows();
    let k = a.nrows();
    let q = a.ncols() / m;
    // per output: the rows of A_a with a nonzero entry, and those rows of A_a, transposed (q × k_a)
    let a_out: Vec<(Vec<usize>, DMatrix<f64>)> = (0..m).map(|o| output_rows(a, m, o)).collect();
    let (products, place) = side_by_side(&a_out);
    let n: usize = blocks.iter().map(|b| b.count).sum();
    let mut h: Vec<Vec<f64>> = (0..k).map(|_| Vec::with_capacity(n)).collect();
    let mut row = 0;
    let mut z = DMatrix::<f64>::zeros(CHUNK, q);
    let mut parts: Vec<DMatrix<f64>> = products
        .iter()
        .map(|at| DMatrix::zeros(CHUNK, at.ncols()))
        .collect();
    let mut eps = vec![0.0; CHUNK * m];
    for b in blocks {
        let ms = b.s.len();
        let mut t0 = b.first;
        let end = b.first + b.count;
        while t0 < end {
            let len = CHUNK.min(end - t0);
            for i in 0..q {
                let src = if ols {
                    &b.psi[i][t0..t0 + len]
                } else {
                    let off = zeta_index(t0, lag, i / ms);
                    &b.s[i % ms][off..off + len]
                };
                z.column_mut(i).as_mut_slice()[..len].copy_from_slice(src);
            }
            chunk_residuals(b, theta, t0, len, &mut eps);
            for (part, at) in parts.iter_mut().zip(&products) {
                part.rows_mut(0, len).gemm(1.0, &z.rows(0, len), at, 0.0);
            }
            for (o, ((rows, _), &(pi, off))) in a_out.iter().zip(&place).enumerate() {
                let e = &eps[o * CHUNK..o * CHUNK + len];
                for (y, &x) in rows.iter().enumerate() {
                    let c = (off + y) * CHUNK;
                    add_scaled(&mut h[x], row, &parts[pi].as_slice()[c..c + len], e);
                }
            }
            // the columns no output reaches stay 0
            for hx in h.iter_mut().filter(|hx| hx.len() == row) {
                hx.resize(row + len, 0.0);
            }
            row += len;
            t0 += len;
        }
    }
    h
}

/// The rows of A_o (output o's columns of A, m outputs) with a nonzero entry, and those rows
/// transposed (q × width), zero columns added up to 6 where A has more than 5 rows.
fn output_rows(a: &DMatrix<f64>, m: usize, o: usize) -> (Vec<usize>, DMatrix<f64>) {
    let (k, q) = (a.nrows(), a.ncols() / m);
    let rows: Vec<usize> = (0..k)
        .filter(|&x| (0..q).any(|i| a[(x, i * m + o)] != 0.0))
        .collect();
    // nalgebra multiplies by its GEMM kernel only when every dimension exceeds 5 (else
    // column by column); zero columns keep the kernel of the full product, so the bits
    let width = if k > 5 { rows.len().max(6) } else { rows.len() };
    let at = DMatrix::from_fn(q, width, |i, y| {
        rows.get(y).map_or(0.0, |&x| a[(x, i * m + o)])
    });
    (rows, at)
}

/// The products of [`scores`] for the outputs' `A_aᵀ` (q × width each) and where output a's
/// columns are in them (product, first column): all side by side in one product (ζ copied and
/// packed once a chunk) where nalgebra gives the whole the kernel it gives each (every width
/// above 5: its GEMM kernel, whose result for a column does not depend on the others; or the
/// whole at most 5 wide: column by column), else one product per output.
fn side_by_side(a_out: &[(Vec<usize>, DMatrix<f64>)]) -> (Vec<DMatrix<f64>>, Vec<(usize, usize)>) {
    let widths: Vec<usize> = a_out.iter().map(|(_, at)| at.ncols()).collect();
    let total: usize = widths.iter().sum();
    if a_out.len() > 1 && (widths.iter().all(|&w| w > 5) || total <= 5) {
        let q = a_out[0].1.nrows();
        let mut whole = DMatrix::zeros(q, total);
        let mut offsets = Vec::new();
        let mut at = 0;
        for ((_, part), w) in a_out.iter().zip(&widths) {
            whole.columns_mut(at, *w).copy_from(part);
            offsets.push((0, at));
            at += w;
        }
        return (vec![whole], offsets);
    }
    let each = a_out.iter().map(|(_, at)| at.clone()).collect();
    (each, (0..a_out.len()).map(|o| (o, 0)).collect())
}

/// Rows `row..row + p.len()` of the column `h` (N long once filled) plus `e p` elementwise:
/// appended as `0.0 + e p` where the column ends at `row` (the entry a zeroed column would
/// hold after the addition), added to where it already reaches past `row`.
fn add_scaled(h: &mut Vec<f64>, row: usize, p: &[f64], e: &[f64]) {
    if h.len() == row {
        h.extend(p.iter().zip(e).map(|(pv, ev)| 0.0 + ev * pv));
    } else {
        for ((hv, pv), ev) in h[row..row + p.len()].iter_mut().zip(p).zip(e) {
            *hv += ev * pv;
        }
    }
}

/// ε_o(t) = y_o(t) − Σ_j Θ_oj ψ_j(t) for t in t0..t0 + len, output o at `eps[o * CHUNK..]`.
fn chunk_residuals(b: &Block, theta: &DMatrix<f64>, t0: usize, len: usize, eps: &mut [f64]) {
    let (m, p) = theta.shape();
    for o in 0..m {
        let out = &mut eps[o * CHUNK..o * CHUNK + len];
        for (r, e) in out.iter_mut().enumerate() {
            let t = t0 + r;
            let pred: f64 = (0..p).map(|j| theta[(o, j)] * b.psi[j][t]).sum();
            *e = b.y[o][t] - pred;
        }
    }
}

/// W·N = Σ g g^T with g = ζ ⊗ ε, accumulated in batches by matrix products.
fn residual_weight(blocks: &[Block], theta: &DMatrix<f64>, lag: usize, q: usize) -> DMatrix<f64> {
    let (m, p) = theta.shape();
    let ms = blocks.first().map_or(0, |b| b.s.len());
    let size = q * m;
    let mut w = DMatrix::<f64>::zeros(size, size);
    const BATCH: usize = 512;
    let mut g = DMatrix::<f64>::zeros(BATCH, size);
    let mut rows = 0;
    let flush = |g: &mut DMatrix<f64>, rows: &mut usize, w: &mut DMatrix<f64>| {
        if *rows > 0 {
            let gv = g.rows(0, *rows);
            w.gemm_tr(1.0, &gv, &gv, 1.0);
            *rows = 0;
        }
    };
    for b in blocks {
        for t in b.first..b.first + b.count {
            let mut eps = [0.0f64; 8];
            for (a, e) in eps.iter_mut().enumerate().take(m) {
                let mut pred = 0.0;
                for j in 0..p {
                    pred += theta[(a, j)] * b.psi[j][t];
                }
                *e = b.y[a][t] - pred;
            }
            for li in 0..(2 * lag + 1) {
                let off = zeta_index(t, lag, li);
                for ch in 0..ms {
                    let zi = b.s[ch][off];
                    let i = li * ms + ch;
                    for a in 0..m {
                        g[(rows, i * m + a)] = zi * eps[a];
                    }
                }
            }
            rows += 1;
            if rows == BATCH {
                flush(&mut g, &mut rows, &mut w);
            }
        }
    }
    flush(&mut g, &mut rows, &mut w);
    w
}

/// The free entries `x` of θ = vec Θ (columns stacked; entry k of `x` is θ index `free[k]`)
/// back to Θ (m × p), the others 0.
pub(super) fn unvec(x: &DMatrix<f64>, free: &[usize], m: usize, p: usize) -> DMatrix<f64> {
    let mut theta = DMatrix::zeros(m, p);
    for (k, &idx) in free.iter().enumerate() {
        theta[(idx % m, idx / m)] = x[(k, 0)];
    }
    theta
}

/// Ordinary least squares of Θ (m × p) over the stacked equations, by a tall-skinny QR
/// (`--instrument none`), with the entries marked in `fixed` (indexed as in [`solve_iv`]; empty:
/// nothing fixed) held at exactly 0: each output's least-squares problem without the fixed
/// entries' regressors (the outputs decouple), from the same QR.
///
/// # Errors
/// [`SolveError`] when there are too few equations or the scaled regressor is rank-deficient.
pub fn solve_ols(
    blocks: &[Block],
    m: usize,
    p: usize,
    names: &dyn Fn(usize) -> String,
    fixed: &[bool],
) -> Result<Fit, SolveError> {
    let (theta, n, condition) = ols_estimate(blocks, (m, p), names, fixed)?;
    Ok(Fit::of(blocks, theta, n, condition))
}

/// Θ of [`solve_ols`] alone, bit for bit, without the residual RMS.
///
/// # Errors
/// As [`solve_ols`].
pub fn solve_ols_theta(
    blocks: &[Block],
    (m, p): (usize, usize),
    names: &dyn Fn(usize) -> String,
    fixed: &[bool],
) -> Result<DMatrix<f64>, SolveError> {
    ols_estimate(blocks, (m, p), names, fixed).map(|(theta, _, _)| theta)
}

/// Θ, the equations and the condition number of [`solve_ols`].
fn ols_estimate(
    blocks: &[Block],
    (m, p): (usize, usize),
    names: &dyn Fn(usize) -> String,
    fixed: &[bool],
) -> Result<(DMatrix<f64>, usize, f64), SolveError> {
    assert!(fixed.is_empty() || fixed.len() == m * p, "mask length");
    let n = equations(blocks)?;
    if n < p {
        return Err(SolveError::TooFewEquations {
            equations: n * m,
            params: p * m,
        });
    }
    // TSQR: keep R (p × p) and Q^T Y (p × m) while stacking blocks of rows.
    const ROWS: usize = 1024;
    let mut r_acc = DMatrix::<f64>::zeros(0, p);
    let mut c_acc = DMatrix::<f64>::zeros(0, m);
    let mut rows: Vec<(usize, usize)> = Vec::with_capacity(ROWS); // (block, t)
    let step =
        |rows: &mut Vec<(usize, usize)>, r_acc: &mut DMatrix<f64>, c_acc: &mut DMatrix<f64>| {
            let k = r_acc.nrows();
            let tot = k + rows.len();
            let mut a = DMatrix::<f64>::zeros(tot, p);
            let mut y = DMatrix::<f64>::zeros(tot, m);
            a.rows_mut(0, k).copy_from(r_acc);
            y.rows_mut(0, k).copy_from(c_acc);
            for (row, &(bi, t)) in rows.iter().enumerate() {
                let b = &blocks[bi];
                for j in 0..p {
                    a[(k + row, j)] = b.psi[j][t];
                }
                for aa in 0..m {
                    y[(k + row, aa)] = b.y[aa][t];
                }
            }
            let keep = tot.min(p);
            let qr = a.qr();
            qr.q_tr_mul(&mut y);
            let r = qr.r();
            *r_acc = r.rows(0, keep).into_owned();
            *c_acc = y.rows(0, keep).into_owned();
            rows.clear();
        };
    for (bi, b) in blocks.iter().enumerate() {
        for t in b.first..b.first + b.count {
            rows.push((bi, t));
            if rows.len() == ROWS {
                step(&mut rows, &mut r_acc, &mut c_acc);
            }
        }
    }
    if !rows.is_empty() {
        step(&mut rows, &mut r_acc, &mut c_acc);
    }
    // r_acc is p × p upper triangular with Q^T y in c_acc: solve it column-scaled
    let (theta, condition) = if fixed.iter().any(|&f| f) {
        ols_rows_masked(&r_acc, &c_acc, names, fixed)?
    } else {
        let names_k = |k: usize| names(k * m);
        let (z, condition) = scaled_lstsq(&r_acc, &c_acc, &names_k)?;
        (z.transpose(), condition)
    };
    Ok((theta, n, condition))
}

/// Per output a, `min ‖R_acc[:, F_a] θ_a − (Qᵀy)_a‖` over the free regressors F_a; the largest
/// condition number of the outputs' problems.
fn ols_rows_masked(
    r_acc: &DMatrix<f64>,
    c_acc: &DMatrix<f64>,
    names: &dyn Fn(usize) -> String,
    fixed: &[bool],
) -> Result<(DMatrix<f64>, f64), SolveError> {
    let (p, m) = (r_acc.ncols(), c_acc.ncols());
    let mut theta = DMatrix::zeros(m, p);
    let mut condition = 1.0f64;
    for a in 0..m {
        let free: Vec<usize> = (0..p).filter(|&j| !fixed[j * m + a]).collect();
        let sub = keep_columns(r_acc.clone(), &free);
        let rhs = c_acc.columns(a, 1).into_owned();
        let (z, c) = masked_lstsq(&sub, &rhs, &|k| names(free[k] * m + a))?;
        for (k, &j) in free.iter().enumerate() {
            theta[(a, j)] = z[(k, 0)];
        }
        condition = condition.max(c);
    }
    Ok((theta, condition))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic pseudo-random sequence in [-1, 1).
    fn noise(seed: u64, n: usize) -> Vec<f64> {
        let mut x = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (0..n)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
            })
            .collect()
    }

    fn names(k: usize) -> String {
        format!("theta[{k}]")
    }

    /// Three regressors driven by two instruments (lagged), plus independent parts; and the
    /// instruments.
    fn instrumented_regressors(n: usize, lag: usize) -> (Vec<Vec<f64>>, [Vec<f64>; 2]) {
        let s0 = noise(1, n + 3 * lag);
        let s1 = noise(2, n + 3 * lag);
        let psi: Vec<Vec<f64>> = (0..3)
            .map(|j| {
                let w = noise(10 + j as u64, n);
                (0..n)
                    .map(|t| {
                        s0[t + lag - j] * (j as f64 + 1.0) + 0.5 * s1[t + lag + j] + 0.3 * w[t]
                    })
                    .collect()
            })
            .collect();
        (psi, [s0, s1])
    }

    #[test]
    fn iv_recovers_an_exact_linear_model_and_normal_equations_hold() {
        let n = 3000;
        let lag = 3;
        let (psi, [s0, s1]) = instrumented_regressors(n, lag);
        let theta = DMatrix::from_row_slice(2, 3, &[0.5, -1.0, 2.0, 0.1, 0.7, -0.3]);
        let y: Vec<Vec<f64>> = (0..2)
            .map(|a| {
                (0..n)
                    .map(|t| (0..3).map(|j| theta[(a, j)] * psi[j][t]).sum())
                    .collect()
            })
            .collect();
        let b = Block {
            y,
            psi: psi.into(),
            s: vec![s0, s1].into(),
            first: 0,
            count: n - lag,
        };
        let fit = solve_iv(
            std::slice::from_ref(&b),
            2,
            3,
            lag,
            Weight::Identity,
            &names,
            &[],
        )
        .unwrap();
        assert!((&fit.theta - &theta).norm() < 1e-10, "{}", fit.theta);
        assert!(fit.residual_rms < 1e-12);
        // with noise on y (uncorrelated with the instruments) both weights stay close to Θ
        let mut noisy = b.clone();
        for (a, ya) in noisy.y.iter_mut().enumerate() {
            let w = noise(50 + a as u64, n);
            for (v, e) in ya.iter_mut().zip(w) {
                *v += 0.05 * e;
            }
        }
        for weight in [Weight::Identity, Weight::Residual] {
            let f = solve_iv(&[noisy.clone()], 2, 3, lag, weight, &names, &[]).unwrap();
            assert!((&f.theta - &theta).norm() < 0.05, "{weight:?}: {}", f.theta);
            assert!((f.residual_rms - 0.05 / 3f64.sqrt()).abs() < 0.005);
        }
        let ols = solve_ols(&[b], 2, 3, &names, &[]).unwrap();
        assert!((&ols.theta - &theta).norm() < 1e-10);
    }

    /// A 2-output, 3-regressor IV problem with noise on y (the one of the recovery test).
    fn noisy_problem(n: usize, lag: usize) -> Block {
        noisy_problem_seeded(n, lag, 50, 0.0, 0.1)
    }

    /// As [`noisy_problem`] with the noise seed, an AR(1) colouring of the noise and the true
    /// Θ(1, 0).
    fn noisy_problem_seeded(n: usize, lag: usize, seed: u64, colour: f64, cross: f64) -> Block {
        let (psi, [s0, s1]) = instrumented_regressors(n, lag);
        let theta = DMatrix::from_row_slice(2, 3, &[0.5, -1.0, 2.0, cross, 0.7, -0.3]);
        let y: Vec<Vec<f64>> = (0..2)
            .map(|a| {
                let w = noise(seed + a as u64, n);
                let mut c = 0.0;
                (0..n)
                    .map(|t| {
                        c = colour * c + w[t];
                        (0..3).map(|j| theta[(a, j)] * psi[j][t]).sum::<f64>() + 0.05 * c
                    })
                    .collect()
            })
            .collect();
        Block {
            y,
            psi: psi.into(),
            s: vec![s0, s1].into(),
            first: 0,
            count: n - lag,
        }
    }

    fn bits(m: &DMatrix<f64>) -> Vec<u64> {
        m.iter().map(|v| v.to_bits()).collect()
    }

    /// The influence rows as before: a zeroed N × k matrix, each chunk's `ε_a (Z A_aᵀ)` added
    /// to its columns.
    fn scores_zeroed(
        blocks: &[Block],
        (theta, a): (&DMatrix<f64>, &DMatrix<f64>),
        (lag, ols): (usize, bool),
    ) -> DMatrix<f64> {
        let m = theta.nrows();
        let (k, q) = (a.nrows(), a.ncols() / m);
        let n: usize = blocks.iter().map(|b| b.count).sum();
        let mut h = DMatrix::<f64>::zeros(n, k);
        let mut row = 0;
        let mut eps = vec![0.0; CHUNK * m];
        for b in blocks {
            let ms = b.s.len();
            let mut t0 = b.first;
            while t0 < b.first + b.count {
                let len = CHUNK.min(b.first + b.count - t0);
                let z = DMatrix::from_fn(len, q, |r, i| {
                    if ols {
                        b.psi[i][t0 + r]
                    } else {
                        b.s[i % ms][zeta_index(t0, lag, i / ms) + r]
                    }
                });
                chunk_residuals(b, theta, t0, len, &mut eps);
                for o in 0..m {
                    let (rows, at) = output_rows(a, m, o);
                    let part = &z * &at;
                    for (y, &x) in rows.iter().enumerate() {
                        for r in 0..len {
                            h[(row + r, x)] += eps[o * CHUNK + r] * part[(r, y)];
                        }
                    }
                }
                row += len;
                t0 += len;
            }
        }
        h
    }

    #[test]
    fn the_influence_columns_are_the_zeroed_matrix_added_to_bit_for_bit() {
        for lag in [2, 10] {
            influence_columns_against_zeroed(lag);
        }
    }

    fn influence_columns_against_zeroed(lag: usize) {
        // windows shorter and longer than a chunk, one ending on a chunk's edge, one whose
        // last chunk has fewer than 6 rows
        let blocks: Vec<Block> = [300, CHUNK + lag, 2 * CHUNK + 517, CHUNK + lag + 3]
            .iter()
            .enumerate()
            .map(|(j, &n)| noisy_problem_seeded(n, lag, 70 + j as u64, 0.5, 0.2))
            .collect();
        let n: usize = blocks.iter().map(|b| b.count).sum();
        // W = I (A block-diagonal by output) and the residual weight (dense), all free and
        // masked to 5, 4 and 2 free entries, IV and least squares
        let f4 = vec![false, true, false, false, true, false];
        let f5 = vec![false, true, false, false, false, false];
        let f2 = vec![true, true, false, true, true, false];
        for (weight, ols, fixed) in [
            (Weight::Identity, false, vec![]),
            (Weight::Residual, false, vec![]),
            (Weight::Identity, false, f4.clone()),
            (Weight::Residual, false, f4),
            (Weight::Residual, false, f5.clone()),
            (Weight::Identity, false, f5),
            (Weight::Identity, false, f2),
            (Weight::Identity, true, vec![]),
            (
                Weight::Identity,
                true,
                vec![false, false, true, false, false, false],
            ),
        ] {
            let fit = if ols {
                solve_ols(&blocks, 2, 3, &names, &fixed).unwrap()
            } else {
                solve_iv(&blocks, 2, 3, lag, weight, &names, &fixed).unwrap()
            };
            let free = free_entries(6, &fixed);
            let a = if ols {
                ols_sensitivity(&blocks, 2, 3, n, &free).unwrap()
            } else {
                iv_sensitivity(&blocks, &fit.theta, lag, weight, n, &free).unwrap()
            };
            let want = scores_zeroed(&blocks, (&fit.theta, &a), (lag, ols));
            let got = influence(&blocks, &fit.theta, lag, weight, &fixed, ols).unwrap();
            assert_eq!(got.len(), want.ncols());
            for (x, col) in got.iter().enumerate() {
                let same = col.len() == n
                    && col
                        .iter()
                        .zip(want.column(x).iter())
                        .all(|(g, w)| g.to_bits() == w.to_bits());
                assert!(same, "{weight:?} ols {ols} column {x}");
            }
            let whole = rows_matrix(n, got);
            assert_eq!(bits(&whole), bits(&want));
        }
    }

    #[test]
    fn an_empty_or_all_free_mask_is_the_unmasked_solve_bit_for_bit() {
        let b = noisy_problem(2000, 3);
        for weight in [Weight::Identity, Weight::Residual] {
            let full = solve_iv(std::slice::from_ref(&b), 2, 3, 3, weight, &names, &[]).unwrap();
            let free = solve_iv(
                std::slice::from_ref(&b),
                2,
                3,
                3,
                weight,
                &names,
                &[false; 6],
            );
            let free = free.unwrap();
            assert_eq!(bits(&full.theta), bits(&free.theta), "{weight:?}");
            assert_eq!(full.condition.to_bits(), free.condition.to_bits());
            assert_eq!(full.residual_rms.to_bits(), free.residual_rms.to_bits());
        }
    }

    #[test]
    fn fixing_a_whole_column_equals_the_fit_without_that_regressor() {
        let b = noisy_problem(2000, 3);
        let mut reduced = b.clone();
        std::sync::Arc::make_mut(&mut reduced.psi).remove(1);
        // Θ column 1 is θ entries 2 and 3 (vec stacks columns)
        let mask = [false, false, true, true, false, false];
        for weight in [Weight::Identity, Weight::Residual] {
            let masked =
                solve_iv(std::slice::from_ref(&b), 2, 3, 3, weight, &names, &mask).unwrap();
            let small = solve_iv(&[reduced.clone()], 2, 2, 3, weight, &names, &[]).unwrap();
            assert_eq!(
                masked
                    .theta
                    .column(1)
                    .iter()
                    .map(|v| v.to_bits())
                    .sum::<u64>(),
                0
            );
            for (a, j, k) in [(0, 0, 0), (1, 0, 0), (0, 2, 1), (1, 2, 1)] {
                let (x, y) = (masked.theta[(a, j)], small.theta[(a, k)]);
                assert!(
                    (x - y).abs() < 1e-12 * y.abs().max(1.0),
                    "{weight:?} {a},{j}: {x} {y}"
                );
            }
            assert!((masked.residual_rms - small.residual_rms).abs() < 1e-12);
        }
    }

    #[test]
    fn a_single_fixed_entry_satisfies_the_reduced_normal_equations() {
        let n = 2000;
        let lag = 3;
        let b = noisy_problem(n, lag);
        // fix Θ(1, 0) (θ index 1) and Θ(0, 2) (θ index 4): cross-term-like single entries
        let mut mask = [false; 6];
        mask[1] = true;
        mask[4] = true;
        let fit = solve_iv(
            std::slice::from_ref(&b),
            2,
            3,
            lag,
            Weight::Identity,
            &names,
            &mask,
        );
        let fit = fit.unwrap();
        assert_eq!(fit.theta[(1, 0)].to_bits(), 0);
        assert_eq!(fit.theta[(0, 2)].to_bits(), 0);
        let (big_r, r) = iv_moments(&[b], 2, 3, lag, n - lag);
        let theta: Vec<f64> = (0..6).map(|k| fit.theta[(k % 2, k / 2)]).collect();
        let resid = &r - &big_r * DMatrix::from_column_slice(6, 1, &theta);
        // R_Fᵀ (r − R θ) = 0 for the free columns only; a fixed column's is not 0
        for (k, &fixed) in mask.iter().enumerate() {
            let g = (big_r.column(k).transpose() * &resid)[(0, 0)];
            let scale = big_r.column(k).norm() * r.norm();
            if fixed {
                assert!(g.abs() > 1e-6 * scale, "fixed column {k}: {g}");
            } else {
                assert!(g.abs() < 1e-12 * scale, "free column {k}: {g}");
            }
        }
        let all = solve_iv(
            &[noisy_problem(n, lag)],
            2,
            3,
            lag,
            Weight::Residual,
            &names,
            &[true; 6],
        );
        assert_eq!(bits(&all.unwrap().theta), vec![0; 6]);
    }

    #[test]
    fn the_newey_west_interval_matches_the_spread_over_noise_draws() {
        use super::super::intervals::covariance;
        let (n, lag, reps) = (4000, 3, 60);
        // a masked (the fixed entry truly 0), residual-weighted and a plain fit, coloured noise
        let mask = [false, true, false, false, false, false];
        for (weight, fixed, ols) in [
            (Weight::Identity, &[][..], false),
            (Weight::Residual, &mask[..], false),
            (Weight::Identity, &mask[..], true),
        ] {
            let mut est = Vec::new();
            let mut var = DMatrix::<f64>::zeros(6, 1);
            for rep in 0..reps {
                let b = noisy_problem_seeded(n, lag, 1000 + 7 * rep, 0.7, 0.0);
                let blocks = [b];
                let fit = solve_iv(&blocks, 2, 3, lag, weight, &names, fixed).unwrap();
                let fit = if ols {
                    solve_ols(&blocks, 2, 3, &names, fixed).unwrap()
                } else {
                    fit
                };
                let fixed_here = fixed;
                let cols = influence(&blocks, &fit.theta, lag, weight, fixed_here, ols).unwrap();
                let h = rows_matrix(blocks[0].count, cols);
                // the influence rows sum to 0 for W = I (the normal equations)
                if weight == Weight::Identity {
                    let sum: f64 = h.row_sum().iter().map(|v| v.abs()).sum();
                    assert!(sum < 1e-9 * h.norm(), "{sum}");
                }
                let cov = covariance(&h, &[blocks[0].count]);
                let free: Vec<usize> = (0..6)
                    .filter(|&k| !fixed_here.get(k).unwrap_or(&false))
                    .collect();
                for (x, &k) in free.iter().enumerate() {
                    var[k] += cov.matrix[(x, x)] / reps as f64;
                }
                est.push(fit.theta.clone());
            }
            let mean = est.iter().fold(DMatrix::zeros(2, 3), |a, t| a + t) / reps as f64;
            for k in 0..6 {
                let (a, j) = (k % 2, k / 2);
                if var[k] == 0.0 {
                    continue;
                }
                let spread = (est
                    .iter()
                    .map(|t| (t[(a, j)] - mean[(a, j)]).powi(2))
                    .sum::<f64>()
                    / (reps - 1) as f64)
                    .sqrt();
                let ratio = var[k].sqrt() / spread;
                // the two-step weight is estimated from the same 4000 samples: looser
                let ok = if weight == Weight::Residual {
                    0.6..2.0
                } else {
                    0.8..1.35
                };
                assert!(ok.contains(&ratio), "{weight:?} ols {ols} θ[{k}]: {ratio}");
            }
        }
    }

    #[test]
    fn masked_least_squares_equals_the_fit_without_those_regressors() {
        let b = noisy_problem(2000, 3);
        let full = solve_ols(std::slice::from_ref(&b), 2, 3, &names, &[]).unwrap();
        let free = solve_ols(std::slice::from_ref(&b), 2, 3, &names, &[false; 6]).unwrap();
        assert_eq!(bits(&full.theta), bits(&free.theta));
        let mut reduced = b.clone();
        std::sync::Arc::make_mut(&mut reduced.psi).remove(0);
        let masked = solve_ols(
            &[b],
            2,
            3,
            &names,
            &[true, true, false, false, false, false],
        );
        let masked = masked.unwrap();
        let small = solve_ols(&[reduced], 2, 2, &names, &[]).unwrap();
        assert_eq!(
            masked
                .theta
                .column(0)
                .iter()
                .map(|v| v.to_bits())
                .sum::<u64>(),
            0
        );
        let diff = (masked.theta.columns(1, 2) - &small.theta).norm();
        assert!(diff < 1e-12, "{diff}");
    }

    #[test]
    fn ols_satisfies_the_normal_equations() {
        let n = 5000;
        let psi: Vec<Vec<f64>> = (0..4).map(|j| noise(j + 20, n)).collect();
        let y = vec![noise(99, n)];
        let b = Block {
            y: y.clone(),
            psi: psi.clone().into(),
            s: vec![].into(),
            first: 0,
            count: n,
        };
        let fit = solve_ols(&[b], 1, 4, &names, &[]).unwrap();
        // Ψ^T (y − Ψ θ) = 0
        for j in 0..4 {
            let g: f64 = (0..n)
                .map(|t| {
                    let pred: f64 = (0..4).map(|k| fit.theta[(0, k)] * psi[k][t]).sum();
                    psi[j][t] * (y[0][t] - pred)
                })
                .sum();
            assert!(g.abs() < 1e-9, "normal equation {j}: {g}");
        }
    }

    #[test]
    fn a_zero_regressor_is_named_in_the_error() {
        let n = 200;
        let b = Block {
            y: vec![noise(1, n)],
            psi: vec![noise(2, n), vec![0.0; n]].into(),
            s: vec![noise(3, n + 2)].into(),
            first: 0,
            count: n - 2,
        };
        let e = solve_iv(&[b], 1, 2, 2, Weight::Identity, &names, &[]).unwrap_err();
        match e {
            SolveError::RankDeficient { hint, .. } => assert!(hint.contains("theta[1]"), "{hint}"),
            other => panic!("{other:?}"),
        }
    }
}
