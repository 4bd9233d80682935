//! `vrft completions SHELL` and `vrft man [-o DIR]`: shell completion scripts and roff
//! man pages generated at run time from the clap definitions of `cli.rs`, so they never drift
//! from the real flags.

use std::io::Write;

use anyhow::Context;
use clap::CommandFactory;

use super::output;
use crate::cli::{Cli, CompletionsArgs, ManArgs};

/// Runs `vrft completions`: the script on stdout.
///
/// # Errors
/// When stdout cannot be written (a closed pipe is turned into exit 0 by `main`).
pub fn run_completions(a: CompletionsArgs) -> anyhow::Result<()> {
    let mut cmd = Cli::command();
    let mut buf = Vec::new();
    clap_complete::generate(a.shell, &mut cmd, "vrft", &mut buf);
    let mut out = std::io::stdout().lock();
    out.write_all(&buf)?;
    out.flush()?;
    Ok(())
}

/// The man pages: `(file name, roff text)`, `vrft.1` first, then `vrft-SUBCOMMAND.1`.
///
/// # Errors
/// When clap_mangen cannot render a page (it writes to memory, so only on a bug).
pub fn pages() -> anyhow::Result<Vec<(String, Vec<u8>)>> {
    // no page for clap's `help` subcommand (as clap_mangen::generate_to does)
    let mut cmd = Cli::command().disable_help_subcommand(true);
    cmd.build();
    let mut pages = Vec::new();
    let mut top = Vec::new();
    clap_mangen::Man::new(cmd.clone())
        .title("VRFT")
        .render(&mut top)
        .context("cannot render the man page")?;
    pages.push(("vrft.1".to_string(), top));
    for sub in cmd.get_subcommands().filter(|s| !s.is_hide_set()) {
        let name = format!("vrft-{}", sub.get_name());
        let mut page = Vec::new();
        clap_mangen::Man::new(sub.clone())
            .title(name.to_uppercase())
            .render(&mut page)
            .with_context(|| format!("cannot render the man page of `{name}`"))?;
        pages.push((format!("{name}.1"), page));
    }
    Ok(pages)
}

/// Runs `vrft man`: `vrft.1` on stdout, or every page into `-o DIR` (created if needed; existing
/// pages are replaced only with --force).
///
/// # Errors
/// When DIR cannot be created, a page exists without --force, or a page cannot be written.
pub fn run_man(a: ManArgs, quiet: bool) -> anyhow::Result<()> {
    let pages = pages()?;
    let Some(dir) = a.output else {
        let mut out = std::io::stdout().lock();
        if let Some((_, top)) = pages.first() {
            out.write_all(top)?;
        }
        out.flush()?;
        return Ok(());
    };
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("cannot create the directory `{}`", dir.display()))?;
    // check every page before writing any, so a refused run leaves the directory as it was
    let outs = pages
        .iter()
        .map(|(name, _)| output::Output::check(Some(&dir.join(name)), a.force, &[]))
        .collect::<anyhow::Result<Vec<_>>>()
        .with_context(|| format!("pass --force to replace the pages in `{}`", dir.display()))?;
    for (out, (_, text)) in outs.iter().zip(&pages) {
        out.write(text)?;
    }
    if !quiet {
        eprintln!(
            "vrft man: {} pages written to `{}` (read with `man -l {}`)",
            pages.len(),
            dir.display(),
            dir.join("vrft.1").display()
        );
    }
    Ok(())
}
