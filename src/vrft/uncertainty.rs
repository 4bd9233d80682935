//! The 95 % intervals of a tuned cascade and the choice of its MIMO cross terms (METHOD §14):
//! the influence rows of the inner and outer fits, the outer loop's sensitivity to the inner
//! gains it was built on (forward differences of the whole outer fit), their joint Newey-West
//! covariance, and `--cross-terms significant`, which fixes at 0 every cross term whose interval
//! holds 0 and refits the loop without it.
//!
//! Outer-loop propagation (delta method): `θ̂_O − θ_O ≈ (1/N) Σ [h_O(t) + J h_I(t)]` with
//! `J = ∂θ̂_O/∂θ_I`, so the stacked rows `[h_I, h_O + J h_I]` give the joint covariance of every
//! gain in one Newey-West sum (the inner and outer equations of a window share their time
//! instants).

use std::sync::Arc;

use nalgebra::{DMatrix, Matrix2};

use super::cascade::{
    inner_mimo_name, inverse_unstable, outer_mimo_name, par_map, virtual_rate_setpoint,
    virtual_rate_setpoint_into, virtual_rate_setpoints_into, CrossTerms, Initial, InnerFit,
    Instrument, Mode, OuterFit, Prepared, TuneError, TuneResult,
};
use super::controller::Mat2;
use super::intervals::{covariance_of, CrossTermChoice, GainIntervals, IntervalFit, Z95};
use super::reference::ReferenceModel;
use super::solver::{influence, solve_iv_theta, solve_ols_theta, Block, SolveError};
use crate::signals::{Axis, Channel};
use crate::window::Window;

/// θ indices of the cross terms of the MIMO inner θ = [vec K_P; vec K_I; vec K_D].
pub const INNER_CROSS: [usize; 6] = [1, 2, 5, 6, 9, 10];
/// θ indices of the cross terms of the MIMO outer θ = vec K_P^O.
pub const OUTER_CROSS: [usize; 2] = [1, 2];

/// One regression: MIMO (both axes at once) or one SISO axis, with the gain indices
/// (g = [vec K_P^I; vec K_I^I; vec K_D^I; vec K_P^O]) of its θ entries.
struct Group {
    axes: Vec<Axis>,
    windows: Vec<Window>,
    inner_index: Vec<usize>,
    outer_index: Vec<usize>,
    label: &'static str,
}

/// A group's joint covariance over its free gains.
#[derive(Clone)]
struct GroupCovariance {
    /// Covariance over `index` (gain indices).
    cov: DMatrix<f64>,
    index: Vec<usize>,
    /// The outer covariance with the inner gains taken as exact, over `outer_index`.
    outer_given_inner: Option<(DMatrix<f64>, Vec<usize>)>,
    bandwidth: usize,
    equations: usize,
}

/// Why a perturbed inner loop gives no outer fit.
fn perturbed(why: String) -> SolveError {
    SolveError::RankDeficient {
        rank: 0,
        params: 16,
        condition: f64::INFINITY,
        hint: format!("a perturbed inner loop: {why}"),
    }
}

/// The 16 gains as a vector.
pub fn gain_vector(p: &Mat2, i: &Mat2, d: &Mat2, outer: Option<&Mat2>) -> [f64; 16] {
    let mut g = [0.0; 16];
    for (c, m) in [Some(p), Some(i), Some(d), outer].into_iter().enumerate() {
        if let Some(m) = m {
            for b in 0..2 {
                for a in 0..2 {
                    g[4 * c + 2 * b + a] = m[(a, b)];
                }
            }
        }
    }
    g
}

/// Matrix `c` (0 K_P^I, 1 K_I^I, 2 K_D^I, 3 K_P^O) of a gain vector.
fn matrix(g: &[f64], c: usize) -> Mat2 {
    Matrix2::new(g[4 * c], g[4 * c + 2], g[4 * c + 1], g[4 * c + 3])
}

/// θ (m × k/m) of the gain indices `index`, θ vec index j ↔ entry (j % m, j / m).
fn theta_of(g: &[f64; 16], index: &[usize], m: usize) -> DMatrix<f64> {
    let mut th = DMatrix::zeros(m, index.len() / m);
    for (j, &gi) in index.iter().enumerate() {
        th[(j % m, j / m)] = g[gi];
    }
    th
}

/// The entries of θ (m × p) at the unmasked positions, in θ order.
fn free_entries(theta: &DMatrix<f64>, fixed: &[bool]) -> Vec<f64> {
    let m = theta.nrows();
    (0..theta.len())
        .filter(|&k| !fixed.get(k).unwrap_or(&false))
        .map(|k| theta[(k % m, k / m)])
        .collect()
}

