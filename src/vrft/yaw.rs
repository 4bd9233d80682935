//! The yaw cascade (SISO, METHOD §4-7 on the yaw channels): an inner PID on the yaw rate, fitted
//! by the velocity-form regression with the extended IV from the same lane-based blocks as one
//! roll/pitch axis of `--siso`, and an outer P on the heading error, fitted on the virtual
//! yaw-rate set-point. The heading is wrapped to (−π, π] in the record; the regressions read the
//! continuous heading of [`continuous_view`] (the wrapped heading jumps by 2π where it crosses
//! ±π, and a filter must not see that jump), and its set-point is that heading plus the wrapped
//! heading error, so every heading error is `signals::angle_error`.

use nalgebra::{DMatrix, Matrix2};

use super::cascade::{
    active_set, diag, equation_range, inverse_unstable, rate_setpoint_from_model_of,
    virtual_rate_setpoint_of, Ctx, Instrument, Lane, LoopDiagnostics, TuneError, TuneOptions,
    WindowUse, MATS_INNER,
};
use super::controller::{ControllerClass, YawGains};
use super::intervals::{covariance, Z95};
use super::reference::ReferenceModel;
use super::solver::{influence, Block, Fit, SolveError};
use crate::signals::{angle_error, Channel, Signals};
use crate::units::Seconds;
use crate::warning::Warning;
use crate::window::Window;

/// The yaw loop's channels.
pub const YAW_LANE: Lane = Lane {
    name: "yaw",
    cmd: Channel::YawCmd,
    rate: Channel::YawRate,
    exc: Channel::YawExc,
    angle: Channel::Yaw,
    angle_sp: Channel::YawSp,
};

/// A copy of `s` whose heading is continuous: `yaw` unwrapped (each step the wrapped
/// difference of two samples), `yaw_sp` that heading plus the wrapped heading error
/// `angle_error(yaw_sp, yaw)`. Every other channel is as in `s`.
pub fn continuous_view(s: &Signals) -> Signals {
    let mut v = s.clone();
    let yaw = s.get(Channel::Yaw);
    let mut un = Vec::with_capacity(yaw.len());
    for (k, &y) in yaw.iter().enumerate() {
        let next = match k {
            0 => y,
            _ => un[k - 1] + angle_error(y, yaw[k - 1]),
        };
        un.push(next);
    }
    let sp = s.get(Channel::YawSp);
    if sp.len() == yaw.len() {
        let cont: Vec<f64> = (0..yaw.len())
            .map(|k| un[k] + angle_error(sp[k], yaw[k]))
            .collect();
        *v.get_mut(Channel::YawSp) = cont;
    }
    *v.get_mut(Channel::Yaw) = un;
    v
}

/// Tuned yaw gains; the outer loop may be undefined (METHOD §7).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct YawTuned {
    /// Outer P (heading error to yaw-rate set-point), None when undefined.
    pub outer_p: Option<f64>,
    /// Inner P.
    pub inner_p: f64,
    /// Inner I.
    pub inner_i: f64,
    /// Inner D.
    pub inner_d: f64,
}

impl YawTuned {
    /// The full yaw gains, when the outer loop is defined.
    pub fn to_gains(&self) -> Option<YawGains> {
        Some(YawGains {
            outer_p: self.outer_p?,
            inner_p: self.inner_p,
            inner_i: self.inner_i,
            inner_d: self.inner_d,
        })
    }
}

/// The inner yaw loop of one reference model.
#[derive(Clone, Debug)]
pub struct YawInner {
    /// M_i.
    pub model: ReferenceModel,
    /// K_P^I, K_I^I, K_D^I.
    pub gains: [f64; 3],
    /// The fit's diagnostics.
    pub loops: Vec<LoopDiagnostics>,
    /// Warnings of this fit.
    pub warnings: Vec<Warning>,
    /// The gains held at 0 by a constrained fit.
    pub fixed: [bool; 3],
}

/// The outer yaw loop of one reference model: K_P^O or why it is undefined.
#[derive(Clone, Debug)]
pub struct YawOuter {
    /// K_P^O, or the reason it is undefined.
    pub p: Result<f64, String>,
    /// The fit's diagnostics.
    pub loops: Vec<LoopDiagnostics>,
}

