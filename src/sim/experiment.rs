//! The flight experiments the simulator flies: the paper's PRBS identification flight, ArduPilot
//! SystemID's chirp, attitude doublets for evaluation, and (for tests) moment steps and plain
//! hover. An [`Experiment`] turns into per-sample attitude set-points and mixer excitations
//! ([`Inputs`]) on the control grid.
//!
//! Every experiment has the same timeline: `lead_in` seconds of hover, then for each axis in
//! `axes` one segment of the experiment followed by `rest` seconds of hover, then (when
//! `yaw_amplitude` is set) one yaw segment in its own slot, also followed by `rest`. Outside its
//! segments an axis's excitation and set-point are exactly 0, so METHOD §4 finds the excitation
//! windows by `*_exc != 0` and METHOD §8 the doublet segments by a non-zero set-point.

use crate::signals::Axis;

use super::{Rng, SimError};

/// The paper's PRBS (§4.1): a maximal-length binary sequence of ±`amplitude` on the moment, one
/// bit per `clock` seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prbs {
    /// Level, normalised moment. Default 0.15 (the paper's).
    pub amplitude: f64,
    /// Bit period, s. Default 0.056 (14 samples at 250 Hz): the spectrum of a PRBS falls as
    /// sinc²(ω T_c / 2), 3 dB down at ω = 2.78 / T_c = 49.7 rad/s, the paper's 50 rad/s band.
    pub clock: f64,
    /// Excitation time per axis, s. Default 20 (the paper's).
    pub duration: f64,
}

impl Default for Prbs {
    fn default() -> Prbs {
        Prbs {
            amplitude: 0.15,
            clock: 0.056,
            duration: 20.0,
        }
    }
}

/// ArduPilot SystemID's chirp (`AP_Math/chirp.cpp`), injected at the mixer: a raised-cosine
/// fade-in, a dwell at the start frequency, a logarithmic sweep to the stop frequency and a
/// raised-cosine fade-out. Field names follow the `SID_*` parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Chirp {
    /// Magnitude, normalised moment (`SID_MAGNITUDE`). Default 0.15.
    pub amplitude: f64,
    /// Start frequency, Hz (`SID_F_START_HZ`). Default 0.5.
    pub f_start_hz: f64,
    /// Stop frequency, Hz (`SID_F_STOP_HZ`). Default 10 (62.8 rad/s, past the 50 rad/s band).
    pub f_stop_hz: f64,
    /// Record length per axis, s (`SID_T_REC`). Default 20.
    pub duration: f64,
    /// Fade-in time, s (`SID_T_FADE_IN`). Default 2.
    pub fade_in: f64,
    /// Fade-out time, s (`SID_T_FADE_OUT`). Default 1.
    pub fade_out: f64,
    /// Dwell at the start frequency before the sweep, s (`SID_T_CONST`). Default 2.
    pub const_freq: f64,
}

impl Default for Chirp {
    fn default() -> Chirp {
        Chirp {
            amplitude: 0.15,
            f_start_hz: 0.5,
            f_stop_hz: 10.0,
            duration: 20.0,
            fade_in: 2.0,
            fade_out: 1.0,
            const_freq: 2.0,
        }
    }
}

impl Chirp {
    /// The waveform at `t` seconds from the start of the record (0 outside `(0, duration]`), as
    /// ArduPilot's `Chirp::update`.
    pub fn value(&self, t: f64) -> f64 {
        let pi = std::f64::consts::PI;
        let rec = self.duration;
        if t <= 0.0 || t > rec {
            return 0.0;
        }
        let window = if t <= self.fade_in {
            0.5 - 0.5 * (pi * t / self.fade_in).cos()
        } else if t <= rec - self.fade_out {
            1.0
        } else {
            0.5 + 0.5 * (pi * (t - (rec - self.fade_out)) / self.fade_out).cos()
        };
        let w_min = 2.0 * pi * self.f_start_hz;
        let w_max = 2.0 * pi * self.f_stop_hz;
        let phase = if t <= self.const_freq {
            w_min * (t - self.const_freq)
        } else if (w_max - w_min).abs() <= f64::EPSILON * w_max {
            w_min * t
        } else {
            let b = (w_max / w_min).ln();
            let span = rec - self.const_freq;
            (w_min * span / b) * ((b * (t - self.const_freq) / span).exp() - 1.0)
        };
        window * self.amplitude * phase.sin()
    }
}

