//! The outer fits of the choice of reference models (METHOD §13) from what every inner candidate
//! shares. For one outer model M_o the regressor (I − M_o) y_o and the instrument (M_o ū, or
//! M_o r_o) of each window do not depend on the inner fit, so the moments Σ ζ ψᵀ, the
//! column-scaled QR of R = (Σ ζ ψᵀ ⊗ I)/N and its least-squares inverse G (θ = G r for every
//! right-hand side r) are computed once ([`SharedOuter::new`]). Since r = (Σ ζ ⊗ y)/N is linear
//! in y = M_o r_i, θ = (1/N) Σ_t Σ_a y_a(t) w_(θ,a)(t) with the combined instruments
//! w_(θ,a) = Σ_i G_(θ,(i,a)) ζ_i, built once per window (two signals in MIMO, one per SISO
//! axis, in place of the 42 or 21 lagged instrument rows). Each candidate's virtual rate
//! set-point r_i then needs only y (filtered chunk by chunk, [`super::chunked`]) and its sums of
//! products with the combined instruments, with ψ and with itself (the residual from the
//! moments), in one pass over each window, without building its blocks ([`SharedOuter::fit`]).
//! R, its QR, the condition number and y are those of [`super::solver::solve_iv`] on the
//! candidate's blocks bit for bit; θ is G r summed in another order (the estimate agrees to
//! rounding, ≤ 1e-12 relative: `tests/choose_outer.rs`). For the identity weight with an
//! instrument that does not depend on r_i (excitation, set-point).

use nalgebra::DMatrix;

use super::chunked::{dots, filtered, CHUNK, MAX_ORDER};
use super::reference::ReferenceModel;
use super::solver::{equations, iv_moments, unvec, Block, Fit, ScaledQr, SolveError};

/// The parts of the outer fits of one outer model that every inner candidate shares, for one
/// regression (MIMO: both axes on every window; SISO: one axis on its own windows).
pub(super) struct SharedOuter {
    /// The equations and columns of each window.
    blocks: Vec<Columns>,
    /// The first record sample of each block's window.
    starts: Vec<usize>,
    /// The index into r_i of each output.
    lanes: Vec<usize>,
    model: ReferenceModel,
    steady: bool,
    n: usize,
    p: usize,
    /// Σ ψ_j ψ_k over every equation.
    pp: Vec<Vec<f64>>,
    /// The combined instruments: `sig[q][a]` is the column of w_(q,a) (θ entry q = vec index,
    /// output a), None where it is zero.
    sig: Vec<Vec<Option<usize>>>,
    /// Distinct combined instruments (the first columns of each block; then the p ψ).
    combined: usize,
    condition: f64,
}