/// What a [`Prepared`] keeps of the work one tuning asks for more than once, each with the
/// description of everything it was computed from besides the record and options the
/// `Prepared` holds: the inner blocks of the last reference models (the fit, the cross-term
/// test and the intervals filter the same windows by the same M_i), the last inner influence
/// rows (the inner cross-term test and the outer intervals of the pair it keeps), and the last
/// group covariance (the outer cross-term test, then the intervals of the pair it keeps).
#[derive(Default)]
pub(super) struct Memo {
    covariance: Kept<String, GroupCovariance>,
    inner_blocks: Kept<(ReferenceModel, Vec<Axis>), Arc<Vec<Block>>>,
    influence: Kept<String, Arc<Vec<Vec<f64>>>>,
}

/// The last [`KEPT`] values computed, each with its key, behind a lock (a `Prepared` is shared
/// by the threads of the choice, and the cross-term test runs beside the outer loop); a value
/// is cloned out (an `Arc` or a small matrix). Each key has its own cell: a thread that asks
/// for a value another thread is computing waits for it instead of computing it again.
struct Kept<K, V>(std::sync::Mutex<Vec<(K, Cell<V>)>>);

/// One kept value, or the place it is being computed in.
type Cell<V> = Arc<std::sync::Mutex<Option<V>>>;

/// Values a [`Kept`] holds: SISO asks for roll's and pitch's in turn.
const KEPT: usize = 2;

impl<K, V> Default for Kept<K, V> {
    fn default() -> Self {
        Kept(std::sync::Mutex::new(Vec::new()))
    }
}

impl<K: PartialEq, V: Clone> Kept<K, V> {
    /// The kept value of `key`, or `make()` (then kept in place of the oldest).
    fn get_or(&self, key: K, make: impl FnOnce() -> V) -> V {
        match self.get_or_try(key, || Ok::<V, std::convert::Infallible>(make())) {
            Ok(v) => v,
            Err(never) => match never {},
        }
    }

    /// [`Kept::get_or`] for a computation that may fail (a failure is not kept).
    fn get_or_try<E>(&self, key: K, make: impl FnOnce() -> Result<V, E>) -> Result<V, E> {
        let Some(cell) = self.cell(key) else {
            return make();
        };
        let mut slot = cell
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some(v) = slot.as_ref() {
            return Ok(v.clone());
        }
        let v = make()?;
        *slot = Some(v.clone());
        Ok(v)
    }

    /// The cell of `key`, made (in place of the oldest) when there is none; None when the lock
    /// is poisoned.
    fn cell(&self, key: K) -> Option<Cell<V>> {
        let mut kept = self.0.lock().ok()?;
        if let Some((_, c)) = kept.iter().find(|(k, _)| *k == key) {
            return Some(c.clone());
        }
        if kept.len() >= KEPT {
            kept.remove(0);
        }
        let c = Cell::default();
        kept.push((key, c.clone()));
        Some(c)
    }
}

impl Prepared<'_> {
    /// The inner blocks of the windows serving `axes` (all the usable ones for both axes) for
    /// the reference model `mi`, built once and kept.
    pub(super) fn inner_blocks(&self, mi: &ReferenceModel, axes: &[Axis]) -> Arc<Vec<Block>> {
        let ctx = &self.ctx;
        self.memo
            .inner_blocks
            .get_or((mi.clone(), axes.to_vec()), || {
                let own: Vec<Window> = match axes {
                    [ax] => self
                        .usable
                        .iter()
                        .filter(|w| w.serves(*ax))
                        .cloned()
                        .collect(),
                    _ => self.usable.clone(),
                };
                Arc::new(par_map(&own, |w| ctx.inner_block(w, axes, mi)))
            })
    }
}

fn segments(blocks: &[Block]) -> Vec<usize> {
    blocks.iter().map(|b| b.count).collect()
}

/// The columns of influence rows as slices.
fn slices(cols: &[Vec<f64>]) -> Vec<&[f64]> {
    cols.iter().map(Vec::as_slice).collect()
}

/// Rows of one pass of [`add_product`].
const PRODUCT_ROWS: usize = 1024;