/// The 95 % intervals of the yaw gains (METHOD §14: Newey-West on the influence rows of the
/// inner and outer fits, the outer one including the inner gains' uncertainty).
#[derive(Clone, Debug, PartialEq)]
pub struct YawIntervals {
    /// Covariance of (K_P^I, K_I^I, K_D^I, K_P^O); a held or undefined gain has 0 variance.
    pub covariance: DMatrix<f64>,
    /// Newey-West bandwidth, samples.
    pub bandwidth: usize,
    /// Equations.
    pub equations: usize,
}

impl YawIntervals {
    /// The 95 % half-width of gain `k` (0 K_P^I, 1 K_I^I, 2 K_D^I, 3 K_P^O).
    pub fn half_width(&self, k: usize) -> f64 {
        Z95 * self.covariance[(k, k)].max(0.0).sqrt()
    }
}

/// A tuned yaw loop (METHOD §9 for the yaw cascade).
#[derive(Clone, Debug)]
pub struct YawResult {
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
    pub gains: YawTuned,
    /// Windows used.
    pub windows: Vec<WindowUse>,
    /// One entry per fit.
    pub loops: Vec<LoopDiagnostics>,
    /// Warnings.
    pub warnings: Vec<Warning>,
    /// The constrained fit (gains held ≥ 0).
    pub constrained: bool,
    /// 95 % intervals, when they could be computed.
    pub intervals: Option<YawIntervals>,
}

/// A record whose yaw windows have been checked: what every yaw candidate shares.
pub struct YawPrepared<'a> {
    ctx: Ctx<'a>,
    usable: Vec<Window>,
    uses: Vec<WindowUse>,
}

fn solve_err(loop_name: &'static str) -> impl Fn(SolveError) -> TuneError {
    move |source| TuneError::Solve {
        loop_name,
        axis: "yaw",
        source,
    }
}

fn inner_name(k: usize) -> String {
    format!("{}[yaw]", MATS_INNER[k])
}

