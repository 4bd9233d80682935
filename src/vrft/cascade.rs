//! The cascade tuning of METHOD §4-7: per window, the virtual signals of the inner loop
//! (`u_L = M_i u`, `y_L = M_i y_i`, `e_L = y_i − y_L`) and its velocity-form regression
//! `Δu_L = K_P Δe_L + K_I Ts e_L − K_D Δ²y_L / Ts`; then, with the inner gains fixed, the virtual
//! inner error `e_i` from the inverse inner controller, `r_i = e_i + y_i`, and the outer
//! position-form regression `M_o r_i = K_P^O (I − M_o) y_o`.

use nalgebra::{Matrix2, Matrix4};

use super::controller::{ControllerClass, Mat2};
use super::reference::{ReferenceError, ReferenceModel};
use super::solver::{solve_iv, solve_ols, Block, Fit, SolveError, Weight};
use crate::signals::{Axis, Channel, Signals};
use crate::units::Seconds;
use crate::window::{excitation, Window};

/// MIMO (full 2x2 gains, one regression for both axes) or SISO (each axis on its own).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Full 2x2 matrices with the roll/pitch cross terms.
    Mimo,
    /// Diagonal gains, each axis from its own windows.
    Siso,
}

/// The signal the instrument is built from (METHOD §6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Instrument {
    /// s = ū, the logged excitation: consistent on closed-loop data.
    Excitation,
    /// s = the loop's input (u for the inner loop, r_i for the outer): the paper's literal choice.
    Input,
    /// Ordinary least squares.
    None,
    /// s = r_o, the logged angle set-point: external to the loop, so uncorrelated with the
    /// noise; valid when the set-point excites the window (METHOD §6, last line).
    Setpoint,
}

impl Instrument {
    /// Name as the CLI and JSON spell it.
    pub fn name(self) -> &'static str {
        match self {
            Instrument::Excitation => "excitation",
            Instrument::Input => "input",
            Instrument::None => "none",
            Instrument::Setpoint => "setpoint",
        }
    }
}

/// What every signal is taken to be before a window (METHOD §4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Initial {
    /// Constant at its value on the window's first sample.
    Steady,
    /// Zero.
    Zero,
}

/// A reference model as the user specified it (built once Ts is known).
#[derive(Clone, Debug, PartialEq)]
pub enum ReferenceSpec {
    /// `W,ZETA[,DELAY]`.
    SecondOrder {
        /// rad/s.
        omega: f64,
        /// Damping.
        zeta: f64,
        /// Extra samples of delay.
        delay: usize,
    },
    /// Custom coefficients of z^0, z^-1, ….
    Tf {
        /// Numerator.
        num: Vec<f64>,
        /// Denominator.
        den: Vec<f64>,
    },
}

impl ReferenceSpec {
    /// The model at sample time `ts`.
    ///
    /// # Errors
    /// [`ReferenceError`] when the model is refused.
    pub fn build(&self, ts: Seconds) -> Result<ReferenceModel, ReferenceError> {
        match self {
            ReferenceSpec::SecondOrder { omega, zeta, delay } => {
                ReferenceModel::second_order(*omega, *zeta, *delay, ts)
            }
            ReferenceSpec::Tf { num, den } => ReferenceModel::custom(num, den, ts),
        }
    }
}

/// Options of a tuning run; `Default` gives METHOD's defaults.
#[derive(Clone, Debug)]
pub struct TuneOptions {
    /// MIMO or SISO.
    pub mode: Mode,
    /// Inner reference model (paper: 20 rad/s, 0.4).
    pub inner: ReferenceSpec,
    /// Outer reference model (paper: 10 rad/s, 0.7).
    pub outer: ReferenceSpec,
    /// Instrument signal.
    pub instrument: Instrument,
    /// Instrument half-length l.
    pub lag: usize,
    /// Samples left out at the start of each window.
    pub discard: usize,
    /// IV weight.
    pub weight: Weight,
    /// Pre-window assumption.
    pub initial: Initial,
    /// Inner PID derivative form.
    pub controller: ControllerClass,
    /// Windows to use instead of the detected ones.
    pub windows: Option<Vec<Window>>,
    /// Inner gains to hold instead of tuning them (K_P^I, K_I^I, K_D^I): only the outer loop is
    /// tuned (used when the log's rate signals are too slow for the inner loop).
    pub fixed_inner: Option<[Mat2; 3]>,
}