/// `h_o += h_i Jᵀ` (the columns of N × k_o, N × k_i and J k_o × k_i), each entry as nalgebra's
/// `&h_o + &h_i * j.transpose()` forms it: with a Jᵀ of at most 5 columns its product is
/// column by column, `p = h_i,0 J_c0`, then `p = h_i,k J_ck + p` for k = 1.., and the sum
/// `h_o + p`; here in passes of [`PRODUCT_ROWS`] rows through one small buffer instead of two
/// new N × k_o matrices (every entry's operations and their order are the same).
///
/// Preconditions: every column of `h_i` is as long as those of `h_o`, J is k_o × k_i, k_o ≤ 5.
fn add_product(h_o: &mut [Vec<f64>], h_i: &[Vec<f64>], j: &DMatrix<f64>) {
    assert!(
        j.nrows() <= 5 && j.shape() == (h_o.len(), h_i.len()),
        "J's shape"
    );
    let n = h_o.first().map_or(0, Vec::len);
    let mut p = vec![0.0; PRODUCT_ROWS];
    // a pass's rows of h_i stay in cache for every column of h_o
    for r0 in (0..n).step_by(PRODUCT_ROWS) {
        let r = r0..(r0 + PRODUCT_ROWS).min(n);
        for (c, out) in h_o.iter_mut().enumerate() {
            let p = &mut p[..r.len()];
            match h_i.split_first() {
                // an empty product is 0
                None => p.fill(0.0),
                Some((first, rest)) => {
                    let jc = j[(c, 0)];
                    for (pv, hv) in p.iter_mut().zip(&first[r.clone()]) {
                        *pv = hv * jc;
                    }
                    for (k, col) in rest.iter().enumerate() {
                        let jc = j[(c, k + 1)];
                        for (pv, hv) in p.iter_mut().zip(&col[r.clone()]) {
                            *pv += hv * jc;
                        }
                    }
                }
            }
            for (ov, pv) in out[r.clone()].iter_mut().zip(p.iter()) {
                *ov += *pv;
            }
        }
    }
}

