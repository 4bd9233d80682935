//! The controller class of METHOD §3 (paper Fig. 4): an outer P on the attitude error and an
//! inner PID on the rate error, 2x2 gain matrices (row = output axis, column = error axis), in
//! velocity form with a backward-Euler integral. Two inner forms: derivative on the measurement
//! (PX4 and the paper) or on the error (ArduPilot). The controller survives saturation: it
//! remembers its unclamped output and integrates conditionally (docs/sim.md, "Saturation").

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// A 2x2 gain matrix, `[[roll<-roll, roll<-pitch], [pitch<-roll, pitch<-pitch]]`.
pub type Mat2 = Matrix2<f64>;
/// A (roll, pitch) pair.
pub type Vec2 = Vector2<f64>;

/// Where the inner PID takes its derivative.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerClass {
    /// Derivative on the measured rate (PX4, the paper): `− K_D Δ²y / Ts`.
    #[default]
    Px4,
    /// Derivative on the rate error (ArduPilot): `+ K_D Δ²e / Ts`.
    Ardupilot,
}

/// The four gain matrices of the cascade.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gains {
    /// Outer P, (rad/s) per rad.
    pub outer_p: Mat2,
    /// Inner P, moment per (rad/s).
    pub inner_p: Mat2,
    /// Inner I, moment per rad.
    pub inner_i: Mat2,
    /// Inner D, moment per (rad/s²).
    pub inner_d: Mat2,
}

impl Gains {
    /// The paper's Table 1 baseline: K_P^O = 6.5 I, K_P^I = 0.15 I, K_I^I = 0.05 I, K_D^I = 0.003 I.
    pub fn baseline() -> Gains {
        Gains {
            outer_p: Mat2::identity() * 6.5,
            inner_p: Mat2::identity() * 0.15,
            inner_i: Mat2::identity() * 0.05,
            inner_d: Mat2::identity() * 0.003,
        }
    }

    /// Diagonal gains from per-axis scalars `[roll, pitch]`.
    pub fn diagonal(outer_p: [f64; 2], p: [f64; 2], i: [f64; 2], d: [f64; 2]) -> Gains {
        let dg = |v: [f64; 2]| Mat2::new(v[0], 0.0, 0.0, v[1]);
        Gains {
            outer_p: dg(outer_p),
            inner_p: dg(p),
            inner_i: dg(i),
            inner_d: dg(d),
        }
    }

    /// The same gains with the off-diagonal (cross-axis) terms set to 0.
    pub fn diagonal_part(&self) -> Gains {
        let d = |m: &Mat2| Mat2::new(m[(0, 0)], 0.0, 0.0, m[(1, 1)]);
        Gains {
            outer_p: d(&self.outer_p),
            inner_p: d(&self.inner_p),
            inner_i: d(&self.inner_i),
            inner_d: d(&self.inner_d),
        }
    }
}

/// The yaw cascade's gains: an outer P on the wrapped heading error and an inner PID on the yaw
/// rate, scalars in the same units and controller forms as one axis of [`Gains`] (the yaw loop is
/// SISO). In a gains file they are the optional `gains.yaw` object with these four keys.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct YawGains {
    /// Outer P, (rad/s) per rad of heading error.
    pub outer_p: f64,
    /// Inner P, yaw moment per (rad/s).
    pub inner_p: f64,
    /// Inner I, yaw moment per rad.
    pub inner_i: f64,
    /// Inner D, yaw moment per (rad/s²).
    pub inner_d: f64,
}

impl YawGains {
    /// The simulator's yaw baseline, deliberately untuned: a soft rate loop (K_P^I = 0.5 on a
    /// yaw-rate gain of about 10.5 rad/s² per unit moment gives a rate loop near 5 rad/s) with a
    /// small integral under a heading P of 2, so the heading follows a set-point step slowly; a
    /// tuning has room to do clearly better (docs/sim.md, "Yaw").
    pub fn baseline() -> YawGains {
        YawGains {
            outer_p: 2.0,
            inner_p: 0.5,
            inner_i: 0.1,
            inner_d: 0.0,
        }
    }

