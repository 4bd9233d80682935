//! The cascade tuning of METHOD §4-7: per window, the virtual signals of the inner loop
//! (`u_L = M_i u`, `y_L = M_i y_i`, `e_L = y_i − y_L`) and its velocity-form regression
//! `Δu_L = K_P Δe_L + K_I Ts e_L − K_D Δ²y_L / Ts`; then, with the inner gains fixed, the virtual
//! inner error `e_i` from the inverse inner controller, `r_i = e_i + y_i`, and the outer
//! position-form regression `M_o r_i = K_P^O (I − M_o) y_o`.

use nalgebra::{Matrix2, Matrix4};

use super::controller::{ControllerClass, Mat2};
use super::intervals::{CrossTermChoice, GainIntervals};
use super::reference::{ReferenceError, ReferenceModel};
use super::solver::{solve_iv, solve_ols, Block, Fit, IvMoments, SolveError, Weight};
use super::targets::SharedOuter;
use crate::signals::{Axis, Channel, Signals};
use crate::units::Seconds;
use crate::warning::Warning;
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

/// Which MIMO cross terms the fit keeps (METHOD §14).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CrossTerms {
    /// A cross term is kept only when its 95 % interval excludes 0; the others are fixed at 0
    /// and the loop is refitted without them.
    Significant,
    /// Every cross term as estimated: the paper's full MIMO estimate.
    All,
}

impl CrossTerms {
    /// Name as the CLI and JSON spell it.
    pub fn name(self) -> &'static str {
        match self {
            CrossTerms::Significant => "significant",
            CrossTerms::All => "all",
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
    /// Which MIMO cross terms to keep (no effect in SISO).
    pub cross_terms: CrossTerms,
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
            cross_terms: CrossTerms::Significant,
        }
    }
}

/// Why tuning failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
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

/// Everything a tuning run produced (METHOD §9): of the roll/pitch cascade ([`TuneResult`]) or
/// of the yaw cascade ([`super::yaw::YawResult`]), `G` its gains and `I` their intervals.
#[derive(Clone, Debug)]
pub struct CascadeResult<G, I> {
    /// Mode (the yaw cascade is SISO).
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
    pub gains: G,
    /// Windows used.
    pub windows: Vec<WindowUse>,
    /// One entry per fit.
    pub loops: Vec<LoopDiagnostics>,
    /// Warnings.
    pub warnings: Vec<Warning>,
    /// 95 % intervals on every gain (None when they could not be computed; a warning says why).
    pub intervals: Option<I>,
    /// MIMO: which cross terms were kept and which fixed at 0.
    pub cross_terms: Option<CrossTermChoice>,
    /// The inner fit was constrained (every diagonal gain held ≥ 0, METHOD §13).
    pub constrained: bool,
    /// The yaw loop's gains beside a roll/pitch result, when yaw was tuned and its outer loop is
    /// defined (the whole yaw result is [`crate::predict::yaw::YawJudged`]); None in a yaw result.
    pub yaw: Option<super::controller::YawGains>,
}

/// The roll/pitch cascade's result (the yaw loop's is [`crate::predict::yaw::YawJudged`]).
pub type TuneResult = CascadeResult<TunedGains, GainIntervals>;

impl<G, I> CascadeResult<G, I> {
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

pub(super) const MATS_INNER: [&str; 3] = ["K_P^I", "K_I^I", "K_D^I"];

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
pub(super) fn equation_range(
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

/// The channels one SISO regression reads: a roll or pitch axis, or yaw (which is no [`Axis`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Lane {
    /// Name in diagnostics and warnings (`roll`, `pitch`, `yaw`).
    pub name: &'static str,
    /// Total moment command u.
    pub cmd: Channel,
    /// Measured rate y_i.
    pub rate: Channel,
    /// Injected excitation ū.
    pub exc: Channel,
    /// Measured angle y_o (continuous: yaw unwrapped).
    pub angle: Channel,
    /// Angle set-point r_o.
    pub angle_sp: Channel,
}

impl Lane {
    /// The channels of a roll or pitch axis.
    pub fn of(ax: Axis) -> Lane {
        Lane {
            name: ax.name(),
            cmd: ax.cmd(),
            rate: ax.rate(),
            exc: ax.exc(),
            angle: ax.angle(),
            angle_sp: ax.angle_sp(),
        }
    }
}

pub(super) struct Ctx<'a> {
    pub(super) s: &'a Signals,
    pub(super) opts: &'a TuneOptions,
    pub(super) warnings: Vec<Warning>,
}

