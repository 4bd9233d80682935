//! Typed warnings: every non-fatal thing vrft must tell the user, from reading a log to writing
//! a parameter file, as one enum that carries its numbers. `Display` gives the text printed on
//! stderr and in the reports; [`Warning::code`] gives a stable identifier for machines (the JSON
//! writes `{code, message}` per warning, docs/report-schema.md), so callers can filter,
//! de-duplicate and count warnings without matching on prose.
//!
//! The variants are grouped by the layer that raises them (the code's prefix: `log.`,
//! `signals.`, `window.`, `tune.`, `params.`, `inspect.`). A variant whose text is composed by
//! a lower-level part that words it itself (a format's field mapper, a list of logged
//! messages) carries that text as `detail`.

use std::fmt;

use serde::ser::SerializeStruct;

/// A warning: something the user must know that does not stop the command.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Warning {
    // ---- log: reading a file ----
    /// A detail of one format's reader or field mapper, worded by it (unit conversions,
    /// selected instances, firmware quirks, flag bits, parameter changes).
    LogDetail {
        /// The format's name (`tlog`, `ULog`, `DataFlash`, `MCAP`).
        format: &'static str,
        /// The text.
        detail: String,
    },
    /// A parameter that changed during the log (the value at the start is used).
    ParamChanged {
        /// The format's name.
        format: &'static str,
        /// The parameter.
        name: String,
        /// When, s (None: the record has no time).
        at_s: Option<f64>,
        /// The value before.
        from: String,
        /// The value after.
        to: String,
    },
    /// A message the firmware logged at warning level or above (its own text).
    LoggedMessage {
        /// `ERROR`, `WARNING`, …
        level: &'static str,
        /// When, s.
        at_s: f64,
        /// The firmware's text.
        text: String,
    },
    /// Samples left out of the time span `inspect` shows (zero stamps, another clock).
    SpanLeftOut {
        /// What was left out, and why.
        list: String,
    },
    /// The commands that tune will refuse this log, and why.
    WillRefuse {
        /// The commands.
        commands: &'static str,
        /// Why.
        why: String,
    },
    /// What the log says of the flight state (METHOD §15): vehicle type, VTOL phases, spans.
    FlightNote {
        /// The note.
        detail: String,
    },
    /// The file ends inside a record.
    Truncated {
        /// The format's name.
        format: &'static str,
        /// Where and how the file is cut and what was read, as the reader words it.
        detail: String,
    },
    /// A tlog's last frame is cut.
    CutFrame {
        /// Byte offset of the cut frame.
        at_byte: u64,
        /// Bytes of it present.
        present: u64,
        /// Whole frames read before it.
        frames_read: u64,
    },
    /// tlog frames that failed the CRC check.
    BadCrc {
        /// How many.
        frames: u64,
    },
    /// tlog bytes outside any valid frame.
    UnframedBytes {
        /// How many bytes.
        bytes: u64,
        /// In how many runs.
        runs: u64,
        /// Byte offset of the first.
        first_at: u64,
    },
    /// tlog frames with message ids outside the dialect.
    UnknownMessageIds {
        /// How many frames.
        frames: u64,
        /// The ids.
        ids: Vec<u32>,
    },
    /// tlog frames the mavlink crate cannot decode.
    Undecodable {
        /// The message name.
        message: &'static str,
        /// How many frames.
        frames: u64,
    },
    /// Signed MAVLink 2 frames (read without checking the signature).
    SignedFrames {
        /// How many.
        frames: u64,
    },
    /// MAVLink 2 frames with unknown incompat flags (counted, not decoded).
    UnsupportedFlags {
        /// How many.
        frames: u64,
    },
    /// The flight modes a tlog's HEARTBEATs report, with their spans.
    FlightModes {
        /// `name start-end s` per mode.
        modes: Vec<String>,
    },
    /// A tlog with none of the messages vrft maps.
    NoCanonicalChannel,
    /// Streams too slow for a loop (the rate check), with the rates and how to raise them.
    SlowStreams {
        /// The refusal as the rate check words it.
        detail: String,
    },
    /// DataFlash bytes that are not records.
    SkippedBytes {
        /// How many bytes.
        bytes: u64,
        /// In how many places.
        regions: u64,
        /// Length of the first run.
        first_len: u64,
        /// Byte offset of the first run.
        first_at: u64,
    },
    /// DataFlash FMT records ignored.
    BadFormatRecords {
        /// How many.
        count: u64,
    },
    /// Controller parameter changes beyond those listed.
    MoreParamChanges {
        /// How many more.
        count: usize,
    },
    /// DataFlash record types without a time field.
    Untimed {
        /// Their names.
        names: Vec<String>,
    },
    /// More ULog messages of a kind than are listed.
    MoreNotListed {
        /// How many more.
        count: u64,
        /// What kind (`corrupt regions`, `parameter changes`, …).
        kind: &'static str,
    },
    /// ULog data messages without a subscription.
    Unsubscribed {
        /// How many messages.
        messages: u64,
        /// The message ids.
        ids: Vec<u16>,
    },
    /// ULog messages of the topics read without a timestamp.
    ZeroTimestamps {
        /// How many.
        messages: u64,
    },
    /// ULog logging dropouts.
    Dropouts {
        /// How many.
        count: u64,
        /// Total time lost, ms.
        total_ms: u64,
        /// The longest, ms.
        max_ms: u64,
        /// When the longest happened, s.
        at_s: f64,
    },
    /// A channel's samples came out of time order and were sorted.
    UnsortedTimestamps {
        /// The channel.
        channel: &'static str,
    },
    /// An MCAP channel whose messages are counted but not decoded.
    ChannelSkipped {
        /// The topic.
        topic: String,
        /// Why, as the reader words it.
        why: String,
    },
    /// MCAP payloads in XCDR2 alignment under an XCDR1 header.
    Xcdr2Alignment {
        /// The topic.
        topic: String,
    },
    /// An MCAP schema or channel record that cannot be parsed.
    BadRecord {
        /// Record kind (`schema`, `channel`).
        kind: &'static str,
        /// Where it is (`near byte N`, or its place in a chunk).
        place: String,
        /// The parse error.
        error: String,
    },
    /// An MCAP file read linearly because its summary is missing or unreadable.
    NoSummary {
        /// The error reading the summary (None: there is none).
        error: Option<String>,
    },
    /// MCAP summary statistics that disagree with the messages read.
    CountMismatch {
        /// Messages the summary counts.
        counted: u64,
        /// Messages read.
        read: u64,
    },
    /// MCAP chunks that could not be read to their end.
    BadChunks {
        /// How many.
        count: usize,
        /// The first fault.
        first: String,
    },
    /// MCAP messages naming an undefined channel id.
    UnknownChannel {
        /// The channel id.
        id: u16,
        /// How many messages.
        messages: u64,
    },
    /// MCAP message records shorter than their header.
    ShortMessages {
        /// How many.
        count: u64,
    },
    /// MCAP messages of a channel that could not be decoded.
    DecodeErrors {
        /// The topic.
        topic: String,
        /// How many.
        count: u64,
        /// What failed, as the reader words it.
        what: String,
    },
    /// An MCAP channel declared without messages.
    EmptyChannel {
        /// The topic.
        topic: String,
    },
    /// MCAP topics on two clocks that cannot be compared.
    MixedClocks {
        /// Topics with their own `timestamp`.
        timestamp: Vec<String>,
        /// Topics on the record's log_time.
        log_time: Vec<String>,
    },
    /// MCAP MAVLink channels that could not be mapped.
    MavlinkChannels {
        /// Why.
        error: String,
    },
    /// An MCAP file with both PX4 topics and MAVLink channels.
    BothPx4AndMavlink,
    /// A PX4 log without the excitation topic.
    NoExcitationTopic {
        /// The topic looked for.
        topic: &'static str,
        /// Autotune spans found instead.
        autotune_spans: usize,
    },

    // ---- signals: the canonical grid ----
    /// A channel starts after the grid.
    LateStart {
        /// The channel.
        channel: &'static str,
        /// By how much, s.
        by_s: f64,
    },
    /// Stamps of a stream dropped by the time-base rule (`signals::timebase`).
    DroppedStamps(crate::signals::timebase::Dropped),
    /// The grid stream's span was over the length bound: the grid covers its longest run.
    GridLongestRun {
        /// The grid stream.
        channel: &'static str,
        /// Its whole span, s.
        span_s: f64,
        /// The bound on grid instants.
        cap: usize,
        /// The step, s.
        ts: f64,
        /// The run kept, from, s.
        from_s: f64,
        /// ... to, s.
        to_s: f64,
        /// Samples in the run.
        kept: usize,
        /// Samples in the stream.
        samples: usize,
    },
    /// A channel ends before the grid.
    EarlyEnd {
        /// The channel.
        channel: &'static str,
        /// By how much, s.
        by_s: f64,
    },
    /// CSV columns outside the canonical set.
    IgnoredColumns {
        /// The file.
        path: String,
        /// The columns.
        columns: Vec<String>,
    },
    /// A CSV time grid that is not uniform and was resampled.
    NonUniformGrid {
        /// The file.
        path: String,
        /// Smallest interval, s.
        min_dt: f64,
        /// Largest interval, s.
        max_dt: f64,
        /// The grid's sample time, s.
        ts: f64,
    },

    // ---- window: choosing the spans ----
    /// Tuning on broadband spans of the command (no excitation, no markers).
    BroadbandSpans {
        /// `axis:start:end` per span.
        spans: Vec<String>,
    },
    /// No excitation signal: the instrument defaults to the plant input.
    InstrumentFromInput,

    // ---- tune: the fit ----
    /// The `input` instrument was chosen.
    InputInstrument,
    /// The `none` instrument (OLS) was chosen.
    OlsInstrument,
    /// A window too short for discard + lag.
    WindowTooShort {
        /// Start, s.
        start_s: f64,
        /// End, s.
        end_s: f64,
        /// Which axis it serves.
        axis: String,
        /// Its samples.
        samples: usize,
        /// --discard.
        discard: usize,
        /// --lag.
        lag: usize,
    },
    /// A window giving few equations.
    FewEquations {
        /// Start, s.
        start_s: f64,
        /// End, s.
        end_s: f64,
        /// Which axis it serves.
        axis: String,
        /// Equations.
        equations: usize,
    },
    /// The inner loop is held at given gains.
    InnerHeld,
    /// Negative diagonal gains of the unconstrained fit held at 0 (METHOD §13).
    ConstrainedFit,
    /// The inner loop cannot be tuned from the log's rates; its logged gains are held.
    InnerRefused {
        /// Why, as the rate check words it.
        why: String,
    },
    /// ArduPilot form with an unstable inverse of the tuned inner controller: the outer loop was
    /// tuned on the virtual rate set-point the inner reference model implies.
    OuterFromReference {
        /// Why the controller's inverse could not be used.
        why: String,
    },
    /// A diagonal gain's interval is wide: how much longer to fly, or what to change (§14).
    FlyLonger {
        /// The advice, with the gain, its interval and the seconds.
        advice: String,
    },
    /// The intervals could not be computed.
    NoIntervals {
        /// Why.
        why: String,
    },
    /// The inner loop's intervals could not be computed, so every cross term was kept.
    CrossTermsKept {
        /// Why.
        why: String,
    },
    /// A safety check failed and the result was written anyway (`--allow-unsafe`).
    UnsafeWritten {
        /// The failed check, as the gate words it.
        check: String,
    },
    /// The outer loop cannot be defined.
    OuterUndefined {
        /// Why.
        why: String,
    },
    /// A negative diagonal gain.
    NegativeGain {
        /// The gain (`K_P^I`, …).
        gain: &'static str,
        /// The axis.
        axis: &'static str,
        /// Its value.
        value: f64,
    },
    /// An ill-conditioned fit.
    IllConditioned {
        /// `inner` or `outer`.
        loop_name: String,
        /// The axis.
        axis: String,
        /// Condition number.
        condition: f64,
    },
    /// Commands at the moment limit in a window.
    ClippedCommands {
        /// Start, s.
        start_s: f64,
        /// End, s.
        end_s: f64,
        /// Clipped samples.
        samples: usize,
        /// The command channel.
        channel: &'static str,
    },
    /// A weak excitation in a window.
    WeakExcitation {
        /// Start, s.
        start_s: f64,
        /// End, s.
        end_s: f64,
        /// The axis.
        axis: &'static str,
        /// Excitation RMS.
        exc_rms: f64,
        /// Command RMS.
        cmd_rms: f64,
    },

    // ---- params: the autopilot parameter file ----
    /// Gains tuned for one PID form written for the other autopilot.
    DerivativeForm {
        /// The firmware written for (`ArduPilot`, `PX4`).
        firmware: &'static str,
    },
    /// The outer gains left out of a parameter file.
    OuterGainsOmitted {
        /// The parameter names, with `are`.
        names: &'static str,
        /// Why the outer loop is undefined.
        why: String,
    },

    // ---- inspect ----
    /// A stream too slow for the inner loop.
    SlowChannel {
        /// The channel.
        channel: String,
        /// Its rate, Hz.
        rate_hz: f64,
        /// The rate the inner loop needs, Hz.
        needed_hz: f64,
    },
}

