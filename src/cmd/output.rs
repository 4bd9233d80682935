//! Writing results: the one path by which vrft puts bytes into a file the user named.
//!
//! [`Output::check`] is called before any work, so that a run that would be refused is refused
//! at once: a directory, a missing parent directory, a dangling symbolic link, or the very file
//! of an input (same device and inode, through links) is refused, the last even with `--force`;
//! an existing regular file is replaced only with `--force`. [`Output::write`] then either
//! writes through (stdout, `/dev/stdout`, a character device or FIFO: never replaced) or
//! replaces a regular file atomically: a [`tempfile::NamedTempFile`] in the destination's
//! directory (an unpredictable name created with O_EXCL), synced, then renamed into place
//! (`persist`, or `persist_noclobber` without `--force`, so a file created meanwhile is not
//! clobbered). A symbolic link is followed and its target replaced. Temporary files are removed
//! on error and, through a SIGINT/SIGTERM hook installed with the first one, when the run is
//! interrupted (the process then exits with 128 + the signal number).

use std::fs::{Metadata, Permissions};
use std::io::Write;
use std::os::unix::fs::{FileTypeExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard, Once};

use anyhow::{bail, Context};

/// Where a command's result goes, checked before any work.
#[derive(Debug)]
pub struct Output {
    dest: Dest,
    force: bool,
}

#[derive(Debug, PartialEq)]
enum Dest {
    Stdout,
    Stderr,
    /// A device, FIFO or `/dev/fd/N`: opened and written, never replaced.
    Through(PathBuf),
    /// A regular file (new, or replaced with --force): the path after following links.
    Replace(PathBuf),
}

impl Output {
    /// Checks `-o` (`None` or `-` = stdout) against the rules of the module doc; `inputs` are
    /// the files the command reads (absent ones are skipped).
    ///
    /// # Errors
    /// A directory, a missing parent, a dangling link, an input's own file, an existing file
    /// without `force`, a block device without `force`.
    pub fn check(path: Option<&Path>, force: bool, inputs: &[&Path]) -> anyhow::Result<Output> {
        let dest = match path {
            None => Dest::Stdout,
            Some(p) if p.as_os_str() == "-" => Dest::Stdout,
            Some(p) => destination(p, force, inputs)?,
        };
        Ok(Output { dest, force })
    }

    /// True when the result goes to the terminal or a pipe rather than a named file.
    pub fn is_stdout(&self) -> bool {
        self.dest == Dest::Stdout
    }

    /// Writes `bytes` to the destination.
    ///
    /// # Errors
    /// The destination cannot be written (nothing of a replaced file is changed then).
    pub fn write(&self, bytes: &[u8]) -> anyhow::Result<()> {
        self.write_with(|w| w.write_all(bytes))
    }

    /// Writes what `write` produces to the destination (buffered; flushed here).
    ///
    /// # Errors
    /// As [`Output::write`], or the error `write` returns.
    pub fn write_with(
        &self,
        write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
    ) -> anyhow::Result<()> {
        match &self.dest {
            Dest::Stdout => {
                to_stream(std::io::stdout().lock(), write).context("cannot write to stdout")
            }
            Dest::Stderr => {
                to_stream(std::io::stderr().lock(), write).context("cannot write to stderr")
            }
            Dest::Through(p) => std::fs::OpenOptions::new()
                .write(true)
                .open(p)
                .and_then(|f| to_stream(f, write))
                .with_context(|| format!("cannot write `{}`", p.display())),
            Dest::Replace(p) => replace(p, self.force, write),
        }
    }
}

/// Writes `text` to `path` (`None` or `-` = stdout), checked as [`Output::check`] without inputs.
///
/// # Errors
/// As [`Output::check`] and [`Output::write`].
pub fn emit(path: Option<&Path>, force: bool, text: &str) -> anyhow::Result<()> {
    Output::check(path, force, &[])?.write(text.as_bytes())
}

fn to_stream(
    w: impl Write,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let mut bw = std::io::BufWriter::new(w);
    write(&mut bw)?;
    bw.flush()
}