impl Ctx<'_> {
    fn span(&self, w: &Window) -> (f64, f64) {
        (self.s.time_s[w.first], self.s.time_s[w.last])
    }

    /// The block of window `w` from its outputs `y`, regressors `psi` and instruments `s`: its
    /// equations are those of [`equation_range`].
    fn block(&self, w: &Window, y: Vec<Vec<f64>>, psi: Vec<Vec<f64>>, s: Vec<Vec<f64>>) -> Block {
        let o = self.opts;
        let (first, count) =
            equation_range(w.samples(), o.discard, o.lag, o.instrument).unwrap_or((0, 0));
        Block {
            y,
            psi: psi.into(),
            s: s.into(),
            first,
            count,
        }
    }

    /// The inner-loop block of one window for the given axes.
    pub(super) fn inner_block(&self, w: &Window, axes: &[Axis], mi: &ReferenceModel) -> Block {
        let lanes: Vec<Lane> = axes.iter().map(|&a| Lane::of(a)).collect();
        self.inner_lanes(w, &lanes, mi)
    }

    /// The inner-loop block of one window for the given lanes (axes, or yaw).
    pub(super) fn inner_lanes(&self, w: &Window, axes: &[Lane], mi: &ReferenceModel) -> Block {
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
            raw.push(&self.s.get(ax.cmd)[r.clone()]);
            raw.push(&self.s.get(ax.rate)[r.clone()]);
            match self.opts.instrument {
                Instrument::Excitation => raw.push(&self.s.get(ax.exc)[r.clone()]),
                Instrument::Input => raw.push(&self.s.get(ax.cmd)[r.clone()]),
                Instrument::Setpoint => raw.push(&self.s.get(ax.angle_sp)[r.clone()]),
                Instrument::None => {}
            }
        }
        let lag = self.opts.lag;
        let per = if self.opts.instrument == Instrument::None {
            2
        } else {
            3
        };
        // u_L and y_L without the instrument's prefix of `lag` pre-window values (the same
        // numbers as the prefixed filter's after it)
        let mut outs: Vec<Vec<f64>> = raw
            .iter()
            .enumerate()
            .map(|(j, x)| vec![0.0; x.len() + if j % per < 2 { 0 } else { lag }])
            .collect();
        let mut views: Vec<&mut [f64]> = outs.iter_mut().map(|o| o.as_mut_slice()).collect();
        mi.filter_many_into(&raw, steady, &mut views);
        let mut filtered = outs.into_iter();
        for (i, _) in axes.iter().enumerate() {
            let yi = raw[per * i + 1];
            let (ub, yb) = (before(raw[per * i], init), before(yi, init));
            let (ulb, ylb) = (mi.output_before(ub), mi.output_before(yb));
            let elb = yb - ylb;
            let mut ul = filtered.next().unwrap_or_default();
            let mut yl = filtered.next().unwrap_or_default();
            // Δu_L in place
            diff_in_place(&mut ul, 0, ulb);
            // e_L = y_i − y_L, its difference and Ts e_L
            let mut d_e = Vec::with_capacity(yi.len());
            let mut i_e = Vec::with_capacity(yi.len());
            let mut prev = elb;
            for (&v, &l) in yi.iter().zip(&yl) {
                let el = v - l;
                d_e.push(el - prev);
                i_e.push(ts * el);
                prev = el;
            }
            // the derivative regressor in place of y_L
            match self.opts.controller {
                ControllerClass::Px4 => {
                    diff2_in_place(&mut yl, 0, ylb);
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
        self.block(w, y, psi, inst)
    }

    /// Filtered signals per axis held per instrument: angle and instrument (`Excitation`,
    /// `Setpoint`), or the angle alone.
    fn outer_per(&self) -> usize {
        match self.opts.instrument {
            Instrument::Excitation | Instrument::Setpoint => 2,
            Instrument::Input | Instrument::None => 1,
        }
    }

    /// The M_o outputs of an outer block that do not depend on the rate set-point: per axis the
    /// angle's and, for the excitation or set-point instrument, the instrument's.
    pub(super) fn outer_parts(
        &self,
        w: &Window,
        axes: &[Axis],
        mo: &ReferenceModel,
    ) -> Vec<Vec<f64>> {
        let lanes: Vec<Lane> = axes.iter().map(|&a| Lane::of(a)).collect();
        self.outer_parts_lanes(w, &lanes, mo)
    }

    /// [`Ctx::outer_parts`] for the given lanes.
    pub(super) fn outer_parts_lanes(
        &self,
        w: &Window,
        lanes: &[Lane],
        mo: &ReferenceModel,
    ) -> Vec<Vec<f64>> {
        let r = w.first..w.last + 1;
        let mut raw: Vec<&[f64]> = Vec::new();
        for ax in lanes {
            raw.push(&self.s.get(ax.angle)[r.clone()]);
            match self.opts.instrument {
                Instrument::Excitation => raw.push(&self.s.get(ax.exc)[r.clone()]),
                Instrument::Setpoint => raw.push(&self.s.get(ax.angle_sp)[r.clone()]),
                Instrument::Input | Instrument::None => {}
            }
        }
        mo.filter_many_prefixed(&raw, self.opts.initial == Initial::Steady, self.opts.lag)
    }

    /// The outer-loop block of one window.
    pub(super) fn outer_block(
        &self,
        w: &Window,
        axes: &[Axis],
        mo: &ReferenceModel,
        ri: &[Vec<f64>; 2],
    ) -> Block {
        let lanes: Vec<Lane> = axes.iter().map(|&a| Lane::of(a)).collect();
        let ris: Vec<&[f64]> = axes.iter().map(|a| ri[a.index()].as_slice()).collect();
        self.outer_lanes(w, &lanes, mo, &ris)
    }

    /// The outer-loop block of one window for the given lanes, `ri[j]` the virtual rate
    /// set-point of lane j.
    pub(super) fn outer_lanes(
        &self,
        w: &Window,
        lanes: &[Lane],
        mo: &ReferenceModel,
        ri: &[&[f64]],
    ) -> Block {
        let parts = self.outer_parts_lanes(w, lanes, mo);
        self.outer_lanes_with(w, lanes, mo, ri, &parts)
    }

    /// [`Ctx::outer_block`] with the parts of [`Ctx::outer_parts`] already filtered (each
    /// signal is filtered on its own, so the block is the same bit for bit).
    pub(super) fn outer_block_with(
        &self,
        w: &Window,
        axes: &[Axis],
        mo: &ReferenceModel,
        ri: &[Vec<f64>; 2],
        parts: &[Vec<f64>],
    ) -> Block {
        let lanes: Vec<Lane> = axes.iter().map(|&a| Lane::of(a)).collect();
        let ris: Vec<&[f64]> = axes.iter().map(|a| ri[a.index()].as_slice()).collect();
        self.outer_lanes_with(w, &lanes, mo, &ris, parts)
    }

    /// [`Ctx::outer_lanes`] with the parts of [`Ctx::outer_parts_lanes`] already filtered.
    pub(super) fn outer_lanes_with(
        &self,
        w: &Window,
        axes: &[Lane],
        mo: &ReferenceModel,
        ri: &[&[f64]],
        parts: &[Vec<f64>],
    ) -> Block {
        let steady = self.opts.initial == Initial::Steady;
        let r = w.first..w.last + 1;
        let raw: Vec<&[f64]> = ri.iter().map(|ri| &ri[r.clone()]).collect();
        let lag = self.opts.lag;
        let per = self.outer_per();
        let targets = mo.filter_many_prefixed(&raw, steady, lag);
        let mut y = Vec::new();
        let mut psi = Vec::new();
        let mut inst = Vec::new();
        for ((i, ax), target) in axes.iter().enumerate().zip(targets) {
            let yo = &self.s.get(ax.angle)[r.clone()];
            let mut yol = parts[per * i][lag..].to_vec();
            for (v, o) in yol.iter_mut().zip(yo) {
                *v = o - *v;
            }
            psi.push(yol);
            match self.opts.instrument {
                Instrument::Excitation | Instrument::Setpoint => {
                    inst.push(parts[per * i + 1].clone());
                    y.push(target[lag..].to_vec());
                }
                Instrument::Input => {
                    y.push(target[lag..].to_vec());
                    inst.push(target);
                }
                Instrument::None => y.push(target[lag..].to_vec()),
            }
        }
        self.block(w, y, psi, inst)
    }

    /// The fit of the `m` outputs on `p` regressors each, with the θ entries marked in `fixed`
    /// held at 0 (empty: none): IV, or least squares with `--instrument none`.
    pub(super) fn fit(
        &self,
        blocks: &[Block],
        (m, p): (usize, usize),
        names: &dyn Fn(usize) -> String,
        fixed: &[bool],
    ) -> Result<Fit, SolveError> {
        match self.opts.instrument {
            Instrument::None => solve_ols(blocks, m, p, names, fixed),
            _ => solve_iv(blocks, m, p, self.opts.lag, self.opts.weight, names, fixed),
        }
    }

    /// The SISO inner fit of the lane `lane` on its `blocks` (`constrained`: every gain ≥ 0,
    /// METHOD §13): K_P^I, K_I^I, K_D^I and the fit's diagnostics.
    pub(super) fn inner_lane(
        &self,
        blocks: &[Block],
        lane: &'static str,
        constrained: bool,
    ) -> Result<([f64; 3], LoopDiagnostics), TuneError> {
        let names = |k: usize| format!("{}[{}]", MATS_INNER[k], lane);
        let fit = if constrained {
            active_set(self, blocks, 1, 3, &[0, 1, 2], &names)
        } else {
            self.fit(blocks, (1, 3), &names, &[])
        }
        .map_err(solve_err("inner", lane))?;
        Ok((
            [0, 1, 2].map(|j| fit.theta[(0, j)]),
            diag("inner", lane, &fit),
        ))
    }

    /// The SISO outer fit of the lane `lane` on its `blocks`: K_P^O and the fit's diagnostics.
    pub(super) fn outer_lane(
        &self,
        blocks: &[Block],
        lane: &'static str,
    ) -> Result<(f64, LoopDiagnostics), TuneError> {
        let fit = self
            .outer_lane_fit(blocks, lane)
            .map_err(solve_err("outer", lane))?;
        Ok((fit.theta[(0, 0)], diag("outer", lane, &fit)))
    }

    /// The SISO outer fit of the lane `lane`.
    pub(super) fn outer_lane_fit(&self, blocks: &[Block], lane: &str) -> Result<Fit, SolveError> {
        let names = |_: usize| format!("K_P^O[{lane}]");
        self.fit(blocks, (1, 1), &names, &[])
    }
}

/// Tunes the cascade on a uniform record (METHOD §4-7): the checked windows, the inner fit, the
/// virtual rate set-point, the outer fit and the diagnostics, in that order.
///
/// # Errors
/// [`TuneError`] when a reference model is refused, there is no usable window, a fit is
/// rank-deficient, or the record holds non-finite values.
pub fn tune(s: &Signals, opts: &TuneOptions) -> Result<TuneResult, TuneError> {
    let (mi, mo) = build_models(opts, s.ts)?;
    Prepared::new(s, opts)?.tune_pair(&mi, mo)
}

/// Both reference models of the options at sample time `ts`.
pub(crate) fn build_models(
    opts: &TuneOptions,
    ts: Seconds,
) -> Result<(ReferenceModel, ReferenceModel), TuneError> {
    let build = |spec: &ReferenceSpec, which: &'static str| {
        spec.build(ts)
            .map_err(|source| TuneError::Reference { which, source })
    };
    Ok((build(&opts.inner, "inner")?, build(&opts.outer, "outer")?))
}

/// The inner loop of one inner reference model: gains and the diagnostics of its fits.
#[derive(Clone, Debug)]
pub struct InnerFit {
    /// The inner reference model M_i.
    pub model: ReferenceModel,
    /// K_P^I.
    pub p: Mat2,
    /// K_I^I.
    pub i: Mat2,
    /// K_D^I.
    pub d: Mat2,
    /// One entry per fit (none when the gains were held).
    pub loops: Vec<LoopDiagnostics>,
    /// Warnings of this fit.
    pub warnings: Vec<Warning>,
    /// The entries of g = [vec K_P; vec K_I; vec K_D] (12, the MIMO θ order) held at exactly 0
    /// by the fit (dropped cross terms, constrained diagonal gains); empty when none.
    pub fixed: Vec<bool>,
}

/// The outer loop of one outer reference model: K_P^O, or why it is undefined (METHOD §7).
#[derive(Clone, Debug)]
pub struct OuterFit {
    /// K_P^O, or the reason it is undefined.
    pub p: Result<Mat2, String>,
    /// One entry per fit.
    pub loops: Vec<LoopDiagnostics>,
    /// MIMO: the θ entries (θ = vec K_P^O) held at 0; empty when none.
    pub fixed: Vec<bool>,
}

/// The M_o outputs of the outer blocks that do not depend on the inner loop, one entry per
/// block in fit order ([`Prepared::outer_parts`]).
pub struct OuterParts {
    model: ReferenceModel,
    per_window: Vec<Vec<Vec<f64>>>,
    /// Each regression's shared moments and QR, where the options allow them (`per_window` is
    /// then empty).
    shared: Option<Vec<Result<SharedOuter, SolveError>>>,
}

/// A record whose windows have been checked: the part of a tuning run that every reference-model
/// candidate shares (METHOD §13 tunes many pairs on the same windows).
pub struct Prepared<'a> {
    pub(super) ctx: Ctx<'a>,
    pub(super) usable: Vec<Window>,
    pub(super) uses: Vec<WindowUse>,
    pub(super) memo: super::uncertainty::Memo,
}