impl Warning {
    /// A stable identifier, `layer.name` (documented in docs/report-schema.md).
    pub fn code(&self) -> &'static str {
        use Warning::*;
        match self {
            LogDetail { .. } => "log.detail",
            ParamChanged { .. } => "log.param_changed",
            LoggedMessage { .. } => "log.logged_message",
            FlightNote { .. } => "flight.note",
            SpanLeftOut { .. } => "inspect.span_left_out",
            WillRefuse { .. } => "inspect.will_refuse",
            Truncated { .. } => "log.truncated",
            CutFrame { .. } => "log.cut_frame",
            BadCrc { .. } => "log.bad_crc",
            UnframedBytes { .. } => "log.unframed_bytes",
            UnknownMessageIds { .. } => "log.unknown_message_ids",
            Undecodable { .. } => "log.undecodable",
            SignedFrames { .. } => "log.signed_frames",
            UnsupportedFlags { .. } => "log.unsupported_flags",
            FlightModes { .. } => "log.flight_modes",
            NoCanonicalChannel => "log.no_canonical_channel",
            SlowStreams { .. } => "log.slow_streams",
            SkippedBytes { .. } => "log.skipped_bytes",
            BadFormatRecords { .. } => "log.bad_format_records",
            MoreParamChanges { .. } => "log.more_param_changes",
            Untimed { .. } => "log.untimed",
            MoreNotListed { .. } => "log.more_not_listed",
            Unsubscribed { .. } => "log.unsubscribed",
            ZeroTimestamps { .. } => "log.zero_timestamps",
            Dropouts { .. } => "log.dropouts",
            UnsortedTimestamps { .. } => "log.unsorted_timestamps",
            ChannelSkipped { .. } => "log.channel_skipped",
            Xcdr2Alignment { .. } => "log.xcdr2_alignment",
            BadRecord { .. } => "log.bad_record",
            NoSummary { .. } => "log.no_summary",
            CountMismatch { .. } => "log.count_mismatch",
            BadChunks { .. } => "log.bad_chunks",
            UnknownChannel { .. } => "log.unknown_channel",
            ShortMessages { .. } => "log.short_messages",
            DecodeErrors { .. } => "log.decode_errors",
            EmptyChannel { .. } => "log.empty_channel",
            MixedClocks { .. } => "log.mixed_clocks",
            MavlinkChannels { .. } => "log.mavlink_channels",
            BothPx4AndMavlink => "log.both_px4_and_mavlink",
            NoExcitationTopic { .. } => "log.no_excitation_topic",
            LateStart { .. } => "signals.late_start",
            EarlyEnd { .. } => "signals.early_end",
            DroppedStamps(_) => "signals.dropped_stamps",
            GridLongestRun { .. } => "signals.grid_longest_run",
            IgnoredColumns { .. } => "signals.ignored_columns",
            NonUniformGrid { .. } => "signals.non_uniform_grid",
            BroadbandSpans { .. } => "window.broadband_spans",
            InstrumentFromInput => "window.instrument_from_input",
            InputInstrument => "tune.input_instrument",
            OlsInstrument => "tune.ols_instrument",
            WindowTooShort { .. } => "tune.window_too_short",
            FewEquations { .. } => "tune.few_equations",
            InnerHeld => "tune.inner_held",
            ConstrainedFit => "tune.constrained_fit",
            InnerRefused { .. } => "tune.inner_refused",
            OuterFromReference { .. } => "tune.outer_from_reference",
            UnsafeWritten { .. } => "tune.unsafe_written",
            FlyLonger { .. } => "tune.fly_longer",
            NoIntervals { .. } => "tune.no_intervals",
            CrossTermsKept { .. } => "tune.cross_terms_kept",
            OuterUndefined { .. } => "tune.outer_undefined",
            NegativeGain { .. } => "tune.negative_gain",
            IllConditioned { .. } => "tune.ill_conditioned",
            ClippedCommands { .. } => "tune.clipped_commands",
            WeakExcitation { .. } => "tune.weak_excitation",
            DerivativeForm { .. } => "params.derivative_form",
            OuterGainsOmitted { .. } => "params.outer_gains_omitted",
            SlowChannel { .. } => "inspect.slow_channel",
        }
    }
}

