//! The command line: clap derive definitions (doc comments are the help text) and their parse
//! tests. Values are parsed into typed options here; `cmd/*` turns them into library calls.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

/// Tune multirotor attitude controllers from flight logs with closed-loop VRFT.
#[derive(Debug, Parser)]
#[command(
    name = "vrft",
    version,
    about,
    long_about = None,
    propagate_version = true,
    after_help = "Exit codes: 0 success, 1 error (bad input, failed fit: the message says what, where and what to do), 2 usage error.\nStart with `vrft demo`; docs/ explains the method, the formats and how to fly the experiment."
)]
pub struct Cli {
    /// Print no warnings or progress on stderr (errors are still printed).
    #[arg(long, short, global = true)]
    pub quiet: bool,
    /// Print every warning on stderr, the informational ones too (parameter changes, messages
    /// the firmware logged, flight modes), none grouped; the default prints each warning that
    /// bears on the result once and groups repeats.
    #[arg(long, short, global = true, conflicts_with = "quiet")]
    pub verbose: bool,
    /// The subcommand.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Tune the cascade (outer P on angle, inner PID on rate) from an identification flight.
    Tune(TuneArgs),
    /// Score doublet flights with the paper's costs J_M and J_r.
    Eval(EvalArgs),
    /// Show what a log holds: format, time span, streams and rates, parameters.
    Inspect(InspectArgs),
    /// Simulate a flight of an ADAM-0-like quadrotor and write it as canonical CSV.
    Sim(SimArgs),
    /// Fly simulated doublets with candidate gains (and the baseline), each in its file's
    /// controller form, compare J_M, J_r, coupling and rate-loop matching side by side, and judge
    /// each flight (divergence, saturation, limit cycle, settling): exit 1 when a file fails.
    Validate(ValidateArgs),
    /// Predict a gain set on the plant model identified from a flight (METHOD §11-§12):
    /// stability, gain and delay margins, the predicted doublets, next to the log's controller.
    Predict(PredictArgs),
    /// The one-command demo: simulate an identification flight, tune SISO and MIMO, validate
    /// both, and print the gains and the comparison. No files, no network.
    Demo(DemoArgs),
    // --- shell completions and man pages ---
    /// Print a shell completion script on stdout, generated from these definitions.
    Completions(CompletionsArgs),
    /// Write the man pages (vrft.1 and one per subcommand), generated from these definitions.
    Man(ManArgs),
    // --- the windows subcommand ---
    /// List every excitation window, doublet, pulse and 3-2-1-1 found in a log, what was
    /// rejected and why, and the --window arguments that pin them.
    Windows(WindowsArgs),
    // ---- vrft report ----
    /// Write a report with plots (HTML, or Markdown with SVG files): the flight and its windows,
    /// the excitation and its spectrum, fit diagnostics, SISO and MIMO gains, reference models,
    /// and doublets.
    Report(ReportArgs),
    // ---- vrft batch ----
    /// Tune many logs in parallel on every core: one JSON line per log on stdout (the tune
    /// document and the identified plant, or the error), progress and a summary on stderr.
    Batch(BatchArgs),
}

/// The experiment `vrft sim` flies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ExperimentArg {
    /// The paper's identification flight: PRBS on the roll moment, then on the pitch moment.
    Prbs,
    /// ArduPilot SystemID's logarithmic chirp at the mixer, roll then pitch.
    Chirp,
    /// Attitude doublets (0.42 s, 22.5 deg), roll then pitch, to evaluate a tuning.
    Doublet,
}

/// A set of attitude axes, `--axes roll,pitch,yaw`: comma-separated names, each at most once, in
/// any order (flown and reported roll, pitch, yaw).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AxesArg {
    /// Roll named.
    pub roll: bool,
    /// Pitch named.
    pub pitch: bool,
    /// Yaw named.
    pub yaw: bool,
}

impl AxesArg {
    /// Roll and pitch (the default of `vrft sim`, the paper's pair).
    pub const PAIR: AxesArg = AxesArg {
        roll: true,
        pitch: true,
        yaw: false,
    };

    /// The roll/pitch axes named, in order.
    pub fn pair_axes(&self) -> Vec<vrft::signals::Axis> {
        let mut v = Vec::new();
        if self.roll {
            v.push(vrft::signals::Axis::Roll);
        }
        if self.pitch {
            v.push(vrft::signals::Axis::Pitch);
        }
        v
    }
}

impl Default for AxesArg {
    fn default() -> AxesArg {
        AxesArg::PAIR
    }
}

impl std::fmt::Display for AxesArg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<&str> = [
            (self.roll, "roll"),
            (self.pitch, "pitch"),
            (self.yaw, "yaw"),
        ]
        .into_iter()
        .filter_map(|(on, n)| on.then_some(n))
        .collect();
        f.write_str(&names.join(","))
    }
}