impl Prepared<'_> {
    fn groups(&self) -> Vec<Group> {
        match self.ctx.opts.mode {
            Mode::Mimo => vec![Group {
                axes: Axis::BOTH.to_vec(),
                windows: self.usable.clone(),
                inner_index: (0..12).collect(),
                outer_index: (12..16).collect(),
                label: "both",
            }],
            Mode::Siso => Axis::BOTH
                .iter()
                .map(|&ax| {
                    let a = 3 * ax.index();
                    Group {
                        axes: vec![ax],
                        windows: self
                            .usable
                            .iter()
                            .filter(|w| w.serves(ax))
                            .cloned()
                            .collect(),
                        inner_index: vec![a, 4 + a, 8 + a],
                        outer_index: vec![12 + a],
                        label: ax.name(),
                    }
                })
                .collect(),
        }
    }

    fn influence_of(
        &self,
        blocks: &[Block],
        theta: &DMatrix<f64>,
        fixed: &[bool],
    ) -> Result<Vec<Vec<f64>>, SolveError> {
        let o = self.ctx.opts;
        let ols = o.instrument == Instrument::None;
        influence(blocks, theta, o.lag, o.weight, fixed, ols)
    }

    /// The outer blocks of a group on the virtual rate set-point of the gains `g`.
    fn outer_blocks(
        &self,
        grp: &Group,
        g: &[f64; 16],
        mo: &ReferenceModel,
    ) -> Result<Vec<Block>, SolveError> {
        let ctx = &self.ctx;
        let ri = self.perturbed_setpoint(g)?;
        Ok(par_map(&grp.windows, |w| {
            ctx.outer_block(w, &grp.axes, mo, &ri)
        }))
    }

    /// The virtual rate set-point of the inner gains in `g`.
    fn perturbed_setpoint(&self, g: &[f64; 16]) -> Result<[Vec<f64>; 2], SolveError> {
        let ctx = &self.ctx;
        let (p, i, d) = (matrix(g, 0), matrix(g, 1), matrix(g, 2));
        virtual_rate_setpoint(ctx.s, &p, &i, &d, ctx.opts.controller).map_err(perturbed)
    }

    /// [`Prepared::perturbed_setpoint`] into `ri`, up to the last sample of the group's windows
    /// (the recursion runs forward from the first sample, so those samples are the same).
    fn perturbed_setpoint_into(
        &self,
        grp: &Group,
        g: &[f64; 16],
        ri: &mut [Vec<f64>; 2],
    ) -> Result<(), SolveError> {
        let (s, class) = (self.ctx.s, self.ctx.opts.controller);
        let (p, i, d) = (matrix(g, 0), matrix(g, 1), matrix(g, 2));
        if let Some(why) = inverse_unstable(&p, &i, &d, s.ts, class) {
            return Err(perturbed(why));
        }
        let end = grp.windows.iter().map(|w| w.last + 1).max().unwrap_or(0);
        let u = [Channel::RollCmd, Channel::PitchCmd].map(|c| &s.get(c)[..end]);
        let y = [Channel::RollRate, Channel::PitchRate].map(|c| &s.get(c)[..end]);
        virtual_rate_setpoint_into(u, y, s.ts, [&p, &i, &d], class, ri).map_err(perturbed)
    }

    /// [`Prepared::perturbed_setpoint_into`] of each of `gs` into `ris` (as many), two
    /// recursions in one pass where there are two and both inverses are stable
    /// ([`virtual_rate_setpoints_into`]; the same numbers).
    fn perturbed_setpoints_into(
        &self,
        grp: &Group,
        gs: &[[f64; 16]],
        ris: &mut [[Vec<f64>; 2]],
    ) -> Vec<Result<(), SolveError>> {
        let (s, class) = (self.ctx.s, self.ctx.opts.controller);
        let pid = |g: &[f64; 16]| (matrix(g, 0), matrix(g, 1), matrix(g, 2));
        if let ([ga, gb], [ra, rb]) = (gs, &mut *ris) {
            let ((pa, ia, da), (pb, ib, db)) = (pid(ga), pid(gb));
            if inverse_unstable(&pa, &ia, &da, s.ts, class).is_none()
                && inverse_unstable(&pb, &ib, &db, s.ts, class).is_none()
            {
                let end = grp.windows.iter().map(|w| w.last + 1).max().unwrap_or(0);
                let u = [Channel::RollCmd, Channel::PitchCmd].map(|c| &s.get(c)[..end]);
                let y = [Channel::RollRate, Channel::PitchRate].map(|c| &s.get(c)[..end]);
                let gains = [[&pa, &ia, &da], [&pb, &ib, &db]];
                if virtual_rate_setpoints_into(u, y, s.ts, gains, class, [ra, rb]).is_ok() {
                    return vec![Ok(()), Ok(())];
                }
            }
        }
        gs.iter()
            .zip(ris.iter_mut())
            .map(|(g, ri)| self.perturbed_setpoint_into(grp, g, ri))
            .collect()
    }

    /// `blocks` (a group's outer blocks) moved onto the virtual rate set-point `ri`: only what
    /// depends on it is filtered again, in place, the target M_o r_i (and, for the `input`
    /// instrument, the instrument); the angle terms and any other instrument are left as they
    /// are, so the blocks are those [`Prepared::outer_blocks`] builds, bit for bit.
    fn move_outer_blocks(
        &self,
        grp: &Group,
        ri: &[Vec<f64>; 2],
        mo: &ReferenceModel,
        blocks: &mut [Block],
    ) {
        let ctx = &self.ctx;
        let (steady, lag) = (ctx.opts.initial == Initial::Steady, ctx.opts.lag);
        for (w, b) in grp.windows.iter().zip(blocks.iter_mut()) {
            let r = w.first..w.last + 1;
            let raw: Vec<&[f64]> = grp.axes.iter().map(|a| &ri[a.index()][r.clone()]).collect();
            if ctx.opts.instrument == Instrument::Input {
                let s = Arc::make_mut(&mut b.s);
                let mut outs: Vec<&mut [f64]> = s.iter_mut().map(|v| v.as_mut_slice()).collect();
                mo.filter_many_into(&raw, steady, &mut outs);
                for (y, s) in b.y.iter_mut().zip(b.s.iter()) {
                    y.copy_from_slice(&s[lag..]);
                }
            } else {
                let mut outs: Vec<&mut [f64]> = b.y.iter_mut().map(|v| v.as_mut_slice()).collect();
                mo.filter_many_into(&raw, steady, &mut outs);
            }
        }
    }

    /// Θ of the outer fit on `blocks` with the mask `fixed` ([`Ctx::fit`]'s Θ, bit for bit,
    /// without its residual RMS).
    fn outer_theta(
        &self,
        blocks: &[Block],
        m: usize,
        fixed: &[bool],
    ) -> Result<DMatrix<f64>, SolveError> {
        let o = self.ctx.opts;
        let names = |k: usize| format!("K_P^O θ[{k}]");
        match o.instrument {
            Instrument::None => solve_ols_theta(blocks, (m, m), &names, fixed),
            _ => solve_iv_theta(blocks, (m, m), (o.lag, o.weight), &names, fixed),
        }
    }

    /// J = ∂θ̂_O,F/∂θ_I,F by forward differences of the whole outer fit (virtual rate
    /// set-point, filtering, masked fit), one inner gain at a time, from the unperturbed outer
    /// blocks `base`; the gains in contiguous shares over [`crate::parallel::threads`] threads,
    /// each share on its own copy of the blocks and set-point buffers (each column depends only
    /// on its gain).
    fn outer_sensitivity(
        &self,
        grp: &Group,
        g: &[f64; 16],
        inner_free: &[usize],
        outer_fixed: &[bool],
        (mo, base): (&ReferenceModel, &[Block]),
    ) -> Result<DMatrix<f64>, SolveError> {
        let m = grp.axes.len();
        let theta0 = free_entries(&theta_of(g, &grp.outer_index, m), outer_fixed);
        // the gains with inner gain k stepped, relative to the larger of the gain and its
        // matrix's diagonal, and the step
        let stepped = |k: usize| -> ([f64; 16], f64) {
            let gi = grp.inner_index[k];
            let c = gi / 4;
            let scale = g[gi].abs().max(g[4 * c].abs()).max(g[4 * c + 3].abs());
            let step = 1e-6 * scale.max(1e-12);
            let mut gp = *g;
            gp[gi] += step;
            (gp, step)
        };
        let column = |step: f64, ri: &[Vec<f64>; 2], blocks: &mut Vec<Block>| {
            self.move_outer_blocks(grp, ri, mo, blocks);
            let theta = self.outer_theta(blocks, m, outer_fixed)?;
            let col = free_entries(&theta, outer_fixed);
            Ok(col
                .iter()
                .zip(&theta0)
                .map(|(a, b)| (a - b) / step)
                .collect::<Vec<f64>>())
        };
        let share = inner_free
            .len()
            .div_ceil(crate::parallel::threads().max(1))
            .max(1);
        let shares: Vec<&[usize]> = inner_free.chunks(share).collect();
        let columns = crate::parallel::map(&shares, |ks| {
            let mut blocks = base.to_vec();
            let mut ris: [[Vec<f64>; 2]; 2] = Default::default();
            let mut out: Vec<Result<Vec<f64>, SolveError>> = Vec::new();
            // the set-points of two gains in one pass, then each one's outer fit
            for pair in ks.chunks(2) {
                let (gs, steps): (Vec<[f64; 16]>, Vec<f64>) =
                    pair.iter().map(|&k| stepped(k)).unzip();
                let made = self.perturbed_setpoints_into(grp, &gs, &mut ris[..pair.len()]);
                for ((r, step), ri) in made.into_iter().zip(steps).zip(&ris) {
                    out.push(r.and_then(|()| column(step, ri, &mut blocks)));
                }
            }
            out
        });
        let mut j = DMatrix::zeros(theta0.len(), inner_free.len());
        for (x, col) in columns.into_iter().flatten().enumerate() {
            for (y, v) in col?.into_iter().enumerate() {
                j[(y, x)] = v;
            }
        }
        Ok(j)
    }

    /// The joint covariance of a group's free gains (inner, and outer when `outer_fixed` is
    /// given: the outer loop is defined and fitted with that mask). A tuning asks for the same
    /// one twice (the outer cross-term test, then the intervals of the pair it keeps): the last
    /// one computed is kept in the `Prepared` (whose record and options it shares) with the
    /// windows, gains, masks and models it was computed from, and handed back when all of them
    /// are the same.
    fn group_covariance(
        &self,
        grp: &Group,
        g: &[f64; 16],
        (inner, outer_fixed): (&InnerFit, Option<&[bool]>),
        (mo, given): (&ReferenceModel, Option<&[Block]>),
        go_on: &dyn Fn() -> bool,
    ) -> Result<GroupCovariance, SolveError> {
        // an empty mask and an all-free one are the same fit
        let of = outer_fixed.map(|f| {
            (0..grp.outer_index.len())
                .map(|k| f.get(k).copied().unwrap_or(false))
                .collect::<Vec<bool>>()
        });
        let inner_fixed: Vec<bool> = (0..12)
            .map(|k| inner.fixed.get(k).copied().unwrap_or(false))
            .collect();
        let g_bits: Vec<u64> = g.iter().map(|v| v.to_bits()).collect();
        let what = format!(
            "{:?}",
            (
                self.ctx.opts,
                &grp.axes,
                &grp.windows,
                g_bits,
                inner_fixed,
                of,
                &inner.model,
                mo
            )
        );
        self.memo.covariance.get_or_try(what, || {
            self.group_covariance_of(grp, g, (inner, outer_fixed), (mo, given), go_on)
        })
    }

    /// [`Prepared::group_covariance`], computed; abandoned (an error) where `go_on` says no
    /// before the outer sensitivity.
    fn group_covariance_of(
        &self,
        grp: &Group,
        g: &[f64; 16],
        (inner, outer_fixed): (&InnerFit, Option<&[bool]>),
        (mo, given): (&ReferenceModel, Option<&[Block]>),
        go_on: &dyn Fn() -> bool,
    ) -> Result<GroupCovariance, SolveError> {
        let ctx = &self.ctx;
        let m = grp.axes.len();
        let held = ctx.opts.fixed_inner.is_some();
        let mi = &inner.model;
        let inner_blocks = self.inner_blocks(mi, &grp.axes);
        let segs = segments(&inner_blocks);
        let n: usize = segs.iter().sum();
        // the inner mask in this group's θ order
        let inner_fixed: Vec<bool> = grp
            .inner_index
            .iter()
            .map(|&gi| inner.fixed.get(gi).copied().unwrap_or(false))
            .collect();
        let inner_free: Vec<usize> = if held {
            Vec::new()
        } else {
            (0..grp.inner_index.len())
                .filter(|&k| !inner_fixed[k])
                .collect()
        };
        // the inner rows, asked for last on the outer path: the cross-term test beside it
        // computes them meanwhile
        let inner_rows = || -> Result<Arc<Vec<Vec<f64>>>, SolveError> {
            if held {
                return Ok(Arc::new(Vec::new()));
            }
            let th = theta_of(g, &grp.inner_index, m);
            let bits: Vec<u64> = th.iter().map(|v| v.to_bits()).collect();
            let what = format!("{:?}", (mi, &grp.axes, bits, &inner_fixed));
            self.memo.influence.get_or_try(what, || {
                self.influence_of(&inner_blocks, &th, &inner_fixed)
                    .map(Arc::new)
            })
        };
        let mut index: Vec<usize> = inner_free.iter().map(|&k| grp.inner_index[k]).collect();
        let Some(outer_fixed) = outer_fixed else {
            let cov = covariance_of(&slices(&inner_rows()?), n, &segs);
            return Ok(GroupCovariance {
                bandwidth: cov.bandwidth,
                cov: cov.matrix,
                index,
                outer_given_inner: None,
                equations: n,
            });
        };
        let built;
        let outer_blocks = match given {
            Some(b) => b,
            None => {
                built = self.outer_blocks(grp, g, mo)?;
                &built[..]
            }
        };
        let outer_segs = segments(outer_blocks);
        let n_o: usize = outer_segs.iter().sum();
        let th_o = theta_of(g, &grp.outer_index, m);
        let mut h_o = self.influence_of(outer_blocks, &th_o, outer_fixed)?;
        let outer_index: Vec<usize> = (0..grp.outer_index.len())
            .filter(|&k| !outer_fixed.get(k).unwrap_or(&false))
            .map(|k| grp.outer_index[k])
            .collect();
        if !go_on() {
            return Err(perturbed("abandoned".into()));
        }
        // the outer rows' own covariance beside the outer sensitivity
        let propagated = n_o == n && !inner_free.is_empty();
        let (given, j) = crate::parallel::join(
            || covariance_of(&slices(&h_o), n_o, &outer_segs).matrix,
            || {
                propagated
                    .then(|| {
                        self.outer_sensitivity(grp, g, &inner_free, outer_fixed, (mo, outer_blocks))
                    })
                    .transpose()
            },
        );
        let h_i = inner_rows()?;
        // h_o becomes h_o + h_i Jᵀ in place
        if let Some(j) = j? {
            add_product(&mut h_o, &h_i, &j);
        }
        // the stacked rows [h_i, h_o + h_i Jᵀ] as the columns of both, not copied
        let mut stacked = slices(&h_o);
        let segs = if n_o == n {
            stacked.splice(0..0, slices(&h_i));
            index.extend(&outer_index);
            segs
        } else {
            index = outer_index.clone();
            outer_segs
        };
        let cov = covariance_of(&stacked, n_o, &segs);
        Ok(GroupCovariance {
            bandwidth: cov.bandwidth,
            cov: cov.matrix,
            index,
            outer_given_inner: Some((given, outer_index)),
            equations: n,
        })
    }

    /// The 95 % intervals of a tuned pair (METHOD §14): the joint covariance of every gain,
    /// the outer loop's including the uncertainty of the inner gains it was built on.
    ///
    /// # Errors
    /// [`SolveError`] when an influence system is singular or a perturbed inner loop has an
    /// unstable inverse.
    pub fn intervals(
        &self,
        inner: &InnerFit,
        outer: &OuterFit,
        mo: &ReferenceModel,
    ) -> Result<GainIntervals, SolveError> {
        let outer_p = outer.p.as_ref().ok();
        let g = gain_vector(&inner.p, &inner.i, &inner.d, outer_p);
        let mut cov = DMatrix::zeros(16, 16);
        let mut given = outer_p.map(|_| DMatrix::zeros(16, 16));
        let mut fits = Vec::new();
        for grp in self.groups() {
            let of = outer_p.map(|_| outer.fixed.as_slice());
            let gc = self.group_covariance(&grp, &g, (inner, of), (mo, None), &|| true)?;
            scatter(&mut cov, &gc.cov, &gc.index);
            if let (Some(dst), Some((src, idx))) = (given.as_mut(), &gc.outer_given_inner) {
                scatter(dst, src, idx);
            }
            fits.push(IntervalFit {
                axis: grp.label,
                bandwidth: gc.bandwidth,
                equations: gc.equations,
            });
        }
        Ok(GainIntervals {
            gains: g,
            covariance: cov,
            outer_given_inner: given,
            fits,
        })
    }

    /// `--cross-terms significant` on the inner loop: the full MIMO fit `full`, its intervals,
    /// then the refit with every cross term whose interval holds 0 fixed at 0.
    ///
    /// # Errors
    /// [`TuneError::Solve`] when the refit fails.
    pub(super) fn inner_significant(&self, full: InnerFit) -> Result<InnerFit, TuneError> {
        let g = gain_vector(&full.p, &full.i, &full.d, None);
        let grp = &self.groups()[0];
        let gc = match self.group_covariance(grp, &g, (&full, None), (&full.model, None), &|| true)
        {
            Ok(gc) => gc,
            Err(e) => return Ok(kept_all(full, e)),
        };
        let fixed = insignificant(&gc, &g, &INNER_CROSS, 12);
        if !fixed.iter().any(|&f| f) {
            return Ok(InnerFit { fixed, ..full });
        }
        let (p, i, d, loops) = self.inner_mimo(&full.model, &fixed)?;
        Ok(InnerFit {
            p,
            i,
            d,
            loops,
            fixed,
            ..full
        })
    }

    /// `--cross-terms significant` on the outer loop: the intervals of the full outer fit
    /// `full` (inner uncertainty included), then the refit without the insignificant cross
    /// terms. `go_on` is asked before the intervals' outer sensitivity; where it says no, the
    /// full fit is returned as it is.
    ///
    /// # Errors
    /// [`TuneError::Solve`] when the refit fails.
    pub(super) fn outer_significant(
        &self,
        (inner, (blocks, from_gains)): (&InnerFit, (&[Block], bool)),
        mo: &ReferenceModel,
        full: OuterFit,
        go_on: &dyn Fn() -> bool,
    ) -> Result<OuterFit, TuneError> {
        let Ok(k) = full.p else { return Ok(full) };
        let g = gain_vector(&inner.p, &inner.i, &inner.d, Some(&k));
        let grp = &self.groups()[0];
        let given = from_gains.then_some(blocks);
        let gc = match self.group_covariance(grp, &g, (inner, Some(&[])), (mo, given), go_on) {
            Ok(gc) => gc,
            Err(_) => return Ok(full),
        };
        let cross: Vec<usize> = OUTER_CROSS.iter().map(|c| 12 + c).collect();
        let fixed: Vec<bool> = insignificant(&gc, &g, &cross, 16)[12..].to_vec();
        if !fixed.iter().any(|&f| f) {
            return Ok(OuterFit { fixed, ..full });
        }
        self.outer_on(blocks, &fixed)
    }
}