/// An attitude doublet (paper §4.1): the set-point steps to +`amplitude` for half a period, then
/// to −`amplitude` for the other half, then back to 0 (zero mean).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Doublet {
    /// Full period, s. Default 0.42 (the paper's). Each half lasts round(period / (2 Ts))
    /// samples: 53 samples (0.212 s) at 250 Hz.
    pub period: f64,
    /// Amplitude, rad. Default 22.5° = 0.3927 rad (the paper's).
    pub amplitude: f64,
}

impl Doublet {
    /// The yaw doublet: 2 s period, 10°. Yaw is driven by the rotors' drag torque (about 10
    /// rad/s² per unit moment against 170 on roll), so a 0.42 s doublet is over before any yaw
    /// loop can follow it (standing still would score the best J_r); over 1 s halves a tuned
    /// loop tracks the heading, and 10° keeps the yaw moment within its limit.
    pub fn yaw() -> Doublet {
        Doublet {
            period: 2.0,
            amplitude: 10f64.to_radians(),
        }
    }
}

impl Default for Doublet {
    fn default() -> Doublet {
        Doublet {
            period: 0.42,
            amplitude: 22.5_f64.to_radians(),
        }
    }
}

/// A constant moment step at the mixer (for open-loop and physics checks).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// Level, normalised moment.
    pub amplitude: f64,
    /// Length per axis, s.
    pub duration: f64,
}

/// What is flown on each axis's segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ExperimentKind {
    /// PRBS on the moment (identification).
    Prbs(Prbs),
    /// Chirp on the moment (identification).
    Chirp(Chirp),
    /// Attitude doublet (evaluation).
    Doublet(Doublet),
    /// Moment step (tests).
    Step(Step),
    /// Nothing: hover for the given seconds (one segment, no axis used).
    Hover(f64),
}

impl ExperimentKind {
    /// `"prbs"`, `"chirp"`, `"doublet"`, `"step"` or `"hover"`.
    pub fn name(&self) -> &'static str {
        match self {
            ExperimentKind::Prbs(_) => "prbs",
            ExperimentKind::Chirp(_) => "chirp",
            ExperimentKind::Doublet(_) => "doublet",
            ExperimentKind::Step(_) => "step",
            ExperimentKind::Hover(_) => "hover",
        }
    }
}

/// A whole simulated flight: the experiment, the axes it is flown on in order, and the timeline.
#[derive(Clone, Debug, PartialEq)]
pub struct Experiment {
    /// What each segment holds.
    pub kind: ExperimentKind,
    /// Axes in flight order. Default roll, then pitch (the paper's order).
    pub axes: Vec<Axis>,
    /// Hover before the first segment, s. Default 2.
    pub lead_in: f64,
    /// Hover after each segment, s. Default 3 (longer than the 0.5 s METHOD §4 bridges, and long
    /// enough for the doublet response to settle).
    pub rest: f64,
    /// Vehicle clock at the first sample, s (logs are never re-based to 0). Default 10.
    pub start_time: f64,
    /// The yaw segment, flown after the roll/pitch segments when set, with its own parameters:
    /// a PRBS, chirp or step on the yaw moment (normalised), or a doublet on the heading
    /// set-point ([`Doublet::yaw`]). None (the default): yaw only holds the heading.
    pub yaw: Option<ExperimentKind>,
}

/// The default level of a yaw PRBS or chirp, normalised yaw moment: the yaw moment scale (0.35
/// N·m per unit against 3.1 for roll and pitch) and the larger J_zz make yaw about 16 times less
/// responsive to a unit of moment, so its excitation is larger than the 0.15 of roll and pitch.
pub const YAW_MOMENT_AMPLITUDE: f64 = 0.3;

