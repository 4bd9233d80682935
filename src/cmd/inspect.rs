//! `vrft inspect`: what a log holds ([`vrft::inspect`]), as a table or JSON.

use super::output;
use crate::cli::{InspectArgs, WindowsFormat};

/// Runs `vrft inspect`.
pub fn run(a: InspectArgs, quiet: bool) -> anyhow::Result<()> {
    let ins = vrft::inspect::inspect(&a.file, &a.select.read_options())?;
    let text = match a.format {
        WindowsFormat::Json => serde_json::to_string_pretty(&ins)? + "\n",
        WindowsFormat::Table => {
            if !quiet {
                super::term::warn_all(&ins.warnings);
            }
            vrft::inspect::table(&ins)
        }
    };
    output::emit(None, false, &text)
}