impl<'a> YawPrepared<'a> {
    /// Checks the yaw windows (`windows`) of `view` (a [`continuous_view`]) with the options'
    /// instrument, lag and discard; the options' models and mode are not used.
    ///
    /// # Errors
    /// [`TuneError`] for non-finite yaw signals, no usable window, or a window that cannot carry
    /// the instrument.
    pub fn new(
        view: &'a Signals,
        opts: &'a TuneOptions,
        windows: &[Window],
    ) -> Result<YawPrepared<'a>, TuneError> {
        for c in Channel::YAW {
            if view.get(c).iter().any(|v| !v.is_finite()) {
                return Err(TuneError::NotFinite(c.name()));
            }
        }
        let mut ctx = Ctx {
            s: view,
            opts,
            warnings: Vec::new(),
        };
        let mut usable = Vec::new();
        let mut uses = Vec::new();
        for w in windows {
            let (a, b) = (view.time_s[w.first], view.time_s[w.last]);
            match equation_range(w.samples(), opts.discard, opts.lag, opts.instrument) {
                None => ctx.warnings.push(Warning::WindowTooShort {
                    start_s: a,
                    end_s: b,
                    axis: "yaw".into(),
                    samples: w.samples(),
                    discard: opts.discard,
                    lag: opts.lag,
                }),
                Some((_, count)) => {
                    if count < 250 {
                        ctx.warnings.push(Warning::FewEquations {
                            start_s: a,
                            end_s: b,
                            axis: "yaw".into(),
                            equations: count,
                        });
                    }
                    check_window(&mut ctx, w)?;
                    uses.push(WindowUse {
                        axis: "yaw",
                        start_s: a,
                        end_s: b,
                        samples: w.samples(),
                    });
                    usable.push(w.clone());
                }
            }
        }
        if usable.is_empty() {
            return Err(TuneError::NoWindowForAxis { axis: "yaw" });
        }
        match opts.instrument {
            Instrument::Input => ctx.warnings.push(Warning::InputInstrument),
            Instrument::None => ctx.warnings.push(Warning::OlsInstrument),
            Instrument::Excitation | Instrument::Setpoint => {}
        }
        Ok(YawPrepared { ctx, usable, uses })
    }

    /// The record (continuous heading).
    pub fn signals(&self) -> &'a Signals {
        self.ctx.s
    }

    /// The windows the fits use.
    pub fn windows(&self) -> &[Window] {
        &self.usable
    }

    fn inner_blocks(&self, mi: &ReferenceModel) -> Vec<Block> {
        let ctx = &self.ctx;
        super::cascade::par_map(&self.usable, |w| ctx.inner_lanes(w, &[YAW_LANE], mi))
    }

    fn inner_of(&self, mi: &ReferenceModel, fit: &Fit, warnings: Vec<Warning>) -> YawInner {
        let g = [0, 1, 2].map(|j| fit.theta[(0, j)]);
        YawInner {
            model: mi.clone(),
            gains: g,
            loops: vec![diag("inner", "yaw", fit)],
            warnings,
            fixed: [false; 3],
        }
    }

    /// The inner yaw loop for `mi` (METHOD §5 on the yaw lane).
    ///
    /// # Errors
    /// [`TuneError::Solve`] when the fit fails.
    pub fn inner(&self, mi: &ReferenceModel) -> Result<YawInner, TuneError> {
        let blocks = self.inner_blocks(mi);
        let fit = self
            .ctx
            .fit(&blocks, 1, 3, &inner_name)
            .map_err(solve_err("inner"))?;
        Ok(self.inner_of(mi, &fit, Vec::new()))
    }

    /// The inner yaw loop for `mi` with every gain ≥ 0 (METHOD §13, the active set of
    /// `--siso`).
    ///
    /// # Errors
    /// As [`YawPrepared::inner`].
    pub fn inner_constrained(&self, mi: &ReferenceModel) -> Result<YawInner, TuneError> {
        let blocks = self.inner_blocks(mi);
        let fit = active_set(&self.ctx, &blocks, 1, 3, &[0, 1, 2], &inner_name)
            .map_err(solve_err("inner"))?;
        let mut inner = self.inner_of(mi, &fit, vec![Warning::ConstrainedFit]);
        inner.fixed = inner.gains.map(|g| g == 0.0);
        Ok(inner)
    }

    /// The virtual yaw-rate set-point of `g` = (K_P^I, K_I^I, K_D^I) over the whole record
    /// (METHOD §7); ArduPilot form: `M_i⁻¹ y_i` where the inverse controller is unstable.
    ///
    /// # Errors
    /// The reason when the inverse inner controller is unstable.
    pub fn rate_setpoint(&self, g: [f64; 3], mi: &ReferenceModel) -> Result<Vec<f64>, String> {
        let s = self.ctx.s;
        let class = self.ctx.opts.controller;
        let d = |k: f64| Matrix2::new(k, 0.0, 0.0, k);
        let (u, y) = (s.get(Channel::YawCmd), s.get(Channel::YawRate));
        let r = virtual_rate_setpoint_of([u, u], [y, y], s.ts, &d(g[0]), &d(g[1]), &d(g[2]), class);
        match r {
            Ok([ri, _]) => Ok(ri),
            Err(why) if class == ControllerClass::Ardupilot => {
                rate_setpoint_from_model_of(y, mi).map_err(|e| format!("{why}; {e}"))
            }
            Err(why) => Err(why),
        }
    }

    fn outer_blocks(&self, ri: &[f64], mo: &ReferenceModel) -> Vec<Block> {
        let ctx = &self.ctx;
        super::cascade::par_map(&self.usable, |w| ctx.outer_lanes(w, &[YAW_LANE], mo, &[ri]))
    }

    /// The outer yaw fit (METHOD §7) on the virtual rate set-point `ri`.
    ///
    /// # Errors
    /// [`TuneError::Solve`] when the fit fails.
    pub fn outer(&self, ri: &[f64], mo: &ReferenceModel) -> Result<YawOuter, TuneError> {
        let blocks = self.outer_blocks(ri, mo);
        let names = |_: usize| "K_P^O[yaw]".to_string();
        let fit = self
            .ctx
            .fit(&blocks, 1, 1, &names)
            .map_err(solve_err("outer"))?;
        Ok(YawOuter {
            p: Ok(fit.theta[(0, 0)]),
            loops: vec![diag("outer", "yaw", &fit)],
        })
    }

    /// The outer loop of `inner` for `mo`: the virtual rate set-point, then the outer fit.
    ///
    /// # Errors
    /// As [`YawPrepared::outer`].
    pub fn outer_loop(&self, inner: &YawInner, mo: &ReferenceModel) -> Result<YawOuter, TuneError> {
        match self.rate_setpoint(inner.gains, &inner.model) {
            Ok(ri) => self.outer(&ri, mo),
            Err(why) => Ok(YawOuter {
                p: Err(why),
                loops: Vec::new(),
            }),
        }
    }

    /// The result of one (inner, outer) pair, with its warnings.
    pub fn finish(&self, inner: YawInner, outer: YawOuter, mo: ReferenceModel) -> YawResult {
        let opts = self.ctx.opts;
        let mut warnings = self.ctx.warnings.clone();
        let constrained = inner.warnings.contains(&Warning::ConstrainedFit);
        warnings.extend(inner.warnings);
        let [p, i, d] = inner.gains;
        let dg = |k: f64| Matrix2::new(k, 0.0, 0.0, k);
        if let (Some(why), Ok(_)) = (
            inverse_unstable(&dg(p), &dg(i), &dg(d), self.ctx.s.ts, opts.controller),
            &outer.p,
        ) {
            warnings.push(Warning::OuterFromReference { why });
        }
        let mut loops = inner.loops;
        loops.extend(outer.loops);
        let outer_p = match outer.p {
            Ok(k) => Some(k),
            Err(why) => {
                warnings.push(Warning::OuterUndefined { why });
                None
            }
        };
        let named = [("K_P^I", Some(p)), ("K_I^I", Some(i)), ("K_D^I", Some(d))];
        for (gain, v) in named.into_iter().chain([("K_P^O", outer_p)]) {
            if let Some(value) = v.filter(|v| *v < 0.0) {
                warnings.push(Warning::NegativeGain {
                    gain,
                    axis: "yaw",
                    value,
                });
            }
        }
        for l in loops.iter().filter(|l| l.condition > 1e8) {
            warnings.push(Warning::IllConditioned {
                loop_name: l.loop_name.to_string(),
                axis: l.axis.to_string(),
                condition: l.condition,
            });
        }
        YawResult {
            ts: self.ctx.s.ts,
            inner: inner.model,
            outer: mo,
            instrument: opts.instrument,
            lag: opts.lag,
            discard: opts.discard,
            controller: opts.controller,
            gains: YawTuned {
                outer_p,
                inner_p: p,
                inner_i: i,
                inner_d: d,
            },
            windows: self.uses.clone(),
            loops,
            warnings,
            constrained,
            intervals: None,
        }
    }

    /// One pair tuned in full: inner fit (plain or constrained), outer loop, intervals; and why
    /// the outer loop is undefined when it is.
    ///
    /// # Errors
    /// As [`YawPrepared::inner`] and [`YawPrepared::outer`].
    pub fn tune_pair(
        &self,
        mi: &ReferenceModel,
        mo: ReferenceModel,
        constrained: bool,
    ) -> Result<(YawResult, Option<String>), TuneError> {
        let inner = if constrained {
            self.inner_constrained(mi)?
        } else {
            self.inner(mi)?
        };
        let outer = self.outer_loop(&inner, &mo)?;
        let why = outer.p.as_ref().err().cloned();
        let intervals = self.intervals(&inner, outer.p.as_ref().ok().copied(), &mo);
        let mut result = self.finish(inner, outer, mo);
        match intervals {
            Ok(iv) => result.intervals = Some(iv),
            Err(e) => result.warnings.push(Warning::NoIntervals {
                why: format!("yaw: {e}"),
            }),
        }
        Ok((result, why))
    }

    /// The 95 % intervals of the yaw gains (METHOD §14), the outer gain's including the inner
    /// gains' uncertainty by the delta method (forward differences of the whole outer fit).
    ///
    /// # Errors
    /// [`SolveError`] when an influence system is singular or a perturbed inner loop has an
    /// unstable inverse.
    pub fn intervals(
        &self,
        inner: &YawInner,
        outer_p: Option<f64>,
        mo: &ReferenceModel,
    ) -> Result<YawIntervals, SolveError> {
        let o = self.ctx.opts;
        let ols = o.instrument == Instrument::None;
        let blocks = self.inner_blocks(&inner.model);
        let segs: Vec<usize> = blocks.iter().map(|b| b.count).collect();
        let n: usize = segs.iter().sum();
        let th = DMatrix::from_row_slice(1, 3, &inner.gains);
        let h_i = influence(&blocks, &th, o.lag, o.weight, &inner.fixed, ols)?;
        let free: Vec<usize> = (0..3).filter(|&k| !inner.fixed[k]).collect();
        let mut index = free.clone();
        let stacked = match outer_p {
            None => h_i,
            Some(kp) => {
                let unstable = |why: String| SolveError::RankDeficient {
                    rank: 0,
                    params: 4,
                    condition: f64::INFINITY,
                    hint: format!("a perturbed yaw inner loop: {why}"),
                };
                let ri = self
                    .rate_setpoint(inner.gains, &inner.model)
                    .map_err(unstable)?;
                let ob = self.outer_blocks(&ri, mo);
                let h_o = influence(
                    &ob,
                    &DMatrix::from_element(1, 1, kp),
                    o.lag,
                    o.weight,
                    &[],
                    ols,
                )?;
                let mut j = DMatrix::zeros(1, free.len());
                let names = |_: usize| "K_P^O[yaw]".to_string();
                for (x, &k) in free.iter().enumerate() {
                    let mut g = inner.gains;
                    let step = 1e-6 * g[k].abs().max(g[0].abs()).max(1e-12);
                    g[k] += step;
                    let ri = self.rate_setpoint(g, &inner.model).map_err(unstable)?;
                    let fit = self.ctx.fit(&self.outer_blocks(&ri, mo), 1, 1, &names)?;
                    j[(0, x)] = (fit.theta[(0, 0)] - kp) / step;
                }
                if h_o.nrows() != n {
                    return Err(SolveError::NoEquations);
                }
                let total = &h_o + &h_i * j.transpose();
                let mut s = DMatrix::zeros(n, h_i.ncols() + 1);
                s.columns_mut(0, h_i.ncols()).copy_from(&h_i);
                s.column_mut(h_i.ncols()).copy_from(&total.column(0));
                index.push(3);
                s
            }
        };
        let cov = covariance(&stacked, &segs);
        let mut full = DMatrix::zeros(4, 4);
        for (a, &ia) in index.iter().enumerate() {
            for (b, &ib) in index.iter().enumerate() {
                full[(ia, ib)] = cov.matrix[(a, b)];
            }
        }
        Ok(YawIntervals {
            covariance: full,
            bandwidth: cov.bandwidth,
            equations: n,
        })
    }
}