/// The destination of a named path, or why it is refused.
fn destination(p: &Path, force: bool, inputs: &[&Path]) -> anyhow::Result<Dest> {
    match p.to_str() {
        Some("/dev/stdout" | "/dev/fd/1" | "/proc/self/fd/1") => return Ok(Dest::Stdout),
        Some("/dev/stderr" | "/dev/fd/2" | "/proc/self/fd/2") => return Ok(Dest::Stderr),
        _ => {}
    }
    let link = match std::fs::symlink_metadata(p) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            check_parent(p)?;
            return Ok(Dest::Replace(p.to_path_buf()));
        }
        Err(e) => return Err(e).with_context(|| format!("cannot look at `{}`", p.display())),
    };
    let (target, meta) = if link.file_type().is_symlink() {
        follow(p)?
    } else {
        (p.to_path_buf(), link)
    };
    if meta.is_dir() {
        bail!(
            "`{}` is a directory; give a file name (e.g. `{}`)",
            p.display(),
            p.join("out.txt").display()
        );
    }
    if let Some(input) = inputs.iter().find(|i| same_file(i, &meta)) {
        bail!(
            "`{}` is the input `{}`; vrft never writes over its input, even with --force: name another output file",
            p.display(),
            input.display()
        );
    }
    let ft = meta.file_type();
    if ft.is_block_device() && !force {
        bail!(
            "`{}` is a block device; pass --force to write to it",
            p.display()
        );
    }
    if !meta.is_file() {
        return Ok(Dest::Through(target));
    }
    if !force {
        bail!(
            "`{}` already exists; pass --force to overwrite it",
            p.display()
        );
    }
    Ok(Dest::Replace(target))
}

/// The target of a symbolic link and its metadata; a dangling link is refused.
fn follow(p: &Path) -> anyhow::Result<(PathBuf, Metadata)> {
    let target = match std::fs::canonicalize(p) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let to = std::fs::read_link(p).unwrap_or_default();
            bail!(
                "`{}` is a symbolic link to `{}`, which does not exist; vrft does not create files through a dangling link: remove the link or name the file itself",
                p.display(),
                to.display()
            );
        }
        Err(e) => {
            return Err(e).with_context(|| format!("cannot follow the link `{}`", p.display()))
        }
    };
    let meta = std::fs::metadata(&target)
        .with_context(|| format!("cannot look at `{}`", target.display()))?;
    Ok((target, meta))
}

/// A new file's directory must exist.
fn check_parent(p: &Path) -> anyhow::Result<()> {
    let dir = parent_dir(p);
    match std::fs::metadata(&dir) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(_) => bail!(
            "cannot write `{}`: `{}` is not a directory",
            p.display(),
            dir.display()
        ),
        Err(_) => bail!(
            "cannot write `{}`: the directory `{}` does not exist; create it first",
            p.display(),
            dir.display()
        ),
    }
}

