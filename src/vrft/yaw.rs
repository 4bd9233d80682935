//! The yaw cascade (SISO, METHOD §4-7 on the yaw channels): an inner PID on the yaw rate, fitted
//! by the velocity-form regression with the extended IV from the same lane-based blocks as one
//! roll/pitch axis of `--siso`, and an outer P on the heading error, fitted on the virtual
//! yaw-rate set-point. The heading is wrapped to (−π, π] in the record; the regressions read the
//! continuous heading of [`continuous_view`] (the wrapped heading jumps by 2π where it crosses
//! ±π, and a filter must not see that jump), and its set-point is that heading plus the wrapped
//! heading error, so every heading error is `signals::angle_error`.

use nalgebra::{DMatrix, Matrix2};

use super::cascade::{
    check_finite, instrument_warning, or_from_model, par_map, rate_setpoint_from_model_of,
    virtual_rate_setpoint_of, CascadeResult, InnerFit, Instrument, Lane, LoopDiagnostics, Mode,
    OuterFit, Prepared, TuneError, TuneOptions, WindowLanes,
};
use super::controller::YawGains;
use super::intervals::{covariance, Covariance};
use super::reference::ReferenceModel;
use super::solver::{influence, rows_matrix, Block, SolveError};
use crate::signals::{angle_error, Channel, Signals};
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
/// inner and outer fits, the outer one including the inner gains' uncertainty): the covariance
/// of (K_P^I, K_I^I, K_D^I, K_P^O), a held or undefined gain with 0 variance, so
/// [`Covariance::half_width`] of 0 K_P^I, 1 K_I^I, 2 K_D^I, 3 K_P^O.
pub type YawIntervals = Covariance;

/// A tuned yaw loop (METHOD §9 for the yaw cascade): the roll/pitch result's fields with the
/// yaw gains, in SISO mode.
pub type YawResult = CascadeResult<YawTuned, YawIntervals>;

/// A record whose yaw windows have been checked: what every yaw candidate shares (the
/// roll/pitch preparation on the yaw lane).
pub struct YawPrepared<'a> {
    p: Prepared<'a>,
}

/// A yaw window's lanes: the yaw lane, its own.
fn yaw_lanes(_: &Window) -> WindowLanes {
    WindowLanes {
        label: "yaw",
        lanes: vec![YAW_LANE],
        own: Some(YAW_LANE),
    }
}

