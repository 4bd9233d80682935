//! Writing results: stdout, or a file that is never overwritten without `--force` and is
//! replaced atomically (a temporary file in the same directory, then a rename), so a failed run
//! never leaves a half-written or damaged output behind.

use std::io::Write;
use std::path::Path;

use anyhow::{bail, Context};

/// Writes `text` to `path` (`None` or `-` = stdout).
pub fn emit(path: Option<&Path>, force: bool, text: &str) -> anyhow::Result<()> {
    match path {
        None => write_stdout(text),
        Some(p) if p.as_os_str() == "-" => write_stdout(text),
        Some(p) => write_file_atomic(p, force, text.as_bytes()),
    }
}

fn write_stdout(text: &str) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.flush()?;
    Ok(())
}

/// Writes bytes to `path` atomically; refuses to replace an existing file unless `force`.
pub fn write_file_atomic(path: &Path, force: bool, bytes: &[u8]) -> anyhow::Result<()> {
    if path.exists() && !force {
        bail!(
            "`{}` already exists; pass --force to overwrite it",
            path.display()
        );
    }
    if path.is_dir() {
        bail!("`{}` is a directory; give a file name", path.display());
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let tmp = dir.join(format!(".{name}.vrft-{}.tmp", std::process::id()));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("cannot write `{}`", path.display()));
    }
    Ok(())
}
