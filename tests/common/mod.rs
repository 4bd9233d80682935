//! Test support: closed-loop data with a known answer, and helpers to run the binary.
//!
//! `exact_plant_data` builds, from the project's own reference models, a linear 2x2 plant for
//! which a chosen controller C* is exactly ideal (METHOD §5/§7 and issue 2):
//! inner `P = M_i [(1 − M_i) C_e − M_i C_y]⁻¹` with `C_e = K_P + K_I Ts/(1 − z⁻¹)`,
//! `C_y = K_D (1 − z⁻¹)/Ts` (derivative on the measurement; on the error for ArduPilot's class,
//! where `C_e` takes the D term and `C_y = 0`), and outer `P_o = M_o / ((1 − M_o) M_i) · K_P^O*⁻¹`.
//! It flies that plant with a different stabilising cascade plus an excitation and returns the
//! canonical record; VRFT on it must return C*.
#![allow(dead_code)]

use nalgebra::{Matrix2, Vector2};
use vrft::signals::{Channel, Signals};
use vrft::vrft::{CascadeController, ControllerClass, Gains, ReferenceModel};

/// Polynomial product (coefficients of z^0, z^-1, …).
pub fn conv(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

/// A deterministic PRBS-like sequence of ±amp with random hold lengths in [1, max_hold].
pub fn prbs(seed: u64, n: usize, amp: f64, max_hold: usize) -> Vec<f64> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let mut out = Vec::with_capacity(n);
    let mut level = amp;
    while out.len() < n {
        let hold = 1 + (next() % max_hold as u64) as usize;
        if next() & 1 == 0 {
            level = -level;
        }
        for _ in 0..hold {
            out.push(level);
        }
    }
    out.truncate(n);
    out
}

/// Gaussian-ish noise (sum of uniforms), seeded.
pub fn noise(seed: u64, n: usize, sigma: f64) -> Vec<f64> {
    let mut x = seed.wrapping_mul(0xD1B5_4A32_D192_ED03) | 1;
    let mut u = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| ((0..12).map(|_| u()).sum::<f64>() - 6.0) * sigma)
        .collect()
}

/// The C* of the MIMO tests: full, asymmetric matrices (a transposed vec() fails).
pub fn cstar_mimo() -> Gains {
    Gains {
        outer_p: Matrix2::new(5.2, 0.11, -0.07, 4.9),
        inner_p: Matrix2::new(0.146, 0.0094, -0.006, 0.1275),
        inner_i: Matrix2::new(0.263, 0.0138, 0.0052, 0.2555),
        inner_d: Matrix2::new(0.0031, 0.0004, -0.0002, 0.0026),
    }
}

/// The C* of the SISO tests: diagonal, different per axis.
pub fn cstar_siso() -> Gains {
    Gains::diagonal(
        [4.66, 4.68],
        [0.149, 0.130],
        [0.1765, 0.1807],
        [0.0012, 0.0009],
    )
}

/// The flying controller: the Table 1 baseline, which differs from every C*.
pub fn flying() -> Gains {
    Gains::baseline()
}

/// What `exact_plant_data` flies.
pub struct ExactSetup {
    /// Ideal controller.
    pub cstar: Gains,
    /// Flying controller.
    pub cd: Gains,
    /// Derivative form of C* and of the flying controller.
    pub class: ControllerClass,
    /// Inner model.
    pub mi: ReferenceModel,
    /// Outer model.
    pub mo: ReferenceModel,
    /// Samples.
    pub n: usize,
    /// Samples at rest before the excitation starts.
    pub rest: usize,
    /// Measurement noise σ on rates (rad/s) and angles (rad).
    pub noise: (f64, f64),
    /// Seed of the excitation and noise.
    pub seed: u64,
    /// Which axes (roll, pitch) are excited.
    pub excite: [bool; 2],
}

impl ExactSetup {
    /// The default setup with reference-model delay `d` on both loops.
    pub fn new(cstar: Gains, d: usize) -> ExactSetup {
        ExactSetup {
            cstar,
            cd: flying(),
            class: ControllerClass::Px4,
            mi: ReferenceModel::second_order(20.0, 0.4, d, 0.004).unwrap(),
            mo: ReferenceModel::second_order(10.0, 0.7, d, 0.004).unwrap(),
            n: 6000,
            rest: 25,
            noise: (0.0, 0.0),
            seed: 7,
            excite: [true, true],
        }
    }
}

