//! The flight simulator (`vrft sim`): a rigid-body attitude model of an ADAM-0-like quadrotor
//! ([`vehicle`]) flown by the controller of METHOD §3 with any gains, through the identification
//! and doublet experiments ([`experiment`]), recorded as the canonical signals of METHOD §1.
//!
//! ```
//! use vrft::sim::{simulate, Experiment, Vehicle};
//! use vrft::vrft::Gains;
//! let rec = simulate(&Vehicle::default(), &Gains::baseline(), &Experiment::doublet(), 7).unwrap();
//! assert_eq!(rec.ts, 0.004);
//! ```
//!
//! Timing (METHOD §1): row k holds the measurements at t_k, the set-points computed from them,
//! and the command sent at t_k, which the plant holds over [t_k, t_k + Ts); so y(k+1) is the
//! first measurement that depends on cmd(k). `*_cmd` is what the plant receives: controller
//! output plus excitation, saturated at the vehicle's moment limit.
//!
//! Random numbers come from a seeded xoshiro256** generator ([`Rng`]), so a run is a pure
//! function of the vehicle, gains, experiment and seed.

pub mod experiment;
pub mod pilot;
pub mod validation;
pub mod vehicle;

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::Deserialize;

pub use experiment::{Chirp, Doublet, Experiment, ExperimentKind, Inputs, Prbs, Segment, Step};
pub use vehicle::{Inertia, Noise, Plant, State, Vehicle, YawHold};

use crate::signals::{angle_error, wrap_pi, Channel, Signals};
use crate::vrft::controller::{
    mat_to_rows, rows_to_mat, CascadeController, ControllerClass, Gains, Vec2,
};

/// Why a simulation could not be run or did not finish.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A file could not be read.
    #[error("cannot read `{path}`: {error}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause (in the message; not chained, so it prints once).
        error: std::io::Error,
    },
    /// A vehicle file is not valid TOML for [`Vehicle`].
    #[error("`{path}` is not a valid vehicle file: {message} (see docs/sim.md for the fields)")]
    VehicleFile {
        /// File.
        path: PathBuf,
        /// The TOML parser's message (it names the line and the field).
        message: String,
    },
    /// A vehicle parameter is out of range.
    #[error("vehicle parameter `{field}` = {value}: must be {need}")]
    InvalidVehicle {
        /// The field, as in the TOML file.
        field: &'static str,
        /// The value given.
        value: String,
        /// What it must be.
        need: &'static str,
    },
    /// An experiment parameter is out of range.
    #[error("invalid experiment: {0}")]
    InvalidExperiment(String),
    /// A gain is NaN or infinite.
    #[error("gain {name} is not finite ({value})")]
    InvalidGains {
        /// Which gain, e.g. `inner_p[0][1]`.
        name: String,
        /// Its value.
        value: f64,
    },
    /// The closed loop lost the vehicle.
    #[error("the closed loop diverged at t = {time:.3} s ({what}): these gains do not fly this vehicle stably")]
    Diverged {
        /// Vehicle clock when it was detected, s.
        time: f64,
        /// What went out of bounds.
        what: String,
    },
}

/// A seeded pseudo-random generator: xoshiro256** (Blackman and Vigna, 2018) seeded through
/// SplitMix64, with Box-Muller normal deviates. Not for cryptography.
#[derive(Clone, Debug)]
pub struct Rng {
    s: [u64; 4],
    spare: Option<f64>,
}