/// The yaw segment on the grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct YawSegment {
    /// First sample.
    pub start: usize,
    /// Number of samples.
    pub len: usize,
}

/// One axis's segment on the grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Segment {
    /// The axis.
    pub axis: Axis,
    /// First sample.
    pub start: usize,
    /// Number of samples.
    pub len: usize,
}

/// The experiment sampled on the control grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Inputs {
    /// Attitude set-points `[roll, pitch]`, rad, one per sample.
    pub att_sp: [Vec<f64>; 2],
    /// Mixer excitations `[roll, pitch]`, normalised moment, one per sample.
    pub exc: [Vec<f64>; 2],
    /// Each axis's segment, in flight order.
    pub segments: Vec<Segment>,
    /// Heading set-point offsets, rad, one per sample (empty: 0 throughout). The heading held is
    /// the initial one plus this offset.
    pub yaw_sp: Vec<f64>,
    /// Yaw-moment excitation at the mixer, normalised, one per sample (empty: 0 throughout).
    pub yaw_exc: Vec<f64>,
    /// The yaw segment, when yaw is flown.
    pub yaw_segment: Option<YawSegment>,
}

impl Inputs {
    /// Inputs without yaw: set-points and excitations on roll and pitch only.
    pub fn pair(att_sp: [Vec<f64>; 2], exc: [Vec<f64>; 2], segments: Vec<Segment>) -> Inputs {
        Inputs {
            att_sp,
            exc,
            segments,
            yaw_sp: Vec::new(),
            yaw_exc: Vec::new(),
            yaw_segment: None,
        }
    }

    /// The heading set-point offset and the yaw excitation at sample `k` (0 past an empty
    /// series).
    pub fn yaw_at(&self, k: usize) -> (f64, f64) {
        (
            self.yaw_sp.get(k).copied().unwrap_or(0.0),
            self.yaw_exc.get(k).copied().unwrap_or(0.0),
        )
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.att_sp[0].len()
    }

    /// True when there is no sample.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The longest flight simulated, s.
pub const MAX_FLIGHT: f64 = 3600.0;

/// The most samples a flight may have (a bound on memory, about 100 MB of record: 1 h at 250 Hz
/// is 900 000 samples).
pub const MAX_SAMPLES: usize = 1_000_000;

impl Experiment {
    /// An experiment on roll then pitch with the default timeline.
    pub fn new(kind: ExperimentKind) -> Experiment {
        Experiment {
            kind,
            axes: vec![Axis::Roll, Axis::Pitch],
            lead_in: 2.0,
            rest: 3.0,
            start_time: 10.0,
            yaw: None,
        }
    }

    /// The same experiment with a yaw segment after the roll/pitch ones: the roll/pitch
    /// segment's parameters at the yaw level [`YAW_MOMENT_AMPLITUDE`] for a PRBS or chirp,
    /// [`Doublet::yaw`] for a doublet, the same step for a step.
    pub fn with_yaw(mut self) -> Experiment {
        self.yaw = match self.kind {
            ExperimentKind::Prbs(p) => Some(ExperimentKind::Prbs(Prbs {
                amplitude: YAW_MOMENT_AMPLITUDE,
                ..p
            })),
            ExperimentKind::Chirp(c) => Some(ExperimentKind::Chirp(Chirp {
                amplitude: YAW_MOMENT_AMPLITUDE,
                ..c
            })),
            ExperimentKind::Doublet(_) => Some(ExperimentKind::Doublet(Doublet::yaw())),
            ExperimentKind::Step(s) => Some(ExperimentKind::Step(s)),
            ExperimentKind::Hover(_) => None,
        };
        self
    }

    /// The paper's PRBS identification flight (48 s at the defaults).
    pub fn prbs() -> Experiment {
        Experiment::new(ExperimentKind::Prbs(Prbs::default()))
    }

    /// ArduPilot SystemID's chirp on the roll then the pitch moment (48 s at the defaults).
    pub fn chirp() -> Experiment {
        Experiment::new(ExperimentKind::Chirp(Chirp::default()))
    }

