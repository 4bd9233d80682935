//! The vehicle: an ADAM-0-like quadrotor's rigid-body attitude dynamics ([`Vehicle`], the
//! parameters, every one with a documented default and loadable from a TOML file) and the
//! integrated plant ([`Plant`]: Euler's equations with a full inertia tensor, the gyroscopic term
//! ω × Jω, aerodynamic rate damping, a first-order moment lag, moment saturation and ZYX Euler
//! kinematics, integrated by RK4 with sub-steps).
//!
//! Conventions: body axes x forward, y right, z down; ω = (p, q, r) in rad/s; attitude as ZYX
//! Euler angles (φ roll, ϑ pitch, ψ yaw) in rad. Moments are normalised (1 = the largest the
//! mixer can give on that axis) until [`Vehicle::moment_scale`] turns them into N·m.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::SimError;

/// The symmetric inertia tensor J about the centre of mass, body axes, kg·m².
///
/// The entries are those of the tensor itself (`J = [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]`),
/// so a product of inertia `I_xy = ∫xy dm` appears here as `xy = −I_xy`. The defaults put the
/// off-diagonal terms at 10 % of the geometric mean of the two diagonal terms they couple, as the
/// paper's simulation does (§4.1): roll and pitch are then no longer principal axes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Inertia {
    /// J_xx (roll), kg·m². Default 0.0185.
    pub xx: f64,
    /// J_yy (pitch), kg·m². Default 0.0205.
    pub yy: f64,
    /// J_zz (yaw), kg·m². Default 0.0340.
    pub zz: f64,
    /// J_xy, kg·m². Default 0.1·√(J_xx J_yy) = 0.00195.
    pub xy: f64,
    /// J_xz, kg·m². Default 0.1·√(J_xx J_zz) = 0.00251.
    pub xz: f64,
    /// J_yz, kg·m². Default 0.1·√(J_yy J_zz) = 0.00264.
    pub yz: f64,
}

impl Default for Inertia {
    fn default() -> Inertia {
        Inertia {
            xx: 0.0185,
            yy: 0.0205,
            zz: 0.0340,
            xy: 0.00195,
            xz: 0.00251,
            yz: 0.00264,
        }
    }
}

impl Inertia {
    /// The tensor as a matrix.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.xx, self.xy, self.xz, self.xy, self.yy, self.yz, self.xz, self.yz, self.zz,
        )
    }

    /// The same diagonal with every off-diagonal term 0 (principal body axes).
    pub fn principal(&self) -> Inertia {
        Inertia {
            xy: 0.0,
            xz: 0.0,
            yz: 0.0,
            ..*self
        }
    }
}

/// White Gaussian sensor noise added to what the controller measures (and what is logged).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Noise {
    /// Standard deviation on each Euler angle, rad. Default 0.0015 (0.086°).
    pub angle: f64,
    /// Standard deviation on each body rate, rad/s. Default 0.01.
    pub rate: f64,
}

impl Default for Noise {
    fn default() -> Noise {
        Noise {
            angle: 0.0015,
            rate: 0.01,
        }
    }
}

/// The state at the start of the flight.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Initial {
    /// Euler angles `[roll, pitch, yaw]`, rad. Default 0 (level hover).
    pub attitude: [f64; 3],
    /// Body rates `[p, q, r]`, rad/s. Default 0.
    pub rates: [f64; 3],
}

