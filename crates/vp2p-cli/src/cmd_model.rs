//! `vp2p model info [--model M] [--json]`: a model's inputs, outputs, inference settings
//! (`vp2p.inference`) and metadata.

use std::fmt::Write as _;
use std::path::PathBuf;
use vp2p_core::names::{path_json, Shown};

use anyhow::Result;
use serde_json::json;

use crate::model_source::load_model;

#[derive(clap::Subcommand)]
pub enum ModelCommand {
    /// Print a model's inputs (name, shape, type), outputs, inference settings and metadata.
    Info(InfoArgs),
}

#[derive(clap::Args)]
pub struct InfoArgs {
    /// ONNX model (default: the model built into the binary).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(cmd: &ModelCommand) -> Result<()> {
    match cmd {
        ModelCommand::Info(args) => info(args),
    }
}

fn info(args: &InfoArgs) -> Result<()> {
    let model = load_model(args.model.as_deref(), Some(1))?;
    let i = model.info();
    let tensors = |ts: &[vp2p_core::network::TensorInfo]| -> Vec<serde_json::Value> {
        ts.iter().map(|t| json!({ "name": t.name, "dtype": t.dtype.to_string(), "shape": t.shape.iter().map(|d| d.to_string()).collect::<Vec<_>>() })).collect()
    };
    let c = model.contract();
    let text = if args.json {
        let v = json!({
            "source": path_json(&i.source), "runtime_library": path_json(&i.runtime_library),
            "inputs": tensors(&i.inputs), "outputs": tensors(&i.outputs),
            "inference": c.inference.to_json(), "metadata": i.metadata,
        });
        serde_json::to_string_pretty(&v)? + "\n"
    } else {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "{}: vp2p model (plan version {}), run by {}",
            i.source.shown(),
            model.contract().plan_version,
            i.runtime_library.shown()
        );
        for (title, ts) in [("inputs", &i.inputs), ("outputs", &i.outputs)] {
            let _ = writeln!(out, "{title} ({}):", ts.len());
            for t in ts {
                let _ =
                    writeln!(out, "  {:<22} {:<8} {}", t.name, t.dtype.to_string(), t.shape_text());
            }
        }
        let p = &c.pair;
        let scaled = if p.focal_px > 0.0 {
            format!(
                "resized by {} or, for a camera more than {:.0} % off its focal length, to a focal length of {:.1} px",
                p.resize_scale,
                vp2p_core::pairs::FOCAL_TOLERANCE * 100.0,
                p.focal_px
            )
        } else {
            format!("resized by {}", p.resize_scale)
        };
        let _ = writeln!(
            out,
            "image: {scaled}, centre crop {} x {}; {} points a scan",
            p.crop_width, p.crop_height, p.num_points
        );
        let _ = writeln!(out, "inference settings (vp2p.inference):");
        for line in c.inference.describe() {
            let _ = writeln!(out, "  {line}");
        }
        let _ = writeln!(out, "metadata:");
        for (k, v) in &i.metadata {
            let v = if v.chars().count() > 160 {
                format!(
                    "{}... ({} characters; --json prints all)",
                    v.chars().take(160).collect::<String>(),
                    v.len()
                )
            } else {
                v.clone()
            };
            let _ = writeln!(out, "  {k}: {v}");
        }
        out
    };
    crate::output::print(&text)?;
    Ok(())
}
