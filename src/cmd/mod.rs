//! One file per subcommand; `dispatch` runs the one the user chose. Commands add file context to
//! library errors; `main` prints them and picks the exit code.

use vrft::report::Format;

use crate::cli::{Cli, Command, OutputFormat};

mod batch;
mod completions;
mod demo;
mod eval;
mod inspect;
mod load;
pub mod memory;
mod output;
mod params;
mod predict;
mod report;
mod sim;
pub mod term;
mod tune;
mod validate;
mod windows;

/// Runs the chosen subcommand.
pub fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Tune(a) => tune::run(a, cli.quiet),
        Command::Eval(a) => eval::run(a, cli.quiet),
        Command::Inspect(a) => inspect::run(a, cli.quiet),
        Command::Sim(a) => sim::run(a, cli.quiet),
        Command::Validate(a) => validate::run(a, cli.quiet),
        Command::Predict(a) => predict::run(a, cli.quiet),
        Command::Demo(a) => demo::run(a, cli.quiet),
        Command::Completions(a) => completions::run_completions(a),
        Command::Man(a) => completions::run_man(a, cli.quiet),
        Command::Windows(a) => windows::run(a, cli.quiet),
        Command::Report(a) => report::run(a, cli.quiet),
        Command::Batch(a) => batch::run(a, cli.quiet),
    }
}

/// The report format for an output format.
pub fn report_format(f: OutputFormat) -> Format {
    match f {
        OutputFormat::Table => Format::Table,
        OutputFormat::Json => Format::Json,
        OutputFormat::Toml => Format::Toml,
        OutputFormat::Csv => Format::Csv,
        OutputFormat::Markdown => Format::Markdown,
    }
}