/// Every parameter of the simulated vehicle. `Vehicle::default()` is the ADAM-0-like quadrotor
/// (1.45 kg, 500 mm frame, 250 Hz control) that the Table 1 baseline gains fly with a rate-loop
/// crossover near 20 rad/s. A TOML vehicle file sets any subset of these fields (the rest keep
/// their defaults); an unknown field is an error, so a typo cannot pass silently.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Vehicle {
    /// A label for reports. Default `"ADAM-0-like quadrotor (1.45 kg, 500 mm)"`.
    pub name: String,
    /// Control (and logging) sample time, s. Default 0.004 (250 Hz).
    pub ts: f64,
    /// RK4 integration sub-steps per control sample. Default 4 (1 ms steps).
    pub substeps: u32,
    /// Inertia tensor, kg·m².
    pub inertia: Inertia,
    /// N·m per unit of normalised moment, `[roll, pitch, yaw]`. Default `[3.1, 3.1, 0.35]`
    /// (four ~8 N rotors at 0.177 m lever arms in an X frame give ±2.8-3.1 N·m on roll/pitch; the
    /// rotor drag torque gives about a tenth of that on yaw).
    pub moment_scale: [f64; 3],
    /// Saturation of the normalised moment command on every axis. Default 1.0.
    pub moment_limit: f64,
    /// Time constant of the first-order lag between the command and the moment the rotors
    /// produce (motor and propeller spin-up), s. Default 0.02. 0 means no lag.
    pub moment_lag: f64,
    /// Aerodynamic rate damping, N·m per (rad/s), `[roll, pitch, yaw]`. Default
    /// `[0.03, 0.03, 0.02]` (a pole near 1.6 rad/s on roll).
    pub damping: [f64; 3],
    /// A constant disturbance moment (centre-of-mass offset, a bent arm), N·m, `[roll, pitch,
    /// yaw]`. Default 0.
    pub moment_bias: [f64; 3],
    /// Sensor noise.
    pub noise: Noise,
    /// Initial state.
    pub initial: Initial,
}

impl Default for Vehicle {
    fn default() -> Vehicle {
        Vehicle {
            name: "ADAM-0-like quadrotor (1.45 kg, 500 mm)".to_string(),
            ts: 0.004,
            substeps: 4,
            inertia: Inertia::default(),
            moment_scale: [3.1, 3.1, 0.35],
            moment_limit: 1.0,
            moment_lag: 0.02,
            damping: [0.03, 0.03, 0.02],
            moment_bias: [0.0; 3],
            noise: Noise::default(),
            initial: Initial::default(),
        }
    }
}

/// The largest |roll| or |pitch| the simulation accepts, rad (80°): beyond it the attitude
/// controller has lost the vehicle, and ZYX Euler angles approach their singularity at 90°.
pub const MAX_TILT: f64 = 80.0 * std::f64::consts::PI / 180.0;

impl Vehicle {
    /// The default vehicle with the sensor noise switched off.
    pub fn noiseless() -> Vehicle {
        Vehicle {
            noise: Noise {
                angle: 0.0,
                rate: 0.0,
            },
            ..Vehicle::default()
        }
    }

