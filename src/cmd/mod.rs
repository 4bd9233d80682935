//! One file per subcommand; `dispatch` runs the one the user chose. Commands add file context to
//! library errors; `main` prints them and picks the exit code.

use crate::cli::{Cli, Command};

mod inspect;
mod sim;

/// Runs the chosen subcommand.
pub fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Tune(_) => anyhow::bail!("not yet"),
        Command::Eval(_) => anyhow::bail!("not yet"),
        Command::Inspect(a) => inspect::run(a, cli.quiet),
        Command::Sim(a) => sim::run(a, cli.quiet),
    }
}
