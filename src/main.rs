//! `precritic`: the command line. Glue only — parsing, validation, wiring the crates together,
//! printing. Every piece of behaviour lives in a library crate.
//!
//! Exit status: 0 when every cell finished; 1 when the run finished but some episodes errored
//! (the count is printed and in `report.json`); 2 for usage errors and fatal errors (bad input,
//! unreadable run directory), which never leave partial work unrecorded.

mod cli;
mod commands;
mod progress;
mod registry;
mod runtime;

use std::process::ExitCode;

use clap::Parser;

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    critics::local::device::settle_cpu_threads();
    let cli = cli::Cli::parse();
    if matches!(cli.command, cli::Command::Train(_) | cli::Command::Run(_) | cli::Command::Perf(_)) {
        // Training's steps re-allocate gigabytes and a coordinator's steps megabytes of request
        // bodies; either returns to the same peak anyway (`harness::memory`). `perf` measures
        // what `run` does, so it keeps memory as `run` does.
        harness::memory::keep_freed_memory_mapped();
    }
    init_tracing(cli.verbose, cli.quiet);
    match commands::dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn init_tracing(verbose: u8, quiet: bool) {
    use tracing_subscriber::EnvFilter;
    let default = match (quiet, verbose) {
        (true, _) => "error",
        (false, 0) => "warn",
        (false, 1) => "info",
        (false, 2) => "debug",
        _ => "trace",
    };
    let filter = EnvFilter::try_from_env("PRECRITIC_LOG").unwrap_or_else(|_| EnvFilter::new(default));
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_target(false).try_init();
}