/// Adds `sign` times coefficient `k` of the product of the matrix polynomial `a` and the scalar
/// polynomial `p` to `m`, term by term (j ascending).
fn add_product_at(m: &mut Matrix2<f64>, a: &[Matrix2<f64>], p: &[f64], k: usize, sign: f64) {
    for (j, aj) in a.iter().enumerate() {
        if k >= j && k - j < p.len() {
            *m += aj * (sign * p[k - j]);
        }
    }
}

fn mat_poly_apply(q: &[Matrix2<f64>], w: &[Vector2<f64>], t: usize, from: usize) -> Vector2<f64> {
    let mut acc = Vector2::zeros();
    for (k, qk) in q.iter().enumerate().skip(from) {
        if t >= k {
            acc += qk * w[t - k];
        }
    }
    acc
}

/// Flies the exact plant in closed loop with `setup.cd` plus PRBS excitation on both axes at once
/// (after `rest` samples at rest) and returns the canonical record, time starting at 100 s.
pub fn exact_plant_data(setup: &ExactSetup) -> Signals {
    let ts = 0.004;
    let (mi, mo) = (&setup.mi, &setup.mo);
    let (a_i, b_i) = (&mi.den, &mi.num);
    let c: Vec<f64> = a_i.iter().zip(b_i).map(|(a, b)| a - b).collect();
    let g = &setup.cstar;
    // Q(z^-1) w = Δu, y = B w
    let q: Vec<Matrix2<f64>> = match setup.class {
        ControllerClass::Px4 => {
            let e_part = [g.inner_p + g.inner_i * ts, -g.inner_p];
            let y_part = [g.inner_d / ts, -2.0 * g.inner_d / ts, g.inner_d / ts];
            let len = (c.len() + 1).max(b_i.len() + 2);
            (0..len)
                .map(|k| {
                    let mut m = Matrix2::zeros();
                    add_product_at(&mut m, &e_part, &c, k, 1.0);
                    add_product_at(&mut m, &y_part, b_i, k, -1.0);
                    m
                })
                .collect()
        }
        ControllerClass::Ardupilot => {
            let e_part = [
                g.inner_p + g.inner_i * ts + g.inner_d / ts,
                -g.inner_p - 2.0 * g.inner_d / ts,
                g.inner_d / ts,
            ];
            let len = c.len() + 2;
            (0..len)
                .map(|k| {
                    let mut m = Matrix2::zeros();
                    add_product_at(&mut m, &e_part, &c, k, 1.0);
                    m
                })
                .collect()
        }
    };
    let q0inv = q[0].try_inverse().unwrap();
    // outer: y_o = h(z) K*^-1 y_i, h = Bo' Ai / ((Ao - Bo) Bi'), Bo', Bi' without leading zeros
    let lead = |b: &[f64]| b.iter().take_while(|v| **v == 0.0).count();
    let bo_t = &mo.num[lead(&mo.num)..];
    let bi_t = &b_i[lead(b_i)..];
    assert_eq!(
        lead(&mo.num),
        lead(b_i),
        "the test needs equal delays on both loops"
    );
    let ao_bo: Vec<f64> = mo.den.iter().zip(&mo.num).map(|(a, b)| a - b).collect();
    let hn = conv(bo_t, a_i);
    let hd = conv(&ao_bo, bi_t);
    let kinv = g.outer_p.try_inverse().unwrap();

    let n = setup.n;
    let exc_r = prbs(setup.seed, n, 0.08, 12);
    let exc_p = prbs(setup.seed + 101, n, 0.08, 12);
    let nr = noise(setup.seed + 1, n, setup.noise.0);
    let np = noise(setup.seed + 2, n, setup.noise.0);
    let nar = noise(setup.seed + 3, n, setup.noise.1);
    let nap = noise(setup.seed + 4, n, setup.noise.1);
    let mut ctl = CascadeController::new(setup.cd, ts, setup.class);
    let mut w: Vec<Vector2<f64>> = vec![Vector2::zeros(); n];
    let mut u: Vec<Vector2<f64>> = vec![Vector2::zeros(); n];
    let mut yi: Vec<Vector2<f64>> = vec![Vector2::zeros(); n];
    let mut v: Vec<Vector2<f64>> = vec![Vector2::zeros(); n];
    let mut yo: Vec<Vector2<f64>> = vec![Vector2::zeros(); n];
    let mut s = Signals::zeros(n, ts, 100.0);
    for t in 0..n {
        // plant outputs at t from the past
        let mut y = Vector2::zeros();
        for (k, bk) in b_i.iter().enumerate().skip(1) {
            if t >= k {
                y += w[t - k] * *bk;
            }
        }
        yi[t] = y;
        v[t] = kinv * y;
        let mut acc = Vector2::zeros();
        for (k, nk) in hn.iter().enumerate() {
            if t >= k {
                acc += v[t - k] * *nk;
            }
        }
        for (k, dk) in hd.iter().enumerate().skip(1) {
            if t >= k {
                acc -= yo[t - k] * *dk;
            }
        }
        yo[t] = acc / hd[0];
        // measured (noisy) signals go to the controller and the log
        let rate_m = yi[t] + Vector2::new(nr[t], np[t]);
        let att_m = yo[t] + Vector2::new(nar[t], nap[t]);
        let out = ctl.step(Vector2::zeros(), att_m, rate_m);
        let exc = if t >= setup.rest {
            Vector2::new(
                if setup.excite[0] { exc_r[t] } else { 0.0 },
                if setup.excite[1] { exc_p[t] } else { 0.0 },
            )
        } else {
            Vector2::zeros()
        };
        u[t] = out.u + exc;
        let du = if t > 0 { u[t] - u[t - 1] } else { u[t] };
        w[t] = q0inv * (du - mat_poly_apply(&q, &w, t, 1));
        let put = |s: &mut Signals, c: Channel, val: f64| s.get_mut(c)[t] = val;
        put(&mut s, Channel::Roll, att_m[0]);
        put(&mut s, Channel::Pitch, att_m[1]);
        put(&mut s, Channel::RollRate, rate_m[0]);
        put(&mut s, Channel::PitchRate, rate_m[1]);
        put(&mut s, Channel::RollRateSp, out.rate_sp[0]);
        put(&mut s, Channel::PitchRateSp, out.rate_sp[1]);
        put(&mut s, Channel::RollCmd, u[t][0]);
        put(&mut s, Channel::PitchCmd, u[t][1]);
        put(&mut s, Channel::RollExc, exc[0]);
        put(&mut s, Channel::PitchExc, exc[1]);
    }
    let peak = s
        .get(Channel::RollRate)
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(
        peak.is_finite() && peak < 1e3,
        "the flying controller does not stabilise the test plant (peak rate {peak})"
    );
    s
}

