//! `precritic merge`: flags to `harness::merge::merge`, then the merged run's report and viewer.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::Args;

// ---- flags ----

#[derive(Debug, Args)]
pub(crate) struct MergeArgs {
    /// The shard run directories (`run --shard I/N`), all N of them, in any order.
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
    /// The merged run directory (new, or empty).
    #[arg(long)]
    pub out: PathBuf,
    /// Print the merged report as JSON.
    #[arg(long)]
    pub json: bool,
}

pub(crate) fn merge(args: MergeArgs) -> Result<ExitCode> {
    let (dir, manifest, summary) = harness::merge::merge(&args.shards, &args.out)?;
    let report = harness::report::load(&dir, &manifest)?;
    harness::report::write(&dir, &report)?;
    let viewer = super::write_viewer(&dir, &manifest, &report, false)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", harness::report::summary_table(&report));
        println!(
            "\nmerged {} shards: {} cells, {} journal lines, {} stored files · run directory {} · report.md, report.json, {}",
            summary.shards.len(),
            summary.cells,
            summary.events,
            summary.files,
            dir.root().display(),
            viewer.index.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
