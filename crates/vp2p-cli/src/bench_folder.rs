//! A `vp2p bench` run's output folder: the files a run writes, taking the folder (its lock,
//! another run's results refused or removed) and reading back the run's identity.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use vp2p_core::benchmark::lock::RunLock;
use vp2p_core::benchmark::RunIdentity;
use vp2p_core::names::Shown;

/// The files a run writes into its folder, other than its plots (`errors_*.png`).
pub(crate) const RUN_FILES: [&str; 4] = ["pairs.csv", "run.json", "summary.json", "summary.md"];

/// The results of a run that `out` holds: its files and plots.
fn previous_results(out: &Path) -> Result<Vec<PathBuf>> {
    // A link counts (even a dangling one): it is removed, never written through.
    let mut found: Vec<PathBuf> =
        RUN_FILES.iter().map(|n| out.join(n)).filter(|p| p.symlink_metadata().is_ok()).collect();
    for entry in std::fs::read_dir(out)
        .with_context(|| format!("{}: cannot list the output folder", out.shown()))?
    {
        let path = entry
            .with_context(|| format!("{}: cannot list the output folder", out.shown()))?
            .path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.starts_with("errors_") && name.ends_with(".png") {
            found.push(path);
        }
    }
    Ok(found)
}

/// Takes the output folder: created, its lock taken; another run's results refused (the error
/// ends with `remedy`) or removed (`force`) unless `resume`.
pub(crate) fn claim_folder(out: &Path, resume: bool, force: bool, remedy: &str) -> Result<RunLock> {
    vp2p_core::io::file::create_folder(out)?;
    let lock = RunLock::acquire(out)?;
    if let Some(stale) = lock.replaced() {
        eline!(
            "note: {}: took over a stale lock (process {} is no longer running)",
            lock.path().shown(),
            stale.pid
        );
    }
    if !resume {
        let previous = previous_results(out)?;
        if !previous.is_empty() && !force {
            let names: Vec<String> = previous
                .iter()
                .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
                .collect();
            bail!("{}: holds another run's results ({}): {remedy}", out.shown(), names.join(", "));
        }
        for p in previous {
            std::fs::remove_file(&p)
                .with_context(|| format!("{}: cannot remove the previous run's file", p.shown()))?;
        }
    }
    Ok(lock)
}

/// The identity a run's `run.json` records.
pub(crate) fn read_identity(run_path: &Path) -> Result<RunIdentity> {
    let text = vp2p_core::io::file::read_text(
        run_path,
        vp2p_core::io::Limits::DEFAULT.max_text_bytes,
        "a bench's run file",
    )?;
    serde_json::from_str(&text)
        .with_context(|| format!("{}: not a vp2p bench run file", run_path.shown()))
}