/// Largest relative error between two gain matrices, relative to the largest entry of `want`.
pub fn rel_err(got: &Matrix2<f64>, want: &Matrix2<f64>) -> f64 {
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    (got - want).iter().fold(0.0f64, |m, v| m.max(v.abs())) / scale
}

/// Entry-wise relative error (each entry against itself), for matrices with no zero entry.
pub fn entry_rel_err(got: &Matrix2<f64>, want: &Matrix2<f64>) -> f64 {
    got.iter()
        .zip(want.iter())
        .map(|(g, w)| {
            if *w == 0.0 {
                g.abs()
            } else {
                ((g - w) / w).abs()
            }
        })
        .fold(0.0, f64::max)
}

/// Runs the `vrft` binary with `args`.
pub fn vrft(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_vrft"))
        .args(args)
        .output()
        .expect("run vrft")
}

/// Runs the `vrft` binary with `args` and asserts that it succeeded (showing its stderr if not).
pub fn vrft_ok(args: &[&str]) -> std::process::Output {
    let o = vrft(args);
    assert!(o.status.success(), "vrft {args:?}: {}", text(&o.stderr));
    o
}

/// The standard error of a run, as text.
pub fn stderr(o: &std::process::Output) -> String {
    text(&o.stderr)
}

/// Flies `vrft sim ARGS… -o OUT` and asserts that it succeeded.
pub fn sim(out: &std::path::Path, args: &[&str]) {
    let out = out.to_str().expect("a UTF-8 path");
    let o = vrft(&[&["sim"], args, &["-o", out]].concat());
    assert!(o.status.success(), "{}", text(&o.stderr));
}

