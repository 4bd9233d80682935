//! Reference models (METHOD §2): the zero-order-hold discretisation of ω²/(s² + 2ζωs + ω²) times
//! z^-d, or a custom discrete transfer function, with the checks that reject a model that cannot
//! work, and the filtering of signals through it with the window's initial condition (METHOD §4).

use crate::units::Seconds;

/// Why a reference model was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum ReferenceError {
    /// ω must be a positive finite number.
    #[error("natural frequency ω = {0} rad/s must be positive")]
    Omega(f64),
    /// ζ must be a positive finite number.
    #[error("damping ζ = {0} must be positive (ζ ≤ 0 is an undamped or unstable model)")]
    Zeta(f64),
    /// The text could not be parsed.
    #[error("`{text}` is not a reference model: {why}")]
    Syntax {
        /// What the user wrote.
        text: String,
        /// What is expected.
        why: String,
    },
    /// A custom model's DC gain is not 1.
    #[error("the DC gain is {gain:.6}, it must be 1 (the loop must track a constant set-point); multiply the numerator by {scale:.9}")]
    DcGain {
        /// Σb / Σa.
        gain: f64,
        /// 1 / gain.
        scale: f64,
    },
    /// A custom model has a pole on or outside the unit circle.
    #[error("the denominator has a root on or outside the unit circle, so the model is unstable; choose poles with |z| < 1")]
    Unstable,
    /// A custom model responds instantly.
    #[error("the first numerator coefficient (z^0) is {0}, it must be 0: a closed loop cannot respond in the same sample (relative degree ≥ 1)")]
    NotStrictlyProper(f64),
    /// The sample time is unusable.
    #[error("sample time {0} s must be positive")]
    SampleTime(f64),
}

/// A discrete SISO reference model `M(z) = (Σ b_k z^-k) / (Σ a_k z^-k)`, `a_0 = 1`.
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceModel {
    /// Natural frequency, rad/s (None for a custom model).
    pub omega: Option<f64>,
    /// Damping ratio (None for a custom model).
    pub zeta: Option<f64>,
    /// Extra delay, samples (0 for a custom model).
    pub delay: usize,
    /// Numerator coefficients of z^0, z^-1, …; same length as `den`.
    pub num: Vec<f64>,
    /// Denominator coefficients of z^0, z^-1, …, `den[0] = 1`.
    pub den: Vec<f64>,
    /// Sample time, s.
    pub ts: Seconds,
}

/// Unit-step response of ω²/(s² + 2ζωs + ω²) at time t.
fn step_response(omega: f64, zeta: f64, t: f64) -> f64 {
    let sigma = zeta * omega;
    if zeta < 1.0 {
        let wd = omega * (1.0 - zeta * zeta).sqrt();
        1.0 - (-sigma * t).exp() * ((wd * t).cos() + sigma * t * sinc(wd * t))
    } else if zeta == 1.0 {
        1.0 - (-omega * t).exp() * (1.0 + omega * t)
    } else {
        let r = omega * (zeta * zeta - 1.0).sqrt();
        let (p1, p2) = (-sigma + r, -sigma - r);
        1.0 + (p2 * (p1 * t).exp() - p1 * (p2 * t).exp()) / (p1 - p2)
    }
}

/// sin(x)/x, 1 at 0.
fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-8 {
        1.0 - x * x / 6.0
    } else {
        x.sin() / x
    }
}

