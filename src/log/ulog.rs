//! PX4 ULog (.ulg): the reader that turns a log into [`LogData`] (canonical channels through
//! [`crate::log::px4`], every topic and instance with its count and span, parameters, markers,
//! warnings) and the writer `vrft sim` uses. Format notes and the topic → channel mapping:
//! `docs/formats/ulog.md`.
//!
//! - [`format`]: `F` message parsing and the flattened byte layout of a message type.
//! - [`reader`]: the single-pass reader (memory map or fixed buffer).
//! - [`writer`]: [`Writer`] (any topics) and [`write`] (a [`crate::signals::Signals`] record).
//!
//! ```no_run
//! use std::path::Path;
//! use vrft::log::{ulog, ReadOptions};
//! let data = ulog::read(Path::new("flight.ulg"), &ReadOptions::default()).unwrap();
//! for s in &data.streams {
//!     println!("{} {} messages", s.name, s.count);
//! }
//! ```

pub mod format;
pub mod reader;
pub mod writer;

use std::path::Path;

use super::{LogData, LogError, ReadOptions};

pub use reader::read_from;
pub use writer::{sample_payloads, write, write_definitions, Writer};

/// Reads a ULog file.
///
/// One pass over the memory-mapped file, the kept series sized once from a first walk over the
/// message headers: memory is the signals kept plus the map's pages.
/// `opts.instance` picks the instance of multi-instance topics (default: instance 0, else the
/// instance with the most messages).
///
/// # Errors
/// [`LogError::Io`] when the file cannot be read; [`LogError::Corrupt`] when it is not a ULog
/// (too short for the header, wrong magic); [`LogError::Unsupported`] when its flag bits ask
/// for a feature this reader does not know. Damage after the header is not an error: the
/// reader skips to the next valid message and says so in `warnings`; a file cut mid-message
/// gives what came before, with a warning.
pub fn read(path: &Path, opts: &ReadOptions) -> Result<LogData, LogError> {
    let map = super::mapped::Mapped::open(path)?;
    reader::read_whole(&map, Some(&map), path, opts)
}

/// Reads a ULog held in memory (tests, data from a socket); `path` only names it in messages.
///
/// # Errors
/// As [`read`].
pub fn read_bytes(bytes: &[u8], path: &Path, opts: &ReadOptions) -> Result<LogData, LogError> {
    reader::read_whole(bytes, None, path, opts)
}