impl Default for TuneOptions {
    fn default() -> Self {
        TuneOptions {
            mode: Mode::Mimo,
            inner: ReferenceSpec::SecondOrder {
                omega: 20.0,
                zeta: 0.4,
                delay: 0,
            },
            outer: ReferenceSpec::SecondOrder {
                omega: 10.0,
                zeta: 0.7,
                delay: 0,
            },
            instrument: Instrument::Excitation,
            lag: 10,
            discard: 50,
            weight: Weight::Identity,
            initial: Initial::Steady,
            controller: ControllerClass::Px4,
            windows: None,
            fixed_inner: None,
        }
    }
}

/// Why tuning failed.
#[derive(Debug, thiserror::Error)]
pub enum TuneError {
    /// A reference model was refused.
    #[error("{which} reference model")]
    Reference {
        /// `inner` or `outer`.
        which: &'static str,
        /// Why.
        source: ReferenceError,
    },
    /// No excitation in the record and no window given.
    #[error("no excitation found: roll_exc and pitch_exc are zero throughout the record; log the injected excitation, or give the spans with --window START:END and use --instrument input (biased on closed-loop data)")]
    NoExcitation,
    /// An axis has no window (SISO).
    #[error("no window for the {axis} axis: SISO tunes each axis from its own windows; excite {axis} too, give a {axis}: span with --window, or tune --mimo")]
    NoWindowForAxis {
        /// Axis.
        axis: &'static str,
    },
    /// The excitation instrument over a window with no excitation.
    #[error("--instrument excitation needs the logged excitation, but {channel} is zero throughout the window {start_s}–{end_s} s; use a window with excitation or --instrument input")]
    NoExcitationInWindow {
        /// Channel.
        channel: &'static str,
        /// Start.
        start_s: f64,
        /// End.
        end_s: f64,
    },
    /// The set-point instrument over a window where no set-point moves.
    #[error("--instrument setpoint needs a moving attitude set-point, but {channel} is constant throughout the window {start_s}–{end_s} s; use a window where the set-point excites the loop, or --instrument input")]
    StillSetpointInWindow {
        /// Channel.
        channel: &'static str,
        /// Start.
        start_s: f64,
        /// End.
        end_s: f64,
    },
    /// The moment command does not move where it must carry the excitation.
    #[error("{channel} is constant over the window {start_s}–{end_s} s, yet it must carry the controller's output plus the excitation: the moment command is not logged or is mapped from the wrong field (see `vrft inspect`)")]
    DeadCommand {
        /// Channel.
        channel: &'static str,
        /// Start.
        start_s: f64,
        /// End.
        end_s: f64,
    },
    /// MIMO with the excitation instrument needs excitation on both axes.
    #[error("MIMO tuning needs excitation on both axes, but {axis}_exc is zero in every window: the cross terms cannot be identified; excite {axis} too, or tune with --siso")]
    AxisNotExcited {
        /// Axis.
        axis: &'static str,
    },
    /// The lag is too short for the number of unknowns.
    #[error("--lag {lag} gives {rows} instrument equations for {params} unknowns; use --lag {min} or more")]
    LagTooShort {
        /// l.
        lag: usize,
        /// Rows of R.
        rows: usize,
        /// Unknowns.
        params: usize,
        /// Smallest usable lag.
        min: usize,
    },
    /// A fit failed.
    #[error("{loop_name} loop ({axis})")]
    Solve {
        /// `inner` or `outer`.
        loop_name: &'static str,
        /// Axis or `both`.
        axis: &'static str,
        /// Why.
        source: SolveError,
    },
    /// The record is unusable.
    #[error("the record has non-finite values in {0}")]
    NotFinite(&'static str),
}

/// A window as it was used.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct WindowUse {
    /// `roll`, `pitch` or `both`.
    pub axis: &'static str,
    /// First sample time, s.
    pub start_s: Seconds,
    /// Last sample time, s.
    pub end_s: Seconds,
    /// Samples in the window.
    pub samples: usize,
}

/// Diagnostics of one fit.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LoopDiagnostics {
    /// `inner` or `outer`.
    #[serde(rename = "loop")]
    pub loop_name: &'static str,
    /// `both` (MIMO), `roll` or `pitch` (SISO).
    pub axis: &'static str,
    /// Equations N (time instants).
    pub equations: usize,
    /// Condition number of the column-scaled system.
    pub condition: f64,
    /// RMS of the regression residual.
    pub residual_rms: f64,
}

/// Tuned gains; the outer loop may be undefined (METHOD §7).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TunedGains {
    /// Outer P, or None when undefined.
    pub outer_p: Option<Mat2>,
    /// Inner P.
    pub inner_p: Mat2,
    /// Inner I.
    pub inner_i: Mat2,
    /// Inner D.
    pub inner_d: Mat2,
}

impl TunedGains {
    /// The full cascade gains, when the outer loop is defined.
    pub fn to_gains(&self) -> Option<super::Gains> {
        Some(super::Gains {
            outer_p: self.outer_p?,
            inner_p: self.inner_p,
            inner_i: self.inner_i,
            inner_d: self.inner_d,
        })
    }
}