impl ReferenceModel {
    /// The ZOH discretisation of ω²/(s² + 2ζωs + ω²) with `delay` extra samples (METHOD §2).
    /// Also known as `c2d(tf, ts, zoh)` in python-control.
    ///
    /// # Errors
    /// [`ReferenceError`] when ω ≤ 0, ζ ≤ 0 or ts ≤ 0 (or any is not finite).
    #[doc(alias = "c2d")]
    pub fn second_order(
        omega: f64,
        zeta: f64,
        delay: usize,
        ts: Seconds,
    ) -> Result<ReferenceModel, ReferenceError> {
        if !(omega.is_finite() && omega > 0.0) {
            return Err(ReferenceError::Omega(omega));
        }
        if !(zeta.is_finite() && zeta > 0.0) {
            return Err(ReferenceError::Zeta(zeta));
        }
        if !(ts.is_finite() && ts > 0.0) {
            return Err(ReferenceError::SampleTime(ts));
        }
        let sigma = zeta * omega;
        let (a1, a2) = if zeta < 1.0 {
            let wd = omega * (1.0 - zeta * zeta).sqrt();
            (
                -2.0 * (-sigma * ts).exp() * (wd * ts).cos(),
                (-2.0 * sigma * ts).exp(),
            )
        } else {
            let r = omega * (zeta * zeta - 1.0).max(0.0).sqrt();
            let (z1, z2) = (((-sigma + r) * ts).exp(), ((-sigma - r) * ts).exp());
            (-(z1 + z2), (-2.0 * sigma * ts).exp())
        };
        // step invariance: y1 = b1, y2 = -a1 y1 + b1 + b2
        let y1 = step_response(omega, zeta, ts);
        let y2 = step_response(omega, zeta, 2.0 * ts);
        let b1 = y1;
        let b2 = y2 + a1 * y1 - b1;
        let len = 3 + delay;
        let mut num = vec![0.0; len];
        let mut den = vec![0.0; len];
        num[1 + delay] = b1;
        num[2 + delay] = b2;
        den[0] = 1.0;
        den[1] = a1;
        den[2] = a2;
        Ok(ReferenceModel {
            omega: Some(omega),
            zeta: Some(zeta),
            delay,
            num,
            den,
            ts,
        })
    }

    /// A custom discrete model from coefficients of z^0, z^-1, … (lengths may differ; both are
    /// padded to the same length and normalised so that `den[0] = 1`).
    ///
    /// # Errors
    /// [`ReferenceError`] when the model is not strictly proper, is unstable, or its DC gain is
    /// not 1 within 1e-6.
    pub fn custom(num: &[f64], den: &[f64], ts: Seconds) -> Result<ReferenceModel, ReferenceError> {
        let bad = |why: &str| ReferenceError::Syntax {
            text: format!("{num:?}/{den:?}"),
            why: why.to_string(),
        };
        if num.is_empty() || den.is_empty() {
            return Err(bad(
                "numerator and denominator need at least one coefficient",
            ));
        }
        if num.iter().chain(den).any(|v| !v.is_finite()) {
            return Err(bad("every coefficient must be a finite number"));
        }
        if !(ts.is_finite() && ts > 0.0) {
            return Err(ReferenceError::SampleTime(ts));
        }
        let a0 = den[0];
        if a0 == 0.0 {
            return Err(bad("the first denominator coefficient (z^0) must not be 0"));
        }
        let len = num.len().max(den.len());
        let mut n: Vec<f64> = num.iter().map(|v| v / a0).collect();
        let mut d: Vec<f64> = den.iter().map(|v| v / a0).collect();
        n.resize(len, 0.0);
        d.resize(len, 0.0);
        if n[0] != 0.0 {
            return Err(ReferenceError::NotStrictlyProper(n[0]));
        }
        if !schur_stable(&d) {
            return Err(ReferenceError::Unstable);
        }
        let gain = n.iter().sum::<f64>() / d.iter().sum::<f64>();
        if !gain.is_finite() || (gain - 1.0).abs() > 1e-6 {
            return Err(ReferenceError::DcGain {
                gain,
                scale: 1.0 / gain,
            });
        }
        Ok(ReferenceModel {
            omega: None,
            zeta: None,
            delay: 0,
            num: n,
            den: d,
            ts,
        })
    }