/// Flies `vrft sim --experiment prbs --duration 10 EXTRA… -o OUT` (the identification flight,
/// 10 s per axis) and asserts that it succeeded.
pub fn sim_prbs(out: &std::path::Path, extra: &[&str]) {
    sim(
        out,
        &[&["--experiment", "prbs", "--duration", "10"], extra].concat(),
    );
}

/// A fresh, empty temporary directory for one test, removed when dropped (tempfile's
/// unpredictable name, created with O_EXCL). Derefs to its path.
pub struct Scratch(tempfile::TempDir);

impl std::ops::Deref for Scratch {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        self.0.path()
    }
}

impl AsRef<std::path::Path> for Scratch {
    fn as_ref(&self) -> &std::path::Path {
        self.0.path()
    }
}

/// A [`Scratch`] directory whose name starts with `vrft-GROUP-NAME-`.
pub fn tmpdir(group: &str, name: &str) -> Scratch {
    Scratch(
        tempfile::Builder::new()
            .prefix(&format!("vrft-{group}-{name}-"))
            .tempdir()
            .expect("a temporary directory"),
    )
}

/// The shared real-log folder beside the project, or None (with a message) where it is absent,
/// as in a user's clone.
pub fn real_logs() -> Option<std::path::PathBuf> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/real-logs");
    if root.is_dir() {
        Some(root)
    } else {
        eprintln!(
            "skipping: {} is absent (a user's clone has no ../shared); the real-log tests need it",
            root.display()
        );
        None
    }
}

/// A real log by its path under `../shared/real-logs`. None (with a message) only where the whole
/// folder is absent; where the folder is there (as in CI), a missing file is a test failure.
pub fn real_log(rel: &str) -> Option<std::path::PathBuf> {
    let p = real_logs()?.join(rel);
    assert!(
        p.is_file(),
        "{} is missing although ../shared/real-logs is present",
        p.display()
    );
    Some(p)
}

/// Every file under `dir` whose extension is `ext`, recursively, sorted by path.
pub fn files_with(dir: &std::path::Path, ext: &str) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir(dir) else {
        return out;
    };
    for p in rd.flatten().map(|e| e.path()) {
        if p.is_dir() {
            out.extend(files_with(&p, ext));
        } else if p.extension().is_some_and(|e| e == ext) {
            out.push(p);
        }
    }
    out.sort();
    out
}

/// Output bytes as text.
pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Asserts that the text of some warning in `warnings` contains every one of `needles`, showing
/// them all if none does.
pub fn assert_warned(warnings: &[vrft::Warning], needles: &[&str]) {
    assert!(
        warnings
            .iter()
            .map(ToString::to_string)
            .any(|w| needles.iter().all(|n| w.contains(n))),
        "no warning with {needles:?} in {warnings:?}"
    );
}

/// Asserts that `haystack` contains every one of `needles`, showing the haystack if not.
pub fn assert_has(haystack: &str, needles: &[&str]) {
    for n in needles {
        assert!(haystack.contains(n), "no `{n}` in:\n{haystack}");
    }
}

/// The roll channels of `s` as the yaw channels of a record (roll and pitch left at 0), the
/// heading turned by `offset` and wrapped to (−π, π] as a log holds it.
pub fn as_yaw(s: &vrft::signals::Signals, offset: f64) -> vrft::signals::Signals {
    use vrft::signals::{wrap_pi, Channel as C};
    let mut y = vrft::signals::Signals::zeros_with_yaw(s.len(), s.ts, s.time_s[0]);
    for (from, to) in [
        (C::Roll, C::Yaw),
        (C::RollSp, C::YawSp),
        (C::RollRate, C::YawRate),
        (C::RollRateSp, C::YawRateSp),
        (C::RollCmd, C::YawCmd),
        (C::RollExc, C::YawExc),
    ] {
        *y.get_mut(to) = s.get(from).to_vec();
    }
    for c in [C::Yaw, C::YawSp] {
        y.get_mut(c)
            .iter_mut()
            .for_each(|v| *v = wrap_pi(*v + offset));
    }
    y
}