impl Prepared<'_> {
    /// The inner loop for `mi` ([`Prepared::inner`], or with `constrained`
    /// [`Prepared::inner_constrained`]) and the outer loop on it for `mo`
    /// ([`Prepared::outer_loop`]). Where the inner loop has the MIMO cross-term test, the test
    /// runs beside the outer loop of the full fit, which is the outer loop of the tested fit
    /// when the test holds no cross term at 0 (the same gains and mask); that outer loop waits
    /// for the test's answer before its dearest part (the sensitivity to the inner gains) and
    /// is abandoned, then made again on the tested fit, when the test held a term at 0. The
    /// fits are those of one after the other, bit for bit.
    ///
    /// # Errors
    /// As [`Prepared::inner`] and [`Prepared::outer_loop`].
    pub fn inner_and_outer(
        &self,
        mi: &ReferenceModel,
        mo: &ReferenceModel,
        constrained: bool,
    ) -> Result<(InnerFit, OuterFit), TuneError> {
        let o = self.ctx.opts;
        let tested = o.mode == Mode::Mimo
            && o.cross_terms == CrossTerms::Significant
            && o.fixed_inner.is_none();
        if constrained || !tested {
            let inner = if constrained {
                self.inner_constrained(mi)?
            } else {
                self.inner(mi)?
            };
            let outer = self.outer_loop(&inner, mo)?;
            return Ok((inner, outer));
        }
        let full = self.inner_all(mi)?;
        let kept = InnerFit {
            fixed: vec![false; 12],
            ..full.clone()
        };
        let keeps_all = |f: &InnerFit| !f.fixed.iter().any(|&x| x);
        let latch = crate::parallel::Latch::default();
        let answer = latch.answer();
        let (inner, guess) = crate::parallel::join(
            || {
                let r = self.inner_significant(full);
                answer.give(r.as_ref().is_ok_and(keeps_all));
                r
            },
            || self.outer_loop_until(&kept, mo, &|| latch.wait()),
        );
        let inner = inner?;
        let outer = if keeps_all(&inner) {
            guess?
        } else {
            self.outer_loop(&inner, mo)?
        };
        Ok((inner, outer))
    }
}