    /// The paper's doublets, roll then pitch (8.8 s at the defaults).
    pub fn doublet() -> Experiment {
        Experiment::new(ExperimentKind::Doublet(Doublet::default()))
    }

    /// Seconds of one roll/pitch segment (excitation or doublet), before rounding to samples.
    pub fn segment_seconds(&self) -> f64 {
        kind_seconds(self.kind)
    }

    /// Total flight time, s.
    pub fn flight_seconds(&self) -> f64 {
        let (segments, yaw) = match self.kind {
            ExperimentKind::Hover(_) => (1, 0.0),
            _ => (
                self.axes.len(),
                self.yaw.map_or(0.0, |k| kind_seconds(k) + self.rest),
            ),
        };
        self.lead_in + segments as f64 * (self.segment_seconds() + self.rest) + yaw
    }
}

/// Seconds of one segment of `kind`.
fn kind_seconds(kind: ExperimentKind) -> f64 {
    match kind {
        ExperimentKind::Prbs(p) => p.duration,
        ExperimentKind::Chirp(c) => c.duration,
        ExperimentKind::Doublet(d) => d.period,
        ExperimentKind::Step(s) => s.duration,
        ExperimentKind::Hover(t) => t,
    }
}

impl Experiment {
    /// Checks the parameters.
    ///
    /// # Errors
    /// [`SimError::InvalidExperiment`] saying which parameter is out of range.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |m: String| Err(SimError::InvalidExperiment(m));
        let finite_nonneg = |x: f64| x.is_finite() && x >= 0.0;
        if !finite_nonneg(self.lead_in) || !finite_nonneg(self.rest) {
            return bad(format!(
                "lead-in ({} s) and rest ({} s) must be finite and ≥ 0",
                self.lead_in, self.rest
            ));
        }
        if !self.start_time.is_finite() || self.start_time < 0.0 {
            return bad(format!(
                "start time {} s must be finite and ≥ 0",
                self.start_time
            ));
        }
        let total = self.flight_seconds();
        if !total.is_finite() || total > MAX_FLIGHT {
            return bad(format!(
                "the flight would last {total:.1} s; vrft simulates at most {MAX_FLIGHT} s"
            ));
        }
        if self.axes.is_empty()
            && self.yaw.is_none()
            && !matches!(self.kind, ExperimentKind::Hover(_))
        {
            return bad("no axis to fly the experiment on".to_string());
        }
        validate_kind(self.kind)?;
        match (self.yaw, self.kind) {
            (None, _) | (_, ExperimentKind::Hover(_)) => Ok(()),
            (Some(ExperimentKind::Hover(_)), _) => {
                bad("the yaw segment must be a prbs, chirp, doublet or step".into())
            }
            (Some(kind), _) => validate_kind(kind).map_err(|e| {
                let text = e.to_string().replace("invalid experiment: ", "");
                SimError::InvalidExperiment(format!("yaw: {text}"))
            }),
        }
    }
}