impl<'a> Prepared<'a> {
    /// Checks the record and the options and selects the usable windows (METHOD §4).
    ///
    /// # Errors
    /// [`TuneError`] for non-finite signals, a lag too short, no excitation, or a window that
    /// cannot carry the chosen instrument.
    pub fn new(s: &'a Signals, opts: &'a TuneOptions) -> Result<Prepared<'a>, TuneError> {
        check_record(s, opts)?;
        let warnings = instrument_warning(opts.instrument).into_iter().collect();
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
        let lanes_of = |w: &Window| pair_lanes(opts.mode, w);
        let prepared = Prepared::checked(s, opts, &windows, warnings, &lanes_of)?;
        check_axes_excited(s, opts, &prepared.usable)?;
        Ok(prepared)
    }

    /// The usable windows of `windows`, each checked on the lanes `lanes_of` gives it, after
    /// the run's first `warnings`.
    ///
    /// # Errors
    /// [`TuneError`] for a window that cannot carry the chosen instrument.
    pub(super) fn checked(
        s: &'a Signals,
        opts: &'a TuneOptions,
        windows: &[Window],
        warnings: Vec<Warning>,
        lanes_of: &dyn Fn(&Window) -> WindowLanes,
    ) -> Result<Prepared<'a>, TuneError> {
        let mut ctx = Ctx { s, opts, warnings };
        let (usable, uses) = usable_windows(&mut ctx, windows, lanes_of)?;
        Ok(Prepared {
            ctx,
            usable,
            uses,
            memo: Default::default(),
        })
    }

    /// The record.
    pub fn signals(&self) -> &'a Signals {
        self.ctx.s
    }

    /// The options.
    pub fn options(&self) -> &'a TuneOptions {
        self.ctx.opts
    }

    /// The windows the fits use.
    pub fn windows(&self) -> &[Window] {
        &self.usable
    }

    /// The inner loop for the reference model `mi` (METHOD §5), or the held gains.
    ///
    /// # Errors
    /// [`TuneError::Solve`] when a fit fails, [`TuneError::NoWindowForAxis`] in SISO.
    pub fn inner(&self, mi: &ReferenceModel) -> Result<InnerFit, TuneError> {
        let opts = self.ctx.opts;
        let full = self.inner_all(mi)?;
        match (opts.mode, opts.cross_terms, &opts.fixed_inner) {
            (Mode::Mimo, CrossTerms::Significant, None) => self.inner_significant(full),
            _ => Ok(full),
        }
    }

    /// [`Prepared::inner`] with every MIMO cross term kept whatever `--cross-terms` says (the
    /// fit the choice of METHOD §13 ranks the candidates on; the chosen pair is then tuned with
    /// the cross-term test).
    ///
    /// # Errors
    /// As [`Prepared::inner`].
    pub fn inner_all(&self, mi: &ReferenceModel) -> Result<InnerFit, TuneError> {
        let opts = self.ctx.opts;
        if let Some([p, i, d]) = opts.fixed_inner {
            let dg = |m: Mat2| match opts.mode {
                Mode::Siso => Matrix2::new(m[(0, 0)], 0.0, 0.0, m[(1, 1)]),
                Mode::Mimo => m,
            };
            return Ok(InnerFit {
                model: mi.clone(),
                p: dg(p),
                i: dg(i),
                d: dg(d),
                loops: Vec::new(),
                warnings: vec![Warning::InnerHeld],
                fixed: Vec::new(),
            });
        }
        let (p, i, d, loops) = match opts.mode {
            Mode::Mimo => self.inner_mimo(mi, &[])?,
            Mode::Siso => self.inner_siso(mi, false)?,
        };
        Ok(InnerFit {
            model: mi.clone(),
            p,
            i,
            d,
            loops,
            warnings: Vec::new(),
            fixed: Vec::new(),
        })
    }

    /// The MIMO inner fit with the θ entries in `fixed` held at 0.
    pub(super) fn inner_mimo(
        &self,
        mi: &ReferenceModel,
        fixed: &[bool],
    ) -> Result<InnerGains, TuneError> {
        let blocks = self.inner_mimo_blocks(mi);
        let fit = self
            .ctx
            .fit(&blocks, (2, 6), &inner_mimo_name, fixed)
            .map_err(solve_err("inner", "both"))?;
        Ok(mimo_inner_gains(&fit))
    }

    fn inner_mimo_blocks(&self, mi: &ReferenceModel) -> std::sync::Arc<Vec<Block>> {
        self.inner_blocks(mi, &Axis::BOTH)
    }

    /// The inner loop for `mi` with every diagonal gain ≥ 0 (METHOD §13): an active set on the
    /// same IV problem, the gains held at 0 fixed by [`solve_iv`]. Not available with
    /// `--instrument none`.
    ///
    /// # Errors
    /// As [`Prepared::inner`].
    pub fn inner_constrained(&self, mi: &ReferenceModel) -> Result<InnerFit, TuneError> {
        let gains = match self.ctx.opts.mode {
            Mode::Mimo => {
                let blocks = self.inner_mimo_blocks(mi);
                let fit = active_set(&self.ctx, &blocks, 2, 6, &MIMO_INNER_DIAG, &inner_mimo_name)
                    .map_err(solve_err("inner", "both"))?;
                mimo_inner_gains(&fit)
            }
            Mode::Siso => self.inner_siso(mi, true)?,
        };
        Ok(constrained_inner(mi, gains))
    }

    /// [`Prepared::inner_all`] and, where `negative` says it has a negative diagonal gain,
    /// [`Prepared::inner_constrained`] of the same model (the choice of METHOD §13): in MIMO
    /// with an instrument, both from one set of blocks and IV moments (the same fits bit for
    /// bit).
    ///
    /// # Errors
    /// As [`Prepared::inner_all`]; the constrained fit's error is returned beside the free fit.
    pub fn inner_free_and_constrained(
        &self,
        mi: &ReferenceModel,
        negative: &dyn Fn(&InnerFit) -> bool,
    ) -> Result<(InnerFit, Option<Result<InnerFit, TuneError>>), TuneError> {
        let o = self.ctx.opts;
        if o.mode != Mode::Mimo || o.fixed_inner.is_some() || o.instrument == Instrument::None {
            let free = self.inner_all(mi)?;
            let constrained = negative(&free).then(|| self.inner_constrained(mi));
            return Ok((free, constrained));
        }
        let err = solve_err("inner", "both");
        let blocks = self.inner_mimo_blocks(mi);
        let moments = IvMoments::new(&blocks, 2, 6, o.lag, o.weight).map_err(&err)?;
        let (theta, condition) = moments.theta(&inner_mimo_name, &[]).map_err(&err)?;
        let (p, i, d, loops) = mimo_inner_gains(&moments.fit(theta, condition));
        let free = InnerFit {
            model: mi.clone(),
            p,
            i,
            d,
            loops,
            warnings: Vec::new(),
            fixed: Vec::new(),
        };
        let constrained = negative(&free).then(|| {
            active_set_on(&moments, 2, 6, &MIMO_INNER_DIAG, &inner_mimo_name)
                .map(|fit| constrained_inner(mi, mimo_inner_gains(&fit)))
                .map_err(&err)
        });
        Ok((free, constrained))
    }

    /// The SISO inner fits, each axis on its own windows (`constrained`: every gain ≥ 0).
    fn inner_siso(&self, mi: &ReferenceModel, constrained: bool) -> Result<InnerGains, TuneError> {
        let ctx = &self.ctx;
        let mut g = [[0.0f64; 3]; 2];
        let mut loops = Vec::new();
        for ax in Axis::BOTH {
            if !self.usable.iter().any(|w| w.serves(ax)) {
                return Err(TuneError::NoWindowForAxis { axis: ax.name() });
            }
            let blocks = self.inner_blocks(mi, &[ax]);
            let (gains, diag) = ctx.inner_lane(&blocks, ax.name(), constrained)?;
            g[ax.index()] = gains;
            loops.push(diag);
        }
        let dg = |j: usize| Matrix2::new(g[0][j], 0.0, 0.0, g[1][j]);
        Ok((dg(0), dg(1), dg(2), loops))
    }

    /// The virtual rate set-point of the inner loop `inner` over the whole record (METHOD §7).
    ///
    /// # Errors
    /// The reason when the inverse of the inner controller is unstable.
    ///
    /// ArduPilot form: where the inverse of the tuned inner controller is
    /// unstable, the set-point the inner loop would need to follow M_i exactly, `r_i = M_i⁻¹ y_i`,
    /// takes its place (the outer loop is then defined wherever the inner loop is).
    pub fn rate_setpoint(&self, inner: &InnerFit) -> Result<[Vec<f64>; 2], String> {
        let s = self.ctx.s;
        let class = self.ctx.opts.controller;
        or_from_model(
            class,
            virtual_rate_setpoint(s, &inner.p, &inner.i, &inner.d, class),
            || rate_setpoint_from_model(s, &inner.model),
        )
    }

    /// [`Prepared::rate_setpoint`] of each of `inners`, two recursions to a pass where both
    /// inverses are stable ([`virtual_rate_setpoints_into`]; the same numbers).
    pub fn rate_setpoints(&self, inners: &[&InnerFit]) -> Vec<Result<[Vec<f64>; 2], String>> {
        let (s, class) = (self.ctx.s, self.ctx.opts.controller);
        let stable = |f: &InnerFit| inverse_unstable(&f.p, &f.i, &f.d, s.ts, class).is_none();
        let mut out = Vec::new();
        for pair in inners.chunks(2) {
            if let [a, b] = pair {
                if stable(a) && stable(b) {
                    let u = [s.get(Channel::RollCmd), s.get(Channel::PitchCmd)];
                    let y = [s.get(Channel::RollRate), s.get(Channel::PitchRate)];
                    let n = u[0].len().min(u[1].len()).min(y[0].len()).min(y[1].len());
                    let mut ra = [vec![0.0; n], vec![0.0; n]];
                    let mut rb = [vec![0.0; n], vec![0.0; n]];
                    let gains = [[&a.p, &a.i, &a.d], [&b.p, &b.i, &b.d]];
                    let both = [&mut ra, &mut rb];
                    if virtual_rate_setpoints_into(u, y, s.ts, gains, class, both).is_ok() {
                        out.extend([Ok(ra), Ok(rb)]);
                        continue;
                    }
                }
            }
            out.extend(pair.iter().map(|f| self.rate_setpoint(f)));
        }
        out
    }

    /// The outer loop of `inner` for the reference model `mo`: the virtual rate set-point, then
    /// the outer fit.
    ///
    /// # Errors
    /// [`TuneError::Solve`] when the outer fit fails.
    pub fn outer_loop(&self, inner: &InnerFit, mo: &ReferenceModel) -> Result<OuterFit, TuneError> {
        self.outer_loop_until(inner, mo, &|| true)
    }

    /// [`Prepared::outer_loop`], `go_on` asked before the cross-term test's outer sensitivity
    /// (where it says no, the full outer fit is returned untested).
    ///
    /// # Errors
    /// As [`Prepared::outer_loop`].
    pub(super) fn outer_loop_until(
        &self,
        inner: &InnerFit,
        mo: &ReferenceModel,
        go_on: &dyn Fn() -> bool,
    ) -> Result<OuterFit, TuneError> {
        let (s, class) = (self.ctx.s, self.ctx.opts.controller);
        let own = virtual_rate_setpoint(s, &inner.p, &inner.i, &inner.d, class);
        let from_gains = own.is_ok();
        let ri = or_from_model(class, own, || rate_setpoint_from_model(s, &inner.model));
        match ri {
            Err(why) => Ok(OuterFit {
                p: Err(why),
                loops: Vec::new(),
                fixed: Vec::new(),
            }),
            Ok(ri) => match (self.ctx.opts.mode, self.ctx.opts.cross_terms) {
                (Mode::Mimo, CrossTerms::Significant) => {
                    // one set of outer blocks for the fit, its intervals and the refit
                    let ctx = &self.ctx;
                    let blocks =
                        par_map(&self.usable, |w| ctx.outer_block(w, &Axis::BOTH, mo, &ri));
                    let full = self.outer_on(&blocks, &[])?;
                    self.outer_significant((inner, (&blocks, from_gains)), mo, full, go_on)
                }
                _ => self.outer(&ri, mo),
            },
        }
    }

    /// The MIMO outer fit on the outer `blocks` of every usable window (those
    /// [`Prepared::outer_masked`] builds), the θ entries in `fixed` held at 0.
    ///
    /// # Errors
    /// [`TuneError::Solve`] when the fit fails.
    pub(super) fn outer_on(&self, blocks: &[Block], fixed: &[bool]) -> Result<OuterFit, TuneError> {
        let (p, names) = outer_shape(&Axis::BOTH);
        let fit = |_: usize| self.ctx.fit(blocks, (2, p), &names, fixed);
        self.outer_from(&fit, fixed)
    }

    /// The outer fit of METHOD §7 on the virtual rate set-point `ri`.
    ///
    /// # Errors
    /// [`TuneError::Solve`] when the fit fails.
    pub fn outer(&self, ri: &[Vec<f64>; 2], mo: &ReferenceModel) -> Result<OuterFit, TuneError> {
        self.outer_masked(ri, mo, &[])
    }

    /// [`Prepared::outer`] with the MIMO θ entries in `fixed` held at 0.
    ///
    /// # Errors
    /// [`TuneError::Solve`] when the fit fails.
    pub fn outer_masked(
        &self,
        ri: &[Vec<f64>; 2],
        mo: &ReferenceModel,
        fixed: &[bool],
    ) -> Result<OuterFit, TuneError> {
        self.outer_fit(ri, mo, fixed, None)
    }

    /// The M_o outputs of the outer blocks that do not depend on the inner loop (the angles and
    /// the instrument), for every inner fit tuned against `mo` (the choice of METHOD §13); with
    /// the identity weight and an instrument that does not depend on r_i, also the moments and
    /// the QR of each regression ([`SharedOuter`]).
    pub fn outer_parts(&self, mo: &ReferenceModel) -> OuterParts {
        let ctx = &self.ctx;
        let per_window = match ctx.opts.mode {
            Mode::Mimo => {
                crate::parallel::map(&self.usable, |w| ctx.outer_parts(w, &Axis::BOTH, mo))
            }
            Mode::Siso => Axis::BOTH
                .iter()
                .flat_map(|&ax| {
                    let own = self.usable.iter().filter(move |w| w.serves(ax));
                    own.map(move |w| ctx.outer_parts(w, &[ax], mo))
                })
                .collect(),
        };
        let mut parts = OuterParts {
            model: mo.clone(),
            per_window,
            shared: None,
        };
        let o = ctx.opts;
        let fixed_instrument =
            matches!(o.instrument, Instrument::Excitation | Instrument::Setpoint);
        if fixed_instrument && o.weight == Weight::Identity && SharedOuter::takes(mo) {
            parts.shared = Some(self.shared_outer(mo, &parts));
            parts.per_window = Vec::new();
        }
        parts
    }

    /// The shared parts of each outer regression of `mo` (MIMO: one; SISO: roll, pitch), from
    /// the blocks of a zero rate set-point (their targets are placeholders).
    fn shared_outer(
        &self,
        mo: &ReferenceModel,
        parts: &OuterParts,
    ) -> Vec<Result<SharedOuter, SolveError>> {
        let ctx = &self.ctx;
        let zero = vec![0.0; ctx.s.len()];
        let ri = [zero.clone(), zero];
        let steady = ctx.opts.initial == Initial::Steady;
        let lag = ctx.opts.lag;
        self.outer_regressions()
            .iter()
            .map(|(axes, windows)| {
                let blocks: Vec<Block> = windows
                    .iter()
                    .map(|&(k, w)| ctx.outer_block_with(w, axes, mo, &ri, &parts.per_window[k]))
                    .collect();
                let starts = windows.iter().map(|(_, w)| w.first).collect();
                let lanes = axes.iter().map(|a| a.index()).collect();
                let (p, names) = outer_shape(axes);
                SharedOuter::new(blocks, starts, lanes, mo, steady, lag, p, &names)
            })
            .collect()
    }

    /// The outer regressions in fit order: MIMO both axes on every window; SISO each axis on
    /// its own windows, each window with its index in the blocks of [`Prepared::outer_parts`].
    fn outer_regressions(&self) -> Vec<Regression<'_>> {
        match self.ctx.opts.mode {
            Mode::Mimo => vec![(
                Axis::BOTH.to_vec(),
                self.usable.iter().enumerate().collect(),
            )],
            Mode::Siso => {
                let mut seen = 0;
                Axis::BOTH
                    .iter()
                    .map(|&ax| {
                        let own: Vec<&Window> =
                            self.usable.iter().filter(|w| w.serves(ax)).collect();
                        let indexed = own.into_iter().enumerate().map(|(j, w)| (seen + j, w));
                        let indexed: Vec<(usize, &Window)> = indexed.collect();
                        seen += indexed.len();
                        (vec![ax], indexed)
                    })
                    .collect()
            }
        }
    }

    /// [`Prepared::outer`] from the parts of [`Prepared::outer_parts`] for the same `mo`: the
    /// same fit, with only the rate set-point filtered (and, with [`SharedOuter`], only its
    /// moments summed).
    ///
    /// # Errors
    /// [`TuneError::Solve`] when the fit fails.
    pub fn outer_with(
        &self,
        ri: &[Vec<f64>; 2],
        parts: &OuterParts,
    ) -> Result<OuterFit, TuneError> {
        self.outer_fit(ri, &parts.model, &[], Some(parts))
    }

    fn outer_fit(
        &self,
        ri: &[Vec<f64>; 2],
        mo: &ReferenceModel,
        fixed: &[bool],
        parts: Option<&OuterParts>,
    ) -> Result<OuterFit, TuneError> {
        let ctx = &self.ctx;
        let regressions = self.outer_regressions();
        let fit = |r: usize| -> Result<Fit, SolveError> {
            if let Some(sh) = parts.and_then(|p| p.shared.as_ref()) {
                return sh[r].as_ref().map_err(Clone::clone)?.fit(ri);
            }
            let (axes, windows) = &regressions[r];
            let block = |k: usize, w: &Window| match parts {
                Some(p) => ctx.outer_block_with(w, axes, mo, ri, &p.per_window[k]),
                None => ctx.outer_block(w, axes, mo, ri),
            };
            let blocks: Vec<Block> = crate::parallel::map(windows, |(k, w)| block(*k, w));
            let (p, names) = outer_shape(axes);
            // SISO fits hold nothing at 0
            let fixed = if axes.len() == 1 { &[] } else { fixed };
            ctx.fit(&blocks, (axes.len(), p), &names, fixed)
        };
        self.outer_from(&fit, fixed)
    }

    /// [`Prepared::outer_with`] of each of `parts` (the outer models of a grid), the shared fits
    /// of each regression in one pass ([`SharedOuter::fit_many`]).
    pub fn outer_with_many(
        &self,
        ri: &[Vec<f64>; 2],
        parts: &[&OuterParts],
    ) -> Vec<Result<OuterFit, TuneError>> {
        self.outer_with_many_on(&[ri], parts)
            .pop()
            .unwrap_or_default()
    }

    /// [`Prepared::outer_with_many`] on each of the virtual rate set-points `ris`
    /// (`[set-point][model]`), several set-points to a pass over the shared columns
    /// ([`SharedOuter::fit_many_on`]); the same fits as one set-point at a time.
    pub fn outer_with_many_on(
        &self,
        ris: &[&[Vec<f64>; 2]],
        parts: &[&OuterParts],
    ) -> Vec<Vec<Result<OuterFit, TuneError>>> {
        let shared: Option<Vec<&Vec<Result<SharedOuter, SolveError>>>> =
            parts.iter().map(|p| p.shared.as_ref()).collect();
        let Some(shared) = shared else {
            return ris
                .iter()
                .map(|ri| parts.iter().map(|p| self.outer_with(ri, p)).collect())
                .collect();
        };
        let regressions = shared.first().map_or(0, |s| s.len());
        // fits[b][j][r]: set-point b's fit of model j's regression r
        let mut fits: Vec<Vec<Vec<Result<Fit, SolveError>>>> =
            vec![vec![Vec::new(); shared.len()]; ris.len()];
        for r in 0..regressions {
            let ok: Vec<&SharedOuter> = shared.iter().filter_map(|s| s[r].as_ref().ok()).collect();
            let done = SharedOuter::fit_many_on(&ok, ris);
            for (fb, d) in fits.iter_mut().zip(done) {
                let mut d = d.into_iter();
                for (j, s) in shared.iter().enumerate() {
                    let f = match &s[r] {
                        Ok(_) => d.next().unwrap_or(Err(SolveError::NoEquations)),
                        Err(e) => Err(e.clone()),
                    };
                    fb[j].push(f);
                }
            }
        }
        fits.iter()
            .map(|fb| {
                fb.iter()
                    .map(|f| self.outer_from(&|r| f[r].clone(), &[]))
                    .collect()
            })
            .collect()
    }

    /// The outer loop from the fit of each regression (`fit(r)`, r as in
    /// [`Prepared::outer_regressions`]), the MIMO θ entries in `fixed` held at 0.
    fn outer_from(
        &self,
        fit: &dyn Fn(usize) -> Result<Fit, SolveError>,
        fixed: &[bool],
    ) -> Result<OuterFit, TuneError> {
        match self.ctx.opts.mode {
            Mode::Mimo => {
                let fit = fit(0).map_err(solve_err("outer", "both"))?;
                let th = &fit.theta;
                Ok(OuterFit {
                    p: Ok(Matrix2::new(th[(0, 0)], th[(0, 1)], th[(1, 0)], th[(1, 1)])),
                    loops: vec![diag("outer", "both", &fit)],
                    fixed: fixed.to_vec(),
                })
            }
            Mode::Siso => {
                let mut k = [0.0; 2];
                let mut loops = Vec::new();
                for (r, ax) in Axis::BOTH.iter().enumerate() {
                    let fit = fit(r).map_err(solve_err("outer", ax.name()))?;
                    k[ax.index()] = fit.theta[(0, 0)];
                    loops.push(diag("outer", ax.name(), &fit));
                }
                Ok(OuterFit {
                    p: Ok(Matrix2::new(k[0], 0.0, 0.0, k[1])),
                    loops,
                    fixed: Vec::new(),
                })
            }
        }
    }

    /// The whole tuning of one (M_i, M_o) pair: inner fit, outer loop (each with the cross-term
    /// choice of the options), the intervals, and the result (METHOD §5-§9, §14).
    ///
    /// # Errors
    /// As [`Prepared::inner`] and [`Prepared::outer_loop`].
    pub fn tune_pair(
        &self,
        mi: &ReferenceModel,
        mo: ReferenceModel,
    ) -> Result<TuneResult, TuneError> {
        let (inner, outer) = self.inner_and_outer(mi, &mo, false)?;
        let intervals = self.intervals(&inner, &outer, &mo);
        let mut result = self.finish(inner, outer, mo);
        result.attach_intervals(intervals);
        Ok(result)
    }

    /// The result of one (inner, outer) pair, with its diagnostics and warnings (METHOD §9).
    pub fn finish(&self, inner: InnerFit, outer: OuterFit, mo: ReferenceModel) -> TuneResult {
        let lanes = Axis::BOTH.map(|ax| (ax.index(), ax.name()));
        self.finish_lanes(self.ctx.opts.mode, &lanes, inner, outer, mo, |g| g)
    }

    /// [`Prepared::finish`] in `mode`, the gains of the lanes `lanes` (diagonal entry, name)
    /// checked for sign and given as `gains` makes them: the run's warnings, the inner fit's,
    /// why the outer loop came from the reference model or is undefined, then the negative
    /// gains and the ill-conditioned fits.
    pub(super) fn finish_lanes<G, I>(
        &self,
        mode: Mode,
        lanes: &[(usize, &'static str)],
        inner: InnerFit,
        outer: OuterFit,
        mo: ReferenceModel,
        gains: impl FnOnce(TunedGains) -> G,
    ) -> CascadeResult<G, I> {
        let opts = self.ctx.opts;
        let mut warnings = self.ctx.warnings.clone();
        let constrained = inner.warnings.contains(&Warning::ConstrainedFit);
        warnings.extend(inner.warnings);
        let inverse =
            inverse_unstable(&inner.p, &inner.i, &inner.d, self.ctx.s.ts, opts.controller);
        if let (Some(why), Ok(_)) = (inverse, &outer.p) {
            warnings.push(Warning::OuterFromReference { why });
        }
        let cross_terms = (mode == Mode::Mimo)
            .then(|| CrossTermChoice::new(opts.cross_terms, &inner.fixed, &outer.fixed));
        let mut loops = inner.loops;
        loops.extend(outer.loops);
        let outer_p = match outer.p {
            Ok(k) => Some(k),
            Err(why) => {
                warnings.push(Warning::OuterUndefined { why });
                None
            }
        };
        let tuned = TunedGains {
            outer_p,
            inner_p: inner.p,
            inner_i: inner.i,
            inner_d: inner.d,
        };
        warnings.extend(gain_warnings(&tuned, lanes, &loops));
        CascadeResult {
            mode,
            ts: self.ctx.s.ts,
            inner: inner.model,
            outer: mo,
            instrument: opts.instrument,
            lag: opts.lag,
            discard: opts.discard,
            controller: opts.controller,
            gains: gains(tuned),
            windows: self.uses.clone(),
            loops,
            warnings,
            intervals: None,
            cross_terms,
            constrained,
            yaw: None,
        }
    }
}

/// `min ‖R θ − r‖` with `θ_k ≥ 0` for k in `diag` (θ = vec Θ): the most negative free entry is
/// held at 0 next, and a held one is released when it comes out positive with the others held
/// (Lawson and Hanson's rule), each step one [`solve_iv`].
pub(super) fn active_set(
    ctx: &Ctx,
    blocks: &[Block],
    m: usize,
    p: usize,
    diag: &[usize],
    names: &dyn Fn(usize) -> String,
) -> Result<Fit, SolveError> {
    if ctx.opts.instrument == Instrument::None {
        return Err(SolveError::NoEquations);
    }
    let o = ctx.opts;
    active_set_on(
        &IvMoments::new(blocks, m, p, o.lag, o.weight)?,
        m,
        p,
        diag,
        names,
    )
}

/// [`active_set`] on the moments of its blocks: each step the solve of its mask (the estimate
/// [`solve_iv`] gives), the moments summed once.
fn active_set_on(
    moments: &IvMoments,
    m: usize,
    p: usize,
    diag: &[usize],
    names: &dyn Fn(usize) -> String,
) -> Result<Fit, SolveError> {
    let solve = |held: &[usize]| {
        let mask: Vec<bool> = (0..m * p).map(|k| held.contains(&k)).collect();
        moments.theta(names, &mask)
    };
    let value = |f: &(nalgebra::DMatrix<f64>, f64), k: usize| f.0[(k % m, k / m)];
    let mut held: Vec<usize> = Vec::new();
    let mut best = solve(&held)?;
    for _ in 0..4 * diag.len() {
        let worst = diag
            .iter()
            .copied()
            .filter(|k| !held.contains(k) && value(&best, *k) < 0.0)
            .min_by(|a, b| value(&best, *a).total_cmp(&value(&best, *b)));
        if let Some(k) = worst {
            held.push(k);
            best = solve(&held)?;
            continue;
        }
        let mut released = false;
        for idx in 0..held.len() {
            let mut trial_held = held.clone();
            let k = trial_held.remove(idx);
            let trial = solve(&trial_held)?;
            if value(&trial, k) > 0.0 && diag.iter().all(|&d| value(&trial, d) >= 0.0) {
                held = trial_held;
                best = trial;
                released = true;
                break;
            }
        }
        if !released {
            break;
        }
    }
    Ok(moments.fit(best.0, best.1))
}

/// The axes of one outer regression and its windows, each with its index in the blocks of
/// [`Prepared::outer_parts`].
type Regression<'w> = (Vec<Axis>, Vec<(usize, &'w Window)>);