/// Parameters that bear on the tuning: the rate and angle controllers' gains and filters and
/// the loop rate (ArduPilot `ATC_RAT_*`, `ATC_ANG_*`, `SCHED_LOOP_RATE`, `INS_GYRO_FILTER`;
/// PX4 `MC_ROLL*`, `MC_PITCH*`, `IMU_GYRO_*`). A change of any other parameter is informational.
pub fn is_controller_param(name: &str) -> bool {
    ["ATC_RAT_", "ATC_ANG_", "MC_ROLL", "MC_PITCH", "IMU_GYRO_"]
        .iter()
        .any(|p| name.starts_with(p))
        || name == "SCHED_LOOP_RATE"
        || name == "INS_GYRO_FILTER"
}

impl Warning {
    /// True for a warning that does not bear on the result: a detail of the log the user may
    /// want to see but that changes no signal, window or gain (a change of a parameter that is
    /// not a controller parameter, a message the firmware logged, the flight modes). The
    /// terminal shows these only with `--verbose`; the JSON documents keep them all.
    pub fn informational(&self) -> bool {
        use Warning::*;
        match self {
            ParamChanged { name, .. } => !is_controller_param(name),
            LoggedMessage { .. } | FlightModes { .. } => true,
            MoreNotListed { kind, .. } => {
                matches!(*kind, "parameter changes" | "logged warnings or errors")
            }
            _ => false,
        }
    }