impl std::str::FromStr for AxesArg {
    type Err = String;

    fn from_str(s: &str) -> Result<AxesArg, String> {
        let mut a = AxesArg {
            roll: false,
            pitch: false,
            yaw: false,
        };
        for name in s.split(',').map(str::trim) {
            let slot = match name.to_ascii_lowercase().as_str() {
                "roll" => &mut a.roll,
                "pitch" => &mut a.pitch,
                "yaw" => &mut a.yaw,
                _ => {
                    return Err(format!(
                        "unknown axis `{name}`: give a comma-separated list of roll, pitch, yaw (e.g. roll,pitch,yaw)"
                    ))
                }
            };
            if std::mem::replace(slot, true) {
                return Err(format!("axis `{name}` is given twice"));
            }
        }
        Ok(a)
    }
}

/// The one `--axes` flag (flattened into `vrft sim`, `vrft tune` and `vrft report`).
#[derive(Debug, Args, Clone, Copy, Default)]
pub struct AxesFlag {
    /// Attitude axes, comma-separated from roll, pitch, yaw: for `sim` the axes excited, one
    /// segment each in that order (default roll,pitch); for `tune` and `report` the axes tuned
    /// (default: the axes excited in the log).
    #[arg(long, value_name = "AXES")]
    pub axes: Option<AxesArg>,
}

/// Arguments of `vrft sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// The experiment to fly.
    #[arg(long, value_enum)]
    pub experiment: ExperimentArg,
    /// Seed of the sensor noise and the PRBS sequences (same seed, same flight).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Gains to fly with: the JSON `vrft tune --format json` writes (default: the paper's Table 1
    /// baseline).
    #[arg(long, value_name = "FILE")]
    pub gains: Option<PathBuf>,
    /// Vehicle parameters: a TOML file (fields not given keep their defaults, docs/sim.md).
    #[arg(long, value_name = "FILE")]
    pub vehicle: Option<PathBuf>,
    /// Excitation time per axis, s (prbs and chirp; default 20).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Amplitude: normalised moment for prbs and chirp (default 0.15), degrees for doublet
    /// (default 22.5).
    #[arg(long, value_name = "A")]
    pub amplitude: Option<f64>,
    /// Yaw level (with --axes naming yaw): normalised yaw moment for prbs and chirp (default 0.3:
    /// yaw responds about 16 times less to a unit of moment than roll), degrees for the yaw
    /// doublet (default 10; its period is 2 s).
    #[arg(long, value_name = "A")]
    pub yaw_amplitude: Option<f64>,
    /// The axes excited.
    #[command(flatten)]
    pub axes: AxesFlag,
    /// Switch the sensor noise off.
    #[arg(long)]
    pub no_noise: bool,
    /// Derivative form of the simulated inner PID (default: the `controller` the --gains file
    /// names, else px4).
    #[arg(long, value_enum)]
    pub controller: Option<ControllerArg>,
    /// Output file: the format follows the extension (`.csv`, `.ulg`, `.bin`, `.tlog`, `.mcap`)
    /// unless --format says otherwise; `-` writes CSV to stdout. Never overwrites without --force.
    #[arg(short = 'o', long = "output", value_name = "FILE")]
    pub output: PathBuf,
    /// Output log format (default: from the file's extension).
    #[arg(long = "format", value_enum)]
    pub log_format: Option<LogFormatArg>,
    /// Overwrite FILE if it exists (the file is replaced atomically).
    #[arg(long)]
    pub force: bool,
    // --- the pilot model ---
    /// Fly the set-points as a pilot would: a trim, slow stick wander and stick noise added to
    /// both axes' set-points, steps ramped over 0.04 s (docs/windows.md).
    #[arg(long)]
    pub pilot: bool,
    /// The pilot's trim, roll and pitch set-point offsets in degrees (with --pilot).
    #[arg(
        long,
        value_name = "ROLL,PITCH",
        default_value = "1.5,-2",
        requires = "pilot"
    )]
    pub pilot_trim: String,
    /// Amplitude of the pilot's slow stick wander, degrees (with --pilot).
    #[arg(long, value_name = "DEG", default_value_t = 1.0, requires = "pilot")]
    pub pilot_wander: f64,
    /// Standard deviation of the pilot's stick noise, degrees (with --pilot).
    #[arg(long, value_name = "DEG", default_value_t = 0.05, requires = "pilot")]
    pub pilot_noise: f64,
}

/// Output formats of results.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Default)]
pub enum OutputFormat {
    /// A readable table.
    #[default]
    Table,
    /// JSON (the stable machine interface, docs/report-schema.md).
    Json,
    /// TOML.
    Toml,
    /// CSV, one row per gain entry (or per axis for eval).
    Csv,
    /// Markdown tables.
    Markdown,
}