/// Checks one segment's parameters.
fn validate_kind(kind: ExperimentKind) -> Result<(), SimError> {
    let bad = |m: String| Err(SimError::InvalidExperiment(m));
    let seg = kind_seconds(kind);
    if !(seg.is_finite() && seg > 0.0) {
        return bad(format!(
            "the {} segment length {seg} s must be positive",
            kind.name()
        ));
    }
    {
        let amp_ok = |a: f64| a.is_finite() && a > 0.0;
        match kind {
            ExperimentKind::Prbs(p) => {
                if !amp_ok(p.amplitude) {
                    return bad(format!("PRBS amplitude {} must be positive", p.amplitude));
                }
                if !(p.clock.is_finite() && p.clock > 0.0) {
                    return bad(format!("PRBS clock {} s must be positive", p.clock));
                }
            }
            ExperimentKind::Chirp(c) => {
                if !amp_ok(c.amplitude) {
                    return bad(format!("chirp amplitude {} must be positive", c.amplitude));
                }
                if !(c.f_start_hz.is_finite() && c.f_start_hz > 0.0 && c.f_stop_hz.is_finite())
                    || c.f_stop_hz < c.f_start_hz
                {
                    return bad(format!(
                        "chirp frequencies must satisfy 0 < start ({} Hz) ≤ stop ({} Hz)",
                        c.f_start_hz, c.f_stop_hz
                    ));
                }
                let ok = |x: f64| x.is_finite() && x >= 0.0;
                if !(ok(c.fade_in) && ok(c.fade_out) && ok(c.const_freq))
                    || c.fade_in + c.fade_out > c.duration
                    || c.const_freq >= c.duration
                {
                    return bad(format!(
                        "chirp times must satisfy fade-in ({}) + fade-out ({}) ≤ record ({}) and dwell ({}) < record, all ≥ 0 s",
                        c.fade_in, c.fade_out, c.duration, c.const_freq
                    ));
                }
            }
            ExperimentKind::Doublet(d) => {
                if !amp_ok(d.amplitude) || d.amplitude >= 1.2 {
                    return bad(format!(
                        "doublet amplitude {} rad must be in (0, 1.2) rad (under 69°)",
                        d.amplitude
                    ));
                }
            }
            ExperimentKind::Step(s) => {
                if !s.amplitude.is_finite() {
                    return bad(format!("step amplitude {} must be finite", s.amplitude));
                }
            }
            ExperimentKind::Hover(_) => {}
        }
        Ok(())
    }
}

impl Experiment {
    /// Samples the experiment on a grid of step `ts`. The PRBS sequences start from states drawn
    /// from `rng` (so roll and pitch get different sequences with the same parameters).
    ///
    /// # Errors
    /// [`SimError::InvalidExperiment`] as [`Experiment::validate`], or when a segment is shorter
    /// than 2 samples or a PRBS bit shorter than one sample.
    pub fn inputs(&self, ts: f64, rng: &mut Rng) -> Result<Inputs, SimError> {
        self.validate()?;
        if !(1e-5..=0.1).contains(&ts) {
            return Err(SimError::InvalidExperiment(format!(
                "sample time {ts} s must be in [1e-5, 0.1] s"
            )));
        }
        let estimate = self.flight_seconds() / ts;
        if estimate > MAX_SAMPLES as f64 {
            return Err(SimError::InvalidExperiment(format!(
                "the flight would take {estimate:.0} samples of {ts} s; vrft simulates at most {MAX_SAMPLES}"
            )));
        }
        let samples = |s: f64| (s / ts).round() as usize;
        let lead = samples(self.lead_in);
        let rest = samples(self.rest);
        let seg = segment_samples(self.kind, ts)?;
        let axes: &[Axis] = match self.kind {
            ExperimentKind::Hover(_) => &[],
            _ => &self.axes,
        };
        let yaw = match (self.kind, self.yaw) {
            (ExperimentKind::Hover(_), _) | (_, None) => None,
            (_, Some(kind)) => Some((kind, segment_samples(kind, ts)?)),
        };
        let yaw_slot = yaw.map_or(0, |(_, len)| len + rest);
        let n = lead + axes.len().max(usize::from(yaw.is_none())) * (seg + rest) + yaw_slot;
        let mut att_sp = [vec![0.0; n], vec![0.0; n]];
        let mut exc = [vec![0.0; n], vec![0.0; n]];
        let mut segments = Vec::with_capacity(axes.len());
        for (i, &axis) in axes.iter().enumerate() {
            let start = lead + i * (seg + rest);
            segments.push(Segment {
                axis,
                start,
                len: seg,
            });
            let a = axis.index();
            let r = start..start + seg;
            fill(
                self.kind,
                &mut att_sp[a][r.clone()],
                &mut exc[a][r],
                ts,
                rng,
            )?;
        }
        let mut inputs = Inputs::pair(att_sp, exc, segments);
        if let Some((kind, len)) = yaw {
            let start = lead + axes.len() * (seg + rest);
            let (mut sp, mut ex) = (vec![0.0; n], vec![0.0; n]);
            let r = start..start + len;
            fill(kind, &mut sp[r.clone()], &mut ex[r], ts, rng)?;
            inputs.yaw_sp = sp;
            inputs.yaw_exc = ex;
            inputs.yaw_segment = Some(YawSegment { start, len });
        }
        Ok(inputs)
    }
}