    /// Parses a TOML vehicle file's text (fields not given keep their defaults); `path` is used in
    /// messages only. The result is validated.
    ///
    /// # Errors
    /// [`SimError::VehicleFile`] for TOML syntax, an unknown field or a wrong type (with the line
    /// the parser reports); [`SimError::InvalidVehicle`] for a value out of range.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Vehicle, SimError> {
        let v: Vehicle = toml::from_str(text).map_err(|e| SimError::VehicleFile {
            path: path.to_path_buf(),
            message: e.to_string().trim_end().to_string(),
        })?;
        v.validate()?;
        Ok(v)
    }

    /// Reads and validates a TOML vehicle file.
    ///
    /// # Errors
    /// [`SimError::Io`] when the file cannot be read, otherwise as [`Vehicle::from_toml_str`].
    pub fn read(path: &Path) -> Result<Vehicle, SimError> {
        let text = std::fs::read_to_string(path).map_err(|error| SimError::Io {
            path: PathBuf::from(path),
            error,
        })?;
        Vehicle::from_toml_str(&text, path)
    }

    /// The vehicle as TOML text (every field, for a user to start a vehicle file from).
    ///
    /// # Errors
    /// Never for a `Vehicle` built from finite numbers; a serialiser error otherwise.
    pub fn to_toml_string(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }

    /// Checks every parameter's range.
    ///
    /// # Errors
    /// [`SimError::InvalidVehicle`] naming the first field out of range and what it must be.
    pub fn validate(&self) -> Result<(), SimError> {
        if !pos(self.ts) || self.ts > 0.1 {
            return bad("ts", self.ts, "a sample time in (0, 0.1] s");
        }
        if self.substeps == 0 || self.substeps > 1000 {
            return bad("substeps", self.substeps, "an integer in 1..=1000");
        }
        self.validate_inertia()?;
        self.validate_moments()?;
        let checks = [
            (
                "noise.angle",
                self.noise.angle,
                "a standard deviation ≥ 0 rad",
            ),
            (
                "noise.rate",
                self.noise.rate,
                "a standard deviation ≥ 0 rad/s",
            ),
        ];
        for (field, x, need) in checks {
            if !nonneg(x) {
                return bad(field, x, need);
            }
        }
        self.validate_initial()
    }

    /// The inertia tensor: a positive diagonal, finite products, positive definite.
    fn validate_inertia(&self) -> Result<(), SimError> {
        let j = &self.inertia;
        let diagonal = [
            ("inertia.xx", j.xx),
            ("inertia.yy", j.yy),
            ("inertia.zz", j.zz),
        ];
        for (name, x) in diagonal {
            if !pos(x) {
                return bad(name, x, "a positive moment of inertia in kg·m²");
            }
        }
        let products = [
            ("inertia.xy", j.xy),
            ("inertia.xz", j.xz),
            ("inertia.yz", j.yz),
        ];
        for (name, x) in products {
            if !x.is_finite() {
                return bad(name, x, "a finite number in kg·m²");
            }
        }
        if j.matrix().cholesky().is_none() {
            return bad(
                "inertia",
                format!("{:?}", [j.xx, j.yy, j.zz, j.xy, j.xz, j.yz]),
                "a positive-definite tensor (off-diagonal terms too large for the diagonal)",
            );
        }
        Ok(())
    }

    /// The moment path: scales, limit, lag, damping and bias.
    fn validate_moments(&self) -> Result<(), SimError> {
        for (i, x) in self.moment_scale.iter().enumerate() {
            if !pos(*x) {
                let field = ["moment_scale[0]", "moment_scale[1]", "moment_scale[2]"][i];
                return bad(field, x, "a positive N·m per unit moment");
            }
        }
        if !pos(self.moment_limit) {
            return bad(
                "moment_limit",
                self.moment_limit,
                "a positive normalised moment (1 = the mixer's maximum)",
            );
        }
        if !nonneg(self.moment_lag) || self.moment_lag > 1.0 {
            return bad("moment_lag", self.moment_lag, "a time constant in [0, 1] s");
        }
        for (i, x) in self.damping.iter().enumerate() {
            if !nonneg(*x) {
                let field = ["damping[0]", "damping[1]", "damping[2]"][i];
                return bad(field, x, "a non-negative N·m per (rad/s)");
            }
        }
        for (i, x) in self.moment_bias.iter().enumerate() {
            if !x.is_finite() {
                let field = ["moment_bias[0]", "moment_bias[1]", "moment_bias[2]"][i];
                return bad(field, x, "a finite moment in N·m");
            }
        }
        Ok(())
    }

    /// The initial state: a tilt within ±80°, finite yaw and rates.
    fn validate_initial(&self) -> Result<(), SimError> {
        let [phi, theta, psi] = self.initial.attitude;
        if !(phi.is_finite() && phi.abs() < MAX_TILT) {
            return bad(
                "initial.attitude[0]",
                phi,
                "a roll angle within ±80° (±1.396 rad)",
            );
        }
        if !(theta.is_finite() && theta.abs() < MAX_TILT) {
            return bad(
                "initial.attitude[1]",
                theta,
                "a pitch angle within ±80° (±1.396 rad)",
            );
        }
        if !psi.is_finite() {
            return bad("initial.attitude[2]", psi, "a finite yaw angle in rad");
        }
        for (i, x) in self.initial.rates.iter().enumerate() {
            if !x.is_finite() {
                let field = ["initial.rates[0]", "initial.rates[1]", "initial.rates[2]"][i];
                return bad(field, x, "a finite rate in rad/s");
            }
        }
        Ok(())
    }
}

