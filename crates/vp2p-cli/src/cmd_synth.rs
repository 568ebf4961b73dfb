//! `vp2p synth --out DIR --frames N --seed S [--sequence NN]`: writes a synthetic sequence in
//! the KITTI odometry layout (`DIR/sequences/NN/...`, `DIR/poses/NN.txt`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};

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
    /// Domain randomisation, for training data: each street draws how green it is (groves
    /// instead of buildings, more street trees) and how densely cars are parked.
    #[arg(long)]
    pub randomise: bool,
}

pub fn run(args: &SynthArgs) -> Result<()> {
    let mut params = vp2p_synth::SynthParams { image_3: args.image_3, ..Default::default() };
    params.scene.randomise = args.randomise;
    let bar = ProgressBar::new(args.frames as u64);
    bar.set_style(
        ProgressStyle::with_template("{spinner} synth {bar:30} {pos}/{len} frames [{elapsed_precise} < {eta_precise}]")
            .expect("a valid progress template"),
    );
    let start = Instant::now();
    let summary = vp2p_synth::with_threads(args.threads, || {
        vp2p_synth::write_sequence_with(&params, &args.out, &args.sequence, args.frames, args.seed, |done| bar.set_position(done as u64))
    })?
    .with_context(|| format!("writing synthetic sequence {} under {}", args.sequence, args.out.display()))?;
    bar.finish_and_clear();
    crate::output::print(&format!(
        "wrote {} frames ({} points) to {} in {:.1} s\n",
        summary.frames,
        summary.points,
        summary.dir.display(),
        start.elapsed().as_secs_f64()
    ));
    Ok(())
}