/// A yaw gain as the diagonal of the 2x2 roll/pitch form.
fn dg(k: f64) -> Matrix2<f64> {
    Matrix2::new(k, 0.0, 0.0, k)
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
        check_finite(view, &Channel::YAW)?;
        let mut p = Prepared::checked(view, opts, windows, Vec::new(), &yaw_lanes)?;
        if p.usable.is_empty() {
            return Err(TuneError::NoWindowForAxis { axis: "yaw" });
        }
        p.ctx.warnings.extend(instrument_warning(opts.instrument));
        Ok(YawPrepared { p })
    }

    /// The record (continuous heading).
    pub fn signals(&self) -> &'a Signals {
        self.p.signals()
    }

    /// The windows the fits use.
    pub fn windows(&self) -> &[Window] {
        self.p.windows()
    }

    fn inner_blocks(&self, mi: &ReferenceModel) -> Vec<Block> {
        let ctx = &self.p.ctx;
        par_map(&self.p.usable, |w| ctx.inner_lanes(w, &[YAW_LANE], mi))
    }

    fn inner_fit(&self, mi: &ReferenceModel, constrained: bool) -> Result<YawInner, TuneError> {
        let blocks = self.inner_blocks(mi);
        let (gains, diag) = self.p.ctx.inner_lane(&blocks, "yaw", constrained)?;
        Ok(YawInner {
            model: mi.clone(),
            gains,
            loops: vec![diag],
            warnings: if constrained {
                vec![Warning::ConstrainedFit]
            } else {
                Vec::new()
            },
            fixed: gains.map(|g| constrained && g == 0.0),
        })
    }

    /// The inner yaw loop for `mi` (METHOD §5 on the yaw lane).
    ///
    /// # Errors
    /// [`TuneError::Solve`] when the fit fails.
    pub fn inner(&self, mi: &ReferenceModel) -> Result<YawInner, TuneError> {
        self.inner_fit(mi, false)
    }

    /// The inner yaw loop for `mi` with every gain ≥ 0 (METHOD §13, the active set of
    /// `--siso`).
    ///
    /// # Errors
    /// As [`YawPrepared::inner`].
    pub fn inner_constrained(&self, mi: &ReferenceModel) -> Result<YawInner, TuneError> {
        self.inner_fit(mi, true)
    }

    /// The virtual yaw-rate set-point of `g` = (K_P^I, K_I^I, K_D^I) over the whole record
    /// (METHOD §7); ArduPilot form: `M_i⁻¹ y_i` where the inverse controller is unstable.
    ///
    /// # Errors
    /// The reason when the inverse inner controller is unstable.
    pub fn rate_setpoint(&self, g: [f64; 3], mi: &ReferenceModel) -> Result<Vec<f64>, String> {
        let s = self.p.ctx.s;
        let class = self.p.ctx.opts.controller;
        let (u, y) = (s.get(Channel::YawCmd), s.get(Channel::YawRate));
        let r =
            virtual_rate_setpoint_of([u, u], [y, y], s.ts, &dg(g[0]), &dg(g[1]), &dg(g[2]), class);
        or_from_model(class, r.map(|[ri, _]| ri), || {
            rate_setpoint_from_model_of(y, mi)
        })
    }

    fn outer_blocks(&self, ri: &[f64], mo: &ReferenceModel) -> Vec<Block> {
        let ctx = &self.p.ctx;
        par_map(&self.p.usable, |w| {
            ctx.outer_lanes(w, &[YAW_LANE], mo, &[ri])
        })
    }

    /// The outer yaw fit (METHOD §7) on the virtual rate set-point `ri`.
    ///
    /// # Errors
    /// [`TuneError::Solve`] when the fit fails.
    pub fn outer(&self, ri: &[f64], mo: &ReferenceModel) -> Result<YawOuter, TuneError> {
        let blocks = self.outer_blocks(ri, mo);
        let (k, diag) = self.p.ctx.outer_lane(&blocks, "yaw")?;
        Ok(YawOuter {
            p: Ok(k),
            loops: vec![diag],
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

    /// The result of one (inner, outer) pair, with its warnings: [`Prepared::finish`] on the
    /// yaw lane.
    pub fn finish(&self, inner: YawInner, outer: YawOuter, mo: ReferenceModel) -> YawResult {
        let [p, i, d] = inner.gains.map(dg);
        let inner = InnerFit {
            model: inner.model,
            p,
            i,
            d,
            loops: inner.loops,
            warnings: inner.warnings,
            fixed: Vec::new(),
        };
        let outer = OuterFit {
            p: outer.p.map(dg),
            loops: outer.loops,
            fixed: Vec::new(),
        };
        let yaw = |g: super::cascade::TunedGains| YawTuned {
            outer_p: g.outer_p.map(|m| m[(0, 0)]),
            inner_p: g.inner_p[(0, 0)],
            inner_i: g.inner_i[(0, 0)],
            inner_d: g.inner_d[(0, 0)],
        };
        self.p
            .finish_lanes(Mode::Siso, &[(0, "yaw")], inner, outer, mo, yaw)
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
        let inner = self.inner_fit(mi, constrained)?;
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
        let o = self.p.ctx.opts;
        let ols = o.instrument == Instrument::None;
        let blocks = self.inner_blocks(&inner.model);
        let segs: Vec<usize> = blocks.iter().map(|b| b.count).collect();
        let n: usize = segs.iter().sum();
        let th = DMatrix::from_row_slice(1, 3, &inner.gains);
        let h_i = rows_matrix(
            n,
            influence(&blocks, &th, o.lag, o.weight, &inner.fixed, ols)?,
        );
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
                let theta_o = DMatrix::from_element(1, 1, kp);
                let n_o = ob.iter().map(|b| b.count).sum();
                let h_o = rows_matrix(n_o, influence(&ob, &theta_o, o.lag, o.weight, &[], ols)?);
                let mut j = DMatrix::zeros(1, free.len());
                for (x, &k) in free.iter().enumerate() {
                    let mut g = inner.gains;
                    let step = 1e-6 * g[k].abs().max(g[0].abs()).max(1e-12);
                    g[k] += step;
                    let ri = self.rate_setpoint(g, &inner.model).map_err(unstable)?;
                    let fit = self
                        .p
                        .ctx
                        .outer_lane_fit(&self.outer_blocks(&ri, mo), "yaw")?;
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
        Ok(Covariance {
            matrix: full,
            bandwidth: cov.bandwidth,
            equations: n,
        })
    }
}