fn parent_dir(p: &Path) -> PathBuf {
    match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Whether `input` is the file of `meta` (same device and inode).
fn same_file(input: &Path, meta: &Metadata) -> bool {
    std::fs::metadata(input).is_ok_and(|m| m.dev() == meta.dev() && m.ino() == meta.ino())
}

/// Replaces (or creates) the regular file `path` atomically.
fn replace(
    path: &Path,
    force: bool,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> anyhow::Result<()> {
    let dir = parent_dir(path);
    // an existing file keeps its mode; a new one gets 0666 less the umask, as File::create does
    let mode = std::fs::metadata(path).map_or(0o666, |m| m.permissions().mode() & 0o7777);
    let name = path
        .file_name()
        .map_or("out".into(), |n| n.to_string_lossy().into_owned());
    let (_pending, tmp) = temporary(
        || {
            tempfile::Builder::new()
                .prefix(&format!(".{name}."))
                .suffix(".vrft.tmp")
                .permissions(Permissions::from_mode(mode))
                .tempfile_in(&dir)
        },
        |t| t.path(),
    )
    .with_context(|| format!("cannot create a temporary file in `{}`", dir.display()))?;
    let mut file = tmp.as_file();
    to_stream(&mut file, write)
        .and_then(|()| file.sync_all())
        .with_context(|| format!("cannot write `{}`", path.display()))?;
    let _lock = pending();
    let persisted = if force {
        tmp.persist(path).map(drop)
    } else {
        tmp.persist_noclobber(path).map(drop)
    };
    match persisted {
        Ok(()) => Ok(()),
        Err(e) if e.error.kind() == std::io::ErrorKind::AlreadyExists => bail!(
            "`{}` already exists; pass --force to overwrite it",
            path.display()
        ),
        Err(e) => Err(e.error).with_context(|| format!("cannot write `{}`", path.display())),
    }
}

/// Writes `files` (name, text) into the directory `dir`: into a temporary sibling first, then
/// renamed into place; an existing `dir` is replaced only with `force` (moved aside, then
/// removed once the new one is in place).
///
/// # Errors
/// `dir` exists without `force` or is not a directory; a file cannot be written.
pub fn write_dir(dir: &Path, force: bool, files: &[(String, String)]) -> anyhow::Result<()> {
    check_dir(dir, force)?;
    let parent = parent_dir(dir);
    let temp_dir = |suffix: &str| {
        temporary(
            || {
                tempfile::Builder::new()
                    .prefix(".vrft-")
                    .suffix(suffix)
                    .tempdir_in(&parent)
            },
            |t| t.path(),
        )
        .with_context(|| {
            format!(
                "cannot create a temporary directory in `{}`",
                parent.display()
            )
        })
    };
    let (_pending, new) = temp_dir(".tmp")?;
    for (file, text) in files {
        let p = new.path().join(file);
        std::fs::write(&p, text).with_context(|| format!("cannot write `{}`", p.display()))?;
    }
    let (_pending_old, old) = temp_dir(".old")?;
    let aside = old.path().join("old");
    let _lock = pending();
    let had = dir.exists();
    if had {
        std::fs::rename(dir, &aside)
            .with_context(|| format!("cannot move `{}` aside", dir.display()))?;
    }
    if let Err(e) = std::fs::rename(new.path(), dir) {
        if had {
            let _ = std::fs::rename(&aside, dir);
        }
        return Err(e).with_context(|| format!("cannot write `{}`", dir.display()));
    }
    Ok(())
}

/// Refuses a directory output that exists without `force`, or that is not a directory.
///
/// # Errors
/// As above.
pub fn check_dir(dir: &Path, force: bool) -> anyhow::Result<()> {
    match std::fs::symlink_metadata(dir) {
        Ok(m) if !m.is_dir() => bail!(
            "`{}` exists and is not a directory; move it away or name the output differently",
            dir.display()
        ),
        Ok(_) if !force => bail!(
            "`{}` already exists; pass --force to replace it",
            dir.display()
        ),
        Ok(_) => Ok(()),
        Err(_) => check_parent(dir),
    }
}

/// Temporary paths to remove when the process is interrupted.
static PENDING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn pending() -> MutexGuard<'static, Vec<PathBuf>> {
    PENDING
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A temporary path registered for removal on SIGINT/SIGTERM while this guard lives (its
/// owner, a `NamedTempFile` or `TempDir`, removes it on drop in every other case).
struct Pending(PathBuf);

/// Creates a temporary file or directory with `make` and registers its path, holding the lock
/// from before creation to after registration so that a signal never finds it unregistered.
fn temporary<T>(
    make: impl FnOnce() -> std::io::Result<T>,
    path: impl Fn(&T) -> &Path,
) -> std::io::Result<(Pending, T)> {
    install_signal_hook();
    let mut list = pending();
    let t = make()?;
    let p = path(&t).to_path_buf();
    list.push(p.clone());
    Ok((Pending(p), t))
}

impl Drop for Pending {
    fn drop(&mut self) {
        let mut list = pending();
        if let Some(i) = list.iter().position(|p| *p == self.0) {
            list.swap_remove(i);
        }
    }
}

/// On the first temporary file: a thread that waits for SIGINT or SIGTERM, removes what is
/// pending (holding the lock, so never in the middle of a rename) and exits with 128 + signal.
fn install_signal_hook() {
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        use signal_hook::consts::{SIGINT, SIGTERM};
        let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM]) else {
            return;
        };
        std::thread::spawn(move || {
            if let Some(sig) = signals.forever().next() {
                let list = pending();
                for p in list.iter() {
                    if std::fs::remove_file(p).is_err() {
                        let _ = std::fs::remove_dir_all(p);
                    }
                }
                std::process::exit(128 + sig);
            }
        });
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(p: &Path, force: bool, inputs: &[&Path], text: &str) -> anyhow::Result<()> {
        Output::check(Some(p), force, inputs)?.write(text.as_bytes())
    }

    #[test]
    fn never_clobbers_without_force_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.csv");
        write(&p, false, &[], "one").unwrap();
        let e = write(&p, false, &[], "two").unwrap_err();
        assert!(e.to_string().contains("--force"), "{e}");
        assert_eq!(std::fs::read(&p).unwrap(), b"one");
        write(&p, true, &[], "three").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"three");
        // a failing writer leaves neither the file nor a temporary behind
        let q = dir.path().join("y.csv");
        let out = Output::check(Some(&q), false, &[]).unwrap();
        assert!(out
            .write_with(|_| Err(std::io::Error::other("disk full")))
            .is_err());
        assert!(!q.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        // a file that appears between the check and the write is not clobbered
        let r = dir.path().join("z.csv");
        let out = Output::check(Some(&r), false, &[]).unwrap();
        std::fs::write(&r, "theirs").unwrap();
        assert!(out.write(b"ours").is_err());
        assert_eq!(std::fs::read(&r).unwrap(), b"theirs");
    }

    #[test]
    fn refuses_directories_missing_parents_inputs_and_dangling_links() {
        let dir = tempfile::tempdir().unwrap();
        let e = write(dir.path(), true, &[], "x").unwrap_err();
        assert!(e.to_string().contains("is a directory"), "{e}");
        let e = write(&dir.path().join("no/such.csv"), true, &[], "x").unwrap_err();
        assert!(e.to_string().contains("does not exist"), "{e}");
        let input = dir.path().join("log.csv");
        std::fs::write(&input, "flight").unwrap();
        let e = write(&input, true, &[&input], "x").unwrap_err();
        assert!(e.to_string().contains("even with --force"), "{e}");
        // through a hard link and a symbolic link too
        let hard = dir.path().join("hard.csv");
        std::fs::hard_link(&input, &hard).unwrap();
        assert!(write(&hard, true, &[&input], "x").is_err());
        let soft = dir.path().join("soft.csv");
        std::os::unix::fs::symlink(&input, &soft).unwrap();
        assert!(write(&soft, true, &[&input], "x").is_err());
        assert_eq!(std::fs::read(&input).unwrap(), b"flight");
        let dangling = dir.path().join("dangling.csv");
        std::os::unix::fs::symlink(dir.path().join("gone"), &dangling).unwrap();
        let e = write(&dangling, true, &[], "x").unwrap_err();
        assert!(e.to_string().contains("dangling"), "{e}");
        assert!(!dir.path().join("gone").exists());
    }

    #[test]
    fn links_are_followed_and_devices_written_through() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().join("real.csv");
        std::fs::write(&real, "old").unwrap();
        let link = dir.path().join("link.csv");
        std::os::unix::fs::symlink(&real, &link).unwrap();
        write(&link, true, &[], "new").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read(&real).unwrap(), b"new");
        let null = Output::check(Some(Path::new("/dev/null")), false, &[]).unwrap();
        assert_eq!(null.dest, Dest::Through(PathBuf::from("/dev/null")));
        null.write(b"gone").unwrap();
        assert!(std::fs::metadata("/dev/null")
            .unwrap()
            .file_type()
            .is_char_device());
        let out = Output::check(Some(Path::new("/dev/stdout")), false, &[]).unwrap();
        assert!(out.is_stdout());
    }

    #[test]
    fn directories_are_replaced_whole() {
        let dir = tempfile::tempdir().unwrap();
        let plots = dir.path().join("r_plots");
        let files = vec![("a.svg".to_string(), "<svg/>".to_string())];
        write_dir(&plots, false, &files).unwrap();
        assert!(write_dir(&plots, false, &files).is_err());
        let files2 = vec![("b.svg".to_string(), "<svg/>".to_string())];
        write_dir(&plots, true, &files2).unwrap();
        assert!(!plots.join("a.svg").exists() && plots.join("b.svg").exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
