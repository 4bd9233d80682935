//! The `vrft` binary: parse the command line, run one subcommand, choose the exit code.
//! Exit codes: 0 success, 1 error, 2 usage error (clap). A broken pipe exits 0.

use std::process::ExitCode;

use clap::Parser;

mod cli;
mod cmd;

#[global_allocator]
static ALLOCATOR: cmd::memory::HugePages = cmd::memory::HugePages;

fn main() -> ExitCode {
    cmd::memory::configure();
    let args = match cli::Cli::try_parse() {
        Ok(a) => a,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    cmd::term::init(args.quiet, args.verbose);
    match cmd::dispatch(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            if is_broken_pipe(&err) {
                return ExitCode::SUCCESS;
            }
            cmd::term::error(&format!("{err:#}"));
            ExitCode::from(1)
        }
    }
}

fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