/// One SplitMix64 step: advances `x` and returns the next output.
pub fn splitmix64(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Rng {
    /// A generator whose state is four SplitMix64 outputs from `seed`.
    pub fn new(seed: u64) -> Rng {
        let mut x = seed;
        let s = [
            splitmix64(&mut x),
            splitmix64(&mut x),
            splitmix64(&mut x),
            splitmix64(&mut x),
        ];
        Rng { s, spare: None }
    }

    /// An independent stream `stream` of a seed (one for noise, one for the PRBS, …).
    pub fn stream(seed: u64, stream: u64) -> Rng {
        let mut x = stream;
        Rng::new(seed ^ splitmix64(&mut x))
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let out = s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        out
    }

    /// Uniform on [0, 1), 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box-Muller; the second deviate of each pair is kept for the next call).
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let u1 = 1.0 - self.uniform(); // (0, 1]: ln is finite
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * std::f64::consts::PI * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

const NOISE_STREAM: u64 = 1;
const EXPERIMENT_STREAM: u64 = 2;

/// Simulates a flight with the PX4-form controller (derivative on the measured rate, the
/// paper's): see [`simulate_with`].
///
/// # Errors
/// As [`simulate_with`].
pub fn simulate(
    vehicle: &Vehicle,
    gains: &Gains,
    experiment: &Experiment,
    seed: u64,
) -> Result<Signals, SimError> {
    simulate_with(vehicle, gains, ControllerClass::Px4, experiment, seed)
}

/// Simulates a flight: the cascade of METHOD §3 with `gains` (inner form `class`) holds roll and
/// pitch on the experiment's set-points while its excitation is added at the mixer; a yaw hold
/// loop keeps the heading. Returns the canonical record, time starting at the experiment's
/// `start_time`, sample time `vehicle.ts`.
///
/// Each sample k: measure (state + white noise), run the controller (which remembers its
/// unclamped output and integrates conditionally while the mixer saturates: the anti-windup of
/// [`CascadeController`]), add the excitation, saturate, log, then integrate the plant over one
/// sample with that command held.
///
/// # Errors
/// [`SimError::InvalidVehicle`], [`SimError::InvalidExperiment`] or [`SimError::InvalidGains`]
/// for bad parameters; [`SimError::Diverged`] when |roll| or |pitch| passes 80° or the state
/// stops being finite (the gains do not stabilise the vehicle).
pub fn simulate_with(
    vehicle: &Vehicle,
    gains: &Gains,
    class: ControllerClass,
    experiment: &Experiment,
    seed: u64,
) -> Result<Signals, SimError> {
    vehicle.validate()?;
    check_gains(gains)?;
    let inputs = experiment.inputs(vehicle.ts, &mut experiment_rng(seed))?;
    simulate_inputs(vehicle, gains, class, &inputs, experiment.start_time, seed)
}

/// The generator [`simulate_with`] draws an experiment's random sequences from (so a caller that
/// changes the inputs, e.g. [`pilot::Pilot::apply`], keeps the same PRBS).
pub fn experiment_rng(seed: u64) -> Rng {
    Rng::stream(seed, EXPERIMENT_STREAM)
}

/// Simulates a flight on given per-sample inputs (set-points and mixer excitations), as
/// [`simulate_with`] does for an experiment's; the record's clock starts at `start_time`.
///
/// # Errors
/// As [`simulate_with`]; [`SimError::InvalidExperiment`] when the inputs are longer than
/// [`experiment::MAX_SAMPLES`], their four series differ in length or hold non-finite values.
pub fn simulate_inputs(
    vehicle: &Vehicle,
    gains: &Gains,
    class: ControllerClass,
    inputs: &Inputs,
    start_time: f64,
    seed: u64,
) -> Result<Signals, SimError> {
    vehicle.validate()?;
    check_gains(gains)?;
    let ts = vehicle.ts;
    let n = inputs.len();
    check_inputs(inputs, start_time)?;
    let mut noise = Rng::stream(seed, NOISE_STREAM);
    let mut plant = Plant::new(vehicle)?;
    let mut ctl = CascadeController::new(*gains, ts, class).with_limit(vehicle.moment_limit);
    let mut sig = Signals::zeros_with_yaw(n, ts, start_time);
    let lim = vehicle.moment_limit;
    let (sa, sr) = (vehicle.noise.angle, vehicle.noise.rate);
    let yaw = vehicle.yaw_hold;
    for k in 0..n {
        let st = plant.state;
        let att = st.attitude + Vector3::new(noise.normal(), noise.normal(), noise.normal()) * sa;
        let rate = st.rates + Vector3::new(noise.normal(), noise.normal(), noise.normal()) * sr;
        let att_sp = Vec2::new(inputs.att_sp[0][k], inputs.att_sp[1][k]);
        let exc = Vec2::new(inputs.exc[0][k], inputs.exc[1][k]);
        let out = ctl.step_excited(
            att_sp,
            Vec2::new(att[0], att[1]),
            Vec2::new(rate[0], rate[1]),
            exc,
        );
        let cmd = out.cmd;
        let (heading, heading_sp) = (wrap_pi(att[2]), 0.0);
        let yaw_rate_sp = yaw.angle_p * angle_error(heading_sp, heading);
        let yaw_cmd = (yaw.rate_p * (yaw_rate_sp - rate[2])).clamp(-lim, lim);
        let row = [
            att[0],
            att[1],
            att_sp[0],
            att_sp[1],
            rate[0],
            rate[1],
            out.rate_sp[0],
            out.rate_sp[1],
            cmd[0],
            cmd[1],
            exc[0],
            exc[1],
            heading,
            heading_sp,
            rate[2],
            yaw_rate_sp,
            yaw_cmd,
            0.0,
        ];
        for (c, v) in Channel::ALL.iter().zip(row) {
            if let Some(slot) = sig.data[c.index()].get_mut(k) {
                *slot = v;
            }
        }
        plant.step(Vector3::new(cmd[0], cmd[1], yaw_cmd), ts, vehicle.substeps);
        check_state(&plant.state, start_time + (k + 1) as f64 * ts)?;
    }
    Ok(sig)
}

/// The inputs' lengths, start time and values, before anything is flown.
fn check_inputs(inputs: &Inputs, start_time: f64) -> Result<(), SimError> {
    let n = inputs.len();
    if n > experiment::MAX_SAMPLES
        || inputs
            .att_sp
            .iter()
            .chain(inputs.exc.iter())
            .any(|v| v.len() != n)
        || !start_time.is_finite()
    {
        return Err(SimError::InvalidExperiment(format!(
            "inputs must be four series of equal length up to {} samples (got {} / {} / {} / {}) and a finite start time",
            experiment::MAX_SAMPLES,
            inputs.att_sp[0].len(),
            inputs.att_sp[1].len(),
            inputs.exc[0].len(),
            inputs.exc[1].len()
        )));
    }
    if inputs
        .att_sp
        .iter()
        .chain(inputs.exc.iter())
        .any(|v| v.iter().any(|x| !x.is_finite()))
    {
        return Err(SimError::InvalidExperiment(
            "the set-points and excitations must be finite".into(),
        ));
    }
    Ok(())
}

fn check_gains(g: &Gains) -> Result<(), SimError> {
    for (name, m) in [
        ("outer_p", &g.outer_p),
        ("inner_p", &g.inner_p),
        ("inner_i", &g.inner_i),
        ("inner_d", &g.inner_d),
    ] {
        for (i, row) in mat_to_rows(m).iter().enumerate() {
            for (j, &value) in row.iter().enumerate() {
                if !value.is_finite() {
                    return Err(SimError::InvalidGains {
                        name: format!("{name}[{i}][{j}]"),
                        value,
                    });
                }
            }
        }
    }
    Ok(())
}

/// Why a gains file could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GainsFileError {
    /// The file could not be read.
    #[error("cannot read `{path}`: {error}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause (in the message; not chained, so it prints once).
        error: std::io::Error,
    },
    /// Not the JSON `vrft tune` writes.
    #[error("`{path}` is not a gains file: {error}; expected the JSON `vrft tune --format json` writes, {{\"gains\": {{\"outer_p\": [[..],[..]], \"inner_p\": .., \"inner_i\": .., \"inner_d\": ..}}, \"controller\": \"px4\" or \"ardupilot\" (optional)}}")]
    Json {
        /// File.
        path: PathBuf,
        /// The parser's error (line and column).
        error: serde_json::Error,
    },
    /// `outer_p` is null: the tuning reported the outer loop as undefined.
    #[error("`{path}` has no outer loop (`gains.outer_p` is null: the tuning could not define it); tune again, or give gains with an outer_p matrix")]
    NoOuterLoop {
        /// File.
        path: PathBuf,
    },
}

