//! The predicted doublets of METHOD §12: the closed loop of [`super::closed_loop`] flown from rest
//! through the doublets `vrft validate` flies (same amplitude and timing, roll then pitch), scored
//! as METHOD §8 does (J_r, J_M against the given M_o), plus J_r over the segment and the 1 s after
//! it, the coupling RMS and the peak |u| over segment plus tail; and the 95 % interval of the
//! predicted J_r from the gains' covariance (delta method, [`j_r_interval`]).

use super::closed_loop::{margins, ClosedLoop, Margins};
use super::plant::PlantModel;
use crate::signals::Axis;
use crate::sim::{experiment_rng, Experiment, Inputs};
use crate::vrft::{ControllerClass, Gains, ReferenceModel};

/// Seconds after each doublet that J_r_tail and the peak |u| also cover.
pub const TAIL_S: f64 = 1.0;

/// A predicted doublet on one axis.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct AxisPrediction {
    /// Axis whose set-point moved.
    pub axis: Axis,
    /// Tracking cost over the segment, rad².
    pub j_r: f64,
    /// Model-matching cost against M_o, rad².
    pub j_m: f64,
    /// J_r over the segment and the 1 s after it, rad².
    pub j_r_tail: f64,
    /// RMS of the other axis's angle over the segment, rad.
    pub coupling_rms: f64,
    /// Peak |u| (either axis) over the segment and the tail, normalised moment.
    pub peak_u: f64,
}

/// What a gain set is predicted to do (METHOD §12).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Prediction {
    /// ρ, GM, DM.
    #[serde(flatten)]
    pub margins: Margins,
    /// Per-axis doublets (empty when unstable).
    pub axes: Vec<AxisPrediction>,
    /// 95 % interval `[lower, upper]` of the mean J_r from the gains' covariance (delta
    /// method, [`j_r_interval`]); None when the gains carry no covariance or the loop is unstable.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub j_r_interval: Option<[f64; 2]>,
}

impl Prediction {
    /// Mean J_r over the axes (infinite when unstable).
    pub fn j_r(&self) -> f64 {
        mean(self.axes.iter().map(|a| a.j_r))
    }

    /// Mean J_r_tail over the axes.
    pub fn j_r_tail(&self) -> f64 {
        mean(self.axes.iter().map(|a| a.j_r_tail))
    }

    /// Mean J_M over the axes.
    pub fn j_m(&self) -> f64 {
        mean(self.axes.iter().map(|a| a.j_m))
    }

    /// The largest peak |u|.
    pub fn peak_u(&self) -> f64 {
        self.axes.iter().map(|a| a.peak_u).fold(0.0, f64::max)
    }
}