/// Everything a tuning run produced (METHOD §9).
#[derive(Clone, Debug)]
pub struct TuneResult {
    /// Mode.
    pub mode: Mode,
    /// Sample time, s.
    pub ts: Seconds,
    /// Inner model.
    pub inner: ReferenceModel,
    /// Outer model.
    pub outer: ReferenceModel,
    /// Instrument.
    pub instrument: Instrument,
    /// l.
    pub lag: usize,
    /// Discard.
    pub discard: usize,
    /// Controller class.
    pub controller: ControllerClass,
    /// Gains.
    pub gains: TunedGains,
    /// Windows used.
    pub windows: Vec<WindowUse>,
    /// One entry per fit.
    pub loops: Vec<LoopDiagnostics>,
    /// Warnings.
    pub warnings: Vec<String>,
}

impl TuneResult {
    /// The inner-loop diagnostics summed over fits: equations added, the worst condition, the
    /// pooled residual RMS.
    pub fn inner_summary(&self) -> (usize, f64, f64) {
        summary(self.loops.iter().filter(|l| l.loop_name == "inner"))
    }
}

fn summary<'a>(it: impl Iterator<Item = &'a LoopDiagnostics>) -> (usize, f64, f64) {
    let (mut n, mut c, mut ss, mut w) = (0usize, 0.0f64, 0.0f64, 0.0f64);
    for l in it {
        n += l.equations;
        c = c.max(l.condition);
        ss += l.residual_rms * l.residual_rms * l.equations as f64;
        w += l.equations as f64;
    }
    (n, c, if w > 0.0 { (ss / w).sqrt() } else { 0.0 })
}

const MATS_INNER: [&str; 3] = ["K_P^I", "K_I^I", "K_D^I"];

fn axis_label(axis: Option<Axis>) -> &'static str {
    axis.map_or("both", Axis::name)
}

/// Value before the window (METHOD §4).
fn before(x: &[f64], initial: Initial) -> f64 {
    match initial {
        Initial::Steady => x.first().copied().unwrap_or(0.0),
        Initial::Zero => 0.0,
    }
}

/// First difference in place over `x[start..]`, with `prev` before `x[start]`.
fn diff_in_place(x: &mut [f64], start: usize, prev: f64) {
    let mut p = prev;
    for v in x[start..].iter_mut() {
        let cur = *v;
        *v = cur - p;
        p = cur;
    }
}

/// Second difference in place over `x[start..]`, with `prev` constant before `x[start]`.
fn diff2_in_place(x: &mut [f64], start: usize, prev: f64) {
    let (mut p1, mut p2) = (prev, prev);
    for v in x[start..].iter_mut() {
        let cur = *v;
        *v = cur - 2.0 * p1 + p2;
        p2 = p1;
        p1 = cur;
    }
}

/// Second difference with a constant value before the start.
fn diff2(x: &[f64], prev: f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(x.len());
    let (mut p1, mut p2) = (prev, prev);
    for &v in x {
        out.push(v - 2.0 * p1 + p2);
        p2 = p1;
        p1 = v;
    }
    out
}

/// Equations a window of `n` samples gives.
fn equation_range(
    n: usize,
    discard: usize,
    lag: usize,
    instrument: Instrument,
) -> Option<(usize, usize)> {
    let tail = if instrument == Instrument::None {
        0
    } else {
        lag
    };
    let count = n.checked_sub(discard + tail)?;
    (count > 0).then_some((discard, count))
}

struct Ctx<'a> {
    s: &'a Signals,
    opts: &'a TuneOptions,
    warnings: Vec<String>,
}