/// K_P^I, K_I^I, K_D^I and the fits' diagnostics.
type InnerGains = (Mat2, Mat2, Mat2, Vec<LoopDiagnostics>);

/// The diagonal entries of the MIMO inner θ = vec Θ, Θ = [K_P | K_I | K_D] (2 × 6): entry
/// (a, j) at j·2 + a.
const MIMO_INNER_DIAG: [usize; 6] = [0, 3, 4, 7, 8, 11];

/// The inner loop of `mi` from a constrained fit's gains.
fn constrained_inner(mi: &ReferenceModel, (p, i, d, loops): InnerGains) -> InnerFit {
    InnerFit {
        model: mi.clone(),
        p,
        i,
        d,
        loops,
        warnings: vec![Warning::ConstrainedFit],
        fixed: super::uncertainty::held_at_zero(&p, &i, &d),
    }
}

/// The regressors per output of the outer regression of `axes` (MIMO: both angles; SISO: the
/// axis's own) and the names of its parameters.
fn outer_shape(axes: &[Axis]) -> (usize, Box<dyn Fn(usize) -> String>) {
    match axes {
        [ax] => {
            let lane = ax.name();
            (1, Box::new(move |_| format!("K_P^O[{lane}]")))
        }
        _ => (2, Box::new(outer_mimo_name)),
    }
}