fn mean(it: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = it.collect();
    if v.is_empty() {
        f64::INFINITY
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// The doublet experiment `vrft validate` flies, sampled at `ts`.
pub fn doublet_inputs(ts: f64) -> Option<Inputs> {
    Experiment::doublet()
        .inputs(ts, &mut experiment_rng(0))
        .ok()
}

/// Predicts `g` on `plant` (delay margin searched up to `dm_max`).
pub fn predict(
    plant: &PlantModel,
    g: &Gains,
    class: ControllerClass,
    mo: &ReferenceModel,
    dm_max: usize,
) -> Prediction {
    let margins = margins(plant, g, class, dm_max);
    let axes = match (margins.stable, doublet_inputs(plant.ts)) {
        (true, Some(inputs)) => fly(
            &ClosedLoop::new(plant, g, class, 1.0, 0),
            &inputs,
            mo,
            plant.ts,
        ),
        _ => Vec::new(),
    };
    Prediction {
        margins,
        axes,
        j_r_interval: None,
    }
}

/// The mean predicted J_r of `g` flown through `inputs` (the doublets of [`doublet_inputs`]).
fn mean_j_r(
    plant: &PlantModel,
    g: &Gains,
    class: ControllerClass,
    mo: &ReferenceModel,
    inputs: &Inputs,
) -> f64 {
    let cl = ClosedLoop::new(plant, g, class, 1.0, 0);
    mean(fly(&cl, inputs, mo, plant.ts).iter().map(|a| a.j_r))
}

/// `g` with entry `k` of g = [vec K_P^I; vec K_I^I; vec K_D^I; vec K_P^O] (vec stacks columns)
/// moved by `h`.
fn nudged(g: &Gains, k: usize, h: f64) -> Gains {
    let mut out = *g;
    let m = match k / 4 {
        0 => &mut out.inner_p,
        1 => &mut out.inner_i,
        2 => &mut out.inner_d,
        _ => &mut out.outer_p,
    };
    m[((k % 4) % 2, (k % 4) / 2)] += h;
    out
}

/// The 95 % interval of the predicted mean J_r of `g` from the gains' 16 × 16 covariance `cov`
/// (the order of [`crate::vrft::intervals::GainIntervals`]), by the delta method:
/// `Var J_r ≈ ∇ᵀ Σ ∇`, with ∇ the central-difference gradient of the predicted J_r with respect
/// to each gain entry that was estimated (non-zero variance; step 1 % of its standard deviation,
/// at least 1e-6 of its value), half-width `1.96 √Var`. The plant model is taken as exact.
/// None when `cov` is not 16 × 16 or the predicted J_r is not finite.
pub fn j_r_interval(
    plant: &PlantModel,
    g: &Gains,
    class: ControllerClass,
    mo: &ReferenceModel,
    cov: &nalgebra::DMatrix<f64>,
) -> Option<[f64; 2]> {
    if cov.shape() != (16, 16) {
        return None;
    }
    // no doublet to fly: the predicted J_r is not finite
    let inputs = doublet_inputs(plant.ts)?;
    let j = mean_j_r(plant, g, class, mo, &inputs);
    if !j.is_finite() {
        return None;
    }
    delta_interval(
        j,
        cov,
        |k| entry(g, k),
        |k, h| mean_j_r(plant, &nudged(g, k, h), class, mo, &inputs),
    )
}

/// The 95 % interval `j ± 1.96 √(∇ᵀ Σ ∇)` of a predicted cost `j` from the covariance `cov` of
/// the gain entries (each entry `value(k)`), ∇ by central differences of `moved(k, h)` (the cost
/// with entry k moved by h) over the entries that were estimated (non-zero variance; step 1 % of
/// the standard deviation, at least 1e-6 of the value). None when the half-width is not finite.
pub(super) fn delta_interval(
    j: f64,
    cov: &nalgebra::DMatrix<f64>,
    value: impl Fn(usize) -> f64,
    moved: impl Fn(usize, f64) -> f64 + Sync,
) -> Option<[f64; 2]> {
    let n = cov.nrows();
    let steps: Vec<(usize, f64)> = (0..n)
        .filter(|&k| cov[(k, k)] > 0.0)
        .map(|k| (k, (0.01 * cov[(k, k)].sqrt()).max(1e-6 * value(k).abs())))
        .collect();
    // the two moved costs of every step, side by side over the threads (each depends only on
    // its entry and step)
    let moves: Vec<(usize, f64)> = steps.iter().flat_map(|&(k, h)| [(k, h), (k, -h)]).collect();
    let costs = crate::parallel::map(&moves, |&(k, h)| moved(k, h));
    let mut grad = nalgebra::DVector::<f64>::zeros(n);
    for (&(k, h), c) in steps.iter().zip(costs.chunks(2)) {
        grad[k] = (c[0] - c[1]) / (2.0 * h);
    }
    let var = (grad.transpose() * cov * &grad)[(0, 0)];
    let half = crate::vrft::intervals::Z95 * var.max(0.0).sqrt();
    half.is_finite().then_some([j - half, j + half])
}

/// Entry `k` of g (see [`nudged`]).
fn entry(g: &Gains, k: usize) -> f64 {
    let m = [g.inner_p, g.inner_i, g.inner_d, g.outer_p][k / 4];
    m[((k % 4) % 2, (k % 4) / 2)]
}

/// A time response of the closed loop: attitude and controller output per sample.
pub struct Response {
    /// `[roll, pitch]` attitude, rad.
    pub att: [Vec<f64>; 2],
    /// `[roll, pitch]` controller output.
    pub u: [Vec<f64>; 2],
}

/// The response of the closed loop to the set-points `sp`, from rest.
///
/// Each step is `u = C_u x + D_u r`, `x ← Φ x + Γ r` with every product formed as nalgebra's
/// matrix-vector product forms it (`y_i = a_i0 x_0`, then `y_i = a_ij x_j + y_i` for j = 1..,
/// the columns in order), in two buffers instead of four new vectors a step: the same numbers.
pub fn response(cl: &ClosedLoop, sp: &[Vec<f64>; 2]) -> Response {
    let n = sp[0].len().min(sp[1].len());
    let dim = cl.dim();
    let (phi, gamma, c_u) = (cl.phi.as_slice(), cl.gamma.as_slice(), cl.c_u.as_slice());
    let mut x = vec![0.0; dim];
    let mut next = vec![0.0; dim];
    let mut out = Response {
        att: [Vec::with_capacity(n), Vec::with_capacity(n)],
        u: [Vec::with_capacity(n), Vec::with_capacity(n)],
    };
    for (&r0, &r1) in sp[0].iter().zip(&sp[1]) {
        for i in 0..2 {
            let cu = gemv_entry(c_u, 2, i, &x);
            let du = cl.d_u[(i, 1)] * r1 + cl.d_u[(i, 0)] * r0;
            out.att[i].push(x[6 + i]);
            out.u[i].push(cu + du);
        }
        gemv_into(phi, &x, &mut next);
        for (i, v) in next.iter_mut().enumerate() {
            let g = gamma[dim + i] * r1 + gamma[i] * r0;
            *v += g;
        }
        std::mem::swap(&mut x, &mut next);
    }
    out
}

/// Row `i` of the column-major `rows` × `x.len()` matrix `a` times `x`, in nalgebra's order
/// (each term added to the sum so far: IEEE addition commutes, so the same numbers).
fn gemv_entry(a: &[f64], rows: usize, i: usize, x: &[f64]) -> f64 {
    let Some((&x0, rest)) = x.split_first() else {
        return 0.0;
    };
    let mut acc = a[i] * x0;
    for (j, &xj) in rest.iter().enumerate() {
        acc += a[(j + 1) * rows + i] * xj;
    }
    acc
}

/// `y = A x` for the column-major square matrix `a` (y as long as x), in nalgebra's order:
/// `y = a_0 x_0`, then `y = a_j x_j + y` column by column.
fn gemv_into(a: &[f64], x: &[f64], y: &mut [f64]) {
    let dim = y.len();
    let Some((&x0, rest)) = x.split_first() else {
        y.fill(0.0);
        return;
    };
    for (yv, &av) in y.iter_mut().zip(&a[..dim]) {
        *yv = av * x0;
    }
    for (j, &xj) in rest.iter().enumerate() {
        let col = &a[(j + 1) * dim..(j + 2) * dim];
        for (yv, &av) in y.iter_mut().zip(col) {
            *yv += av * xj;
        }
    }
}

fn fly(cl: &ClosedLoop, inputs: &Inputs, mo: &ReferenceModel, ts: f64) -> Vec<AxisPrediction> {
    let resp = response(cl, &inputs.att_sp);
    let tail = (TAIL_S / ts).round() as usize;
    inputs
        .segments
        .iter()
        .map(|seg| {
            let (a, o) = (seg.axis.index(), seg.axis.other().index());
            let sp = &inputs.att_sp[a];
            let model = mo.filter(sp, 0.0);
            let (y, other) = (&resp.att[a], &resp.att[o]);
            let r = seg.start..seg.start + seg.len;
            let rt = seg.start..(seg.start + seg.len + tail).min(sp.len());
            let mean_sq = |r: std::ops::Range<usize>, f: &dyn Fn(usize) -> f64| {
                let n = r.len().max(1) as f64;
                r.map(|k| f(k).powi(2)).sum::<f64>() / n
            };
            let peak_u = rt
                .clone()
                .map(|k| resp.u[0][k].abs().max(resp.u[1][k].abs()))
                .fold(0.0, f64::max);
            AxisPrediction {
                axis: seg.axis,
                j_r: mean_sq(r.clone(), &|k| y[k] - sp[k]),
                j_m: mean_sq(r.clone(), &|k| y[k] - model[k]),
                j_r_tail: mean_sq(rt, &|k| y[k] - sp[k]),
                coupling_rms: mean_sq(r, &|k| other[k]).sqrt(),
                peak_u,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vrft::controller::Mat2;
    use crate::vrft::Instrument;
    use nalgebra::{DMatrix, DVector};

    /// The response as nalgebra's operators form it, a new vector for every product.
    fn response_nalgebra(cl: &ClosedLoop, sp: &[Vec<f64>; 2]) -> Response {
        let n = sp[0].len();
        let mut x = DVector::<f64>::zeros(cl.dim());
        let mut out = Response {
            att: [Vec::new(), Vec::new()],
            u: [Vec::new(), Vec::new()],
        };
        for (&r0, &r1) in sp[0].iter().zip(&sp[1]).take(n) {
            let r = nalgebra::Vector2::new(r0, r1);
            let u = &cl.c_u * &x + cl.d_u * r;
            for i in 0..2 {
                out.att[i].push(x[6 + i]);
                out.u[i].push(u[i]);
            }
            x = &cl.phi * &x + &cl.gamma * r;
        }
        out
    }

    /// Bit for bit (NaN where NaN: its payload may follow the order of an addition's operands).
    fn same(a: &Response, b: &Response) -> bool {
        let key = |v: &[Vec<f64>; 2]| -> Vec<u64> {
            v.iter()
                .flatten()
                .map(|&x| if x.is_nan() { 1 } else { x.to_bits() })
                .collect()
        };
        key(&a.att) == key(&b.att) && key(&a.u) == key(&b.u)
    }

    fn plant(delay: usize) -> PlantModel {
        PlantModel {
            ts: 0.004,
            a1: Mat2::new(1.62, 0.03, -0.02, 1.58),
            a2: Mat2::new(-0.64, -0.01, 0.015, -0.61),
            b1: Mat2::new(0.9, 0.05, -0.04, 1.1),
            b2: Mat2::new(0.45, 0.02, 0.01, 0.52),
            delay,
            residual_rms: 0.0,
            equations: 0,
            instrument: Instrument::Excitation,
        }
    }

    #[test]
    fn the_response_is_nalgebras_bit_for_bit() {
        let inputs = doublet_inputs(0.004).expect("doublets");
        let g = Gains::baseline();
        for (delay, extra, class) in [
            (0, 0, ControllerClass::Px4),
            (2, 0, ControllerClass::Ardupilot),
            (3, 5, ControllerClass::Px4),
        ] {
            let cl = ClosedLoop::new(&plant(delay), &g, class, 1.3, extra);
            let got = response(&cl, &inputs.att_sp);
            assert!(
                same(&got, &response_nalgebra(&cl, &inputs.att_sp)),
                "delay {delay}"
            );
        }
        // arbitrary matrices, signed zeros and set-points of unequal lengths
        let mut seed = 7u64;
        let mut r = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) / 4.0
        };
        let dim = 18;
        let mut cl = ClosedLoop::new(&plant(1), &g, ControllerClass::Px4, 1.0, 1);
        cl.phi = DMatrix::from_fn(dim, dim, |i, j| if (i + j) % 5 == 0 { -0.0 } else { r() });
        cl.gamma = DMatrix::from_fn(dim, 2, |_, _| r());
        cl.c_u = DMatrix::from_fn(2, dim, |i, _| if i == 0 { 0.0 } else { r() });
        cl.d_u = Mat2::new(r(), -0.0, r(), r());
        let sp = [
            (0..300).map(|_| r()).collect(),
            (0..250).map(|_| r()).collect(),
        ];
        assert!(same(&response(&cl, &sp), &response_nalgebra(&cl, &sp)));
        // a loop that diverges to infinity and NaN: every term formed from there on
        cl.phi *= 400.0;
        let wild = response(&cl, &sp);
        assert!(wild.att[0].iter().any(|v| v.is_nan()), "diverges");
        assert!(same(&wild, &response_nalgebra(&cl, &sp)));
    }

    #[test]
    fn the_interval_is_that_of_one_flight_after_another() {
        // the gradient's flights side by side give the serial form's interval to the bit
        let (p, g) = (plant(1), Gains::baseline());
        let mo = ReferenceModel::second_order(10.0, 0.7, 0, p.ts).expect("M_o");
        let inputs = doublet_inputs(p.ts).expect("doublets");
        let cov = DMatrix::from_fn(16, 16, |i, j| {
            if i == j && i % 5 != 4 {
                1e-4 * (1.0 + i as f64)
            } else if i.abs_diff(j) == 1 {
                2e-6
            } else {
                0.0
            }
        });
        let got = j_r_interval(&p, &g, ControllerClass::Px4, &mo, &cov).expect("an interval");
        let cost = |g: &Gains| mean_j_r(&p, g, ControllerClass::Px4, &mo, &inputs);
        let mut grad = DVector::<f64>::zeros(16);
        for k in (0..16).filter(|&k| cov[(k, k)] > 0.0) {
            let h = (0.01 * cov[(k, k)].sqrt()).max(1e-6 * entry(&g, k).abs());
            grad[k] = (cost(&nudged(&g, k, h)) - cost(&nudged(&g, k, -h))) / (2.0 * h);
        }
        let half =
            crate::vrft::intervals::Z95 * (grad.transpose() * &cov * &grad)[(0, 0)].max(0.0).sqrt();
        let j = cost(&g);
        assert_eq!(
            got.map(f64::to_bits),
            [j - half, j + half].map(f64::to_bits)
        );
    }
}