    /// The code of a warning that already says what this one says, when both are raised
    /// (the terminal then prints only that one).
    pub fn implied_by(&self) -> Option<&'static str> {
        match self {
            // "the log has no excitation signal, so the instrument is built from the plant input"
            Warning::InputInstrument => Some("window.instrument_from_input"),
            _ => None,
        }
    }

    /// For a kind of warning raised once per instance of the same event (a parameter change,
    /// a short window), its plural noun: the terminal prints several of them as one line with
    /// the count and the first. None for warnings that each say something different.
    pub fn group_noun(&self) -> Option<&'static str> {
        use Warning::*;
        Some(match self {
            ParamChanged { .. } => "parameter changes",
            LoggedMessage { .. } => "logged messages",
            UnsortedTimestamps { .. } => "channels with timestamps out of order",
            DecodeErrors { .. } => "channels with decode errors",
            EmptyChannel { .. } => "empty channels",
            ChannelSkipped { .. } => "channels skipped",
            LateStart { .. } => "channels starting after the grid",
            EarlyEnd { .. } => "channels ending before the grid",
            WindowTooShort { .. } => "windows too short",
            FewEquations { .. } => "windows with few equations",
            ClippedCommands { .. } => "windows with clipped commands",
            WeakExcitation { .. } => "windows with weak excitation",
            SlowChannel { .. } => "streams too slow for the inner loop",
            _ => return None,
        })
    }

    /// The first instance of a group, in short: `ATC_RAT_RLL_P at 12.300 s` for a parameter
    /// change, else the full text.
    pub fn brief(&self) -> String {
        match self {
            Warning::ParamChanged {
                name,
                at_s: Some(t),
                ..
            } => format!("{name} at {t:.3} s"),
            Warning::ParamChanged {
                name, at_s: None, ..
            } => name.clone(),
            Warning::LoggedMessage { level, at_s, text } => {
                format!("{level} at {at_s:.3} s: {text}")
            }
            w => w.to_string(),
        }
    }
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use Warning::*;
        match self {
            LogDetail { detail, .. } | FlightNote { detail } | SlowStreams { detail } | Truncated { detail, .. } => f.write_str(detail),
            ParamChanged { format, name, at_s, from, to } => {
                let at = at_s.map_or(String::new(), |t| format!(" at {t:.3} s"));
                // the DataFlash reader keeps the last value, the ULog reader the first
                let used = if *format == "DataFlash" { "last value" } else { "value at the start of the log" };
                write!(f, "parameter {name} changed{at}: {from} → {to} (the {used} is used)")
            }
            LoggedMessage { level, at_s, text } => write!(f, "logged {level} at {at_s:.3} s: {text}"),
            CutFrame { at_byte, present, frames_read } => write!(f, "the file ends inside a record at byte {at_byte} ({present} bytes of it present): it was cut there; the {frames_read} frames before it are read"),
            BadCrc { frames } => write!(f, "{frames} frame(s) failed the CRC check (corrupt bytes, or a dialect other than ardupilotmega) and were skipped"),
            UnframedBytes { bytes, runs, first_at } => write!(f, "{bytes} byte(s) in {runs} run(s) held no valid frame and were skipped (the first at byte {first_at})"),
            UnknownMessageIds { frames, ids } => write!(f, "{frames} frame(s) carry message ids outside the ardupilotmega dialect ({}): counted as UNKNOWN_<id>, not decoded", join(ids)),
            Undecodable { message, frames } => write!(f, "{frames} {message} frame(s) have a valid CRC but the mavlink crate cannot decode them (an enum value it does not know): counted, not mapped"),
            SignedFrames { frames } => write!(f, "{frames} frame(s) are signed (MAVLink 2 signing): read without checking the signature"),
            UnsupportedFlags { frames } => write!(f, "{frames} frame(s) have MAVLink 2 incompat flags other than signing: counted, not decoded"),
            FlightModes { modes } => write!(f, "flight modes (HEARTBEAT): {}", modes.join(", ")),
            NoCanonicalChannel => f.write_str("no canonical channel in the log: it has none of ATTITUDE, ATTITUDE_TARGET, ACTUATOR_CONTROL_TARGET, PID_TUNING, HIGHRES_IMU or VRFT_* NAMED_VALUE_FLOAT from the vehicle (docs/formats/tlog.md)"),
            SkippedBytes { bytes, regions, first_len, first_at } => write!(f, "skipped {bytes} byte(s) that are not records in {regions} place(s) (the first {first_len} byte(s) at byte {first_at}); reading resumed at the next valid record header"),
            BadFormatRecords { count } => write!(f, "ignored {count} FMT record(s) with an impossible length or a redefinition of FMT itself"),
            MoreParamChanges { count } => write!(f, "{count} more controller parameter changes; the last value of each is used"),
            Untimed { names } => write!(f, "{} record(s) have no TimeUS or TimeMS field, so they cannot be placed in time and are not mapped (a log this old needs converting with its GPS time first)", names.join(", ")),
            MoreNotListed { count, kind } => write!(f, "{count} more {kind} not listed"),
            Unsubscribed { messages, ids } => write!(f, "{messages} data messages with no subscription (msg_id {}) skipped; the file is probably corrupt", join(ids)),
            ZeroTimestamps { messages } => write!(f, "{messages} messages of the topics vrft reads have no timestamp (or 0) and were left out of the signals"),
            Dropouts { count, total_ms, max_ms, at_s } => write!(f, "{count} logging dropout{} ({total_ms} ms lost in all; the longest, {max_ms} ms, at {at_s:.3} s)", if *count == 1 { "" } else { "s" }),
            UnsortedTimestamps { channel } => write!(f, "{channel}: timestamps out of order in the log; samples sorted by time"),
            ChannelSkipped { why, .. } => f.write_str(why),
            Xcdr2Alignment { topic } => write!(f, "channel `{topic}`: payloads align 8-byte values to 4 bytes (XCDR2 style) under an XCDR1 header; decoded that way"),
            BadRecord { kind, place, error } => write!(f, "the {kind} record {place} could not be parsed ({error}); it is ignored, so the messages that need it are not decoded (if the recorder crashed, `mcap recover` from the MCAP CLI may rebuild the file)"),
            NoSummary { error: None } => f.write_str("the file has no summary section: read linearly from the start"),
            NoSummary { error: Some(e) } => write!(f, "the summary section cannot be read ({e}): read linearly from the start"),
            CountMismatch { counted, read } => write!(f, "the summary statistics count {counted} messages but {read} were read"),
            BadChunks { count, first } => write!(f, "{count} chunks could not be read to their end and the messages after the fault are missing (first: {first})"),
            UnknownChannel { id, messages } => write!(f, "{messages} messages name channel id {id}, which no channel record defines: they are not counted"),
            ShortMessages { count } => write!(f, "{count} message records are shorter than their 22-byte header and are ignored"),
            DecodeErrors { topic, count, what } => write!(f, "channel `{topic}`: {count} {what}"),
            EmptyChannel { topic } => write!(f, "channel `{topic}` is declared but has no messages"),
            MixedClocks { timestamp, log_time } => write!(f, "mixed clocks: {} carry their own `timestamp` (µs since boot) but {} have none and use the record's log_time (ns); their times cannot be compared", timestamp.join(", "), log_time.join(", ")),
            MavlinkChannels { error } => write!(f, "MAVLink channels: {error}"),
            BothPx4AndMavlink => f.write_str("the file has both PX4 topics and MAVLink channels: the PX4 topics are used"),
            NoExcitationTopic { topic, autotune_spans } => {
                let windows = if *autotune_spans == 0 {
                    "the log has no autotune_attitude_control_status spans either, so give the identification span with --window START:END (vehicle-clock seconds, as `inspect` prints them)".to_string()
                } else {
                    format!("windows are taken from the {autotune_spans} PX4 autotune spans (autotune_attitude_control_status) unless --window is given")
                };
                write!(f, "no excitation signal (`{topic}` roll/pitch) in the log: the default instrument (the injected excitation, METHOD §6) cannot be built; {windows}; use --instrument input (the paper's choice, biased on closed-loop data) or the set-point where it is the exciting signal")
            }
            LateStart { channel, by_s } => write!(f, "{channel} starts {by_s:.3} s after the grid; its first value is held before that"),
            DroppedStamps(d) => write!(f, "{d}"),
            GridLongestRun { channel, span_s, cap, ts, from_s, to_s, kept, samples } => write!(f, "{channel} spans {span_s:.3} s with gaps, more than {cap} grid instants at Ts = {ts} s; the grid covers its longest run, {from_s:.3}-{to_s:.3} s ({kept} of its {samples} samples)"),
            EarlyEnd { channel, by_s } => write!(f, "{channel} ends {by_s:.3} s before the grid; its last value is held after that"),
            IgnoredColumns { path, columns } => write!(f, "`{path}`: columns not in the canonical set are ignored: {}", columns.join(", ")),
            NonUniformGrid { path, min_dt, max_dt, ts } => write!(f, "`{path}`: the time grid is not uniform (intervals {min_dt:.6}..{max_dt:.6} s, median {ts} s); resampled onto a {ts} s grid (linear for measurements, hold for commands and set-points)"),
            BroadbandSpans { spans } => write!(f, "no excitation signal and no markers in the log: tuning on the spans where the moment command carries broadband content ({}); check them with `vrft windows` and pin them with --window", spans.join(", ")),
            InstrumentFromInput => f.write_str("the log has no excitation signal, so the instrument is built from the plant input (`input`, the paper's choice), which is biased on closed-loop data; log the injected excitation for the consistent default (docs/flying.md)"),
            InputInstrument => f.write_str("instrument `input` (s = u) is the paper's literal choice: on closed-loop data u carries the measurement noise back through the controller, so the estimate is biased and the bias does not shrink with more data; the default `excitation` is consistent"),
            OlsInstrument => f.write_str("instrument `none` is ordinary least squares: biased under measurement noise; for comparison only"),
            WindowTooShort { start_s, end_s, axis, samples, discard, lag } => write!(f, "window {start_s:.3}–{end_s:.3} s ({axis}) has {samples} samples, fewer than discard {discard} + lag {lag} + 1: left out"),
            FewEquations { start_s, end_s, axis, equations } => write!(f, "window {start_s:.3}–{end_s:.3} s ({axis}) gives only {equations} equations; a few seconds of excitation per axis give a better-conditioned fit"),
            InnerHeld => f.write_str("the inner loop was not tuned: its gains are held at the given ones and only the outer loop is tuned"),
            ConstrainedFit => f.write_str("constrained fit: diagonal gains held at 0 where the unconstrained fit gave them negative (METHOD §13)"),
            InnerRefused { why } => write!(f, "{why}; only the outer loop is tuned, with the log's inner gains held"),
            OuterFromReference { why } => write!(f, "{why}: the outer loop was tuned on the rate set-point the inner reference model implies, r_i = M_i⁻¹ y_i, instead (ArduPilot form, docs/method.md)"),
            SpanLeftOut { list } => write!(f, "left out of the time span: {list}"),
            WillRefuse { commands, why } => write!(f, "{commands} will refuse this log: {why}"),
            FlyLonger { advice } => f.write_str(advice),
            NoIntervals { why } => write!(f, "no intervals on the gains: {why}"),
            CrossTermsKept { why } => write!(f, "the intervals of the inner loop could not be computed ({why}); every cross term is kept"),
            UnsafeWritten { check } => write!(f, "UNSAFE (written with --allow-unsafe): {check}"),
            OuterUndefined { why } => write!(f, "outer loop undefined: {why}"),
            NegativeGain { gain, axis, value } => write!(f, "{gain}[{axis}<-{axis}] is negative ({value:.4e}): PX4 and ArduPilot take no negative gains; the reference model asks more than the vehicle's dynamics (motor lag, delay) allow (the safety check says what the identified motor lag allows)"),
            IllConditioned { loop_name, axis, condition } => write!(f, "{loop_name} loop ({axis}) is ill-conditioned (condition {condition:.2e}): the gains are poorly determined; excite longer or harder"),
            ClippedCommands { start_s, end_s, samples, channel } => write!(f, "window {start_s:.3}–{end_s:.3} s: {samples} {channel} samples at the moment limit (clipped commands break the linear model); lower the excitation amplitude"),
            WeakExcitation { start_s, end_s, axis, exc_rms, cmd_rms } => write!(f, "window {start_s:.3}–{end_s:.3} s: the {axis} excitation is weak (RMS {exc_rms:.2e} against a command RMS of {cmd_rms:.2e}); the instrument carries little information"),
            DerivativeForm { firmware: "ArduPilot" } => f.write_str("the gains were tuned for the PX4 form of the rate PID (derivative on the measured rate, --controller px4), but ArduPilot differentiates the rate error: the D gain acts on set-point changes too; tune again with --controller ardupilot for an ArduPilot file"),
            DerivativeForm { .. } => f.write_str("the gains were tuned for the ArduPilot form of the rate PID (derivative on the rate error, --controller ardupilot), but PX4 differentiates the measured rate; tune again with --controller px4 for a PX4 file"),
            OuterGainsOmitted { names, why } => write!(f, "{names} not in the file: the outer (angle) loop is undefined ({why}); the vehicle keeps its current angle gains"),
            SlowChannel { channel, rate_hz, needed_hz } => write!(f, "{channel} comes at {rate_hz:.1} Hz, too slow for the inner (rate) loop, which needs about {needed_hz:.0} Hz or more; raise the logging or streaming rate (docs/flying.md)"),
        }
    }
}

