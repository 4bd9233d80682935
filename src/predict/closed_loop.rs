//! The closed loop of METHOD §12: the plant model (§11) and the cascade of §3 in velocity form as
//! one linear discrete state-space system `x(k+1) = Φ x(k) + Γ r_o(k)` from the attitude
//! set-point, with a gain scale and extra whole samples of delay on both moment commands; its
//! spectral radius ρ, the gain margin and the delay margin.
//!
//! State, in 2-vector blocks: `y(k), y(k−1), y(k−2)` (rates), `att(k)`, `e(k−1), e(k−2)` (rate
//! errors), then `u(k−1) … u(k−L)` (controller outputs), L = extra delay + d + 1. The attitude
//! follows the trapezoid rule `att(k+1) = att(k) + Ts (y(k) + y(k+1)) / 2`.

use nalgebra::DMatrix;

use super::plant::PlantModel;
use crate::vrft::controller::Mat2;
use crate::vrft::{ControllerClass, Gains};

/// The largest gain margin searched (METHOD §12: 20 means "at least 20").
pub const GM_MAX: f64 = 20.0;
/// The largest delay margin searched, samples.
pub const DM_MAX: usize = 40;

const Y0: usize = 0;
const Y1: usize = 1;
const Y2: usize = 2;
const ATT: usize = 3;
const E1: usize = 4;
const E2: usize = 5;
const H1: usize = 6;

/// A quantity `q = C x + D r_o` (2 rows).
#[derive(Clone)]
struct Lin {
    c: DMatrix<f64>,
    d: Mat2,
}

impl Lin {
    fn zero(dim: usize) -> Lin {
        Lin {
            c: DMatrix::zeros(2, dim),
            d: Mat2::zeros(),
        }
    }

    /// The state block `b`.
    fn block(dim: usize, b: usize) -> Lin {
        let mut l = Lin::zero(dim);
        l.c[(0, 2 * b)] = 1.0;
        l.c[(1, 2 * b + 1)] = 1.0;
        l
    }

    /// `self + m · other`.
    fn add(mut self, m: &Mat2, other: &Lin) -> Lin {
        let mm = DMatrix::from_fn(2, 2, |i, j| m[(i, j)]);
        self.c += &mm * &other.c;
        self.d += m * other.d;
        self
    }
}

/// The closed loop of a plant model and a gain set.
#[derive(Clone, Debug)]
pub struct ClosedLoop {
    /// Φ.
    pub phi: DMatrix<f64>,
    /// Γ (dim × 2).
    pub gamma: DMatrix<f64>,
    /// The controller output `u(k) = C_u x(k) + D_u r_o(k)`.
    pub c_u: DMatrix<f64>,
    /// D_u.
    pub d_u: Mat2,
}

