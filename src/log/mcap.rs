//! mcap reader: maps the format's records onto the canonical channels (see docs/formats.md).

use std::path::Path;

use super::{LogData, LogError, ReadOptions};

/// Reads a mcap file.
///
/// # Errors
/// [`LogError`] when the file cannot be read or is corrupt.
pub fn read(path: &Path, _opts: &ReadOptions) -> Result<LogData, LogError> {
    Err(super::not_yet(path, "mcap"))
}