/// `a, b, c` from numbers.
fn join<T: fmt::Display>(xs: &[T]) -> String {
    xs.iter().map(T::to_string).collect::<Vec<_>>().join(", ")
}

/// The JSON and TOML form: `{code, message}`.
impl serde::Serialize for Warning {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut st = s.serialize_struct("Warning", 2)?;
        st.serialize_field("code", self.code())?;
        st.serialize_field("message", &self.to_string())?;
        st.end()
    }
}

/// Free text from a format's reader or mapper, as a [`Warning::LogDetail`] of `format`.
pub fn details(format: &'static str, texts: impl IntoIterator<Item = String>) -> Vec<Warning> {
    texts
        .into_iter()
        .map(|detail| Warning::LogDetail { format, detail })
        .collect()
}

/// Each warning's text, for lists that show prose only.
pub fn texts(ws: &[Warning]) -> Vec<String> {
    ws.iter().map(Warning::to_string).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_has_code_and_message() {
        let w = Warning::Dropouts {
            count: 2,
            total_ms: 30,
            max_ms: 20,
            at_s: 1.5,
        };
        let v = serde_json::to_value(vec![w.clone()]).unwrap();
        assert_eq!(v[0]["code"], "log.dropouts");
        assert_eq!(
            v[0]["message"],
            "2 logging dropouts (30 ms lost in all; the longest, 20 ms, at 1.500 s)"
        );
        let one = Warning::Dropouts {
            count: 1,
            total_ms: 5,
            max_ms: 5,
            at_s: 0.0,
        };
        assert!(one.to_string().starts_with("1 logging dropout ("));
    }

    #[test]
    fn codes_are_distinct_per_variant() {
        let ws = [
            Warning::InputInstrument,
            Warning::OlsInstrument,
            Warning::InnerHeld,
            Warning::InstrumentFromInput,
            Warning::NoCanonicalChannel,
            Warning::BothPx4AndMavlink,
        ];
        let mut codes: Vec<&str> = ws.iter().map(Warning::code).collect();
        codes.sort_unstable();
        codes.dedup();
        assert_eq!(codes.len(), ws.len());
    }
}