    /// The four gains as `(name, value)`, in the file's key order.
    pub fn named(&self) -> [(&'static str, f64); 4] {
        [
            ("outer_p", self.outer_p),
            ("inner_p", self.inner_p),
            ("inner_i", self.inner_i),
            ("inner_d", self.inner_d),
        ]
    }

    /// The same gains as a diagonal [`Gains`] with yaw in the roll slot (and 0 elsewhere), so
    /// that code written for one axis of the cascade runs the yaw loop.
    pub fn as_axis_gains(&self) -> Gains {
        Gains::diagonal(
            [self.outer_p, 0.0],
            [self.inner_p, 0.0],
            [self.inner_i, 0.0],
            [self.inner_d, 0.0],
        )
    }
}

/// A 2x2 matrix as the row-major nested array of the JSON interface.
pub fn mat_to_rows(m: &Mat2) -> [[f64; 2]; 2] {
    [[m[(0, 0)], m[(0, 1)]], [m[(1, 0)], m[(1, 1)]]]
}

/// A row-major nested array as a 2x2 matrix.
pub fn rows_to_mat(r: [[f64; 2]; 2]) -> Mat2 {
    Mat2::new(r[0][0], r[0][1], r[1][0], r[1][1])
}

/// The cascaded attitude controller running in discrete time.
///
/// The inner PID runs in the velocity form of METHOD §3, but remembers its own *unclamped*
/// output, so a saturated sample does not corrupt its state: the P and D terms of a set-point
/// step cancel on the next samples exactly as in the position form
/// `u = u₀ + K_P e + Σ K_I Ts e − K_D Δy / Ts`. Anti-windup is conditional integration: on a
/// sample where the command the mixer receives (controller output plus excitation) is past the
/// moment limit, an output axis's integral increment is dropped when it would push that axis
/// further into saturation (the rule PX4's and ArduPilot's rate controllers apply with their
/// saturation flags). Without saturation every step is the METHOD §3 recursion, bit for bit.
#[derive(Clone, Debug)]
pub struct CascadeController {
    /// Gains.
    pub gains: Gains,
    /// Sample time, s.
    pub ts: f64,
    /// Derivative form.
    pub class: ControllerClass,
    limit: f64,
    u_prev: Vec2,
    e_prev: Vec2,
    e_prev2: Vec2,
    y_prev: Vec2,
    y_prev2: Vec2,
}

/// One step's outputs.
#[derive(Clone, Copy, Debug)]
pub struct ControlOutput {
    /// Rate set-point (outer output), rad/s.
    pub rate_sp: Vec2,
    /// Inner controller output (moment, before any excitation is added), unclamped: the
    /// position-form value `u₀ + K_P e + I + D` with the anti-windup integral I.
    pub u: Vec2,
    /// What the mixer receives: `u` plus the excitation, clamped to the moment limit.
    pub cmd: Vec2,
    /// Per axis (roll, pitch): `u` plus the excitation was past the moment limit.
    pub saturated: [bool; 2],
}

impl CascadeController {
    /// A controller at rest (all past signals 0, as `--initial zero`), with no moment limit
    /// (see [`CascadeController::with_limit`]).
    pub fn new(gains: Gains, ts: f64, class: ControllerClass) -> CascadeController {
        CascadeController {
            gains,
            ts,
            class,
            limit: f64::INFINITY,
            u_prev: Vec2::zeros(),
            e_prev: Vec2::zeros(),
            e_prev2: Vec2::zeros(),
            y_prev: Vec2::zeros(),
            y_prev2: Vec2::zeros(),
        }
    }

    /// The same controller with the mixer's moment limit (normalised, > 0): commands are
    /// clamped to ±`limit` and the integral is conditional on it (see the type's doc).
    pub fn with_limit(mut self, limit: f64) -> CascadeController {
        self.limit = limit;
        self
    }