/// Where a result goes.
#[derive(Debug, Args)]
pub struct OutputArgs {
    /// Output format.
    #[arg(long, value_enum, default_value_t = OutputFormat::Table)]
    pub format: OutputFormat,
    /// Write the result to FILE instead of stdout (`-` for stdout). Never overwrites without --force.
    #[arg(short = 'o', long = "output", value_name = "FILE")]
    pub output: Option<PathBuf>,
    /// Overwrite FILE if it exists (the file is replaced atomically).
    #[arg(long)]
    pub force: bool,
}

/// The instrument of the extended IV (METHOD §6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum InstrumentArg {
    /// The logged excitation (consistent on closed-loop data).
    Excitation,
    /// The plant input, the paper's literal choice (biased on closed-loop data).
    Input,
    /// Ordinary least squares (biased under noise; for comparison).
    None,
    /// The angle set-point r_o: external, so consistent on closed-loop data, when the
    /// set-point excites the window (a log without an excitation signal; METHOD §6).
    Setpoint,
}

/// The weight of the IV criterion (METHOD §6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum WeightArg {
    /// W = I.
    Identity,
    /// Two steps, W = residual covariance of the first.
    Residual,
}

/// Which MIMO cross terms to keep (METHOD §14).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum CrossTermsArg {
    /// Keep a cross term only when its 95 % interval excludes 0; refit without the others.
    Significant,
    /// Every cross term as estimated: the paper's full MIMO estimate.
    All,
}

/// The filters' state before each window (METHOD §4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum InitialArg {
    /// Every signal constant at its first in-window value.
    Steady,
    /// Every signal 0.
    Zero,
}

/// The inner PID's derivative form (METHOD §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ControllerArg {
    /// Derivative on the measured rate (PX4, the paper).
    Px4,
    /// Derivative on the rate error (ArduPilot).
    Ardupilot,
}

/// Which vehicle and which topic instance to read from a log that holds several (`vrft tune`,
/// `eval`, `inspect`, `windows` and `report` take the same two flags).
#[derive(Clone, Debug, Default, Args)]
pub struct LogSelectArgs {
    /// MAVLink system id of the vehicle to read (tlog, MCAP MAVLink channels) when a log holds several.
    #[arg(long)]
    pub sysid: Option<u8>,
    /// Instance of multi-instance topics to read (ULog); default: instance 0, else the busiest.
    #[arg(long)]
    pub instance: Option<u8>,
    /// Largest decompressed MCAP chunk accepted, MiB (default 256): a chunk declaring more is
    /// refused before it is decompressed.
    #[arg(long, value_name = "MIB", value_parser = clap::value_parser!(u64).range(1..=1 << 24))]
    pub max_chunk_mib: Option<u64>,
    /// Largest array a ROS 2 schema in an MCAP may declare, elements (default 1048576): a schema
    /// declaring more is refused and its channels are not decoded.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1 << 32))]
    pub max_array_elements: Option<u64>,
}

impl LogSelectArgs {
    /// The reader options these flags ask for (no progress reporting).
    pub fn read_options(&self) -> vrft::log::ReadOptions {
        vrft::log::ReadOptions {
            sysid: self.sysid,
            instance: self.instance,
            max_chunk_bytes: self.max_chunk_mib.map(|m| m << 20),
            max_array_elements: self
                .max_array_elements
                .and_then(|n| usize::try_from(n).ok()),
            ..Default::default()
        }
    }
}