/// The diagonal entries of K_P, K_I, K_D that are exactly 0 (held by a constrained fit), as a
/// mask over g's first 12 entries.
pub fn held_at_zero(p: &Mat2, i: &Mat2, d: &Mat2) -> Vec<bool> {
    let g = gain_vector(p, i, d, None);
    (0..12)
        .map(|k| (k % 4 == 0 || k % 4 == 3) && g[k] == 0.0)
        .collect()
}

/// The inner fit with every cross term kept, and why the intervals failed.
fn kept_all(mut full: InnerFit, e: SolveError) -> InnerFit {
    full.warnings
        .push(crate::Warning::CrossTermsKept { why: e.to_string() });
    full.fixed = vec![false; 12];
    full
}

/// A mask over the first `len` gain indices: the entries of `candidates` whose 95 % interval
/// `g ± 1.96 σ` holds 0.
fn insignificant(
    gc: &GroupCovariance,
    g: &[f64; 16],
    candidates: &[usize],
    len: usize,
) -> Vec<bool> {
    let mut fixed = vec![false; len];
    for &c in candidates {
        if let Some(x) = gc.index.iter().position(|&i| i == c) {
            let half = Z95 * gc.cov[(x, x)].max(0.0).sqrt();
            fixed[c] = g[c].abs() <= half;
        }
    }
    fixed
}