    /// Starts from a trim: past output `u0`, past rate `y0`, zero past error (a hover).
    pub fn with_trim(mut self, u0: Vec2, y0: Vec2) -> CascadeController {
        self.u_prev = u0;
        self.y_prev = y0;
        self.y_prev2 = y0;
        self
    }

    /// One control step without excitation: attitude set-point, measured attitude, measured
    /// rate → rate set-point and moment (see [`CascadeController::step_excited`]).
    pub fn step(&mut self, att_sp: Vec2, att: Vec2, rate: Vec2) -> ControlOutput {
        self.step_excited(att_sp, att, rate, Vec2::zeros())
    }

    /// One control step with `exc` added at the mixer (the command is `u + exc`, clamped).
    ///
    /// `u(t) = u(t−1) + K_P Δe(t) + K_I Ts e(t) − K_D Δ²y(t)/Ts` (PX4) or `+ K_D Δ²e(t)/Ts`
    /// (ArduPilot), with u(t−1) the unclamped last output and the integral term dropped per axis
    /// as the type's doc says.
    pub fn step_excited(
        &mut self,
        att_sp: Vec2,
        att: Vec2,
        rate: Vec2,
        exc: Vec2,
    ) -> ControlOutput {
        let rate_sp = self.gains.outer_p * (att_sp - att);
        self.step_inner_excited(rate_sp, rate, exc)
    }

    /// The inner loop alone, given a rate set-point, without excitation.
    pub fn step_inner(&mut self, rate_sp: Vec2, rate: Vec2) -> ControlOutput {
        self.step_inner_excited(rate_sp, rate, Vec2::zeros())
    }