/// Samples of one segment of `kind` at `ts` (a doublet: two equal halves, so its mean is
/// exactly 0).
fn segment_samples(kind: ExperimentKind, ts: f64) -> Result<usize, SimError> {
    let samples = |s: f64| (s / ts).round() as usize;
    let seg = match kind {
        ExperimentKind::Doublet(d) => 2 * samples(d.period / 2.0),
        _ => samples(kind_seconds(kind)),
    };
    if seg < 2 {
        return Err(SimError::InvalidExperiment(format!(
            "the {} segment ({} s) is shorter than 2 samples of {ts} s",
            kind.name(),
            kind_seconds(kind)
        )));
    }
    Ok(seg)
}

/// Writes one segment of `kind` into its set-point and excitation slices (equal lengths).
fn fill(
    kind: ExperimentKind,
    sp_out: &mut [f64],
    exc_out: &mut [f64],
    ts: f64,
    rng: &mut Rng,
) -> Result<(), SimError> {
    match kind {
        ExperimentKind::Prbs(p) => {
            let bit = (p.clock / ts).round() as usize;
            if bit < 1 {
                return Err(SimError::InvalidExperiment(format!(
                    "PRBS clock {} s is shorter than one sample of {ts} s",
                    p.clock
                )));
            }
            let mut lfsr = Lfsr::new(rng);
            let mut level = 0.0;
            for (j, x) in exc_out.iter_mut().enumerate() {
                if j % bit == 0 {
                    level = if lfsr.next_bit() {
                        p.amplitude
                    } else {
                        -p.amplitude
                    };
                }
                *x = level;
            }
        }
        ExperimentKind::Chirp(c) => {
            // sample j of the segment is the waveform at (j + ½) Ts: every sample of the
            // segment is inside the record (the window is 0 at both ends)
            for (j, x) in exc_out.iter_mut().enumerate() {
                *x = c.value((j as f64 + 0.5) * ts);
            }
        }
        ExperimentKind::Doublet(d) => {
            let half = sp_out.len() / 2;
            for (j, x) in sp_out.iter_mut().enumerate() {
                *x = if j < half { d.amplitude } else { -d.amplitude };
            }
        }
        ExperimentKind::Step(s) => exc_out.fill(s.amplitude),
        ExperimentKind::Hover(_) => {}
    }
    Ok(())
}

/// A 10-bit Fibonacci LFSR with the primitive polynomial x¹⁰ + x⁷ + 1: a maximal-length
/// sequence of period 1023 bits (57 s at the default clock, longer than a 20 s segment).
struct Lfsr(u16);

impl Lfsr {
    fn new(rng: &mut Rng) -> Lfsr {
        // any non-zero 10-bit state is on the one maximal cycle
        Lfsr(((rng.next_u64() % 1023) + 1) as u16)
    }