/// The name of MIMO outer parameter k (θ = vec K_P^O).
pub(super) fn outer_mimo_name(k: usize) -> String {
    let (j, a) = (k / 2, k % 2);
    format!("K_P^O[{}<-{}]", Axis::BOTH[a].name(), Axis::BOTH[j].name())
}

/// The name of MIMO inner parameter k (θ = [vec K_P; vec K_I; vec K_D]).
pub(super) fn inner_mimo_name(k: usize) -> String {
    let (j, a) = (k / 2, k % 2);
    format!(
        "{}[{}<-{}]",
        MATS_INNER[j / 2],
        Axis::BOTH[a].name(),
        Axis::BOTH[j % 2].name()
    )
}

/// Non-finite signals and a lag too short for the unknowns.
fn check_record(s: &Signals, opts: &TuneOptions) -> Result<(), TuneError> {
    check_finite(s, &Channel::ALL)?;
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
    Ok(())
}

/// The lanes a window is checked on, and the name its warnings give it.
pub(super) struct WindowLanes {
    /// `roll`, `pitch`, `both` or `yaw`.
    pub(super) label: &'static str,
    /// The lanes the window's regressions read.
    pub(super) lanes: Vec<Lane>,
    /// The lane the window excites (None: a window of both axes).
    pub(super) own: Option<Lane>,
}

