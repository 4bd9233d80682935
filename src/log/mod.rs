//! Flight-log readers: format detection by magic bytes and extension, the common result of every
//! reader ([`LogData`]), and the typed [`LogError`]. Nothing here knows about VRFT: a reader maps
//! its autopilot's messages to the canonical channels of `crate::signals` and stops there.
//!
//! One file per format: `tlog` (MAVLink telemetry), `ulog` (PX4), `dataflash` (ArduPilot .bin),
//! `mcap` (ROS 2 / JSON / MAVLink channels); `px4` and `mavlink_map` hold the autopilot mappings
//! shared by several formats.

pub mod ardupilot;
pub mod dataflash;
mod mapped;
pub mod mavlink_map;
pub mod mcap;
pub mod number;
pub mod progress;
pub mod px4;
pub mod ros2msg;
pub mod tlog;
pub mod ulog;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::signals::{Axis, RawSignals};
use crate::units::Seconds;

/// The file formats vrft reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// The canonical CSV of METHOD §1.
    Csv,
    /// MAVLink telemetry log (8-byte big-endian µs timestamp before each frame).
    Tlog,
    /// PX4 ULog.
    Ulog,
    /// ArduPilot DataFlash (.bin).
    Dataflash,
    /// MCAP container.
    Mcap,
}

impl Format {
    /// Lower-case name, as `--format` takes it.
    pub fn name(self) -> &'static str {
        match self {
            Format::Csv => "csv",
            Format::Tlog => "tlog",
            Format::Ulog => "ulog",
            Format::Dataflash => "dataflash",
            Format::Mcap => "mcap",
        }
    }
}

/// Which autopilot wrote the log.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Autopilot {
    /// ArduPilot (Copter).
    Ardupilot,
    /// PX4.
    Px4,
    /// Not known from the log.
    #[default]
    Unknown,
}

/// One message type, topic or channel found in a log, for `inspect`.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct StreamInfo {
    /// Message name, topic (`topic` or `topic#k` for instance k) or channel topic.
    pub name: String,
    /// Messages read with a valid framing/CRC.
    pub count: u64,
    /// First timestamp, vehicle clock, seconds.
    pub first_s: Option<Seconds>,
    /// Last timestamp, vehicle clock, seconds.
    pub last_s: Option<Seconds>,
    /// Schema or type name, where the format has one.
    pub schema: Option<String>,
    /// Field names, where known.
    pub fields: Vec<String>,
}

impl StreamInfo {
    /// Mean rate in Hz over the stream's span (None when it has fewer than 2 messages).
    pub fn rate_hz(&self) -> Option<f64> {
        match (self.first_s, self.last_s) {
            (Some(a), Some(b)) if b > a && self.count >= 2 => {
                Some((self.count - 1) as f64 / (b - a))
            }
            _ => None,
        }
    }
}

/// A span the log itself marks as an excitation (ArduPilot SystemID, PX4 autotune).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Marker {
    /// Axis the excitation was on; None when the log does not say.
    pub axis: Option<Axis>,
    /// Start, vehicle clock, seconds.
    pub start_s: Seconds,
    /// End, vehicle clock, seconds.
    pub end_s: Seconds,
    /// What in the log gave the span (e.g. `SIDS/MODE 25`).
    pub source: String,
}

/// What a reader returns: the canonical channels it found plus what `inspect` shows.
#[derive(Clone, Debug, Default)]
pub struct LogData {
    /// Autopilot that wrote the log.
    pub autopilot: Autopilot,
    /// Every message type / topic with its count and span.
    pub streams: Vec<StreamInfo>,
    /// Canonical channels, irregularly sampled.
    pub raw: RawSignals,
    /// Excitation spans marked by the log.
    pub markers: Vec<Marker>,
    /// Yaw excitation spans marked by the log (ArduPilot SystemID on mixer yaw, PX4 autotune's
    /// yaw state); `axis` is None in each.
    pub yaw_markers: Vec<Marker>,
    /// Autopilot parameters found in the log (name → value).
    pub params: BTreeMap<String, f64>,
    /// Things a user should know (truncation, bad CRCs, slow streams...).
    pub warnings: Vec<crate::Warning>,
    /// Where each canonical channel came from (message.field), indexed by `Channel::index`,
    /// where the reader records it.
    pub sources: [Option<String>; crate::signals::Channel::COUNT],
}