#[derive(Deserialize)]
struct GainsFile {
    gains: GainsJson,
    #[serde(default)]
    controller: Option<ControllerClass>,
}

/// The gains of a file and the controller form it names (`"controller": "px4"` or
/// `"ardupilot"`, as `vrft tune` writes; None when the file does not say).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GainSet {
    /// The four gain matrices.
    pub gains: Gains,
    /// The inner PID's derivative form the file names.
    pub controller: Option<ControllerClass>,
}

impl GainSet {
    /// The form to fly: `given` (a `--controller` flag) when set, else the file's, else PX4
    /// (the paper's).
    pub fn form(&self, given: Option<ControllerClass>) -> ControllerClass {
        given.or(self.controller).unwrap_or_default()
    }
}

#[derive(Deserialize)]
struct GainsJson {
    outer_p: Option<[[f64; 2]; 2]>,
    inner_p: [[f64; 2]; 2],
    inner_i: [[f64; 2]; 2],
    inner_d: [[f64; 2]; 2],
}

/// Parses the gains of the JSON `vrft tune` writes (`{"gains": {"outer_p": [[..],[..]], …}}`,
/// row-major 2x2 matrices, SISO or MIMO; other fields are ignored). `path` is used in messages.
///
/// # Errors
/// As [`gain_set_from_json`].
pub fn gains_from_json(text: &str, path: &Path) -> Result<Gains, GainsFileError> {
    gain_set_from_json(text, path).map(|g| g.gains)
}

/// Parses the gains and the `controller` form of the JSON `vrft tune` writes.
///
/// # Errors
/// [`GainsFileError::Json`] when the text is not that JSON (a `controller` other than `px4` or
/// `ardupilot` included); [`GainsFileError::NoOuterLoop`] when `outer_p` is null.
pub fn gain_set_from_json(text: &str, path: &Path) -> Result<GainSet, GainsFileError> {
    let f: GainsFile = serde_json::from_str(text).map_err(|error| GainsFileError::Json {
        path: path.to_path_buf(),
        error,
    })?;
    let g = f.gains;
    let outer = g.outer_p.ok_or_else(|| GainsFileError::NoOuterLoop {
        path: path.to_path_buf(),
    })?;
    Ok(GainSet {
        gains: Gains {
            outer_p: rows_to_mat(outer),
            inner_p: rows_to_mat(g.inner_p),
            inner_i: rows_to_mat(g.inner_i),
            inner_d: rows_to_mat(g.inner_d),
        },
        controller: f.controller,
    })
}