/// The tuning options `vrft tune` and `vrft report` share: the reference models, the
/// estimator, the windows and which vehicle to read. `cmd::tune::prepare` turns them into
/// `TuneOptions`.
#[derive(Clone, Debug, Args)]
pub struct TuningArgs {
    /// Inner (rate) reference model: natural frequency rad/s, damping, extra delay in samples.
    /// Given (or --outer, --inner-tf, --outer-tf): the paper's manual mode, the other model at
    /// its paper default (inner 20,0.4; outer 10,0.7). Without: vrft chooses both (METHOD §13).
    #[arg(long, value_name = "W,ZETA[,DELAY]")]
    pub inner: Option<String>,
    /// Outer (angle) reference model: natural frequency rad/s, damping, extra delay in samples.
    #[arg(long, value_name = "W,ZETA[,DELAY]")]
    pub outer: Option<String>,
    /// The axes tuned.
    #[command(flatten)]
    pub axes: AxesFlag,
    /// Yaw inner (yaw-rate) reference model. Given (or --yaw-outer): yaw's manual mode, the
    /// other yaw model at its default (inner 10,1.0; outer 2,0.8). Without: vrft chooses both on
    /// the yaw grid (docs/method.md, "Yaw").
    #[arg(long, value_name = "W,ZETA[,DELAY]")]
    pub yaw_inner: Option<String>,
    /// Yaw outer (heading) reference model.
    #[arg(long, value_name = "W,ZETA[,DELAY]")]
    pub yaw_outer: Option<String>,
    /// Narrow or change the candidate grid of the choice: `KEY=V,V,…` items separated by `;`,
    /// keys inner-omega, inner-zeta, inner-delay, outer-omega, outer-zeta, outer-delay (e.g.
    /// `inner-omega=30,40;outer-zeta=1`); unnamed keys keep METHOD §13's values.
    #[arg(long, value_name = "SPEC", conflicts_with_all = ["inner", "outer", "inner_tf", "outer_tf"])]
    pub candidates: Option<String>,
    /// The controller that flew the log, when the log does not carry its parameters: the JSON
    /// `vrft tune --format json` writes. Predicted next to the tuned gains and used for the
    /// plausibility check and the choice.
    #[arg(long, value_name = "GAINS.json")]
    pub baseline: Option<PathBuf>,
    /// Custom discrete inner reference model: coefficients of z^0, z^-1, … as `NUM/DEN`,
    /// e.g. `0,0.003131,0.003065/1,-1.932,0.938` (overrides --inner; DC gain must be 1).
    #[arg(long, value_name = "NUM/DEN")]
    pub inner_tf: Option<String>,
    /// Custom discrete outer reference model, as --inner-tf (overrides --outer).
    #[arg(long, value_name = "NUM/DEN")]
    pub outer_tf: Option<String>,
    /// Signal the instrument is built from [default: excitation; without a logged excitation,
    /// setpoint where the set-point excites the detected spans, else input with a warning].
    #[arg(long, value_enum)]
    pub instrument: Option<InstrumentArg>,
    /// Half-length l of the instrument window (samples).
    #[arg(long, default_value_t = 10)]
    pub lag: usize,
    /// Samples left out at the start of each window.
    #[arg(long, default_value_t = 50)]
    pub discard: usize,
    /// Weight of the IV criterion.
    #[arg(long, value_enum, default_value_t = WeightArg::Identity)]
    pub weight: WeightArg,
    /// Signals before each window: constant at the first value, or zero.
    #[arg(long, value_enum, default_value_t = InitialArg::Steady)]
    pub initial: InitialArg,
    /// MIMO cross terms: `significant` keeps a cross term only when its 95 % interval excludes
    /// 0 and refits the loop with the others fixed at 0; `all` is the paper's full estimate.
    /// No effect with --siso.
    #[arg(long, value_enum, default_value_t = CrossTermsArg::Significant)]
    pub cross_terms: CrossTermsArg,
    /// Derivative form of the inner PID: px4 (on the measurement, the paper's) or ardupilot (on
    /// the error). Default: the autopilot the log came from, px4 for a CSV.
    #[arg(long, value_enum)]
    pub controller: Option<ControllerArg>,
    /// Use this span instead of the detected windows: `[roll:|pitch:]START:END` in seconds of the
    /// log's clock; repeatable. A span with an axis serves that axis only (SISO tunes each axis
    /// from its own spans); a span without an axis serves both axes. `vrft windows` prints the
    /// spans it finds in this form.
    #[arg(long = "window", value_name = "[AXIS:]START:END")]
    pub windows: Vec<String>,
    /// Which vehicle and topic instance to read.
    #[command(flatten)]
    pub select: LogSelectArgs,
}

/// `--mimo` or `--siso` (`vrft tune` and `vrft batch`).
#[derive(Clone, Copy, Debug, Default, Args)]
pub struct ModeArgs {
    /// Tune full 2x2 gain matrices with the roll/pitch cross terms (the default).
    #[arg(long, conflicts_with = "siso")]
    pub mimo: bool,
    /// Tune each axis on its own (diagonal gains).
    #[arg(long)]
    pub siso: bool,
}

impl ModeArgs {
    /// The mode these flags ask for.
    pub fn mode(self) -> vrft::vrft::Mode {
        if self.siso {
            vrft::vrft::Mode::Siso
        } else {
            vrft::vrft::Mode::Mimo
        }
    }
}

/// Arguments of `vrft batch`.
#[derive(Debug, Args)]
pub struct BatchArgs {
    /// Logs to tune: files, directories (every .csv, .tlog, .ulg, .bin and .mcap directly inside)
    /// and glob patterns whose last component holds `*` or `?` (quote them: `'logs/*.ulg'`).
    #[arg(required = true, value_name = "LOG|DIR|GLOB")]
    pub inputs: Vec<PathBuf>,
    /// SISO or MIMO.
    #[command(flatten)]
    pub mode: ModeArgs,
    /// The reference models, the estimator and the windows (the same for every log).
    #[command(flatten)]
    pub tuning: TuningArgs,
    /// Logs tuned at once [default: every core].
    #[arg(long, short = 'j', value_name = "N")]
    pub jobs: Option<usize>,
    /// Exit 1 when any log failed (by default a batch in which every log got its line exits 0).
    #[arg(long)]
    pub strict: bool,
    /// Write the JSON lines to FILE instead of stdout (`-` for stdout). Never overwrites without
    /// --force.
    #[arg(short = 'o', long = "output", value_name = "FILE")]
    pub output: Option<PathBuf>,
    /// Overwrite FILE if it exists (the file is replaced atomically).
    #[arg(long)]
    pub force: bool,
}