impl Ctx<'_> {
    fn span(&self, w: &Window) -> (f64, f64) {
        (self.s.time_s[w.first], self.s.time_s[w.last])
    }

    /// The inner-loop block of one window for the given axes.
    fn inner_block(&self, w: &Window, axes: &[Axis], mi: &ReferenceModel) -> Block {
        let ts = self.s.ts;
        let init = self.opts.initial;
        let steady = init == Initial::Steady;
        let r = w.first..w.last + 1;
        let mut de = Vec::new();
        let mut ie = Vec::new();
        let mut dd = Vec::new();
        let mut y = Vec::new();
        let mut inst = Vec::new();
        // every signal to filter by M_i, filtered together: u, y_i (and s) per axis
        let mut raw: Vec<&[f64]> = Vec::new();
        for &ax in axes {
            raw.push(&self.s.get(ax.cmd())[r.clone()]);
            raw.push(&self.s.get(ax.rate())[r.clone()]);
            match self.opts.instrument {
                Instrument::Excitation => raw.push(&self.s.get(ax.exc())[r.clone()]),
                Instrument::Input => raw.push(&self.s.get(ax.cmd())[r.clone()]),
                Instrument::Setpoint => raw.push(&self.s.get(ax.angle_sp())[r.clone()]),
                Instrument::None => {}
            }
        }
        let lag = self.opts.lag;
        let per = if self.opts.instrument == Instrument::None {
            2
        } else {
            3
        };
        let mut filtered = mi.filter_many_prefixed(&raw, steady, lag).into_iter();
        for (i, _) in axes.iter().enumerate() {
            let yi = raw[per * i + 1];
            let (ub, yb) = (before(raw[per * i], init), before(yi, init));
            let (ulb, ylb) = (mi.output_before(ub), mi.output_before(yb));
            let elb = yb - ylb;
            let mut ul = filtered.next().unwrap_or_default();
            let mut yl = filtered.next().unwrap_or_default();
            // Δu_L in place, then drop the prefix
            diff_in_place(&mut ul, lag, ulb);
            ul.drain(..lag);
            // e_L = y_i − y_L, its difference and Ts e_L
            let mut d_e = Vec::with_capacity(yi.len());
            let mut i_e = Vec::with_capacity(yi.len());
            let mut prev = elb;
            for (k, &v) in yi.iter().enumerate() {
                let el = v - yl[lag + k];
                d_e.push(el - prev);
                i_e.push(ts * el);
                prev = el;
            }
            // the derivative regressor in place of y_L
            match self.opts.controller {
                ControllerClass::Px4 => {
                    diff2_in_place(&mut yl, lag, ylb);
                    yl.drain(..lag);
                    yl.iter_mut().for_each(|v| *v = -*v / ts);
                }
                ControllerClass::Ardupilot => {
                    let el: Vec<f64> = i_e.iter().map(|v| v / ts).collect();
                    yl = diff2(&el, elb).into_iter().map(|v| v / ts).collect();
                }
            }
            y.push(ul);
            de.push(d_e);
            ie.push(i_e);
            dd.push(yl);
            if per == 3 {
                inst.push(filtered.next().unwrap_or_default());
            }
        }
        let mut psi = de;
        psi.extend(ie);
        psi.extend(dd);
        let (first, count) = equation_range(
            w.samples(),
            self.opts.discard,
            self.opts.lag,
            self.opts.instrument,
        )
        .unwrap_or((0, 0));
        Block {
            y,
            psi,
            s: inst,
            first,
            count,
        }
    }

    /// The outer-loop block of one window.
    fn outer_block(
        &self,
        w: &Window,
        axes: &[Axis],
        mo: &ReferenceModel,
        ri: &[Vec<f64>; 2],
    ) -> Block {
        let init = self.opts.initial;
        let steady = init == Initial::Steady;
        let r = w.first..w.last + 1;
        let mut raw: Vec<&[f64]> = Vec::new();
        for &ax in axes {
            raw.push(&ri[ax.index()][r.clone()]);
            raw.push(&self.s.get(ax.angle())[r.clone()]);
            match self.opts.instrument {
                Instrument::Excitation => raw.push(&self.s.get(ax.exc())[r.clone()]),
                Instrument::Setpoint => raw.push(&self.s.get(ax.angle_sp())[r.clone()]),
                Instrument::Input | Instrument::None => {}
            }
        }
        let lag = self.opts.lag;
        let per = if matches!(
            self.opts.instrument,
            Instrument::Excitation | Instrument::Setpoint
        ) {
            3
        } else {
            2
        };
        let mut filtered = mo.filter_many_prefixed(&raw, steady, lag).into_iter();
        let mut y = Vec::new();
        let mut psi = Vec::new();
        let mut inst = Vec::new();
        for (i, _) in axes.iter().enumerate() {
            let yo = raw[per * i + 1];
            let target = filtered.next().unwrap_or_default();
            let mut yol = filtered.next().unwrap_or_default();
            yol.drain(..lag);
            for (v, o) in yol.iter_mut().zip(yo) {
                *v = o - *v;
            }
            psi.push(yol);
            match self.opts.instrument {
                Instrument::Excitation | Instrument::Setpoint => {
                    inst.push(filtered.next().unwrap_or_default());
                    let mut t = target;
                    t.drain(..lag);
                    y.push(t);
                }
                Instrument::Input => {
                    y.push(target[lag..].to_vec());
                    inst.push(target);
                }
                Instrument::None => y.push(target[lag..].to_vec()),
            }
        }
        let (first, count) = equation_range(
            w.samples(),
            self.opts.discard,
            self.opts.lag,
            self.opts.instrument,
        )
        .unwrap_or((0, 0));
        Block {
            y,
            psi,
            s: inst,
            first,
            count,
        }
    }

    fn fit(
        &self,
        blocks: &[Block],
        m: usize,
        p: usize,
        names: &dyn Fn(usize) -> String,
    ) -> Result<Fit, SolveError> {
        match self.opts.instrument {
            Instrument::None => solve_ols(blocks, m, p, names),
            _ => solve_iv(blocks, m, p, self.opts.lag, self.opts.weight, names),
        }
    }
}