/// The refusal of a vehicle field: its name, its value, what it must be.
fn bad(field: &'static str, value: impl ToString, need: &'static str) -> Result<(), SimError> {
    Err(SimError::InvalidVehicle {
        field,
        value: value.to_string(),
        need,
    })
}

fn pos(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

fn nonneg(x: f64) -> bool {
    x.is_finite() && x >= 0.0
}

/// The integrated state of the plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State {
    /// ZYX Euler angles (φ, ϑ, ψ), rad.
    pub attitude: Vector3<f64>,
    /// Body rates (p, q, r), rad/s.
    pub rates: Vector3<f64>,
    /// The normalised moment the rotors produce now (the lag's output).
    pub moment: Vector3<f64>,
}

impl State {
    fn axpy(&self, h: f64, d: &State) -> State {
        State {
            attitude: self.attitude + d.attitude * h,
            rates: self.rates + d.rates * h,
            moment: self.moment + d.moment * h,
        }
    }
}

/// The rigid-body plant, integrated between control samples with the command held.
///
/// `J ω̇ = S m + b − ω × (J ω) − D ω`, `τ_m ṁ = sat(u) − m`, and the ZYX kinematics
/// `φ̇ = p + tanϑ (q sinφ + r cosφ)`, `ϑ̇ = q cosφ − r sinφ`, `ψ̇ = (q sinφ + r cosφ) / cosϑ`,
/// with S = diag(moment_scale), D = diag(damping), b = moment_bias, u the normalised command.
#[derive(Clone, Debug)]
pub struct Plant {
    j: Matrix3<f64>,
    j_inv: Matrix3<f64>,
    scale: Vector3<f64>,
    damping: Vector3<f64>,
    bias: Vector3<f64>,
    lag: f64,
    limit: f64,
    /// The current state.
    pub state: State,
}

impl Plant {
    /// The plant of a vehicle, at its initial state.
    ///
    /// # Errors
    /// [`SimError::InvalidVehicle`] when a parameter is out of range.
    pub fn new(v: &Vehicle) -> Result<Plant, SimError> {
        v.validate()?;
        let j = v.inertia.matrix();
        let j_inv = j.try_inverse().ok_or(SimError::InvalidVehicle {
            field: "inertia",
            value: format!("{j:?}"),
            need: "an invertible tensor",
        })?;
        Ok(Plant {
            j,
            j_inv,
            scale: Vector3::from(v.moment_scale),
            damping: Vector3::from(v.damping),
            bias: Vector3::from(v.moment_bias),
            lag: v.moment_lag,
            limit: v.moment_limit,
            state: State {
                attitude: Vector3::from(v.initial.attitude),
                rates: Vector3::from(v.initial.rates),
                moment: Vector3::zeros(),
            },
        })
    }

    /// The command clamped to the saturation limit, per axis.
    pub fn saturate(&self, u: Vector3<f64>) -> Vector3<f64> {
        u.map(|x| x.clamp(-self.limit, self.limit))
    }

    /// The state's time derivative with the (already saturated) command `u` held.
    pub fn derivative(&self, s: &State, u: &Vector3<f64>) -> State {
        let w = s.rates;
        let moment_nm = self.scale.component_mul(&s.moment) + self.bias;
        let gyro = w.cross(&(self.j * w));
        let w_dot = self.j_inv * (moment_nm - gyro - self.damping.component_mul(&w));
        let (sphi, cphi) = s.attitude[0].sin_cos();
        let (sth, cth) = s.attitude[1].sin_cos();
        let a = w[1] * sphi + w[2] * cphi;
        let att_dot = Vector3::new(w[0] + a * sth / cth, w[1] * cphi - w[2] * sphi, a / cth);
        let m_dot = if self.lag > 0.0 {
            (u - s.moment) / self.lag
        } else {
            Vector3::zeros()
        };
        State {
            attitude: att_dot,
            rates: w_dot,
            moment: m_dot,
        }
    }

