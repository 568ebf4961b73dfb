//! The calibration benchmark's output folder: `run.json` (the run's settings) and
//! `results.csv` (one row per run, streamed), fresh or resumed.
//!
//! A fresh run needs an empty or new folder (or `--force`). `--resume` goes on in a folder
//! whose `run.json` holds the same settings: the complete rows of its `results.csv` are kept
//! (a last row cut short by an interrupted run is dropped), and the runs they record are not
//! run again. Each row is flushed as it is written, so an interrupted run loses at most the
//! run in progress.

use std::collections::BTreeSet;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde_json::Value;
use vp2p_core::names::Shown;

/// The CSV's header.
pub const HEADER: &str =
    "camera,level_deg,level_m,seed,frames,start_rre_deg,start_rte_m,rre_deg,rte_m,score,seconds";
const FIELDS: usize = 11;
/// A results file larger than this is not one of ours.
const MAX_CSV_BYTES: u64 = 256 << 20;

/// What identifies one run: camera, level (`10`, `0.5`, or `network` twice), seed, frames.
pub type RunKey = (String, String, String, u64, usize);

/// One recorded run, as the summary reads it.
#[derive(Clone, Debug)]
pub struct Recorded {
    pub key: RunKey,
    pub rre: f64,
    pub rte: f64,
    pub secs: f64,
}

/// The open results file and what it already holds.
pub struct BenchLog {
    path: PathBuf,
    file: std::fs::File,
    done: BTreeSet<RunKey>,
    pub previous: Vec<Recorded>,
}

fn key_of(fields: &[&str]) -> Option<RunKey> {
    Some((
        fields[0].to_string(),
        fields[1].to_string(),
        fields[2].to_string(),
        fields[3].parse().ok()?,
        fields[4].parse().ok()?,
    ))
}

impl BenchLog {
    /// Claims `out` for a run with `settings` (module header).
    pub fn open(out: &Path, settings: &Value, resume: bool, force: bool) -> Result<Self> {
        let run_json = out.join("run.json");
        let path = out.join("results.csv");
        if resume {
            let text = std::fs::read_to_string(&run_json).with_context(|| {
                format!("{}: no run to resume (run.json is missing or unreadable)", out.shown())
            })?;
            let theirs: Value = serde_json::from_str(&text)
                .with_context(|| format!("{}: not a benchmark's run.json", run_json.shown()))?;
            if &theirs != settings {
                bail!(
                    "{}: its run was made with other settings ({}); resume it with the same ones, or choose another --out",
                    run_json.shown(),
                    theirs
                );
            }
            let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
            if size > MAX_CSV_BYTES {
                bail!("{}: {size} bytes, more than a benchmark writes", path.shown());
            }
            let text = match std::fs::read(&path) {
                Ok(b) => {
                    String::from_utf8(b).with_context(|| format!("{}: not UTF-8", path.shown()))?
                }
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
                Err(e) => return Err(e).with_context(|| format!("{}: cannot read", path.shown())),
            };
            let mut kept = vec![HEADER.to_string()];
            let mut previous = Vec::new();
            let mut done = BTreeSet::new();
            let complete = match text.rfind('\n') {
                Some(i) => &text[..i],
                None => "",
            };
            for (n, line) in complete.lines().enumerate() {
                if n == 0 {
                    if line != HEADER {
                        bail!(
                            "{}: not a calibration benchmark's results (header {line:?})",
                            path.shown()
                        );
                    }
                    continue;
                }
                let fields: Vec<&str> = line.split(',').collect();
                let Some(key) = (fields.len() == FIELDS).then(|| key_of(&fields)).flatten() else {
                    bail!("{}: line {}: not a result row: {line:?}", path.shown(), n + 1);
                };
                let num = |i: usize| fields[i].parse::<f64>().unwrap_or(f64::NAN);
                if done.insert(key.clone()) {
                    previous.push(Recorded { key, rre: num(7), rte: num(8), secs: num(10) });
                    kept.push(line.to_string());
                }
            }
            let mut file = std::fs::File::create(&path)
                .with_context(|| format!("{}: cannot rewrite", path.shown()))?;
            writeln!(file, "{}", kept.join("\n"))?;
            file.flush()?;
            return Ok(Self { path, file, done, previous });
        }
        crate::cmd_calibrate::create_out(out, force)?;
        crate::output::write_file(
            &run_json,
            (serde_json::to_string_pretty(settings)? + "\n").as_bytes(),
        )?;
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .open(&path)
            .with_context(|| format!("{}: cannot create", path.shown()))?;
        writeln!(file, "{HEADER}")?;
        Ok(Self { path, file, done: BTreeSet::new(), previous: Vec::new() })
    }

    /// Whether the run `key` is recorded already.
    pub fn has(&self, key: &RunKey) -> bool {
        self.done.contains(key)
    }

    /// Appends one row (its fields after the key), flushed.
    pub fn write(&mut self, key: &RunKey, rest: &str) -> Result<()> {
        writeln!(self.file, "{},{},{},{},{},{rest}", key.0, key.1, key.2, key.3, key.4)
            .and_then(|_| self.file.flush())
            .with_context(|| format!("{}: cannot write", self.path.shown()))?;
        self.done.insert(key.clone());
        Ok(())
    }
}