/// One window's equations (block-local samples first..first + count) and, over them, the
/// combined instruments then the regressors ψ.
struct Columns {
    first: usize,
    count: usize,
    cols: Vec<Vec<f64>>,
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
        blocks: Vec<Block>,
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
        let rows = big_r.nrows();
        // θ = G r for every r: the least-squares solution of each unit right-hand side
        let g = qr.solve(&DMatrix::identity(rows, rows))?;
        let (weights, sig) = combinations(&g, m, p);
        let mut pp = vec![vec![0.0f64; p]; p];
        let blocks = blocks
            .iter()
            .map(|b| {
                let r = b.first..b.first + b.count;
                for (j, pj) in b.psi.iter().enumerate() {
                    for (k, pk) in b.psi.iter().enumerate() {
                        let (mut o, mut none) = ([vec![0.0]], [0.0]);
                        dots(&[&pj[r.clone()]], &[&pk[r.clone()]], &mut o, &mut none);
                        pp[j][k] += o[0][0];
                    }
                }
                let mut cols: Vec<Vec<f64>> = weights.iter().map(|w| combined(b, w, lag)).collect();
                cols.extend(b.psi.iter().map(|x| x[r.clone()].to_vec()));
                Columns {
                    first: b.first,
                    count: b.count,
                    cols,
                }
            })
            .collect();
        Ok(SharedOuter {
            blocks,
            starts,
            lanes,
            model: model.clone(),
            steady,
            n,
            p,
            pp,
            sig,
            combined: weights.len(),
            condition: qr.condition,
        })
    }

    /// The outer fit on the virtual rate set-point `ri`, its residual from the moments
    /// (Σ y², Σ ψ y and Σ ψ ψᵀ) in the same pass.
    ///
    /// # Errors
    /// [`SolveError::NotFinite`] for a non-finite r_i.
    pub(super) fn fit(&self, ri: &[Vec<f64>; 2]) -> Result<Fit, SolveError> {
        let mut fits = SharedOuter::fit_many(&[self], ri);
        fits.pop().unwrap_or(Err(SolveError::NoEquations))
    }

    /// [`SharedOuter::fit`] of each of `shared` on `ri`, in one pass over each window when they
    /// share their windows and model order (the outer models of one grid: their recursions are
    /// then interleaved, which hides the latency of each; each model's sums are those of its own
    /// pass).
    pub(super) fn fit_many(
        shared: &[&SharedOuter],
        ri: &[Vec<f64>; 2],
    ) -> Vec<Result<Fit, SolveError>> {
        SharedOuter::fit_many_on(shared, &[ri])
            .pop()
            .unwrap_or_default()
    }

    /// [`SharedOuter::fit_many`] on each of the virtual rate set-points `ris` (`[set-point][model]`):
    /// as many set-points in one pass as fill the four lanes of a group of recursions (two in
    /// MIMO, four in SISO), so that each chunk of the shared columns, read from memory once, serves
    /// all of them from the cache. Each set-point's sums are added chunk by chunk as in its own
    /// pass, so the fits are those of one set-point at a time, bit for bit.
    pub(super) fn fit_many_on(
        shared: &[&SharedOuter],
        ris: &[&[Vec<f64>; 2]],
    ) -> Vec<Vec<Result<Fit, SolveError>>> {
        let Some(first) = shared.first() else {
            return ris.iter().map(|_| Vec::new()).collect();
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
            let mut out: Vec<Vec<Result<Fit, SolveError>>> =
                ris.iter().map(|_| Vec::new()).collect();
            for o in shared {
                for (fits, mut f) in out.iter_mut().zip(SharedOuter::fit_many_on(&[o], ris)) {
                    fits.push(f.pop().unwrap_or(Err(SolveError::NoEquations)));
                }
            }
            return out;
        }
        let m = first.lanes.len();
        let per = if m > 0 && 4 % m == 0 { 4 / m } else { 1 };
        ris.chunks(per)
            .flat_map(|group| SharedOuter::pass(shared, group))
            .collect()
    }

    /// The fits of every model of `shared` (which share windows, lanes and order) on each of
    /// `ris`, in one pass over each window.
    fn pass(shared: &[&SharedOuter], ris: &[&[Vec<f64>; 2]]) -> Vec<Vec<Result<Fit, SolveError>>> {
        let first = shared[0];
        let m = first.lanes.len();
        let mut sums: Vec<Vec<Sums>> = ris
            .iter()
            .map(|_| shared.iter().map(|o| Sums::new(o)).collect())
            .collect();
        let models: Vec<&ReferenceModel> = shared.iter().map(|o| &o.model).collect();
        for (k, b) in first.blocks.iter().enumerate() {
            let (start, hi) = (first.starts[k], b.first + b.count);
            let xs: Vec<&[f64]> = ris
                .iter()
                .flat_map(|ri| first.lanes.iter().map(move |&l| &ri[l][start..start + hi]))
                .collect();
            let mut each = |t0: usize, ys: &[&[f64]]| {
                for (j, (o, y)) in shared.iter().zip(ys.chunks(xs.len())).enumerate() {
                    for (own, sum) in y.chunks(m).zip(sums.iter_mut()) {
                        o.add_chunk(k, t0, own, &mut sum[j]);
                    }
                }
            };
            filtered(&models, first.order(), &xs, first.steady, &mut each);
        }
        sums.into_iter()
            .map(|s| shared.iter().zip(s).map(|(o, sum)| o.solved(sum)).collect())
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
        let cols: Vec<&[f64]> = b.cols.iter().map(|c| &c[a0 - lo..a1 - lo]).collect();
        dots(&x, &cols, &mut sums.acc, &mut sums.yy);
    }

    /// Θ, the condition number and the residual RMS from the sums of every block.
    fn solved(&self, sums: Sums) -> Result<Fit, SolveError> {
        let (m, p) = (self.lanes.len(), self.p);
        if sums
            .acc
            .iter()
            .flatten()
            .chain(&sums.yy)
            .any(|v| !v.is_finite())
        {
            return Err(SolveError::NotFinite);
        }
        let inv_n = 1.0 / self.n as f64;
        let x = DMatrix::from_fn(m * p, 1, |q, _| {
            let s: f64 = (0..m)
                .filter_map(|a| self.sig[q][a].map(|c| sums.acc[a][c]))
                .sum();
            s * inv_n
        });
        let free: Vec<usize> = (0..m * p).collect();
        let theta = unvec(&x, &free, m, p);
        // Σ (y_a − Σ_j θ_aj ψ_j)² = Σ y_a² − 2 Σ_j θ_aj Σ ψ_j y_a + Σ_jk θ_aj θ_ak Σ ψ_j ψ_k
        let mut ss = 0.0;
        for a in 0..m {
            let mut sa = sums.yy[a];
            for j in 0..p {
                sa -= 2.0 * theta[(a, j)] * sums.acc[a][self.combined + j];
                for k in 0..p {
                    sa += theta[(a, j)] * theta[(a, k)] * self.pp[j][k];
                }
            }
            ss += sa.max(0.0);
        }
        Ok(Fit {
            theta,
            equations: self.n,
            condition: self.condition,
            residual_rms: (ss / (self.n * m) as f64).sqrt(),
        })
    }
}