    /// Parses `W,ZETA[,DELAY]`.
    ///
    /// # Errors
    /// [`ReferenceError::Syntax`] or the checks of [`ReferenceModel::second_order`].
    pub fn parse_spec(text: &str, ts: Seconds) -> Result<ReferenceModel, ReferenceError> {
        let syntax = |why: &str| ReferenceError::Syntax {
            text: text.to_string(),
            why: why.to_string(),
        };
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        if parts.len() < 2 || parts.len() > 3 {
            return Err(syntax("expected W,ZETA or W,ZETA,DELAY (rad/s, damping, samples), e.g. 20,0.4 or 18,0.3,1"));
        }
        let num = |s: &str, what: &str| -> Result<f64, ReferenceError> {
            s.parse::<f64>()
                .map_err(|_| syntax(&format!("{what} `{s}` is not a number")))
        };
        let omega = num(parts[0], "W")?;
        let zeta = num(parts[1], "ZETA")?;
        let delay = match parts.get(2) {
            None => 0,
            Some(d) => d.parse::<usize>().map_err(|_| {
                syntax(&format!(
                    "DELAY `{d}` must be a whole number of samples ≥ 0"
                ))
            })?,
        };
        if delay > 1000 {
            return Err(syntax("DELAY above 1000 samples cannot be meant"));
        }
        ReferenceModel::second_order(omega, zeta, delay, ts)
    }

    /// Parses `NUM/DEN`, each a comma-separated list of coefficients of z^0, z^-1, ….
    ///
    /// # Errors
    /// [`ReferenceError::Syntax`] or the checks of [`ReferenceModel::custom`].
    pub fn parse_tf(text: &str, ts: Seconds) -> Result<ReferenceModel, ReferenceError> {
        let syntax = |why: &str| ReferenceError::Syntax {
            text: text.to_string(),
            why: why.to_string(),
        };
        let (n, d) = text
            .split_once('/')
            .ok_or_else(|| syntax("expected NUM/DEN, e.g. 0,0.003131,0.003065/1,-1.932,0.938"))?;
        let list = |s: &str| -> Result<Vec<f64>, ReferenceError> {
            s.split(',')
                .map(|v| {
                    v.trim()
                        .parse::<f64>()
                        .map_err(|_| syntax(&format!("coefficient `{}` is not a number", v.trim())))
                })
                .collect()
        };
        ReferenceModel::custom(&list(n)?, &list(d)?, ts)
    }

    /// DC gain Σb / Σa.
    pub fn dc_gain(&self) -> f64 {
        self.num.iter().sum::<f64>() / self.den.iter().sum::<f64>()
    }

    /// Numerator and denominator in descending powers of z with the common z^(len-1) factor,
    /// which for equal-length arrays are the same numbers as `num` and `den`.
    pub fn coefficients(&self) -> (&[f64], &[f64]) {
        (&self.num, &self.den)
    }

    /// Filters `x` (the samples of one window) through M, with every sample before the window
    /// taken as `x_before` (METHOD §4: `x[0]` for `--initial steady`, 0 for `--initial zero`).
    /// The filter state before the window is then the steady state for that constant input.
    pub fn filter(&self, x: &[f64], x_before: f64) -> Vec<f64> {
        let mut out = vec![0.0; x.len()];
        self.filter_into(x, x_before, &mut out);
        out
    }

    /// [`ReferenceModel::filter`] into a caller's buffer of the same length.
    pub fn filter_into(&self, x: &[f64], x_before: f64, out: &mut [f64]) {
        let n = self.num.len() - 1;
        let mut st = self.initial_state(x_before);
        let (b, a) = (&self.num, &self.den);
        for (xk, yk) in x.iter().zip(out.iter_mut()) {
            *yk = df2t_step(b, a, n, &mut st, *xk);
        }
    }

    /// Transposed direct-form II state for an input constant at `x_before` forever before:
    /// `s_i = Σ_{j>i} (b_j x − a_j y)` with `y = G x`.
    fn initial_state(&self, x_before: f64) -> Vec<f64> {
        let n = self.num.len() - 1;
        let y_before = self.output_before(x_before);
        (0..n.max(1))
            .map(|i| {
                (i + 1..=n)
                    .map(|j| self.num[j] * x_before - self.den[j] * y_before)
                    .sum()
            })
            .collect()
    }

    /// Filters several signals of one window at once (independent recursions interleaved, which
    /// hides the latency of each); the same arithmetic, so the same result, as
    /// [`ReferenceModel::filter`] on each with `x_before` = its first sample (steady) or 0.
    pub fn filter_many(&self, xs: &[&[f64]], initial_steady: bool) -> Vec<Vec<f64>> {
        self.filter_many_prefixed(xs, initial_steady, 0)
    }