/// The lanes of a roll/pitch window: both axes in MIMO or for a window of both, else its own.
fn pair_lanes(mode: Mode, w: &Window) -> WindowLanes {
    let axes: Vec<Axis> = match (mode, w.axis) {
        (Mode::Mimo, _) | (_, None) => Axis::BOTH.to_vec(),
        (Mode::Siso, Some(ax)) => vec![ax],
    };
    WindowLanes {
        label: axis_label(w.axis),
        lanes: axes.into_iter().map(Lane::of).collect(),
        own: w.axis.map(Lane::of),
    }
}

/// The first of `channels` that holds a non-finite value.
pub(super) fn check_finite(s: &Signals, channels: &[Channel]) -> Result<(), TuneError> {
    // a long record's channels side by side over the threads, the first bad one named
    let finite = if s.time_s.len() < SIDE_BY_SIDE_FROM {
        channels.iter().map(|&c| all_finite(s.get(c))).collect()
    } else {
        crate::parallel::map(channels, |&c| all_finite(s.get(c)))
    };
    match channels.iter().zip(finite).find(|(_, ok)| !ok) {
        Some((c, _)) => Err(TuneError::NotFinite(c.name())),
        None => Ok(()),
    }
}

/// Samples from which a record's channels are checked on more than one thread.
const SIDE_BY_SIDE_FROM: usize = 1 << 16;

/// Every value of `x` finite: eight running sums of `v · 0` (±0 for a finite v, NaN for any
/// other), independent lanes that are vectorized instead of one chain of dependent additions.
fn all_finite(x: &[f64]) -> bool {
    let mut acc = [0.0f64; 8];
    let mut blocks = x.chunks_exact(8);
    for b in blocks.by_ref() {
        for (a, v) in acc.iter_mut().zip(b) {
            *a += v * 0.0;
        }
    }
    let tail = blocks.remainder().iter().all(|v| v.is_finite());
    tail && acc.iter().all(|a| a.is_finite())
}

/// The warning of an instrument that is biased on closed-loop data.
pub(super) fn instrument_warning(instrument: Instrument) -> Option<Warning> {
    match instrument {
        Instrument::Input => Some(Warning::InputInstrument),
        Instrument::None => Some(Warning::OlsInstrument),
        Instrument::Excitation | Instrument::Setpoint => None,
    }
}

/// The windows long enough to give equations, each checked (clipping, excitation) on the lanes
/// `lanes_of` gives it, with how each was used.
fn usable_windows(
    ctx: &mut Ctx,
    windows: &[Window],
    lanes_of: &dyn Fn(&Window) -> WindowLanes,
) -> Result<(Vec<Window>, Vec<WindowUse>), TuneError> {
    let opts = ctx.opts;
    let mut uses = Vec::new();
    let mut usable = Vec::new();
    for w in windows {
        let (a, b) = ctx.span(w);
        let lanes = lanes_of(w);
        match equation_range(w.samples(), opts.discard, opts.lag, opts.instrument) {
            None => ctx.warnings.push(Warning::WindowTooShort {
                start_s: a,
                end_s: b,
                axis: lanes.label.to_string(),
                samples: w.samples(),
                discard: opts.discard,
                lag: opts.lag,
            }),
            Some((_, count)) => {
                if count < 250 {
                    ctx.warnings.push(Warning::FewEquations {
                        start_s: a,
                        end_s: b,
                        axis: lanes.label.to_string(),
                        equations: count,
                    });
                }
                check_window(ctx, w, &lanes)?;
                uses.push(WindowUse {
                    axis: lanes.label,
                    start_s: a,
                    end_s: b,
                    samples: w.samples(),
                });
                usable.push(w.clone());
            }
        }
    }
    Ok((usable, uses))
}

/// MIMO with the excitation instrument: each axis that moves must be excited somewhere.
fn check_axes_excited(s: &Signals, opts: &TuneOptions, usable: &[Window]) -> Result<(), TuneError> {
    if opts.mode != Mode::Mimo || opts.instrument != Instrument::Excitation {
        return Ok(());
    }
    for ax in Axis::BOTH {
        let any = |c: Channel| {
            usable
                .iter()
                .any(|w| s.get(c)[w.first..=w.last].iter().any(|v| *v != 0.0))
        };
        if !any(ax.exc()) && any(ax.rate()) {
            return Err(TuneError::AxisNotExcited { axis: ax.name() });
        }
    }
    Ok(())
}