/// `dst[index[x], index[y]] = src[x, y]`.
fn scatter(dst: &mut DMatrix<f64>, src: &DMatrix<f64>, index: &[usize]) {
    for (x, &i) in index.iter().enumerate() {
        for (y, &j) in index.iter().enumerate() {
            dst[(i, j)] = src[(x, y)];
        }
    }
}

impl TuneResult {
    /// Stores the intervals (or the warning of why there are none) and adds the "fly longer"
    /// advice for every axis whose diagonal gains are known to worse than ±10 %.
    pub fn attach_intervals(&mut self, intervals: Result<GainIntervals, SolveError>) {
        match intervals {
            Ok(iv) => {
                let seconds = ["roll", "pitch"].map(|axis| {
                    self.windows
                        .iter()
                        .filter(|w| w.axis == axis || w.axis == "both")
                        .map(|w| w.end_s - w.start_s + self.ts)
                        .sum::<f64>()
                });
                self.warnings.extend(
                    iv.advice(seconds)
                        .into_iter()
                        .map(|advice| crate::Warning::FlyLonger { advice }),
                );
                self.intervals = Some(iv);
            }
            Err(e) => self
                .warnings
                .push(crate::Warning::NoIntervals { why: e.to_string() }),
        }
    }
}

/// The kept and dropped cross terms of a MIMO result.
pub(super) fn cross_term_names(inner: &[bool], outer: &[bool]) -> (Vec<String>, Vec<String>) {
    let (mut kept, mut dropped) = (Vec::new(), Vec::new());
    let mut sort = |fixed: &[bool], cross: &[usize], name: &dyn Fn(usize) -> String| {
        for &c in cross {
            if fixed.get(c).copied().unwrap_or(false) {
                dropped.push(name(c));
            } else {
                kept.push(name(c));
            }
        }
    };
    sort(inner, &INNER_CROSS, &inner_mimo_name);
    sort(outer, &OUTER_CROSS, &outer_mimo_name);
    (kept, dropped)
}