    /// [`ReferenceModel::filter_many`] with `prefix` extra leading samples in each output holding
    /// the pre-window output value (what an instrument window needs before the first sample).
    pub fn filter_many_prefixed(
        &self,
        xs: &[&[f64]],
        initial_steady: bool,
        prefix: usize,
    ) -> Vec<Vec<f64>> {
        let mut outs: Vec<Vec<f64>> = xs.iter().map(|x| vec![0.0; x.len() + prefix]).collect();
        let mut views: Vec<&mut [f64]> = outs.iter_mut().map(|o| o.as_mut_slice()).collect();
        self.filter_many_into(xs, initial_steady, &mut views);
        outs
    }

    /// [`ReferenceModel::filter_many_prefixed`] into the caller's buffers: `outs[j]` holds
    /// `outs[j].len() − xs[j].len()` leading pre-window values, then M applied to `xs[j]` (the
    /// same arithmetic, so the same numbers; buffers are reused instead of allocated).
    ///
    /// Preconditions: `outs.len() == xs.len()` and every `outs[j]` at least as long as `xs[j]`.
    #[track_caller]
    pub fn filter_many_into(&self, xs: &[&[f64]], initial_steady: bool, outs: &mut [&mut [f64]]) {
        assert_eq!(xs.len(), outs.len(), "one output buffer per signal");
        match self.num.len() - 1 {
            1 => self.filter_many_n::<1>(xs, initial_steady, outs),
            2 => self.filter_many_n::<2>(xs, initial_steady, outs),
            3 => self.filter_many_n::<3>(xs, initial_steady, outs),
            4 => self.filter_many_n::<4>(xs, initial_steady, outs),
            5 => self.filter_many_n::<5>(xs, initial_steady, outs),
            6 => self.filter_many_n::<6>(xs, initial_steady, outs),
            _ => {
                for (x, o) in xs.iter().zip(outs.iter_mut()) {
                    let xb = if initial_steady {
                        x.first().copied().unwrap_or(0.0)
                    } else {
                        0.0
                    };
                    let prefix = o.len() - x.len();
                    o[..prefix].fill(self.output_before(xb));
                    self.filter_into(x, xb, &mut o[prefix..]);
                }
            }
        }
    }

    /// [`ReferenceModel::filter_many_into`] for order `N`, the state in registers.
    fn filter_many_n<const N: usize>(
        &self,
        xs: &[&[f64]],
        initial_steady: bool,
        outs: &mut [&mut [f64]],
    ) {
        let mut b = [0.0; 8];
        let mut a = [0.0; 8];
        b[..=N].copy_from_slice(&self.num[..=N]);
        a[..=N].copy_from_slice(&self.den[..=N]);
        let step = |st: &mut [f64; N], x: f64| -> f64 {
            let y = b[0] * x + st[0];
            for i in 0..N - 1 {
                st[i] = st[i + 1] + b[i + 1] * x - a[i + 1] * y;
            }
            st[N - 1] = b[N] * x - a[N] * y;
            y
        };
        // the steady state before the window, the prefix filled, and the window's part of `o`
        let start = |x: &[f64], o: &mut [f64]| -> [f64; N] {
            let xb = if initial_steady {
                x.first().copied().unwrap_or(0.0)
            } else {
                0.0
            };
            let init = self.initial_state(xb);
            let mut st = [0.0; N];
            st.copy_from_slice(&init[..N]);
            let prefix = o.len() - x.len();
            o[..prefix].fill(self.output_before(xb));
            st
        };
        // channels in pairs: two independent recursions per loop hide each other's latency
        for (pair, out) in xs.chunks(2).zip(outs.chunks_mut(2)) {
            match (pair, out) {
                ([x0, x1], [o0, o1]) if x0.len() == x1.len() => {
                    let (mut s0, mut s1) = (start(x0, o0), start(x1, o1));
                    let (p0, p1) = (o0.len() - x0.len(), o1.len() - x1.len());
                    for (((a0, a1), y0), y1) in x0
                        .iter()
                        .zip(x1.iter())
                        .zip(o0[p0..].iter_mut())
                        .zip(o1[p1..].iter_mut())
                    {
                        *y0 = step(&mut s0, *a0);
                        *y1 = step(&mut s1, *a1);
                    }
                }
                (pair, out) => {
                    for (x, o) in pair.iter().zip(out.iter_mut()) {
                        let mut s0 = start(x, o);
                        let p0 = o.len() - x.len();
                        for (a0, y0) in x.iter().zip(o[p0..].iter_mut()) {
                            *y0 = step(&mut s0, *a0);
                        }
                    }
                }
            }
        }
    }