/// Options a reader may honour.
#[derive(Clone, Debug, Default)]
pub struct ReadOptions {
    /// MAVLink system id of the vehicle to read (tlog, MCAP MAVLink channels).
    pub sysid: Option<u8>,
    /// Multi-instance topic instance to use (ULog).
    pub instance: Option<u8>,
    /// Where the reader reports the bytes it has consumed (for a progress line); None: nothing
    /// is reported.
    pub progress: Option<progress::Progress>,
    /// The most bytes one compressed MCAP chunk may decompress to; None:
    /// [`DEFAULT_MAX_CHUNK_MIB`] MiB. A chunk that declares more is refused before it is
    /// decompressed (`--max-chunk-mib`).
    pub max_chunk_bytes: Option<u64>,
    /// The most elements a ROS 2 schema may declare for one array (size or bound); None:
    /// [`ros2msg::MAX_DECLARED_ELEMENTS`]. A schema that declares more is refused, and the
    /// channels that use it are reported as undecodable (`--max-array-elements`).
    pub max_array_elements: Option<usize>,
}

/// The default cap on one decompressed MCAP chunk, MiB (recorders write chunks of a few MiB).
pub const DEFAULT_MAX_CHUNK_MIB: u64 = 256;

impl ReadOptions {
    /// The chunk cap in bytes.
    pub fn chunk_cap(&self) -> u64 {
        self.max_chunk_bytes.unwrap_or(DEFAULT_MAX_CHUNK_MIB << 20)
    }

    /// The declared-array cap in elements.
    pub fn array_cap(&self) -> usize {
        self.max_array_elements
            .unwrap_or(ros2msg::MAX_DECLARED_ELEMENTS)
    }
}

/// Why a log could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LogError {
    /// The file could not be opened or read.
    #[error("cannot read `{path}`")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The bytes are not what the format says, at a known offset.
    #[error("`{path}` is not a valid {format} file at byte {offset}: {message}")]
    Corrupt {
        /// File.
        path: PathBuf,
        /// Format name.
        format: &'static str,
        /// Byte offset of the problem.
        offset: u64,
        /// What is wrong and, where possible, what to do.
        message: String,
    },
    /// The format is recognised but this reader cannot handle it (yet).
    #[error("`{path}`: {message}")]
    Unsupported {
        /// File.
        path: PathBuf,
        /// What is missing and what to do.
        message: String,
    },
}

/// The attitude controller a log's parameters describe, in vrft's terms.
#[derive(Clone, Debug, serde::Serialize)]
pub struct LoggedController {
    /// `ardupilot` or `px4`.
    pub autopilot: Autopilot,
    /// The controller parameters found, by the autopilot's names.
    pub params: BTreeMap<String, f64>,
    /// The same as the cascade's gains (METHOD §3), when every needed parameter is there.
    #[serde(skip)]
    pub gains: Option<crate::vrft::Gains>,
}

/// The controller of the log (ArduPilot `ATC_*`, PX4 `MC_*`), if its parameters are there.
pub fn logged_controller(
    autopilot: Autopilot,
    params: &BTreeMap<String, f64>,
) -> Option<LoggedController> {
    let (rows, gains): (Vec<(String, f64)>, Option<crate::vrft::Gains>) = match autopilot {
        Autopilot::Ardupilot => {
            let c = ardupilot::ArdupilotParams::from_params(params);
            (
                c.rows()
                    .into_iter()
                    .filter_map(|(n, v)| v.map(|v| (n.to_string(), v)))
                    .collect(),
                c.gains(),
            )
        }
        Autopilot::Px4 => {
            let names = [
                "MC_ROLLRATE_P",
                "MC_ROLLRATE_I",
                "MC_ROLLRATE_D",
                "MC_ROLLRATE_K",
                "MC_ROLLRATE_FF",
                "MC_PITCHRATE_P",
                "MC_PITCHRATE_I",
                "MC_PITCHRATE_D",
                "MC_PITCHRATE_K",
                "MC_PITCHRATE_FF",
                "MC_ROLL_P",
                "MC_PITCH_P",
                "IMU_GYRO_RATEMAX",
            ];
            (
                names
                    .iter()
                    .filter_map(|n| params.get(*n).map(|v| (n.to_string(), *v)))
                    .collect(),
                px4::Px4ControllerParams::from_params(params).map(|c| c.gains()),
            )
        }
        Autopilot::Unknown => return None,
    };
    if rows.is_empty() {
        return None;
    }
    Some(LoggedController {
        autopilot,
        params: rows.into_iter().collect(),
        gains,
    })
}

