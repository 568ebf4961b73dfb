//! `vp2p demo [--out DIR]`: one synthetic KITTI-like frame (vp2p-synth), registered with the
//! default model; prints the errors against the simulator's ground truth and writes the
//! overlay (estimate above ground truth) and the JSON into DIR.

use std::path::PathBuf;
use vp2p_core::names::Shown;

use anyhow::Result;
use vp2p_core::io::Frame;

use crate::cmd_register::PipelineArgs;
use crate::registration_report as report;

#[derive(clap::Args)]
pub struct DemoArgs {
    /// Folder for overlay.png and registration.json.
    #[arg(long, default_value = "target/demo")]
    pub out: PathBuf,
    /// Seed of the synthetic street.
    #[arg(long, default_value_t = 1)]
    pub scene_seed: u64,
    #[command(flatten)]
    pub pipeline: PipelineArgs,
}

/// Frame 0 of a synthetic street (camera 2), as the KITTI odometry reader would load it.
fn synthetic_frame(seed: u64) -> Frame {
    let params = vp2p_synth::SynthOptions::default();
    let street = vp2p_synth::Street::new(&params.scene, seed, "demo", 1);
    let (image_path, cloud_path) = (
        format!("synthetic street {seed}, image_2/000000"),
        format!("synthetic street {seed}, velodyne/000000"),
    );
    Frame {
        image_path: PathBuf::from(image_path),
        cloud_path: PathBuf::from(cloud_path),
        ..vp2p_synth::generate_core_frame(&street, &params, 0, 2)
    }
}

pub fn run(args: &DemoArgs) -> Result<()> {
    if let Some(m) = &args.pipeline.model {
        let outputs = [
            ("the overlay", args.out.join("overlay.png")),
            ("the JSON", args.out.join("registration.json")),
        ];
        crate::output::check_outputs(
            &outputs.iter().map(|(w, p)| (*w, p.as_path())).collect::<Vec<_>>(),
            &[("the model", m)],
        )?;
    }
    // The synthetic rig's LiDAR points as KITTI's: x forward, y left, z up.
    let axes = args.pipeline.lidar_axes.unwrap_or(crate::cmd_register::Axes::ForwardLeftUp);
    let mut registrar = args.pipeline.registrar(axes)?;
    if args.pipeline.ground_plane.is_none() && registrar.settings().ground.level {
        // A synthetic frame levels onto the synthetic rig's ground, whatever rig the model records.
        let target = vp2p_synth::rig_ground_plane(&vp2p_synth::SynthOptions::default());
        let opts =
            vp2p_core::RegisterOptions { ground_target: target, ..registrar.options().clone() };
        registrar = registrar.with_options(opts);
    }
    let frame = synthetic_frame(args.scene_seed);
    crate::output::print(&format!(
        "synthetic frame: {}x{} image, {} LiDAR points (street seed {})\n",
        frame.image.width(),
        frame.image.height(),
        frame.cloud.len(),
        args.scene_seed
    ))?;
    let reg = report::registration_of(registrar.register_frame(&frame)?, || {
        format!("registering the synthetic frame (street seed {})", args.scene_seed)
    })?;
    crate::output::print(&report::to_text(&reg, &frame, registrar.settings()))?;
    if let Some(w) = report::support_warning(&reg) {
        eline!("{w}");
    }
    let overlay = args.out.join("overlay.png");
    let json = args.out.join("registration.json");
    let panels =
        report::write_overlay(&overlay, &reg.cam_from_lidar, report::ESTIMATE_TITLE, &frame)?;
    report::write_json(
        &json,
        &report::to_json(&reg, &frame, &args.pipeline.model_name(), registrar.settings()),
    )?;
    crate::output::print(&format!("wrote {} ({panels}) and {}\n", overlay.shown(), json.shown()))?;
    Ok(())
}