/// Tunes the cascade on a uniform record (METHOD §4-7).
///
/// # Errors
/// [`TuneError`] when a reference model is refused, there is no usable window, a fit is
/// rank-deficient, or the record holds non-finite values.
pub fn tune(s: &Signals, opts: &TuneOptions) -> Result<TuneResult, TuneError> {
    let ts = s.ts;
    let mi = opts
        .inner
        .build(ts)
        .map_err(|source| TuneError::Reference {
            which: "inner",
            source,
        })?;
    let mo = opts
        .outer
        .build(ts)
        .map_err(|source| TuneError::Reference {
            which: "outer",
            source,
        })?;
    for c in Channel::ALL {
        // a sum is NaN or infinite exactly when some term is non-finite (or it overflows)
        let sum: f64 = s.get(c).iter().map(|v| v * 0.0).sum();
        if !sum.is_finite() {
            return Err(TuneError::NotFinite(c.name()));
        }
    }
    let m_total = if opts.mode == Mode::Mimo { 2 } else { 1 };
    if opts.instrument != Instrument::None {
        // inner loop: q = ms (2l+1) rows per output, p = 3 ms regressors
        let rows = 2 * opts.lag + 1;
        if rows < 3 {
            return Err(TuneError::LagTooShort {
                lag: opts.lag,
                rows: rows * m_total * m_total,
                params: 3 * m_total * m_total,
                min: 1,
            });
        }
    }
    let mut ctx = Ctx {
        s,
        opts,
        warnings: Vec::new(),
    };
    match opts.instrument {
        Instrument::Input => ctx.warnings.push("instrument `input` (s = u) is the paper's literal choice: on closed-loop data u carries the measurement noise back through the controller, so the estimate is biased and the bias does not shrink with more data; the default `excitation` is consistent".into()),
        Instrument::None => ctx.warnings.push("instrument `none` is ordinary least squares: biased under measurement noise; for comparison only".into()),
        Instrument::Excitation | Instrument::Setpoint => {}
    }
    let windows = match &opts.windows {
        Some(w) => w.clone(),
        None => {
            let w = excitation::find(s);
            if w.is_empty() {
                return Err(TuneError::NoExcitation);
            }
            w
        }
    };
    let mut uses = Vec::new();
    let mut usable = Vec::new();
    for w in &windows {
        let (a, b) = ctx.span(w);
        let eq = equation_range(w.samples(), opts.discard, opts.lag, opts.instrument);
        match eq {
            None => ctx.warnings.push(format!(
                "window {a:.3}–{b:.3} s ({}) has {} samples, fewer than discard {} + lag {} + 1: left out",
                axis_label(w.axis),
                w.samples(),
                opts.discard,
                opts.lag
            )),
            Some((_, count)) => {
                if count < 250 {
                    ctx.warnings.push(format!(
                        "window {a:.3}–{b:.3} s ({}) gives only {count} equations; a few seconds of excitation per axis give a better-conditioned fit",
                        axis_label(w.axis)
                    ));
                }
                check_window(&mut ctx, w, opts)?;
                uses.push(WindowUse {
                    axis: axis_label(w.axis),
                    start_s: a,
                    end_s: b,
                    samples: w.samples(),
                });
                usable.push(w.clone());
            }
        }
    }
    if opts.mode == Mode::Mimo && opts.instrument == Instrument::Excitation {
        for ax in Axis::BOTH {
            let excited = usable
                .iter()
                .any(|w| s.get(ax.exc())[w.first..=w.last].iter().any(|v| *v != 0.0));
            let moving = usable
                .iter()
                .any(|w| s.get(ax.rate())[w.first..=w.last].iter().any(|v| *v != 0.0));
            if !excited && moving {
                return Err(TuneError::AxisNotExcited { axis: ax.name() });
            }
        }
    }
    let mut loops = Vec::new();
    let (inner_p, inner_i, inner_d);
    match (opts.mode, opts.fixed_inner) {
        (_, Some([p, i, d])) => {
            let dg = |m: Mat2| {
                if opts.mode == Mode::Siso {
                    Matrix2::new(m[(0, 0)], 0.0, 0.0, m[(1, 1)])
                } else {
                    m
                }
            };
            inner_p = dg(p);
            inner_i = dg(i);
            inner_d = dg(d);
            ctx.warnings.push("the inner loop was not tuned: its gains are held at the given ones and only the outer loop is tuned".into());
        }
        (Mode::Mimo, None) => {
            let blocks: Vec<Block> = par_map(&usable, |w| ctx.inner_block(w, &Axis::BOTH, &mi));
            let names = |k: usize| {
                let (j, a) = (k / 2, k % 2);
                format!(
                    "{}[{}<-{}]",
                    MATS_INNER[j / 2],
                    Axis::BOTH[a].name(),
                    Axis::BOTH[j % 2].name()
                )
            };
            let fit = ctx
                .fit(&blocks, 2, 6, &names)
                .map_err(|source| TuneError::Solve {
                    loop_name: "inner",
                    axis: "both",
                    source,
                })?;
            let th = &fit.theta;
            let mat =
                |c: usize| Matrix2::new(th[(0, c)], th[(0, c + 1)], th[(1, c)], th[(1, c + 1)]);
            inner_p = mat(0);
            inner_i = mat(2);
            inner_d = mat(4);
            loops.push(diag("inner", "both", &fit));
        }
        (Mode::Siso, None) => {
            let mut g = [[0.0f64; 3]; 2];
            for ax in Axis::BOTH {
                let own: Vec<&Window> = usable.iter().filter(|w| w.serves(ax)).collect();
                if own.is_empty() {
                    return Err(TuneError::NoWindowForAxis { axis: ax.name() });
                }
                let blocks: Vec<Block> =
                    own.iter().map(|w| ctx.inner_block(w, &[ax], &mi)).collect();
                let names = |k: usize| format!("{}[{}]", MATS_INNER[k], ax.name());
                let fit = ctx
                    .fit(&blocks, 1, 3, &names)
                    .map_err(|source| TuneError::Solve {
                        loop_name: "inner",
                        axis: ax.name(),
                        source,
                    })?;
                for (j, gj) in g[ax.index()].iter_mut().enumerate() {
                    *gj = fit.theta[(0, j)];
                }
                loops.push(diag("inner", ax.name(), &fit));
            }
            let dg = |j: usize| Matrix2::new(g[0][j], 0.0, 0.0, g[1][j]);
            inner_p = dg(0);
            inner_i = dg(1);
            inner_d = dg(2);
        }
    }
    // outer loop
    let outer_p = match virtual_rate_setpoint(s, &inner_p, &inner_i, &inner_d, opts.controller) {
        Err(why) => {
            ctx.warnings.push(format!("outer loop undefined: {why}"));
            None
        }
        Ok(ri) => match opts.mode {
            Mode::Mimo => {
                let blocks: Vec<Block> =
                    par_map(&usable, |w| ctx.outer_block(w, &Axis::BOTH, &mo, &ri));
                let names = |k: usize| {
                    let (j, a) = (k / 2, k % 2);
                    format!("K_P^O[{}<-{}]", Axis::BOTH[a].name(), Axis::BOTH[j].name())
                };
                let fit = ctx
                    .fit(&blocks, 2, 2, &names)
                    .map_err(|source| TuneError::Solve {
                        loop_name: "outer",
                        axis: "both",
                        source,
                    })?;
                loops.push(diag("outer", "both", &fit));
                let th = &fit.theta;
                Some(Matrix2::new(th[(0, 0)], th[(0, 1)], th[(1, 0)], th[(1, 1)]))
            }
            Mode::Siso => {
                let mut k = [0.0; 2];
                for ax in Axis::BOTH {
                    let own: Vec<&Window> = usable.iter().filter(|w| w.serves(ax)).collect();
                    let blocks: Vec<Block> = own
                        .iter()
                        .map(|w| ctx.outer_block(w, &[ax], &mo, &ri))
                        .collect();
                    let names = |_k: usize| format!("K_P^O[{}]", ax.name());
                    let fit =
                        ctx.fit(&blocks, 1, 1, &names)
                            .map_err(|source| TuneError::Solve {
                                loop_name: "outer",
                                axis: ax.name(),
                                source,
                            })?;
                    k[ax.index()] = fit.theta[(0, 0)];
                    loops.push(diag("outer", ax.name(), &fit));
                }
                Some(Matrix2::new(k[0], 0.0, 0.0, k[1]))
            }
        },
    };
    for (name, m) in [
        ("K_P^I", Some(inner_p)),
        ("K_I^I", Some(inner_i)),
        ("K_D^I", Some(inner_d)),
        ("K_P^O", outer_p),
    ] {
        let Some(m) = m else { continue };
        for ax in Axis::BOTH {
            let v = m[(ax.index(), ax.index())];
            if v < 0.0 {
                ctx.warnings.push(format!(
                    "{name}[{0}<-{0}] is negative ({v:.4e}): PX4 and ArduPilot take no negative gains, and a negative gain usually means the reference model asks more than the vehicle's dynamics (motor lag, delay) allow; try a delay (e.g. --inner 20,0.4,1 --outer 10,0.7,1) or a slower ω",
                    ax.name()
                ));
            }
        }
    }
    for l in &loops {
        if l.condition > 1e8 {
            ctx.warnings.push(format!(
                "{} loop ({}) is ill-conditioned (condition {:.2e}): the gains are poorly determined; excite longer or harder",
                l.loop_name, l.axis, l.condition
            ));
        }
    }
    Ok(TuneResult {
        mode: opts.mode,
        ts,
        inner: mi,
        outer: mo,
        instrument: opts.instrument,
        lag: opts.lag,
        discard: opts.discard,
        controller: opts.controller,
        gains: TunedGains {
            outer_p,
            inner_p,
            inner_i,
            inner_d,
        },
        windows: uses,
        loops,
        warnings: ctx.warnings,
    })
}