/// The PX4 parameters that fly the diagonal of `g` (no `MC_*RATE_K`, so K = 1): `MC_ROLLRATE_P/I/D`,
/// `MC_PITCHRATE_P/I/D`, `MC_ROLL_P`, `MC_PITCH_P`, as a log carries them; [`logged_controller`]
/// reads them back as the diagonal of `g`.
pub fn px4_params(g: &crate::vrft::Gains) -> BTreeMap<String, f64> {
    let mut p = BTreeMap::new();
    for (i, axis) in ["ROLL", "PITCH"].into_iter().enumerate() {
        p.insert(format!("MC_{axis}RATE_P"), g.inner_p[(i, i)]);
        p.insert(format!("MC_{axis}RATE_I"), g.inner_i[(i, i)]);
        p.insert(format!("MC_{axis}RATE_D"), g.inner_d[(i, i)]);
        p.insert(format!("MC_{axis}_P"), g.outer_p[(i, i)]);
    }
    p
}

/// The yaw controller of the log, when its parameters are all there: PX4 `MC_YAW_P` and
/// `MC_YAWRATE_P/I/D` (times `MC_YAWRATE_K`, default 1, as for roll and pitch); ArduPilot
/// `ATC_ANG_YAW_P` and `ATC_RAT_YAW_P/I/D`.
pub fn logged_yaw_controller(
    autopilot: Autopilot,
    params: &BTreeMap<String, f64>,
) -> Option<crate::vrft::controller::YawGains> {
    let get = |n: &str| params.get(n).copied().filter(|v| v.is_finite());
    let (outer, p, i, d, k) = match autopilot {
        Autopilot::Px4 => (
            get("MC_YAW_P")?,
            get("MC_YAWRATE_P")?,
            get("MC_YAWRATE_I")?,
            get("MC_YAWRATE_D")?,
            get("MC_YAWRATE_K").unwrap_or(1.0),
        ),
        Autopilot::Ardupilot => (
            get("ATC_ANG_YAW_P")?,
            get("ATC_RAT_YAW_P")?,
            get("ATC_RAT_YAW_I")?,
            get("ATC_RAT_YAW_D")?,
            1.0,
        ),
        Autopilot::Unknown => return None,
    };
    Some(crate::vrft::controller::YawGains {
        outer_p: outer,
        inner_p: k * p,
        inner_i: k * i,
        inner_d: k * d,
    })
}

/// The usual source of a canonical channel for an autopilot (for `inspect` when the reader did
/// not record one).
pub fn default_source(
    autopilot: Autopilot,
    format: Format,
    c: crate::signals::Channel,
) -> Option<&'static str> {
    use crate::signals::Channel as C;
    let i = c.index();
    match (format, autopilot) {
        (Format::Ulog | Format::Mcap, _) | (_, Autopilot::Px4) => Some(
            [
                "vehicle_attitude.q",
                "vehicle_attitude.q",
                "vehicle_attitude_setpoint.q_d",
                "vehicle_attitude_setpoint.q_d",
                "vehicle_angular_velocity.xyz",
                "vehicle_angular_velocity.xyz",
                "vehicle_rates_setpoint.roll",
                "vehicle_rates_setpoint.pitch",
                "vehicle_torque_setpoint.xyz",
                "vehicle_torque_setpoint.xyz",
                "vrft_excitation.roll",
                "vrft_excitation.pitch",
                "vehicle_attitude.q",
                "vehicle_attitude_setpoint.q_d",
                "vehicle_angular_velocity.xyz",
                "vehicle_rates_setpoint.yaw",
                "vehicle_torque_setpoint.xyz",
                "vrft_excitation.yaw",
            ][i],
        ),
        (Format::Dataflash, _) => Some(
            [
                "ATT.Roll",
                "ATT.Pitch",
                "ATT.DesRoll",
                "ATT.DesPitch",
                "RATE.R",
                "RATE.P",
                "RATE.RDes",
                "RATE.PDes",
                "RATE.ROut",
                "RATE.POut",
                "SIDD.Targ (SID_AXIS 10)",
                "SIDD.Targ (SID_AXIS 11)",
                "ATT.Yaw",
                "ATT.DesYaw",
                "RATE.Y",
                "RATE.YDes",
                "RATE.YOut",
                "SIDD.Targ (SID_AXIS 12)",
            ][i],
        ),
        _ => {
            let _ = C::Roll;
            None
        }
    }
}