/// Reads a gains file (see [`gains_from_json`]).
///
/// # Errors
/// As [`read_gain_set`].
pub fn read_gains(path: &Path) -> Result<Gains, GainsFileError> {
    read_gain_set(path).map(|g| g.gains)
}

/// Reads a gains file with its controller form (see [`gain_set_from_json`]).
///
/// # Errors
/// [`GainsFileError::Io`] when it cannot be read, otherwise as [`gain_set_from_json`].
pub fn read_gain_set(path: &Path) -> Result<GainSet, GainsFileError> {
    let text = std::fs::read_to_string(path).map_err(|error| GainsFileError::Io {
        path: path.to_path_buf(),
        error,
    })?;
    gain_set_from_json(&text, path)
}

/// Stops a flight whose state is no longer finite or tilted past ±80°; `time` is the
/// sample's end.
fn check_state(s: &State, time: f64) -> Result<(), SimError> {
    let finite = s
        .attitude
        .iter()
        .chain(s.rates.iter())
        .all(|x| x.is_finite());
    let tilt = s.attitude[0].abs().max(s.attitude[1].abs());
    if finite && tilt <= vehicle::MAX_TILT {
        return Ok(());
    }
    let what = if !finite {
        "the state is no longer finite".to_string()
    } else {
        format!(
            "roll {:.1}°, pitch {:.1}°, past the ±80° limit",
            s.attitude[0].to_degrees(),
            s.attitude[1].to_degrees()
        )
    };
    Err(SimError::Diverged { time, what })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_reference_outputs() {
        // SplitMix64 from seed 0 (Vigna's reference splitmix64.c)
        let mut x = 0u64;
        assert_eq!(splitmix64(&mut x), 0xE220_A839_7B1D_CDAF);
        assert_eq!(splitmix64(&mut x), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(splitmix64(&mut x), 0x06C4_5D18_8009_454F);
    }

    #[test]
    fn normal_deviates_have_unit_variance() {
        let mut r = Rng::new(42);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| r.normal()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        // standard errors: 1/sqrt(n) = 0.0022 on the mean, sqrt(2/n) = 0.0032 on the variance
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((var - 1.0).abs() < 0.015, "{var}");
        let u: Vec<f64> = (0..1000).map(|_| r.uniform()).collect();
        assert!(u.iter().all(|&x| (0.0..1.0).contains(&x)));
    }

    #[test]
    fn gains_json_siso_mimo_and_null_outer() {
        let p = Path::new("g.json");
        let text = r#"{"gains": {"outer_p": [[5.2, 0.01], [0.011, 5.18]],
            "inner_p": [[0.146, 0.009], [0.0094, 0.1275]], "inner_i": [[0.26, 0.0038], [0.0038, 0.2555]],
            "inner_d": [[0.0005, 0], [0, 0.0004]]}, "windows": []}"#;
        let g = gains_from_json(text, p).unwrap();
        assert_eq!(g.outer_p[(0, 1)], 0.01);
        assert_eq!(g.outer_p[(1, 0)], 0.011);
        assert_eq!(g.inner_i[(1, 1)], 0.2555);
        let null = text.replace("[[5.2, 0.01], [0.011, 5.18]]", "null");
        assert!(matches!(
            gains_from_json(&null, p),
            Err(GainsFileError::NoOuterLoop { .. })
        ));
        assert_eq!(gain_set_from_json(text, p).unwrap().controller, None);
        let ap = text.replace("\"windows\"", "\"controller\": \"ardupilot\", \"windows\"");
        let set = gain_set_from_json(&ap, p).unwrap();
        assert_eq!(set.controller, Some(ControllerClass::Ardupilot));
        assert_eq!(set.form(None), ControllerClass::Ardupilot);
        assert_eq!(set.form(Some(ControllerClass::Px4)), ControllerClass::Px4);
        let bad = text.replace("\"windows\"", "\"controller\": \"betaflight\", \"windows\"");
        let e = gain_set_from_json(&bad, p).unwrap_err().to_string();
        assert!(e.contains("betaflight") && e.contains("ardupilot"), "{e}");
        let e = gains_from_json("{\"inner_p\": 1}", p).unwrap_err();
        assert!(e.to_string().contains("gains"), "{e}");
    }
}