    /// Advances the state by `dt` seconds in `substeps` RK4 steps with the command `u` held
    /// (saturated here first). Without a lag the moment jumps to the command at once.
    pub fn step(&mut self, u: Vector3<f64>, dt: f64, substeps: u32) {
        let u = self.saturate(u);
        if self.lag <= 0.0 {
            self.state.moment = u;
        }
        let n = substeps.max(1);
        let h = dt / f64::from(n);
        for _ in 0..n {
            let s = self.state;
            let k1 = self.derivative(&s, &u);
            let k2 = self.derivative(&s.axpy(h / 2.0, &k1), &u);
            let k3 = self.derivative(&s.axpy(h / 2.0, &k2), &u);
            let k4 = self.derivative(&s.axpy(h, &k3), &u);
            self.state = State {
                attitude: s.attitude
                    + (k1.attitude + 2.0 * k2.attitude + 2.0 * k3.attitude + k4.attitude)
                        * (h / 6.0),
                rates: s.rates
                    + (k1.rates + 2.0 * k2.rates + 2.0 * k3.rates + k4.rates) * (h / 6.0),
                moment: s.moment
                    + (k1.moment + 2.0 * k2.moment + 2.0 * k3.moment + k4.moment) * (h / 6.0),
            };
        }
    }

    /// Rotational kinetic energy `½ ωᵀ J ω`, J.
    pub fn kinetic_energy(&self) -> f64 {
        0.5 * self.state.rates.dot(&(self.j * self.state.rates))
    }

    /// Angular momentum in body axes `J ω`, kg·m²/s (its norm is conserved without moments).
    pub fn angular_momentum(&self) -> Vector3<f64> {
        self.j * self.state.rates
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_off_diagonals_are_ten_percent() {
        let j = Inertia::default();
        assert!((j.xy / (j.xx * j.yy).sqrt() - 0.1).abs() < 0.002);
        assert!((j.xz / (j.xx * j.zz).sqrt() - 0.1).abs() < 0.002);
        assert!((j.yz / (j.yy * j.zz).sqrt() - 0.1).abs() < 0.002);
    }

    #[test]
    fn toml_round_trip_and_partial_file() {
        let v = Vehicle::default();
        let text = v.to_toml_string().unwrap();
        let back = Vehicle::from_toml_str(&text, Path::new("v.toml")).unwrap();
        assert_eq!(back, v);
        let partial = "moment_lag = 0.0\n[noise]\nrate = 0.0\n";
        let p = Vehicle::from_toml_str(partial, Path::new("p.toml")).unwrap();
        assert_eq!(p.moment_lag, 0.0);
        assert_eq!(p.noise.rate, 0.0);
        assert_eq!(p.noise.angle, Noise::default().angle);
        assert_eq!(p.inertia, Inertia::default());
    }

    #[test]
    fn toml_errors_name_the_problem() {
        let e = Vehicle::from_toml_str("moment_lagg = 0.1\n", Path::new("v.toml")).unwrap_err();
        assert!(e.to_string().contains("moment_lagg"), "{e}");
        let e = Vehicle::from_toml_str("ts = -1.0\n", Path::new("v.toml")).unwrap_err();
        assert!(
            matches!(e, SimError::InvalidVehicle { field: "ts", .. }),
            "{e}"
        );
        let e = Vehicle::from_toml_str("[inertia]\nxy = 0.5\n", Path::new("v.toml")).unwrap_err();
        assert!(
            matches!(
                e,
                SimError::InvalidVehicle {
                    field: "inertia",
                    ..
                }
            ),
            "{e}"
        );
        let e = Vehicle::from_toml_str("ts = \"fast\"\n", Path::new("v.toml")).unwrap_err();
        assert!(matches!(e, SimError::VehicleFile { .. }), "{e}");
    }

    #[test]
    fn saturation_clamps_each_axis() {
        let p = Plant::new(&Vehicle::default()).unwrap();
        let u = p.saturate(Vector3::new(3.0, -0.5, -7.0));
        assert_eq!(u, Vector3::new(1.0, -0.5, -1.0));
    }
}