/// The distinct weight vectors over ζ (row i of R per output: i·m + a) of G's rows, and for
/// each θ entry q and output a which of them it is (None: all zero; in MIMO the Kronecker
/// structure of R makes G's entries across outputs exactly zero, and the two outputs' weights
/// the same numbers).
#[allow(clippy::type_complexity)]
fn combinations(g: &DMatrix<f64>, m: usize, p: usize) -> (Vec<Vec<f64>>, Vec<Vec<Option<usize>>>) {
    let q_rows = g.ncols() / m;
    let mut weights: Vec<Vec<f64>> = Vec::new();
    let mut sig = vec![vec![None; m]; m * p];
    for (q, sq) in sig.iter_mut().enumerate() {
        for (a, s) in sq.iter_mut().enumerate() {
            let w: Vec<f64> = (0..q_rows).map(|i| g[(q, i * m + a)]).collect();
            if w.iter().all(|v| *v == 0.0) {
                continue;
            }
            *s = Some(weights.iter().position(|x| *x == w).unwrap_or_else(|| {
                weights.push(w);
                weights.len() - 1
            }));
        }
    }
    (weights, sig)
}

/// w(t) = Σ_i weights_i ζ_i(t) over block `b`'s equations (ζ row i = lag index · channels +
/// channel, lag index 0 ↔ s(t + l)), in chunks; a channel that is zero throughout adds nothing.
fn combined(b: &Block, weights: &[f64], lag: usize) -> Vec<f64> {
    let ms = b.s.len();
    let live: Vec<bool> =
        b.s.iter()
            .map(|s| {
                s[b.first..b.first + b.count + 2 * lag]
                    .iter()
                    .any(|v| *v != 0.0)
            })
            .collect();
    let mut w = vec![0.0; b.count];
    let mut t0 = 0;
    while t0 < b.count {
        let l = CHUNK.min(b.count - t0);
        let out = &mut w[t0..t0 + l];
        for (i, &c) in weights.iter().enumerate() {
            let (li, ch) = (i / ms, i % ms);
            if !live[ch] || c == 0.0 {
                continue;
            }
            let from = b.first + t0 + 2 * lag - li;
            for (o, v) in out.iter_mut().zip(&b.s[ch][from..from + l]) {
                *o += c * v;
            }
        }
        t0 += l;
    }
    w
}

/// What one candidate's outer fit sums over the equations.
struct Sums {
    /// acc[a][c] = Σ y_a · column c (the combined instruments, then ψ).
    acc: Vec<Vec<f64>>,
    /// yy[a] = Σ y_a².
    yy: Vec<f64>,
}

impl Sums {
    fn new(o: &SharedOuter) -> Sums {
        let m = o.lanes.len();
        Sums {
            acc: vec![vec![0.0; o.combined + o.p]; m],
            yy: vec![0.0; m],
        }
    }
}