impl ClosedLoop {
    /// The closed loop with the moment commands scaled by `scale` and delayed by `extra` samples.
    pub fn new(
        plant: &PlantModel,
        gains: &Gains,
        class: ControllerClass,
        scale: f64,
        extra: usize,
    ) -> ClosedLoop {
        let l = extra + plant.delay + 1;
        let dim = 2 * (H1 + l);
        let ts = plant.ts;
        let id = Mat2::identity();
        let blk = |b: usize| Lin::block(dim, b);
        // e = K_P^O (r_o − att) − y
        let mut e = Lin::zero(dim)
            .add(&(-gains.outer_p), &blk(ATT))
            .add(&(-id), &blk(Y0));
        e.d = gains.outer_p;
        // u = u(k−1) + K_P (e − e1) + K_I Ts e + derivative term
        let mut u = blk(H1)
            .add(&(gains.inner_p + gains.inner_i * ts), &e)
            .add(&(-gains.inner_p), &blk(E1));
        let kd = gains.inner_d / ts;
        u = match class {
            ControllerClass::Px4 => u
                .add(&(-kd), &blk(Y0))
                .add(&(kd * 2.0), &blk(Y1))
                .add(&(-kd), &blk(Y2)),
            ControllerClass::Ardupilot => u
                .add(&kd, &e)
                .add(&(kd * -2.0), &blk(E1))
                .add(&kd, &blk(E2)),
        };
        // the plant receives scale · u(k − extra − d) and scale · u(k − extra − d − 1)
        let delayed = |j: usize| if j == 0 { u.clone() } else { blk(H1 + j - 1) };
        let m = extra + plant.delay;
        let y_next = Lin::zero(dim)
            .add(&plant.a1, &blk(Y0))
            .add(&plant.a2, &blk(Y1))
            .add(&(plant.b1 * scale), &delayed(m))
            .add(&(plant.b2 * scale), &delayed(m + 1));
        let att_next = blk(ATT)
            .add(&(id * (ts / 2.0)), &blk(Y0))
            .add(&(id * (ts / 2.0)), &y_next);
        let mut rows: Vec<Lin> = vec![y_next, blk(Y0), blk(Y1), att_next, e, blk(E1), u.clone()];
        rows.extend((1..l).map(|j| blk(H1 + j - 1)));
        let mut phi = DMatrix::zeros(dim, dim);
        let mut gamma = DMatrix::zeros(dim, 2);
        for (b, q) in rows.iter().enumerate() {
            phi.rows_mut(2 * b, 2).copy_from(&q.c);
            for i in 0..2 {
                for j in 0..2 {
                    gamma[(2 * b + i, j)] = q.d[(i, j)];
                }
            }
        }
        ClosedLoop {
            phi,
            gamma,
            c_u: u.c,
            d_u: u.d,
        }
    }

    /// Spectral radius of Φ.
    pub fn spectral_radius(&self) -> f64 {
        spectral_radius(&self.phi)
    }

    /// Number of states.
    pub fn dim(&self) -> usize {
        self.phi.nrows()
    }
}

/// Largest |eigenvalue| (infinite when the matrix holds non-finite numbers).
pub fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    if m.iter().any(|v| !v.is_finite()) {
        return f64::INFINITY;
    }
    m.complex_eigenvalues()
        .iter()
        .map(|l| l.norm())
        .fold(0.0, f64::max)
}

/// Stability figures of a gain set on a plant model.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Margins {
    /// Spectral radius of the closed loop.
    pub rho: f64,
    /// ρ < 1.
    pub stable: bool,
    /// Gain margin in [1, 20] (1 % resolution; 20 means at least 20), 0 when unstable.
    pub gain_margin: f64,
    /// Delay margin, extra whole samples (0..40; 40 means at least 40), None when unstable.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delay_margin: Option<usize>,
}

/// ρ, the gain margin (bisection in [1, 20] to 1 %) and the delay margin, this one searched
/// up to `dm_max` samples only (the choice needs only to know it reaches 5).
pub fn margins(plant: &PlantModel, g: &Gains, class: ControllerClass, dm_max: usize) -> Margins {
    let rho_at =
        |scale: f64, extra: usize| ClosedLoop::new(plant, g, class, scale, extra).spectral_radius();
    let rho = rho_at(1.0, 0);
    if rho.is_nan() || rho >= 1.0 {
        return Margins {
            rho,
            stable: false,
            gain_margin: 0.0,
            delay_margin: None,
        };
    }
    let gain_margin = if rho_at(GM_MAX, 0) < 1.0 {
        GM_MAX
    } else {
        let (mut lo, mut hi) = (1.0f64, GM_MAX);
        while hi / lo > 1.01 {
            let mid = (lo * hi).sqrt();
            if rho_at(mid, 0) < 1.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    };
    let mut dm = 0;
    while dm < dm_max.min(DM_MAX) && rho_at(1.0, dm + 1) < 1.0 {
        dm += 1;
    }
    Margins {
        rho,
        stable: true,
        gain_margin,
        delay_margin: Some(dm),
    }
}