impl CrossTermChoice {
    /// The choice of a MIMO result from the masks of its inner and outer fits.
    pub fn new(mode: CrossTerms, inner: &[bool], outer: &[bool]) -> CrossTermChoice {
        let (kept, dropped) = cross_term_names(inner, outer);
        CrossTermChoice {
            mode,
            kept,
            dropped,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vrft::intervals::tests::lcg;

    #[test]
    fn the_product_in_place_is_nalgebras_bit_for_bit() {
        let mut r = lcg(17);
        // MIMO (4 outer × 12 inner), a masked outer loop, SISO (1 × 3), across pass edges
        for (k_o, k_i, n) in [(4, 12, 2 * PRODUCT_ROWS + 333), (2, 10, 700), (1, 3, 1025)] {
            let h_i = DMatrix::from_fn(n, k_i, |_, _| r() * 1e-3);
            let h_o = DMatrix::from_fn(n, k_o, |_, _| r());
            let j = DMatrix::from_fn(k_o, k_i, |_, _| r() * 50.0);
            let want = &h_o + &h_i * j.transpose();
            let cols = |m: &DMatrix<f64>| -> Vec<Vec<f64>> {
                m.column_iter()
                    .map(|c| c.iter().copied().collect())
                    .collect()
            };
            let mut got = cols(&h_o);
            add_product(&mut got, &cols(&h_i), &j);
            for (c, col) in got.iter().enumerate() {
                let same = col
                    .iter()
                    .zip(want.column(c).iter())
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "k_o {k_o} k_i {k_i} column {c}");
            }
        }
    }
}
