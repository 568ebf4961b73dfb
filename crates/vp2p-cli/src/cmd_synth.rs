//! `vp2p synth --out DIR --frames N --seed S [--sequence NN]`: writes a synthetic sequence in
//! the KITTI odometry layout (`DIR/sequences/NN/...`, `DIR/poses/NN.txt`).
//!
//! The rules of `vp2p bench`'s output folder: the folder is locked while it is written (a
//! second run into it is refused, naming the holder); a sequence already there is refused
//! unless `--force` replaces it (a second run with fewer frames would leave the first run's
//! frames mixed in); nothing is written through a symbolic link (the files are written
//! atomically, replacing a link; `sequences/` and `poses/` may not be links).

use std::path::{Path, PathBuf};
use std::time::Instant;
use vp2p_core::names::Shown;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use vp2p_core::benchmark::lock::RunLock;
use vp2p_core::io::file::{create_folder, refuse_link};

#[derive(clap::Args)]
pub struct SynthArgs {
    /// Root folder of the dataset to write (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of frames (10 Hz), at most 100,000.
    #[arg(long, default_value_t = 10, allow_negative_numbers = true, value_parser = crate::option_ranges::sequence_frames)]
    pub frames: usize,
    /// Seed of the scene; the same seed writes byte-identical files.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sequence name (the folder under `sequences/`).
    #[arg(long, default_value = "00")]
    pub sequence: String,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Also render the right colour camera (`image_3`, P3).
    #[arg(long)]
    pub image_3: bool,
    /// Cameras of this many times KITTI's focal length, at as many times its resolution (the
    /// same view; 2: 2484 x 750, fx 1443 px): another rig's camera, for measuring what a focal
    /// length the network was not trained on does.
    #[arg(long, default_value_t = 1.0, value_parser = crate::option_ranges::focal_scale)]
    pub focal_scale: f64,
    /// Domain randomisation, for training data: each street draws how green it is (groves
    /// instead of buildings, more street trees) and how densely cars are parked.
    #[arg(long)]
    pub randomise: bool,
    /// Replace the sequence when the folder holds it already (its frames, calibration and
    /// poses are removed first).
    #[arg(long)]
    pub force: bool,
}

/// What a sequence `seq` of the dataset at `out` consists of: its folder and its poses.
fn sequence_paths(out: &Path, seq: &str) -> [PathBuf; 2] {
    [out.join("sequences").join(seq), out.join("poses").join(format!("{seq}.txt"))]
}

/// Takes the dataset folder: created and locked; the sequence refused when it is there already,
/// or removed (`force`); `sequences/` and `poses/` refused when they are links.
fn claim_dataset(out: &Path, seq: &str, force: bool) -> Result<RunLock> {
    // Checked before the name is joined to any path (`..` would name a folder elsewhere).
    if seq.is_empty() || !seq.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
        bail!(
            "--sequence {}: a sequence name is letters, digits, '-' or '_'",
            vp2p_core::names::shown_text(seq)
        );
    }
    create_folder(out)?;
    let lock = RunLock::acquire(out)?;
    if let Some(stale) = lock.replaced() {
        eline!(
            "note: {}: took over a stale lock (process {} is no longer running)",
            lock.path().shown(),
            stale.pid
        );
    }
    for d in ["sequences", "poses"] {
        refuse_link(&out.join(d))?;
    }
    let present: Vec<PathBuf> =
        sequence_paths(out, seq).into_iter().filter(|p| p.symlink_metadata().is_ok()).collect();
    if !present.is_empty() && !force {
        let names: Vec<String> = present.iter().map(|p| p.shown().to_string()).collect();
        bail!("{}: holds sequence {seq} already ({}): pass --force to replace it, or choose another --sequence or --out", out.shown(), names.join(", "));
    }
    for p in present {
        let is_dir = p.symlink_metadata().is_ok_and(|m| m.is_dir());
        if is_dir { std::fs::remove_dir_all(&p) } else { std::fs::remove_file(&p) }
            .with_context(|| format!("{}: cannot remove the previous sequence", p.shown()))?;
    }
    Ok(lock)
}

pub fn run(args: &SynthArgs) -> Result<()> {
    let mut params = vp2p_synth::SynthOptions { image_3: args.image_3, ..Default::default() };
    params.scene.randomise = args.randomise;
    params.rig = params.rig.with_focal_scale(args.focal_scale);
    let bar = ProgressBar::new(args.frames as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} synth {bar:30} {pos}/{len} frames [{elapsed_precise} < {eta_precise}]",
        )
        .expect("a valid progress template"),
    );
    let _lock = claim_dataset(&args.out, &args.sequence, args.force)?;
    let start = Instant::now();
    let summary = vp2p_synth::with_threads(args.threads, || {
        vp2p_synth::write_sequence_with(
            &params,
            &args.out,
            &args.sequence,
            args.frames,
            args.seed,
            |done| bar.set_position(done as u64),
        )
    })?
    .with_context(|| {
        format!("writing synthetic sequence {} under {}", args.sequence, args.out.shown())
    })?;
    bar.finish_and_clear();
    crate::output::print(&format!(
        "wrote {} frames ({} points) to {} in {:.1} s\n",
        summary.frames,
        summary.points,
        summary.dir.shown(),
        start.elapsed().as_secs_f64()
    ))?;
    Ok(())
}