/// Per-window checks of a yaw window: a dead command is an error, clipped commands and weak
/// excitation are warnings, and the instrument must be there.
fn check_window(ctx: &mut Ctx, w: &Window) -> Result<(), TuneError> {
    let (a, b) = (ctx.s.time_s[w.first], ctx.s.time_s[w.last]);
    let r = w.first..w.last + 1;
    let exc = &ctx.s.get(Channel::YawExc)[r.clone()];
    let cmd = &ctx.s.get(Channel::YawCmd)[r.clone()];
    let n = cmd.len() as f64;
    let exc_rms = (exc.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
    let mean = cmd.iter().sum::<f64>() / n;
    let cmd_rms = (cmd.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    if cmd_rms == 0.0 {
        return Err(TuneError::DeadCommand {
            channel: "yaw_cmd",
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
            channel: "yaw_cmd",
        });
    }
    if exc_rms > 0.0 && exc_rms < 0.02 * cmd_rms {
        ctx.warnings.push(Warning::WeakExcitation {
            start_s: a,
            end_s: b,
            axis: "yaw",
            exc_rms,
            cmd_rms,
        });
    }
    match ctx.opts.instrument {
        Instrument::Excitation if exc_rms == 0.0 => Err(TuneError::NoExcitationInWindow {
            channel: "yaw_exc",
            start_s: a,
            end_s: b,
        }),
        Instrument::Setpoint => {
            let sp = &ctx.s.get(Channel::YawSp)[r];
            if sp.iter().any(|v| *v != sp[0]) {
                Ok(())
            } else {
                Err(TuneError::StillSetpointInWindow {
                    channel: "yaw_sp",
                    start_s: a,
                    end_s: b,
                })
            }
        }
        _ => Ok(()),
    }
}
