//! The controller class of METHOD §3 (paper Fig. 4): an outer P on the attitude error and an
//! inner PID on the rate error, 2x2 gain matrices (row = output axis, column = error axis), in
//! velocity form with a backward-Euler integral. Two inner forms: derivative on the measurement
//! (PX4 and the paper) or on the error (ArduPilot).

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

/// A 2x2 matrix as the row-major nested array of the JSON interface.
pub fn mat_to_rows(m: &Mat2) -> [[f64; 2]; 2] {
    [[m[(0, 0)], m[(0, 1)]], [m[(1, 0)], m[(1, 1)]]]
}

/// A row-major nested array as a 2x2 matrix.
pub fn rows_to_mat(r: [[f64; 2]; 2]) -> Mat2 {
    Mat2::new(r[0][0], r[0][1], r[1][0], r[1][1])
}

/// The cascaded attitude controller running in discrete time.
#[derive(Clone, Debug)]
pub struct CascadeController {
    /// Gains.
    pub gains: Gains,
    /// Sample time, s.
    pub ts: f64,
    /// Derivative form.
    pub class: ControllerClass,
    u_prev: Vec2,
    e_prev: Vec2,
    e_prev2: Vec2,
    y_prev: Vec2,
    y_prev2: Vec2,
    started: bool,
}

/// One step's outputs.
#[derive(Clone, Copy, Debug)]
pub struct ControlOutput {
    /// Rate set-point (outer output), rad/s.
    pub rate_sp: Vec2,
    /// Inner controller output (moment, before any excitation is added).
    pub u: Vec2,
}

impl CascadeController {
    /// A controller at rest (all past signals 0, as `--initial zero`).
    pub fn new(gains: Gains, ts: f64, class: ControllerClass) -> CascadeController {
        CascadeController {
            gains,
            ts,
            class,
            u_prev: Vec2::zeros(),
            e_prev: Vec2::zeros(),
            e_prev2: Vec2::zeros(),
            y_prev: Vec2::zeros(),
            y_prev2: Vec2::zeros(),
            started: false,
        }
    }

    /// Starts from a trim: past output `u0`, past rate `y0`, zero past error (a hover).
    pub fn with_trim(mut self, u0: Vec2, y0: Vec2) -> CascadeController {
        self.u_prev = u0;
        self.y_prev = y0;
        self.y_prev2 = y0;
        self.started = true;
        self
    }

    /// One control step: attitude set-point, measured attitude, measured rate → rate set-point
    /// and moment. `u_applied_prev` lets the caller feed back the moment actually applied at the
    /// previous step (controller output plus excitation, or saturated); pass None to use the
    /// controller's own last output.
    ///
    /// `u(t) = u(t−1) + K_P Δe(t) + K_I Ts e(t) − K_D Δ²y(t)/Ts` (PX4) or `+ K_D Δ²e(t)/Ts` (ArduPilot).
    pub fn step(&mut self, att_sp: Vec2, att: Vec2, rate: Vec2) -> ControlOutput {
        let g = &self.gains;
        let rate_sp = g.outer_p * (att_sp - att);
        self.step_inner(rate_sp, rate)
    }

    /// The inner loop alone, given a rate set-point.
    pub fn step_inner(&mut self, rate_sp: Vec2, rate: Vec2) -> ControlOutput {
        let g = &self.gains;
        let ts = self.ts;
        let e = rate_sp - rate;
        if !self.started {
            self.started = true;
        }
        let d_term = match self.class {
            ControllerClass::Px4 => -(g.inner_d * (rate - 2.0 * self.y_prev + self.y_prev2)) / ts,
            ControllerClass::Ardupilot => g.inner_d * (e - 2.0 * self.e_prev + self.e_prev2) / ts,
        };
        let u = self.u_prev + g.inner_p * (e - self.e_prev) + g.inner_i * e * ts + d_term;
        self.u_prev = u;
        self.e_prev2 = self.e_prev;
        self.e_prev = e;
        self.y_prev2 = self.y_prev;
        self.y_prev = rate;
        ControlOutput { rate_sp, u }
    }

    /// Replaces the remembered last output (anti-windup on saturation, or to include an
    /// excitation the plant actually received).
    pub fn set_last_output(&mut self, u: Vec2) {
        self.u_prev = u;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