/// Arguments of `vrft tune`.
#[derive(Debug, Args)]
pub struct TuneArgs {
    /// The identification flight: canonical CSV (or a log format vrft reads).
    pub file: PathBuf,
    /// SISO or MIMO.
    #[command(flatten)]
    pub mode: ModeArgs,
    /// The reference models, the estimator and the windows.
    #[command(flatten)]
    pub tuning: TuningArgs,
    /// Regression check: compare the gains with those of this `vrft tune --format json` output
    /// and exit 1, naming each gain that moved, when they differ by more than --rtol.
    #[arg(long, value_name = "EXPECTED.json")]
    pub expect: Option<PathBuf>,
    /// Tolerance of --expect, relative to the largest entry of each expected matrix.
    #[arg(long, default_value_t = 1e-6, value_name = "R")]
    pub rtol: f64,
    /// Write the gains (or parameter file) even when a safety check fails; the failed checks are
    /// recorded in the file's comments and the JSON.
    #[arg(long)]
    pub allow_unsafe: bool,
    /// Output options.
    #[command(flatten)]
    pub out: OutputArgs,
    // --- autopilot parameter files ---
    /// Write an autopilot parameter file instead of the table: `ardupilot` (`.param`, Mission
    /// Planner / MAVProxy) or `px4` (QGroundControl `.params`), to -o FILE or stdout
    /// (docs/parameters.md).
    #[arg(long, value_enum, value_name = "FIRMWARE", conflicts_with = "format")]
    pub params: Option<ParamsArg>,
    /// With --params and a MIMO tune: the simulated vehicle (TOML, docs/sim.md) on which the
    /// full and the diagonal gains are flown to show what dropping the cross terms costs.
    #[arg(long, value_name = "FILE", requires = "params")]
    pub vehicle: Option<PathBuf>,
}

/// Arguments of `vrft predict`.
#[derive(Debug, Args)]
pub struct PredictArgs {
    /// The identification flight the plant model is fitted on.
    pub file: PathBuf,
    /// The gains to predict: the JSON `vrft tune --format json` writes.
    pub gains: PathBuf,
    /// Windows, instrument and M_o (the doublets' J_M is scored against --outer).
    #[command(flatten)]
    pub tuning: TuningArgs,
    /// Output options.
    #[command(flatten)]
    pub out: OutputArgs,
}

/// The autopilot a parameter file is written for (`vrft tune --params`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ParamsArg {
    /// ArduPilot `.param`: `NAME,VALUE` lines (ATC_RAT_*, ATC_ANG_*).
    Ardupilot,
    /// PX4 QGroundControl `.params`: tab-separated `1 1 NAME VALUE 9` lines (MC_*RATE_*, MC_*_P).
    Px4,
}

/// Arguments of `vrft completions`.
#[derive(Debug, Args)]
pub struct CompletionsArgs {
    /// The shell to complete for.
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}

/// Arguments of `vrft man`.
#[derive(Debug, Args)]
pub struct ManArgs {
    /// Write vrft.1 and vrft-SUBCOMMAND.1 into DIR (default: vrft.1 on stdout).
    #[arg(short = 'o', long = "output", value_name = "DIR")]
    pub output: Option<PathBuf>,
    /// Replace pages that already exist in DIR.
    #[arg(long)]
    pub force: bool,
}

/// Arguments of `vrft eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The doublet flight: canonical CSV (or a log format vrft reads).
    pub file: PathBuf,
    /// Outer reference model M_o the response is scored against.
    #[arg(long, value_name = "W,ZETA[,DELAY]", default_value = "10,0.7")]
    pub outer: String,
    /// Custom discrete outer reference model `NUM/DEN` (overrides --outer).
    #[arg(long, value_name = "NUM/DEN")]
    pub outer_tf: Option<String>,
    /// The yaw loop's outer (heading) reference model its manoeuvres are scored against (yaw
    /// set-point doublets are scored when the log has yaw and yaw_sp).
    #[arg(long, value_name = "W,ZETA[,DELAY]", default_value = "2,0.8")]
    pub yaw_outer: String,
    /// Which vehicle and topic instance to read.
    #[command(flatten)]
    pub select: LogSelectArgs,
    /// Seconds added after each doublet segment.
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    pub tail: f64,
    // --- windows, eval and the pilot ---
    /// The controller that was flying, when the log does not say: the JSON `vrft tune --format
    /// json` writes (recorded in the report).
    #[arg(long, value_name = "GAINS.json")]
    pub gains: Option<PathBuf>,
    /// Score this span instead of the detected manoeuvres: `[roll:|pitch:]START:END` in seconds
    /// of the log's clock, repeatable (the pins `vrft windows` prints). A span without an axis
    /// is scored on both axes.
    #[arg(long = "window", value_name = "[AXIS:]START:END")]
    pub windows: Vec<String>,
    /// Output options.
    #[command(flatten)]
    pub out: OutputArgs,
}