    /// The value the filter output holds before a window whose input is `x_before` before it.
    pub fn output_before(&self, x_before: f64) -> f64 {
        if x_before == 0.0 {
            0.0
        } else {
            self.dc_gain() * x_before
        }
    }
}

/// One step of the transposed direct-form II recursion of order `n`.
#[inline(always)]
fn df2t_step(b: &[f64], a: &[f64], n: usize, st: &mut [f64], x: f64) -> f64 {
    let y = b[0] * x + st[0];
    for i in 0..n.saturating_sub(1) {
        st[i] = st[i + 1] + b[i + 1] * x - a[i + 1] * y;
    }
    if n >= 1 {
        st[n - 1] = b[n] * x - a[n] * y;
    }
    y
}

/// Schur–Cohn test: are all roots of `1 + a1 z^-1 + … + an z^-n` strictly inside the unit circle?
pub fn schur_stable(den: &[f64]) -> bool {
    let mut a: Vec<f64> = den.to_vec();
    while a.len() > 1 && a[a.len() - 1] == 0.0 {
        a.pop();
    }
    if a.is_empty() || a[0] == 0.0 {
        return false;
    }
    let a0 = a[0];
    for v in a.iter_mut() {
        *v /= a0;
    }
    // step-down recursion on the reflection coefficients
    while a.len() > 1 {
        let n = a.len() - 1;
        let k = a[n];
        if k.abs() >= 1.0 || k.is_nan() {
            return false;
        }
        let s = 1.0 - k * k;
        let next: Vec<f64> = (0..n).map(|i| (a[i] - k * a[n - i]) / s).collect();
        a = next;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rounds to `sig` significant digits, as the paper prints.
    fn sig(v: f64, digits: i32) -> f64 {
        let e = v.abs().log10().floor() as i32;
        let f = 10f64.powi(digits - 1 - e);
        (v * f).round() / f
    }

    #[test]
    fn inner_model_matches_the_paper() {
        // METHOD §2 / paper §4.1: M_i(z) = (0.003131 z + 0.003065) / (z² − 1.932 z + 0.9380)
        let m = ReferenceModel::second_order(20.0, 0.4, 0, 0.004).unwrap();
        assert_eq!(sig(m.num[1], 4), 0.003131);
        assert_eq!(sig(m.num[2], 4), 0.003065);
        assert_eq!(sig(m.den[1], 4), -1.932);
        assert_eq!(sig(m.den[2], 4), 0.9380);
        assert!((m.dc_gain() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn outer_model_matches_the_paper() {
        // M_o(z) = (0.0007852 z + 0.0007706) / (z² − 1.9440 z + 0.9455)
        let m = ReferenceModel::second_order(10.0, 0.7, 0, 0.004).unwrap();
        assert_eq!(sig(m.num[1], 4), 0.0007852);
        assert_eq!(sig(m.num[2], 4), 0.0007706);
        assert_eq!(sig(m.den[1], 5), -1.9440);
        assert_eq!(sig(m.den[2], 4), 0.9455);
    }

    #[test]
    fn step_response_is_sampled_exactly() {
        // the discrete step response equals the continuous one at the samples, for all damping regimes
        for &(w, z) in &[(20.0, 0.4), (10.0, 1.0), (5.0, 2.5), (30.0, 0.999999)] {
            let m = ReferenceModel::second_order(w, z, 2, 0.004).unwrap();
            let y = m.filter(&[1.0; 200], 0.0);
            for (k, yk) in y.iter().enumerate() {
                let t = (k as f64 - 2.0) * 0.004;
                let want = if t <= 0.0 {
                    0.0
                } else {
                    step_response(w, z, t)
                };
                assert!((yk - want).abs() < 1e-9, "w={w} z={z} k={k}");
            }
        }
    }

    #[test]
    fn delay_adds_samples_of_relative_degree() {
        let m = ReferenceModel::second_order(18.0, 0.3, 1, 0.004).unwrap();
        assert_eq!(m.num.len(), 4);
        assert_eq!(&m.num[..2], &[0.0, 0.0]);
        assert_eq!(m.den[3], 0.0);
        let y = m.filter(&[1.0, 0.0, 0.0, 0.0], 0.0);
        assert_eq!(&y[..2], &[0.0, 0.0]);
        assert!(y[2] > 0.0);
    }

    #[test]
    fn filter_many_equals_filter() {
        let m = ReferenceModel::second_order(20.0, 0.4, 1, 0.004).unwrap();
        let a: Vec<f64> = (0..300).map(|k| (k as f64 * 0.1).sin() + 0.5).collect();
        let b: Vec<f64> = (0..300).map(|k| (k as f64 * 0.37).cos()).collect();
        for steady in [true, false] {
            let many = m.filter_many(&[&a, &b], steady);
            for (x, got) in [&a, &b].iter().zip(&many) {
                let xb = if steady { x[0] } else { 0.0 };
                assert_eq!(&m.filter(x, xb), got);
            }
        }
    }

    #[test]
    fn steady_initial_condition_gives_no_transient() {
        let m = ReferenceModel::second_order(20.0, 0.4, 3, 0.004).unwrap();
        let y = m.filter(&[0.7; 50], 0.7);
        assert!(y.iter().all(|v| (v - 0.7).abs() < 1e-12));
    }

    #[test]
    fn bad_models_are_refused_with_a_reason() {
        assert_eq!(
            ReferenceModel::second_order(0.0, 0.4, 0, 0.004),
            Err(ReferenceError::Omega(0.0))
        );
        assert_eq!(
            ReferenceModel::second_order(20.0, -0.1, 0, 0.004),
            Err(ReferenceError::Zeta(-0.1))
        );
        assert!(matches!(
            ReferenceModel::parse_tf("0,0.003131,0.003065/1,-1.932,0.938", 0.004),
            Err(ReferenceError::DcGain { .. })
        ));
        assert_eq!(
            ReferenceModel::parse_tf("0,0.5/1,-1.5", 0.004),
            Err(ReferenceError::Unstable)
        );
        assert_eq!(
            ReferenceModel::parse_tf("0.5,0.5/1,0", 0.004),
            Err(ReferenceError::NotStrictlyProper(0.5))
        );
        assert!(ReferenceModel::parse_spec("20", 0.004).is_err());
        assert!(ReferenceModel::parse_spec("20,0.4,x", 0.004).is_err());
    }

    #[test]
    fn a_custom_model_equal_to_the_second_order_is_accepted() {
        let m = ReferenceModel::second_order(20.0, 0.4, 1, 0.004).unwrap();
        let c = ReferenceModel::custom(&m.num, &m.den, 0.004).unwrap();
        assert_eq!(c.num, m.num);
        assert_eq!(c.den, m.den);
        // first-order model 0.2 z^-1 / (1 - 0.8 z^-1)
        let f = ReferenceModel::parse_tf("0,0.2/1,-0.8", 0.01).unwrap();
        assert!((f.dc_gain() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn schur_cohn_agrees_with_known_roots() {
        assert!(schur_stable(&[1.0, -1.932, 0.938]));
        assert!(!schur_stable(&[1.0, -2.0, 1.0])); // double root at 1
        assert!(!schur_stable(&[1.0, 0.0, -1.21])); // roots ±1.1
        assert!(schur_stable(&[1.0, -0.5]));
        assert!(!schur_stable(&[1.0, -1.5]));
    }
}