/// Warnings on the gains: negative diagonal entries (of the lanes `lanes`: diagonal entry,
/// name) and ill-conditioned fits.
fn gain_warnings(
    g: &TunedGains,
    lanes: &[(usize, &'static str)],
    loops: &[LoopDiagnostics],
) -> Vec<Warning> {
    let mut out = Vec::new();
    let mats = [
        ("K_P^I", Some(g.inner_p)),
        ("K_I^I", Some(g.inner_i)),
        ("K_D^I", Some(g.inner_d)),
        ("K_P^O", g.outer_p),
    ];
    for (name, m) in mats {
        let Some(m) = m else { continue };
        for &(k, axis) in lanes {
            let v = m[(k, k)];
            if v < 0.0 {
                out.push(Warning::NegativeGain {
                    gain: name,
                    axis,
                    value: v,
                });
            }
        }
    }
    for l in loops {
        if l.condition > 1e8 {
            out.push(Warning::IllConditioned {
                loop_name: l.loop_name.to_string(),
                axis: l.axis.to_string(),
                condition: l.condition,
            });
        }
    }
    out
}

/// Maps windows to blocks on the machine's cores, keeping the order.
pub(super) fn par_map<F: Fn(&Window) -> Block + Sync>(windows: &[Window], f: F) -> Vec<Block> {
    crate::parallel::map(windows, f)
}

/// The error of a failed fit of the `loop_name` loop on `axis`.
pub(super) fn solve_err(
    loop_name: &'static str,
    axis: &'static str,
) -> impl Fn(SolveError) -> TuneError {
    move |source| TuneError::Solve {
        loop_name,
        axis,
        source,
    }
}

/// K_P^I, K_I^I, K_D^I of a MIMO inner fit (θ = [K_P | K_I | K_D], 2 × 6).
fn mimo_inner_gains(fit: &Fit) -> InnerGains {
    let th = &fit.theta;
    let mat = |c: usize| Matrix2::new(th[(0, c)], th[(0, c + 1)], th[(1, c)], th[(1, c + 1)]);
    (mat(0), mat(2), mat(4), vec![diag("inner", "both", fit)])
}

/// The ArduPilot form's fallback: where the inverse of the tuned inner controller is unstable
/// (`virtual_sp` failed), the set-point `from_model` the inner loop would need to follow M_i
/// exactly.
pub(super) fn or_from_model<T>(
    class: ControllerClass,
    virtual_sp: Result<T, String>,
    from_model: impl FnOnce() -> Result<T, String>,
) -> Result<T, String> {
    match virtual_sp {
        Err(why) if class == ControllerClass::Ardupilot => {
            from_model().map_err(|e| format!("{why}; {e}"))
        }
        other => other,
    }
}

pub(super) fn diag(loop_name: &'static str, axis: &'static str, fit: &Fit) -> LoopDiagnostics {
    LoopDiagnostics {
        loop_name,
        axis,
        equations: fit.equations,
        condition: fit.condition,
        residual_rms: fit.residual_rms,
    }
}

/// Per-window checks on the window's lanes that give warnings (clipping, weak excitation on
/// its own lane) or errors (a dead command on a lane it excites, no excitation for the
/// excitation instrument, a still set-point for the set-point instrument).
fn check_window(ctx: &mut Ctx, w: &Window, wl: &WindowLanes) -> Result<(), TuneError> {
    let (a, b) = ctx.span(w);
    let r = w.first..w.last + 1;
    let mut any_exc = false;
    for &lane in &wl.lanes {
        let exc = &ctx.s.get(lane.exc)[r.clone()];
        let cmd = &ctx.s.get(lane.cmd)[r.clone()];
        let n = cmd.len() as f64;
        let (exc_sq, cmd_sum) = sums_side_by_side(exc, cmd);
        let exc_rms = (exc_sq / n).sqrt();
        if exc_rms > 0.0 {
            any_exc = true;
        }
        let mean = cmd_sum / n;
        let cmd_rms = (cmd.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        if cmd_rms == 0.0 && wl.own.is_none_or(|own| own == lane) {
            return Err(TuneError::DeadCommand {
                channel: lane.cmd.name(),
                start_s: a,
                end_s: b,
            });
        }
        let clipped = cmd.iter().filter(|v| v.abs() >= 0.999).count();
        if clipped > 0 {
            ctx.warnings.push(Warning::ClippedCommands {
                start_s: a,
                end_s: b,
                samples: clipped,
                channel: lane.cmd.name(),
            });
        }
        if wl.own == Some(lane) && exc_rms > 0.0 && exc_rms < 0.02 * cmd_rms {
            ctx.warnings.push(Warning::WeakExcitation {
                start_s: a,
                end_s: b,
                axis: lane.name,
                exc_rms,
                cmd_rms,
            });
        }
    }
    if ctx.opts.instrument == Instrument::Excitation && !any_exc {
        return Err(TuneError::NoExcitationInWindow {
            channel: wl.lanes[0].exc.name(),
            start_s: a,
            end_s: b,
        });
    }
    if ctx.opts.instrument == Instrument::Setpoint {
        let moves = |lane: &Lane| {
            let sp = &ctx.s.get(lane.angle_sp)[r.clone()];
            sp.iter().any(|v| *v != sp[0])
        };
        if !wl.lanes.iter().any(moves) {
            return Err(TuneError::StillSetpointInWindow {
                channel: wl.lanes[0].angle_sp.name(),
                start_s: a,
                end_s: b,
            });
        }
    }
    Ok(())
}

/// `(Σ e², Σ c)` over `e` and `c` (as long), each added in order from −0.0 as
/// `Iterator::sum` does, in one pass: the two chains of additions overlap.
fn sums_side_by_side(e: &[f64], c: &[f64]) -> (f64, f64) {
    let (mut sq, mut sum) = (-0.0f64, -0.0f64);
    for (&ev, &cv) in e.iter().zip(c) {
        sq += ev * ev;
        sum += cv;
    }
    (sq, sum)
}

/// Why the inverse inner controller cannot be run.
pub(super) fn inverse_unstable(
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
            let rho = largest_modulus((ainv * kp).complex_eigenvalues().as_slice());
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
            let rho = largest_modulus(c.complex_eigenvalues().as_slice());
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
    let u = [s.get(Channel::RollCmd), s.get(Channel::PitchCmd)];
    let y = [s.get(Channel::RollRate), s.get(Channel::PitchRate)];
    virtual_rate_setpoint_of(u, y, s.ts, kp, ki, kd, class)
}

/// [`virtual_rate_setpoint`] on the commands `u` and rates `y` of two lanes (yaw uses one lane
/// twice, with diagonal gains).
///
/// # Errors
/// The reason when the inverse inner controller is unstable.
pub(super) fn virtual_rate_setpoint_of(
    u: [&[f64]; 2],
    y: [&[f64]; 2],
    ts: f64,
    kp: &Mat2,
    ki: &Mat2,
    kd: &Mat2,
    class: ControllerClass,
) -> Result<[Vec<f64>; 2], String> {
    if let Some(why) = inverse_unstable(kp, ki, kd, ts, class) {
        return Err(why);
    }
    let n = u[0].len().min(u[1].len()).min(y[0].len()).min(y[1].len());
    let mut ri = [vec![0.0; n], vec![0.0; n]];
    virtual_rate_setpoint_into(u, y, ts, [kp, ki, kd], class, &mut ri)?;
    Ok(ri)
}

/// [`virtual_rate_setpoint_of`] into the caller's buffers `ri` (resized to the shortest of
/// `u` and `y`), without the stability check: the same numbers, no allocation once the
/// buffers are large enough.
///
/// # Errors
/// When the inner gain matrix is singular.
pub(super) fn virtual_rate_setpoint_into(
    u: [&[f64]; 2],
    y: [&[f64]; 2],
    ts: f64,
    gains: [&Mat2; 3],
    class: ControllerClass,
    ri: &mut [Vec<f64>; 2],
) -> Result<(), String> {
    virtual_rate_setpoints_into(u, y, ts, [gains], class, [ri])
}

/// [`virtual_rate_setpoint_into`] of L gain sets on the same `u` and `y` in one pass: the L
/// recursions (each a serial chain of 2x2 products) side by side, so that each hides the
/// others' latency; lane l's set-point into `ri[l]`, each the numbers of its own pass.
///
/// # Errors
/// When an inner gain matrix is singular (then no buffer is written).
pub(super) fn virtual_rate_setpoints_into<const L: usize>(
    u: [&[f64]; 2],
    y: [&[f64]; 2],
    ts: f64,
    gains: [[&Mat2; 3]; L],
    class: ControllerClass,
    mut ri: [&mut [Vec<f64>; 2]; L],
) -> Result<(), String> {
    let n = u[0].len().min(u[1].len()).min(y[0].len()).min(y[1].len());
    let mut ainv = [[0.0; 4]; L];
    let mut extra = [None; L];
    for (l, [kp, ki, kd]) in gains.iter().enumerate() {
        let (a, x) = match class {
            ControllerClass::Px4 => (*kp + *ki * ts, None),
            ControllerClass::Ardupilot => (*kp + *ki * ts + *kd / ts, Some(*kd / ts)),
        };
        let inv = a
            .try_inverse()
            .ok_or_else(|| "the inner gain matrix is singular".to_string())?;
        ainv[l] = entries(&inv);
        extra[l] = x.map(|m| entries(&m));
    }
    for r in ri.iter_mut() {
        for v in r.iter_mut() {
            v.resize(n, 0.0);
        }
    }
    let kp: [[f64; 4]; L] = std::array::from_fn(|l| entries(gains[l][0]));
    let kd: [[f64; 4]; L] = std::array::from_fn(|l| entries(gains[l][2]));
    // the signals constant before the first sample
    let (mut u1, mut y1, mut y2) = ([0.0; 2], [0.0; 2], [0.0; 2]);
    if n > 0 {
        u1 = [u[0][0], u[1][0]];
        y1 = [y[0][0], y[1][0]];
        y2 = y1;
    }
    let mut e1 = [[0.0; 2]; L];
    let mut e2 = [[0.0; 2]; L];
    for k in 0..n {
        let (uk, yk) = ([u[0][k], u[1][k]], [y[0][k], y[1][k]]);
        let du = [uk[0] - u1[0], uk[1] - u1[1]];
        let d2y = [yk[0] - 2.0 * y1[0] + y2[0], yk[1] - 2.0 * y1[1] + y2[1]];
        (u1, y2, y1) = (uk, y1, yk);
        for l in 0..L {
            let p = mat_vec(&kp[l], e1[l]);
            let w = match (class, extra[l]) {
                (ControllerClass::Px4, _) | (_, None) => {
                    let w = mat_vec(&kd[l], d2y);
                    [w[0] / ts, w[1] / ts]
                }
                (ControllerClass::Ardupilot, Some(kdt)) => {
                    mat_vec(&kdt, [2.0 * e1[l][0] - e2[l][0], 2.0 * e1[l][1] - e2[l][1]])
                }
            };
            let rhs = [p[0] + du[0] + w[0], p[1] + du[1] + w[1]];
            let e = mat_vec(&ainv[l], rhs);
            ri[l][0][k] = e[0] + yk[0];
            ri[l][1][k] = e[1] + yk[1];
            e2[l] = e1[l];
            e1[l] = e;
        }
    }
    Ok(())
}

/// The entries of `m` in column order: (0,0), (1,0), (0,1), (1,1).
fn entries(m: &Mat2) -> [f64; 4] {
    [m[(0, 0)], m[(1, 0)], m[(0, 1)], m[(1, 1)]]
}

/// `m x` for `m` in column order ([`entries`]), as nalgebra forms a 2x2 product: row i is
/// `m_i1 x_1 + m_i0 x_0`.
#[inline(always)]
fn mat_vec(m: &[f64; 4], x: [f64; 2]) -> [f64; 2] {
    [m[2] * x[1] + m[0] * x[0], m[3] * x[1] + m[1] * x[0]]
}

/// `r_i = M_i⁻¹ y_i` over the whole record, solved backwards through M_i's numerator (offline, so
/// the samples after t may be used); signals constant before the record and after its end.
///
/// # Errors
/// When M_i's numerator has a zero on or outside the unit circle (the inverse would diverge).
pub fn rate_setpoint_from_model(s: &Signals, mi: &ReferenceModel) -> Result<[Vec<f64>; 2], String> {
    Ok([
        rate_setpoint_from_model_of(s.get(Channel::RollRate), mi)?,
        rate_setpoint_from_model_of(s.get(Channel::PitchRate), mi)?,
    ])
}

/// [`rate_setpoint_from_model`] for one rate series `ya` (a roll/pitch axis, or yaw).
///
/// # Errors
/// As [`rate_setpoint_from_model`].
pub(super) fn rate_setpoint_from_model_of(
    ya: &[f64],
    mi: &ReferenceModel,
) -> Result<Vec<f64>, String> {
    let k0 = mi
        .num
        .iter()
        .position(|v| v.abs() > 1e-15)
        .ok_or("the inner reference model has a zero numerator")?;
    let b: Vec<f64> = mi.num[k0..].iter().map(|v| v / mi.num[k0]).collect();
    if b.len() > 1 && companion_radius(&b[1..]) >= 1.0 {
        return Err("the inner reference model's inverse is unstable too, so the outer loop stays undefined".into());
    }
    let n = ya.len();
    let at = |k: isize| ya[k.clamp(0, n as isize - 1) as usize];
    let mut r = vec![0.0; n];
    for t in 0..n {
        // Σ den_j y(t + k0 − j) = Σ num_j r(t + k0 − j)
        let lhs: f64 = (0..mi.den.len())
            .map(|j| mi.den[j] * at(t as isize + k0 as isize - j as isize))
            .sum();
        let past: f64 = (1..b.len())
            .map(|j| b[j] * if t >= j { r[t - j] } else { ya[0] })
            .sum();
        r[t] = lhs / mi.num[k0] - past;
    }
    Ok(r)
}

/// Spectral radius of the monic polynomial `z^m + c_1 z^(m−1) + … + c_m`.
fn companion_radius(c: &[f64]) -> f64 {
    let m = c.len();
    let mut a = nalgebra::DMatrix::<f64>::zeros(m, m);
    for (j, v) in c.iter().enumerate() {
        a[(0, j)] = -v;
    }
    for i in 1..m {
        a[(i, i - 1)] = 1.0;
    }
    largest_modulus(a.complex_eigenvalues().as_slice())
}

/// The largest modulus of the eigenvalues `eigs` (the spectral radius; 0 for none).
fn largest_modulus(eigs: &[nalgebra::Complex<f64>]) -> f64 {
    eigs.iter().map(|l| l.norm()).fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::{
        all_finite, sums_side_by_side, virtual_rate_setpoints_into, ControllerClass, Mat2,
    };

    /// The recursion of [`virtual_rate_setpoints_into`] in nalgebra's operators, one gain set.
    fn setpoint_nalgebra(
        u: [&[f64]; 2],
        y: [&[f64]; 2],
        ts: f64,
        [kp, ki, kd]: [&Mat2; 3],
        class: ControllerClass,
    ) -> [Vec<f64>; 2] {
        let n = u[0].len().min(u[1].len()).min(y[0].len()).min(y[1].len());
        let at = |x: &[f64], k: isize| -> f64 { x[k.max(0) as usize] };
        let (a, extra) = match class {
            ControllerClass::Px4 => (kp + ki * ts, None),
            ControllerClass::Ardupilot => (kp + ki * ts + kd / ts, Some(kd / ts)),
        };
        let ainv = a.try_inverse().expect("invertible");
        let mut ri = [vec![0.0; n], vec![0.0; n]];
        let (mut e1, mut e2) = (nalgebra::Vector2::zeros(), nalgebra::Vector2::zeros());
        for k in 0..n as isize {
            let du = nalgebra::Vector2::new(
                at(u[0], k) - at(u[0], k - 1),
                at(u[1], k) - at(u[1], k - 1),
            );
            let d2y = nalgebra::Vector2::new(
                at(y[0], k) - 2.0 * at(y[0], k - 1) + at(y[0], k - 2),
                at(y[1], k) - 2.0 * at(y[1], k - 1) + at(y[1], k - 2),
            );
            let rhs = match extra {
                None => kp * e1 + du + kd * d2y / ts,
                Some(kdt) => kp * e1 + du + kdt * (2.0 * e1 - e2),
            };
            let e = ainv * rhs;
            let ku = k as usize;
            ri[0][ku] = e[0] + y[0][ku];
            ri[1][ku] = e[1] + y[1][ku];
            e2 = e1;
            e1 = e;
        }
        ri
    }

    #[test]
    fn the_setpoint_recursion_is_nalgebras_bit_for_bit() {
        let sig = |f: f64, n: usize| -> Vec<f64> {
            (0..n)
                .map(|k| {
                    if k % 97 == 3 {
                        0.0
                    } else {
                        (k as f64 * f).sin() * 0.4
                    }
                })
                .collect()
        };
        let (ts, n) = (0.004, 3001);
        let (u0, u1, y0, y1) = (
            sig(0.011, n),
            sig(0.017, n),
            sig(0.023, n),
            sig(0.029, n - 5),
        );
        let gains = [
            [
                Mat2::new(0.15, 0.012, -0.02, 0.16),
                Mat2::new(0.2, 0.01, 0.0, 0.25),
                Mat2::new(0.003, 0.0004, -0.0002, 0.0035),
            ],
            [
                Mat2::new(0.11, -0.03, 0.0, 0.09),
                Mat2::new(0.3, 0.0, -0.05, 0.2),
                Mat2::new(0.002, 0.0, 0.0, 0.0041),
            ],
        ];
        let bits =
            |r: &[Vec<f64>; 2]| -> Vec<u64> { r.iter().flatten().map(|v| v.to_bits()).collect() };
        for class in [ControllerClass::Px4, ControllerClass::Ardupilot] {
            for len in [0, 1, 2, 3, n] {
                let u = [&u0[..len.min(u0.len())], &u1[..len.min(u1.len())]];
                let y = [&y0[..len.min(y0.len())], &y1[..len.min(y1.len())]];
                let want: Vec<[Vec<f64>; 2]> = gains
                    .iter()
                    .map(|[p, i, d]| setpoint_nalgebra(u, y, ts, [p, i, d], class))
                    .collect();
                let (mut a, mut b) = (<[Vec<f64>; 2]>::default(), <[Vec<f64>; 2]>::default());
                let g = gains.each_ref().map(|[p, i, d]| [p, i, d]);
                virtual_rate_setpoints_into(u, y, ts, g, class, [&mut a, &mut b]).expect("pair");
                assert_eq!(bits(&a), bits(&want[0]), "{class:?} {len}");
                assert_eq!(bits(&b), bits(&want[1]), "{class:?} {len}");
                let mut one = <[Vec<f64>; 2]>::default();
                virtual_rate_setpoints_into(u, y, ts, [g[1]], class, [&mut one]).expect("one");
                assert_eq!(bits(&one), bits(&want[1]), "{class:?} {len} alone");
            }
        }
    }

    #[test]
    fn the_finite_test_is_the_sum_of_zeros_test() {
        // the old form: a sum of v · 0 is finite exactly when every v is
        let by_sum = |x: &[f64]| x.iter().map(|v| v * 0.0).sum::<f64>().is_finite();
        for len in [0usize, 1, 7, 8, 9, 16, 23, 1000] {
            let base: Vec<f64> = (0..len).map(|k| (k as f64 * 0.37).sin() * 1e300).collect();
            assert_eq!(all_finite(&base), by_sum(&base), "len {len}");
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                for at in [0, len / 2, len.saturating_sub(1)]
                    .into_iter()
                    .filter(|&a| a < len)
                {
                    let mut x = base.clone();
                    x[at] = bad;
                    assert!(!all_finite(&x) && !by_sum(&x), "len {len} at {at}");
                }
            }
        }
    }

    #[test]
    fn the_sums_side_by_side_are_the_iterator_sums() {
        let e: Vec<f64> = (0..1001).map(|k| (k as f64 * 0.71).cos() * 0.3).collect();
        let c: Vec<f64> = (0..1001).map(|k| (k as f64 * 0.13).sin() - 0.2).collect();
        let zeros = [-0.0; 5];
        for (e, c) in [
            (&e[..], &c[..]),
            (&zeros[..], &zeros[..]),
            (&[][..], &[][..]),
        ] {
            let (sq, sum) = sums_side_by_side(e, c);
            assert_eq!(sq.to_bits(), e.iter().map(|v| v * v).sum::<f64>().to_bits());
            assert_eq!(sum.to_bits(), c.iter().sum::<f64>().to_bits());
        }
    }
}