/// Log formats `vrft sim` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LogFormatArg {
    /// The canonical CSV.
    Csv,
    /// PX4 ULog.
    Ulg,
    /// ArduPilot DataFlash.
    Bin,
    /// MAVLink telemetry log.
    Tlog,
    /// MCAP (ROS 2 CDR, px4_msgs topics, zstd chunks).
    Mcap,
}

/// Arguments of `vrft validate`.
#[derive(Debug, Args)]
pub struct ValidateArgs {
    /// Gain files (the JSON `vrft tune --format json` writes), flown one after another.
    #[arg(required = true)]
    pub gains: Vec<PathBuf>,
    /// Vehicle parameters (TOML, docs/sim.md); the built-in ADAM-0-like vehicle by default.
    #[arg(long, value_name = "FILE")]
    pub vehicle: Option<PathBuf>,
    /// Inner reference model the rate loop is compared with.
    #[arg(long, value_name = "W,ZETA[,DELAY]", default_value = "20,0.4")]
    pub inner: String,
    /// Outer reference model J_M is computed against.
    #[arg(long, value_name = "W,ZETA[,DELAY]", default_value = "10,0.7")]
    pub outer: String,
    /// The yaw loop's inner (yaw-rate) reference model its rate loop is compared with.
    #[arg(long, value_name = "W,ZETA[,DELAY]", default_value = "10,1.0")]
    pub yaw_inner: String,
    /// The yaw loop's outer (heading) reference model its J_M is computed against.
    #[arg(long, value_name = "W,ZETA[,DELAY]", default_value = "2,0.8")]
    pub yaw_outer: String,
    /// Fly roll and pitch doublets only (by default a yaw doublet, 2 s and 10°, follows them,
    /// flown with each file's `gains.yaw`, else the yaw baseline).
    #[arg(long)]
    pub no_yaw: bool,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Derivative form of the inner PID to fly every file (and the baseline) in (default: the
    /// `controller` each file names, else px4; the baseline flies px4).
    #[arg(long, value_enum)]
    pub controller: Option<ControllerArg>,
    /// Seconds after each doublet included in its costs (default 0, the paper's segment).
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    pub tail: f64,
    /// Output format: table or json.
    #[arg(long, value_enum, default_value_t = OutputFormat::Table)]
    pub format: OutputFormat,
}

/// Arguments of `vrft demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Seed of the simulated flights.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also write the tuned MIMO result as `vrft tune --format json` writes it (for `vrft
    /// validate FILE`, `vrft params FILE`).
    #[arg(long, value_name = "FILE")]
    pub gains: Option<PathBuf>,
    /// Overwrite the --gains file if it exists (replaced atomically).
    #[arg(long)]
    pub force: bool,
}

/// Arguments of `vrft inspect`.
#[derive(Debug, Args)]
pub struct InspectArgs {
    /// The log to look at.
    pub file: PathBuf,
    /// Which vehicle and topic instance to read.
    #[command(flatten)]
    pub select: LogSelectArgs,
    /// Output format: a table or JSON.
    #[arg(long, value_enum, default_value_t = WindowsFormat::Table)]
    pub format: WindowsFormat,
}

// --- windows, eval and the pilot ---
/// Output formats of `vrft windows` and `vrft inspect` (what they render: a table or JSON).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Default)]
pub enum WindowsFormat {
    /// A readable table.
    #[default]
    Table,
    /// JSON (docs/report-schema.md).
    Json,
}

/// Arguments of `vrft windows`.
#[derive(Debug, Args)]
pub struct WindowsArgs {
    /// The flight: canonical CSV or a log format vrft reads.
    pub file: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = WindowsFormat::Table)]
    pub format: WindowsFormat,
    /// Which vehicle and topic instance to read.
    #[command(flatten)]
    pub select: LogSelectArgs,
    /// Write the result to FILE instead of stdout (`-` for stdout). Never overwrites without --force.
    #[arg(short = 'o', long = "output", value_name = "FILE")]
    pub output: Option<PathBuf>,
    /// Overwrite FILE if it exists (the file is replaced atomically).
    #[arg(long)]
    pub force: bool,
}

// ---- vrft report ----

/// Formats `vrft report` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ReportFormatArg {
    /// One self-contained HTML page (inline SVG and CSS, no scripts, readable offline).
    Html,
    /// Markdown, with the plots as SVG files in `<stem>_plots/` beside it.
    Markdown,
}