/// Maps windows to blocks on two threads (the machine's cores), keeping the order.
fn par_map<F: Fn(&Window) -> Block + Sync>(windows: &[Window], f: F) -> Vec<Block> {
    if windows.len() < 2 {
        return windows.iter().map(&f).collect();
    }
    let mid = windows.len() / 2;
    let (a, b) = windows.split_at(mid);
    std::thread::scope(|sc| {
        let h = sc.spawn(|| b.iter().map(&f).collect::<Vec<Block>>());
        let mut out: Vec<Block> = a.iter().map(&f).collect();
        match h.join() {
            Ok(rest) => out.extend(rest),
            Err(_) => out.extend(b.iter().map(&f)),
        }
        out
    })
}

fn diag(loop_name: &'static str, axis: &'static str, fit: &Fit) -> LoopDiagnostics {
    LoopDiagnostics {
        loop_name,
        axis,
        equations: fit.equations,
        condition: fit.condition,
        residual_rms: fit.residual_rms,
    }
}

/// Per-window checks that give warnings (clipping, weak excitation) or errors (no excitation
/// for the excitation instrument).
fn check_window(ctx: &mut Ctx, w: &Window, opts: &TuneOptions) -> Result<(), TuneError> {
    let (a, b) = ctx.span(w);
    let r = w.first..w.last + 1;
    let axes: Vec<Axis> = match (opts.mode, w.axis) {
        (Mode::Mimo, _) | (_, None) => Axis::BOTH.to_vec(),
        (Mode::Siso, Some(ax)) => vec![ax],
    };
    let mut any_exc = false;
    for &ax in &axes {
        let exc = &ctx.s.get(ax.exc())[r.clone()];
        let cmd = &ctx.s.get(ax.cmd())[r.clone()];
        let n = cmd.len() as f64;
        let exc_rms = (exc.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
        if exc_rms > 0.0 {
            any_exc = true;
        }
        let mean = cmd.iter().sum::<f64>() / n;
        let cmd_rms = (cmd.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        if cmd_rms == 0.0 && w.axis.is_none_or(|wa| wa == ax) {
            return Err(TuneError::DeadCommand {
                channel: ax.cmd().name(),
                start_s: a,
                end_s: b,
            });
        }
        let clipped = cmd.iter().filter(|v| v.abs() >= 0.999).count();
        if clipped > 0 {
            ctx.warnings.push(format!(
                "window {a:.3}–{b:.3} s: {clipped} {} samples at the moment limit (clipped commands break the linear model); lower the excitation amplitude",
                ax.cmd().name()
            ));
        }
        if w.axis == Some(ax) && exc_rms > 0.0 && exc_rms < 0.02 * cmd_rms {
            ctx.warnings.push(format!(
                "window {a:.3}–{b:.3} s: the {} excitation is weak (RMS {exc_rms:.2e} against a command RMS of {cmd_rms:.2e}); the instrument carries little information",
                ax.name()
            ));
        }
    }
    if opts.instrument == Instrument::Excitation && !any_exc {
        return Err(TuneError::NoExcitationInWindow {
            channel: axes[0].exc().name(),
            start_s: a,
            end_s: b,
        });
    }
    if opts.instrument == Instrument::Setpoint {
        let moves = |ax: Axis| {
            let sp = &ctx.s.get(ax.angle_sp())[r.clone()];
            sp.iter().any(|v| *v != sp[0])
        };
        if !axes.iter().any(|&ax| moves(ax)) {
            return Err(TuneError::StillSetpointInWindow {
                channel: axes[0].angle_sp().name(),
                start_s: a,
                end_s: b,
            });
        }
    }
    Ok(())
}

/// Why the inverse inner controller cannot be run.
fn inverse_unstable(
    kp: &Mat2,
    ki: &Mat2,
    kd: &Mat2,
    ts: f64,
    class: ControllerClass,
) -> Option<String> {
    match class {
        ControllerClass::Px4 => {
            let a = kp + ki * ts;
            let Some(ainv) = a.try_inverse() else {
                return Some("K_P^I + K_I^I Ts is singular".into());
            };
            let m = ainv * kp;
            let rho = m
                .complex_eigenvalues()
                .iter()
                .map(|l| l.norm())
                .fold(0.0, f64::max);
            (rho >= 1.0).then(|| {
                format!("the inverse of the tuned inner controller is unstable (|eig((K_P^I + K_I^I Ts)^-1 K_P^I)| = {rho:.4} ≥ 1, e.g. a negative integral gain), so the virtual rate set-point diverges; choose a slower inner reference model or check the excitation")
            })
        }
        ControllerClass::Ardupilot => {
            let a = kp + ki * ts + kd / ts;
            let Some(ainv) = a.try_inverse() else {
                return Some("K_P^I + K_I^I Ts + K_D^I / Ts is singular".into());
            };
            let a1 = ainv * (kp + kd * (2.0 / ts));
            let a2 = -(ainv * kd) / ts;
            let mut c = Matrix4::<f64>::zeros();
            c.fixed_view_mut::<2, 2>(0, 0).copy_from(&a1);
            c.fixed_view_mut::<2, 2>(0, 2).copy_from(&a2);
            c[(2, 0)] = 1.0;
            c[(3, 1)] = 1.0;
            let rho = c
                .complex_eigenvalues()
                .iter()
                .map(|l| l.norm())
                .fold(0.0, f64::max);
            (rho >= 1.0).then(|| {
                format!("the inverse of the tuned inner controller is unstable (spectral radius {rho:.4} ≥ 1), so the virtual rate set-point diverges; choose a slower inner reference model or check the excitation")
            })
        }
    }
}

/// The virtual rate set-point `r_i = e_i + y_i` over the whole record (METHOD §7):
/// `(K_P + K_I Ts) e_i(t) = K_P e_i(t−1) + Δu(t) + K_D Δ²y_i(t) / Ts`, from e_i = 0 with the
/// signals constant before the first sample.
///
/// # Errors
/// The reason when the inverse inner controller is unstable.
pub fn virtual_rate_setpoint(
    s: &Signals,
    kp: &Mat2,
    ki: &Mat2,
    kd: &Mat2,
    class: ControllerClass,
) -> Result<[Vec<f64>; 2], String> {
    let ts = s.ts;
    if let Some(why) = inverse_unstable(kp, ki, kd, ts, class) {
        return Err(why);
    }
    let n = s.len();
    let u = [s.get(Channel::RollCmd), s.get(Channel::PitchCmd)];
    let y = [s.get(Channel::RollRate), s.get(Channel::PitchRate)];
    let at = |x: &[f64], k: isize| -> f64 { x[k.max(0) as usize] };
    let mut ri = [vec![0.0; n], vec![0.0; n]];
    let mut e1 = nalgebra::Vector2::<f64>::zeros();
    let mut e2 = nalgebra::Vector2::<f64>::zeros();
    let (a, extra) = match class {
        ControllerClass::Px4 => (kp + ki * ts, None),
        ControllerClass::Ardupilot => (kp + ki * ts + kd / ts, Some(kd / ts)),
    };
    let ainv = a
        .try_inverse()
        .ok_or_else(|| "the inner gain matrix is singular".to_string())?;
    for k in 0..n as isize {
        let du =
            nalgebra::Vector2::new(at(u[0], k) - at(u[0], k - 1), at(u[1], k) - at(u[1], k - 1));
        let rhs = match (class, extra) {
            (ControllerClass::Px4, _) | (_, None) => {
                let d2y = nalgebra::Vector2::new(
                    at(y[0], k) - 2.0 * at(y[0], k - 1) + at(y[0], k - 2),
                    at(y[1], k) - 2.0 * at(y[1], k - 1) + at(y[1], k - 2),
                );
                kp * e1 + du + kd * d2y / ts
            }
            (ControllerClass::Ardupilot, Some(kdt)) => kp * e1 + du + kdt * (2.0 * e1 - e2),
        };
        let e = ainv * rhs;
        let ku = k as usize;
        ri[0][ku] = e[0] + y[0][ku];
        ri[1][ku] = e[1] + y[1][ku];
        e2 = e1;
        e1 = e;
    }
    Ok(ri)
}
