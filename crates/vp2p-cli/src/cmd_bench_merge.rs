//! `vp2p bench merge DIR... --out DIR`: the shard folders of one run (`vp2p bench --shard K/N`)
//! into one folder holding what the unsharded run writes: `pairs.csv` (in the run's order),
//! `run.json` (the run's, without a shard), `summary.json`, `summary.md` and the plots. The
//! checks that the shards make one run are `vp2p_core::benchmark::merge`'s; here: reading the
//! folders, the output folder (never a shard folder; another run's results refused unless
//! `--force`; its lock held while writing) and the files, each written atomically.

use std::path::{Path, PathBuf};
use vp2p_core::names::Shown;

use anyhow::{bail, Result};
use vp2p_core::benchmark::{self, csv, ResumeState, ShardRun};
use vp2p_core::io::file::same_file;

use crate::bench_report::{self, RunInfo};
use crate::{bench_folder, output};

#[derive(clap::Subcommand)]
pub enum BenchCommand {
    /// Merge the shard folders of one run (`vp2p bench --shard K/N`, every K once) into one
    /// folder with the unsharded run's records and summary.
    Merge(MergeArgs),
}

#[derive(clap::Args)]
pub struct MergeArgs {
    /// The shard folders.
    #[arg(required = true, value_name = "DIR")]
    pub dirs: Vec<PathBuf>,
    /// Output folder (not one of the shards').
    #[arg(long)]
    pub out: PathBuf,
    /// Replace the results of another run that the output folder holds.
    #[arg(long)]
    pub force: bool,
    /// Do not write the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
}

/// A shard folder's `run.json` and records.
fn read_shard(dir: &Path) -> Result<ShardRun> {
    if !dir.is_dir() {
        bail!("{}: no such shard folder", dir.shown());
    }
    let run_path = dir.join("run.json");
    if !run_path.is_file() {
        bail!("{}: not a vp2p bench folder (no run.json)", dir.shown());
    }
    let identity = bench_folder::read_identity(&run_path)?;
    let records = ResumeState::read(&dir.join("pairs.csv"))?.records;
    Ok(ShardRun { dir: dir.to_path_buf(), identity, records })
}

pub fn run(args: &MergeArgs) -> Result<()> {
    if let Some(d) = args.dirs.iter().find(|d| same_file(&args.out, d)) {
        bail!(
            "{}: --out names the shard folder {}: refusing to write into an input",
            args.out.shown(),
            d.shown()
        );
    }
    let shards = args.dirs.iter().map(|d| read_shard(d)).collect::<Result<Vec<_>>>()?;
    let merged = benchmark::merge(&shards)?;
    let _lock =
        bench_folder::claim_folder(&args.out, false, args.force, "pass --force to replace it")?;
    let csv_path = args.out.join("pairs.csv");
    let mut text = csv::header();
    merged.records.iter().for_each(|r| text += &csv::to_line(r));
    output::write_file(&csv_path, text.as_bytes())?;
    output::write_file(
        &args.out.join("run.json"),
        (serde_json::to_string_pretty(&merged.identity)? + "\n").as_bytes(),
    )?;
    let id = &merged.identity;
    let info = RunInfo {
        protocol: id.protocol,
        dataset: &id.dataset,
        source: &id.source,
        seed: id.seed,
        cameras: &merged.cameras,
        selected: merged.jobs.len(),
        threads: merged.threads,
        latency: merged.latency,
        solver: &id.solver,
        shard: None,
    };
    let ran = format!("{} shards merged ({} pairs)", shards.len(), merged.jobs.len());
    bench_report::write_reports(
        &args.out,
        &info,
        &merged.records,
        &merged.jobs,
        &merged.labels,
        !args.no_plots,
        vec![csv_path],
        &ran,
    )
}