/// Arguments of `vrft report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The identification flight: canonical CSV (or a log format vrft reads). It is tuned
    /// twice, SISO and MIMO, with the options below (as `vrft tune` takes them).
    pub file: PathBuf,
    /// The reference models, the estimator and the windows, as `vrft tune` takes them (the
    /// doublets are scored against --outer too).
    #[command(flatten)]
    pub tuning: TuningArgs,
    /// A doublet flight to score and plot against M_o, `FILE[=LABEL]` (label default: the file
    /// name); repeatable. Label them SISO and MIMO to get the comparison.
    #[arg(long = "doublets", value_name = "FILE[=LABEL]")]
    pub doublets: Vec<String>,
    /// Also fly the simulator's doublets (default vehicle) with the baseline, SISO and MIMO
    /// gains and plot them, labelled "simulated vehicle".
    #[arg(long)]
    pub sim_doublets: bool,
    /// Seed of the simulated doublets' sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output file: `.html` (one self-contained page) or `.md` (plus the plots as SVG files in
    /// `<stem>_plots/`). Never overwrites without --force.
    #[arg(short = 'o', long = "output", value_name = "FILE")]
    pub output: PathBuf,
    /// Output format (default: from the extension of FILE).
    #[arg(long, value_enum)]
    pub format: Option<ReportFormatArg>,
    /// Overwrite FILE (and its plot directory) if they exist; replaced atomically.
    #[arg(long)]
    pub force: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<Cli, clap::Error> {
        Cli::try_parse_from(std::iter::once("vrft").chain(args.iter().copied()))
    }

    #[test]
    fn tune_defaults_are_methods() {
        let Command::Tune(t) = parse(&["tune", "f.csv"]).unwrap().command else {
            panic!("not tune")
        };
        let t0 = &t.tuning;
        assert_eq!(t0.lag, 10);
        assert_eq!(t0.discard, 50);
        assert_eq!(t0.instrument, None);
        assert_eq!(t0.weight, WeightArg::Identity);
        assert_eq!(t0.initial, InitialArg::Steady);
        assert_eq!(t0.inner, None); // no --inner: the models are chosen (METHOD §13)
        assert_eq!(t0.outer, None);
        assert!(!t.mode.siso);
    }

    #[test]
    fn mimo_and_siso_conflict() {
        assert!(parse(&["tune", "f.csv", "--mimo", "--siso"]).is_err());
        assert!(parse(&["tune", "f.csv", "--siso"]).is_ok());
    }

    #[test]
    fn windows_repeat() {
        let Command::Tune(t) = parse(&["tune", "f", "--window", "1:2", "--window", "roll:3:4"])
            .unwrap()
            .command
        else {
            panic!()
        };
        assert_eq!(t.tuning.windows, vec!["1:2", "roll:3:4"]);
    }

    #[test]
    fn axes_parse_once_each() {
        let a: AxesArg = "roll,pitch,yaw".parse().unwrap();
        assert!(a.roll && a.pitch && a.yaw);
        assert_eq!(a.to_string(), "roll,pitch,yaw");
        let y: AxesArg = " yaw ".parse().unwrap();
        assert_eq!((y.roll, y.pitch, y.yaw), (false, false, true));
        assert_eq!("pitch,roll".parse::<AxesArg>(), Ok(AxesArg::PAIR));
        assert!("roll,roll"
            .parse::<AxesArg>()
            .unwrap_err()
            .contains("twice"));
        assert!("heave".parse::<AxesArg>().unwrap_err().contains("heave"));
        assert!("".parse::<AxesArg>().is_err());
    }

    #[test]
    fn sim_arguments() {
        let Command::Sim(s) = parse(&["sim", "--experiment", "prbs", "-o", "f.csv"])
            .unwrap()
            .command
        else {
            panic!("not sim")
        };
        assert_eq!(s.experiment, ExperimentArg::Prbs);
        assert_eq!(s.seed, 1);
        assert!(s.gains.is_none() && !s.force && !s.no_noise);
        assert!(parse(&["sim", "-o", "f.csv"]).is_err()); // --experiment is required
        assert!(parse(&["sim", "--experiment", "doublet"]).is_err()); // -o is required
        let e = parse(&["sim", "--experiment", "sine", "-o", "f"]).unwrap_err();
        assert_eq!(e.exit_code(), 2);
    }

    #[test]
    fn params_completions_and_man_parse() {
        let Command::Tune(t) = parse(&["tune", "f", "--params", "px4", "-o", "x.params"])
            .unwrap()
            .command
        else {
            panic!("not tune")
        };
        assert_eq!(t.params, Some(ParamsArg::Px4));
        assert!(parse(&["tune", "f", "--params", "px4", "--format", "json"]).is_err());
        assert!(parse(&["tune", "f", "--vehicle", "v.toml"]).is_err()); // needs --params
        assert!(parse(&["tune", "f", "--params", "ardupilot", "--vehicle", "v.toml"]).is_ok());
        assert!(parse(&["tune", "f", "--params", "inav"]).is_err());
        let Command::Completions(c) = parse(&["completions", "zsh"]).unwrap().command else {
            panic!("not completions")
        };
        assert_eq!(c.shell, clap_complete::Shell::Zsh);
        assert!(parse(&["completions", "cmd.exe"]).is_err());
        let Command::Man(m) = parse(&["man", "-o", "d"]).unwrap().command else {
            panic!("not man")
        };
        assert_eq!(m.output.as_deref(), Some(std::path::Path::new("d")));
    }

    #[test]
    fn windows_gains_and_pilot_options() {
        let Command::Windows(w) = parse(&["windows", "f.ulg", "--format", "json"])
            .unwrap()
            .command
        else {
            panic!("not windows")
        };
        assert_eq!(w.format, WindowsFormat::Json);
        let Command::Eval(e) = parse(&["eval", "f", "--gains", "g.json"]).unwrap().command else {
            panic!("not eval")
        };
        assert_eq!(e.gains.as_deref(), Some(std::path::Path::new("g.json")));
        let Command::Sim(s) = parse(&["sim", "--experiment", "doublet", "--pilot", "-o", "f"])
            .unwrap()
            .command
        else {
            panic!("not sim")
        };
        assert!(s.pilot);
        assert_eq!(s.pilot_trim, "1.5,-2");
        // pilot options need --pilot
        assert!(parse(&[
            "sim",
            "--experiment",
            "doublet",
            "--pilot-noise",
            "1",
            "-o",
            "f"
        ])
        .is_err());
        let Command::Tune(t) = parse(&["tune", "f", "--instrument", "setpoint"])
            .unwrap()
            .command
        else {
            panic!("not tune")
        };
        assert_eq!(t.tuning.instrument, Some(InstrumentArg::Setpoint));
    }

    #[test]
    fn window_help_says_a_span_without_an_axis_serves_both() {
        use clap::CommandFactory;
        let mut c = Cli::command();
        let tune = c.find_subcommand_mut("tune").unwrap();
        let help = tune.render_long_help().to_string();
        assert!(help.contains("without an axis serves both axes"), "{help}");
    }

    #[test]
    fn report_arguments() {
        let Command::Report(r) = parse(&[
            "report",
            "id.csv",
            "-o",
            "r.html",
            "--doublets",
            "a.csv=SISO",
            "--doublets",
            "b.csv",
            "--sim-doublets",
            "--window",
            "roll:1:2",
        ])
        .unwrap()
        .command
        else {
            panic!("not report")
        };
        assert_eq!(r.doublets, vec!["a.csv=SISO", "b.csv"]);
        assert!(r.sim_doublets && !r.force);
        assert_eq!((r.tuning.lag, r.tuning.discard, r.seed), (10, 50, 1));
        assert_eq!(r.format, None);
        assert!(parse(&["report", "id.csv"]).is_err()); // -o is required
        assert!(parse(&["report", "id.csv", "-o", "r", "--format", "pdf"]).is_err());
    }

    #[test]
    fn tune_and_report_share_the_tuning_flags() {
        let flags = [
            "--inner",
            "30,0.5",
            "--outer",
            "12,0.8,1",
            "--instrument",
            "input",
            "--lag",
            "7",
            "--discard",
            "20",
            "--weight",
            "residual",
            "--initial",
            "zero",
            "--controller",
            "ardupilot",
            "--window",
            "roll:1:2",
            "--sysid",
            "3",
            "--instance",
            "1",
        ];
        let tune: Vec<&str> = ["tune", "f"].into_iter().chain(flags).collect();
        let report: Vec<&str> = ["report", "f", "-o", "r.html"]
            .into_iter()
            .chain(flags)
            .collect();
        let (Command::Tune(t), Command::Report(r)) = (
            parse(&tune).unwrap().command,
            parse(&report).unwrap().command,
        ) else {
            panic!("not tune and report")
        };
        assert_eq!(format!("{:?}", t.tuning), format!("{:?}", r.tuning));
        assert_eq!(t.tuning.select.sysid, Some(3));
        assert_eq!(t.tuning.weight, WeightArg::Residual);
        let (Command::Tune(t), Command::Report(r)) = (
            parse(&["tune", "f"]).unwrap().command,
            parse(&["report", "f", "-o", "r.html"]).unwrap().command,
        ) else {
            panic!("not tune and report")
        };
        assert_eq!(format!("{:?}", t.tuning), format!("{:?}", r.tuning));
    }

    #[test]
    fn unknown_instrument_is_a_usage_error() {
        let e = parse(&["tune", "f", "--instrument", "magic"]).unwrap_err();
        assert_eq!(e.exit_code(), 2);
    }
}