    /// The inner loop alone, given a rate set-point, with `exc` added at the mixer.
    pub fn step_inner_excited(&mut self, rate_sp: Vec2, rate: Vec2, exc: Vec2) -> ControlOutput {
        let g = &self.gains;
        let ts = self.ts;
        let e = rate_sp - rate;
        let d_term = match self.class {
            ControllerClass::Px4 => -(g.inner_d * (rate - 2.0 * self.y_prev + self.y_prev2)) / ts,
            ControllerClass::Ardupilot => g.inner_d * (e - 2.0 * self.e_prev + self.e_prev2) / ts,
        };
        let p_term = g.inner_p * (e - self.e_prev);
        let i_term = g.inner_i * e * ts;
        let mut u = self.u_prev + p_term + i_term + d_term;
        let mut saturated = [false; 2];
        for (axis, sat) in saturated.iter_mut().enumerate() {
            let mixer = u[axis] + exc[axis];
            *sat = mixer.abs() > self.limit;
            if *sat && i_term[axis] * mixer > 0.0 {
                // conditional integration: this increment would wind the axis further
                u[axis] = self.u_prev[axis] + p_term[axis] + d_term[axis];
            }
        }
        self.u_prev = u;
        self.e_prev2 = self.e_prev;
        self.e_prev = e;
        self.y_prev2 = self.y_prev;
        self.y_prev = rate;
        let cmd = (u + exc).map(|x| x.clamp(-self.limit, self.limit));
        ControlOutput {
            rate_sp,
            u,
            cmd,
            saturated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_gains_json_keys_and_baseline() {
        let b = YawGains::baseline();
        let v = serde_json::to_value(b).unwrap();
        let keys: Vec<&str> = v.as_object().unwrap().keys().map(|k| k.as_str()).collect();
        assert_eq!(keys.len(), 4);
        for (name, value) in b.named() {
            assert_eq!(v[name].as_f64(), Some(value), "{name}");
        }
        let back: YawGains = serde_json::from_value(v).unwrap();
        assert_eq!(back, b);
        assert!(b.outer_p > 0.0 && b.inner_p > 0.0 && b.inner_i > 0.0 && b.inner_d >= 0.0);
        let g = b.as_axis_gains();
        assert_eq!((g.outer_p[(0, 0)], g.inner_p[(0, 0)]), (2.0, 0.5));
        assert_eq!((g.inner_i[(1, 1)], g.inner_p[(0, 1)]), (0.0, 0.0));
    }

    #[test]
    fn constant_error_integrates() {
        let g = Gains::diagonal([1.0; 2], [0.0; 2], [2.0; 2], [0.0; 2]);
        let mut c = CascadeController::new(g, 0.01, ControllerClass::Px4);
        let mut u = Vec2::zeros();
        for _ in 0..100 {
            u = c.step_inner(Vec2::new(1.0, -0.5), Vec2::zeros()).u;
        }
        // K_I * Ts * e * 100 steps = 2 * 0.01 * 1 * 100
        assert!((u[0] - 2.0).abs() < 1e-12 && (u[1] + 1.0).abs() < 1e-12);
    }

    #[test]
    fn proportional_step_and_cross_term() {
        let mut g = Gains::diagonal([1.0; 2], [0.5; 2], [0.0; 2], [0.0; 2]);
        g.inner_p[(0, 1)] = 0.25; // roll moment from a pitch-rate error
        let mut c = CascadeController::new(g, 0.01, ControllerClass::Px4);
        let out = c.step_inner(Vec2::new(0.0, 2.0), Vec2::zeros());
        assert!((out.u[0] - 0.5).abs() < 1e-15 && (out.u[1] - 1.0).abs() < 1e-15);
    }

    /// A full MIMO gain set with every entry non-zero.
    fn full_gains() -> Gains {
        Gains {
            outer_p: Mat2::new(6.0, 0.3, -0.2, 5.5),
            inner_p: Mat2::new(0.15, 0.01, -0.02, 0.13),
            inner_i: Mat2::new(0.2, -0.03, 0.02, 0.25),
            inner_d: Mat2::new(0.003, 0.0004, -0.0003, 0.0025),
        }
    }

    /// Deterministic test signals: a sum of sines per axis.
    fn signal(k: usize, a: f64, w: f64, phase: f64) -> Vec2 {
        let t = k as f64 * 0.004;
        Vec2::new(
            a * (w * t + phase).sin(),
            0.7 * a * (1.3 * w * t - phase).cos(),
        )
    }

    /// The position form `u = u₀ + K_P e + K_I Ts Σe + D` written on its own (D = −K_D Δy/Ts for
    /// PX4, +K_D Δe/Ts for ArduPilot), with the same zero past.
    fn position_form(g: &Gains, class: ControllerClass, es: &[Vec2], ys: &[Vec2]) -> Vec<Vec2> {
        let ts = 0.004;
        let mut sum = Vec2::zeros();
        let (mut e1, mut y1) = (Vec2::zeros(), Vec2::zeros());
        let mut out = Vec::new();
        for (e, y) in es.iter().zip(ys) {
            sum += e;
            let d = match class {
                ControllerClass::Px4 => -(g.inner_d * (y - y1)) / ts,
                ControllerClass::Ardupilot => g.inner_d * (e - e1) / ts,
            };
            out.push(g.inner_p * e + g.inner_i * sum * ts + d);
            (e1, y1) = (*e, *y);
        }
        out
    }

    #[test]
    fn without_saturation_it_is_the_method_velocity_form_and_the_position_form() {
        let g = full_gains();
        for class in [ControllerClass::Px4, ControllerClass::Ardupilot] {
            let n = 2000;
            let sp: Vec<Vec2> = (0..n).map(|k| signal(k, 0.3, 3.0, 0.2)).collect();
            let ys: Vec<Vec2> = (0..n).map(|k| signal(k, 0.8, 11.0, 1.0)).collect();
            let mut c = CascadeController::new(g, 0.004, class).with_limit(1.0);
            let mut free = CascadeController::new(g, 0.004, class);
            // METHOD §3 written out: u(t) = u(t−1) + K_P Δe + K_I Ts e ∓ K_D Δ²(y or e)/Ts
            let (mut u, mut e1, mut e2, mut y1, mut y2) = (
                Vec2::zeros(),
                Vec2::zeros(),
                Vec2::zeros(),
                Vec2::zeros(),
                Vec2::zeros(),
            );
            let mut es = Vec::new();
            let mut outs = Vec::new();
            for k in 0..n {
                let out = c.step_inner(sp[k], ys[k]);
                assert!(
                    out.saturated == [false; 2] && out.u.abs().max() < 1.0,
                    "saturated at {k}"
                );
                assert_eq!(out.u, free.step_inner(sp[k], ys[k]).u);
                assert_eq!(out.cmd, out.u);
                let e = sp[k] - ys[k];
                let d = match class {
                    ControllerClass::Px4 => -(g.inner_d * (ys[k] - 2.0 * y1 + y2)) / 0.004,
                    ControllerClass::Ardupilot => g.inner_d * (e - 2.0 * e1 + e2) / 0.004,
                };
                u += g.inner_p * (e - e1) + g.inner_i * e * 0.004 + d;
                assert!(
                    (out.u - u).abs().max() < 1e-12,
                    "{class:?} {k}: {} vs {u}",
                    out.u
                );
                (e2, e1, y2, y1) = (e1, e, y1, ys[k]);
                es.push(e);
                outs.push(out.u);
            }
            let pos = position_form(&g, class, &es, &ys);
            let worst = outs
                .iter()
                .zip(&pos)
                .map(|(a, b)| (a - b).abs().max())
                .fold(0.0, f64::max);
            assert!(worst < 1e-12, "{class:?}: position form differs by {worst}");
        }
    }

    #[test]
    fn a_saturated_kick_leaves_no_residue() {
        // P and D only: after a clamped set-point kick the output is the unlimited controller's
        for class in [ControllerClass::Px4, ControllerClass::Ardupilot] {
            let mut g = full_gains();
            g.inner_i = Mat2::zeros();
            let mut lim = CascadeController::new(g, 0.004, class).with_limit(0.5);
            let mut free = CascadeController::new(g, 0.004, class);
            let mut seen = false;
            for k in 0..500 {
                let sp = if (100..160).contains(&k) {
                    Vec2::new(8.0, -6.0)
                } else {
                    Vec2::zeros()
                };
                let y = signal(k, 0.2, 7.0, 0.0);
                let a = lim.step_inner(sp, y);
                let b = free.step_inner(sp, y);
                seen |= a.saturated[0];
                assert_eq!(a.u, b.u, "{class:?} step {k}");
                assert_eq!(a.cmd, b.u.map(|x| x.clamp(-0.5, 0.5)));
            }
            assert!(seen, "the test must saturate");
        }
    }

    #[test]
    fn conditional_integration_stops_windup() {
        let g = Gains::diagonal([1.0; 2], [0.1; 2], [5.0; 2], [0.0; 2]);
        let mut c = CascadeController::new(g, 0.004, ControllerClass::Px4).with_limit(1.0);
        // a large error held for 2 s saturates the output; then the error reverses
        let mut last = Vec2::zeros();
        for _ in 0..500 {
            last = c.step_inner(Vec2::new(1.0, -1.0), Vec2::zeros()).u;
        }
        // the integral stopped at the limit: within one increment below it
        let inc = 5.0 * 0.004;
        assert!(last[0] <= 1.0 && last[0] > 1.0 - inc, "{last}");
        assert!(last[1] >= -1.0 && last[1] < -1.0 + inc, "{last}");
        // reversing the error leaves saturation at once (a wound-up integral would need ~2 s)
        let out = c.step_inner(Vec2::new(-1.0, 1.0), Vec2::zeros());
        assert!(out.cmd[0] < 1.0 && out.cmd[1] > -1.0, "{:?}", out.cmd);
        // an excitation that saturates the mixer also stops the integral in its direction
        let mut c = CascadeController::new(g, 0.004, ControllerClass::Px4).with_limit(1.0);
        for _ in 0..10 {
            let out = c.step_inner_excited(Vec2::new(0.5, 0.0), Vec2::zeros(), Vec2::new(1.2, 0.0));
            assert!(out.saturated[0] && !out.saturated[1]);
            assert_eq!(out.cmd[0], 1.0);
            assert_eq!(out.u[0], 0.05); // K_P e only: no integral while pushed into the limit
        }
    }
}