/// Detects a file's format from its first bytes, falling back to the extension.
pub fn detect(path: &Path, head: &[u8]) -> Option<Format> {
    if head.starts_with(b"\x89MCAP") {
        return Some(Format::Mcap);
    }
    if head.starts_with(b"ULog\x01\x12\x35") {
        return Some(Format::Ulog);
    }
    if head.len() >= 3 && head[0] == 0xA3 && head[1] == 0x95 && head[2] == 0x80 {
        return Some(Format::Dataflash);
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    match ext.as_deref() {
        Some("csv") => Some(Format::Csv),
        Some("tlog") | Some("mavlink") => Some(Format::Tlog),
        Some("ulg") => Some(Format::Ulog),
        Some("bin") => Some(Format::Dataflash),
        Some("mcap") => Some(Format::Mcap),
        _ => {
            if head.len() > 8 && (head[8] == 0xFE || head[8] == 0xFD) {
                Some(Format::Tlog)
            } else if head.starts_with(b"time_s") {
                Some(Format::Csv)
            } else {
                None
            }
        }
    }
}

/// Reads the first bytes of a file for [`detect`].
///
/// # Errors
/// [`LogError::Io`] when the file cannot be opened or read.
pub fn read_head(path: &Path) -> Result<Vec<u8>, LogError> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).map_err(|source| LogError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut head = vec![0u8; 64];
    let mut got = 0;
    loop {
        let n = f.read(&mut head[got..]).map_err(|source| LogError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        if n == 0 {
            break;
        }
        got += n;
        if got == head.len() {
            break;
        }
    }
    head.truncate(got);
    Ok(head)
}

/// Reads a binary flight log of a known format.
///
/// # Errors
/// Whatever the format's reader returns; [`LogError::Unsupported`] for CSV (read it with
/// `crate::signals::csv`).
pub fn read(path: &Path, format: Format, opts: &ReadOptions) -> Result<LogData, LogError> {
    let mut data = match format {
        Format::Tlog => tlog::read(path, opts),
        Format::Ulog => ulog::read(path, opts),
        Format::Dataflash => dataflash::read(path, opts),
        Format::Mcap => mcap::read(path, opts),
        Format::Csv => Err(LogError::Unsupported {
            path: path.to_path_buf(),
            message: "the canonical CSV is read by signals::csv, not as a log".into(),
        }),
    }?;
    data.raw.share_stamps();
    Ok(data)
}

/// Reads a binary flight log of a known format held in memory; `path` only names it in messages.
/// Every format's reader has this one signature (`read_bytes(bytes, path, opts)`).
///
/// # Errors
/// As [`read`], without the I/O error.
pub fn read_bytes(
    bytes: &[u8],
    format: Format,
    path: &Path,
    opts: &ReadOptions,
) -> Result<LogData, LogError> {
    let mut data = match format {
        Format::Tlog => tlog::read_bytes(bytes, path, opts),
        Format::Ulog => ulog::read_bytes(bytes, path, opts),
        Format::Dataflash => dataflash::read_bytes(bytes, path, opts),
        Format::Mcap => mcap::read_bytes(bytes, path, opts),
        Format::Csv => Err(LogError::Unsupported {
            path: path.to_path_buf(),
            message: "the canonical CSV is read by signals::csv, not as a log".into(),
        }),
    }?;
    data.raw.share_stamps();
    Ok(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_params_read_back_as_the_diagonal() {
        let g = crate::vrft::Gains::diagonal([6.5, 6.0], [0.15, 0.1], [0.2, 0.3], [0.003, 0.004]);
        let p = px4_params(&g);
        assert_eq!(p.len(), 8);
        assert_eq!(p.get("MC_PITCHRATE_I"), Some(&0.3));
        let back = logged_controller(Autopilot::Px4, &p).and_then(|c| c.gains);
        assert_eq!(back, Some(g));
    }

    #[test]
    fn magic_bytes_win_over_extension() {
        assert_eq!(
            detect(Path::new("x.csv"), b"\x89MCAP0\r\n"),
            Some(Format::Mcap)
        );
        assert_eq!(
            detect(Path::new("x.bin"), b"ULog\x01\x12\x35\x01"),
            Some(Format::Ulog)
        );
        assert_eq!(
            detect(Path::new("x"), &[0xA3, 0x95, 0x80, 0x80]),
            Some(Format::Dataflash)
        );
        assert_eq!(detect(Path::new("a.tlog"), b""), Some(Format::Tlog));
        assert_eq!(detect(Path::new("a.CSV"), b"time_s,"), Some(Format::Csv));
        assert_eq!(detect(Path::new("a.txt"), b"hello"), None);
    }
}