    fn next_bit(&mut self) -> bool {
        let s = self.0;
        let fb = ((s >> 9) ^ (s >> 6)) & 1;
        self.0 = ((s << 1) | fb) & 0x3ff;
        fb == 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lfsr_is_maximal_length() {
        let mut rng = Rng::new(3);
        let mut l = Lfsr::new(&mut rng);
        let s0 = l.0;
        let mut period = 0;
        let mut ones = 0;
        loop {
            ones += usize::from(l.next_bit());
            period += 1;
            if l.0 == s0 || period > 2000 {
                break;
            }
        }
        assert_eq!(period, 1023);
        assert_eq!(ones, 512); // an m-sequence has one more 1 than 0s
    }

    #[test]
    fn prbs_timeline_and_levels() {
        let e = Experiment::prbs();
        let mut rng = Rng::new(1);
        let inp = e.inputs(0.004, &mut rng).unwrap();
        assert_eq!(inp.len(), 500 + 2 * (5000 + 750));
        let r = &inp.exc[0];
        let p = &inp.exc[1];
        // roll on [500, 5500), pitch on [6250, 11250), zero elsewhere
        assert!(r[..500].iter().all(|&x| x == 0.0));
        assert!(r[500..5500].iter().all(|&x| x.abs() == 0.15));
        assert!(r[5500..].iter().all(|&x| x == 0.0));
        assert!(p[..6250].iter().all(|&x| x == 0.0));
        assert!(p[6250..11250].iter().all(|&x| x.abs() == 0.15));
        assert!(p[11250..].iter().all(|&x| x == 0.0));
        // levels change only on 14-sample clock edges
        for k in 501..5500 {
            if r[k] != r[k - 1] {
                assert_eq!((k - 500) % 14, 0, "switch at {k}");
            }
        }
        assert_ne!(r[500..5500], p[6250..11250]);
        assert!(inp.att_sp.iter().all(|v| v.iter().all(|&x| x == 0.0)));
    }

    #[test]
    fn doublet_is_zero_mean_and_zero_outside() {
        let inp = Experiment::doublet()
            .inputs(0.004, &mut Rng::new(0))
            .unwrap();
        let a = 22.5_f64.to_radians();
        let sp = &inp.att_sp[0];
        let nz: Vec<usize> = (0..sp.len()).filter(|&k| sp[k] != 0.0).collect();
        assert_eq!(nz.first(), Some(&500));
        assert_eq!(nz.len(), 106);
        assert_eq!(nz.last(), Some(&605));
        assert!(sp[500..553].iter().all(|&x| x == a));
        assert!(sp[553..606].iter().all(|&x| x == -a));
        // zero mean: as many samples at +A as at −A
        let pos = sp.iter().filter(|&&x| x > 0.0).count();
        let neg = sp.iter().filter(|&&x| x < 0.0).count();
        assert_eq!((pos, neg), (53, 53));
        assert!(inp.exc.iter().all(|v| v.iter().all(|&x| x == 0.0)));
        assert_eq!(inp.segments[1].start, 500 + 106 + 750);
    }

    #[test]
    fn chirp_follows_the_ardupilot_waveform() {
        let c = Chirp::default();
        assert_eq!(c.value(0.0), 0.0);
        assert_eq!(c.value(20.01), 0.0);
        // in the full-amplitude dwell: sin(w_min (t - T_const)) at 0.5 Hz
        // a quarter period before the sweep starts, still inside the 2 s fade-in
        let t = 2.0 - 0.25;
        let w = 0.5 - 0.5 * (std::f64::consts::PI * t / 2.0).cos();
        let expect = w * 0.15 * (std::f64::consts::PI * (t - 2.0)).sin();
        assert!((c.value(t) - expect).abs() < 1e-15);
        // instantaneous frequency reaches f_stop at the end: phase slope over the last 1 ms
        let b = (10.0f64 / 0.5).ln();
        let phase =
            |t: f64| (std::f64::consts::PI * 18.0 / b) * ((b * (t - 2.0) / 18.0).exp() - 1.0);
        let slope = (phase(20.0) - phase(19.999)) / 0.001;
        assert!((slope / (2.0 * std::f64::consts::PI) - 10.0).abs() < 0.01);
        // amplitude never exceeds the magnitude
        assert!((0..5000).all(|j| c.value(j as f64 * 0.004).abs() <= 0.15));
    }

    #[test]
    fn bad_parameters_are_refused() {
        let mut e = Experiment::prbs();
        e.kind = ExperimentKind::Prbs(Prbs {
            duration: -1.0,
            ..Prbs::default()
        });
        assert!(e.validate().is_err());
        let mut e = Experiment::prbs();
        e.rest = f64::NAN;
        assert!(e.validate().is_err());
        let mut e = Experiment::prbs();
        e.kind = ExperimentKind::Prbs(Prbs {
            duration: 1e9,
            ..Prbs::default()
        });
        assert!(e.validate().is_err());
        // too many samples for the memory bound, and nonsense sample times
        let e = Experiment::prbs();
        assert!(e.inputs(1e-5, &mut Rng::new(0)).is_err());
        assert!(e.inputs(0.0, &mut Rng::new(0)).is_err());
        assert!(e.inputs(f64::NAN, &mut Rng::new(0)).is_err());
    }
}
