//! Which model a command uses: `--model FILE`, or the default model built into the binary
//! (`models/vp2p-small.onnx` at build time, see build.rs).

use std::path::Path;
use vp2p_core::names::Shown;

use anyhow::{bail, Result};
use vp2p_core::network::{Model, ModelOptions, EMBEDDED_MODEL_NAME};

#[cfg(vp2p_default_model)]
static DEFAULT_MODEL: Option<&[u8]> = Some(include_bytes!(env!("VP2P_DEFAULT_MODEL")));
#[cfg(not(vp2p_default_model))]
static DEFAULT_MODEL: Option<&[u8]> = None;

/// Loads `path`, or the built-in default model when `path` is `None`; `threads` sets ONNX
/// Runtime's intra-op threads.
pub fn load_model(path: Option<&Path>, threads: Option<usize>) -> Result<Model> {
    let opts = ModelOptions { threads };
    match (path, DEFAULT_MODEL) {
        (Some(p), _) => {
            if !p.exists() {
                bail!("{}: no such model file", p.shown());
            }
            Ok(Model::load_with(p, &opts)?)
        }
        (None, Some(bytes)) => Ok(Model::from_bytes_with(bytes, Path::new(EMBEDDED_MODEL_NAME), &opts)?),
        (None, None) => bail!("no default model was built in (models/vp2p-small.onnx was absent at build time); pass --model FILE.onnx"),
    }
}

/// The most threads a command takes: four per core, at least 8 and at most 256. More only
/// adds start-up time and contention (thousands of threads make ONNX Runtime and the pools
/// crawl).
pub fn max_threads() -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    cores.saturating_mul(4).clamp(8, 256)
}

/// `--threads` as the commands take it: 0 is refused, more than [`max_threads`] is capped to
/// it with a one-line warning.
pub fn thread_count(threads: Option<usize>) -> Result<Option<usize>> {
    let max = max_threads();
    match threads {
        Some(0) => bail!("--threads 0: at least 1 thread is needed"),
        Some(t) if t > max => {
            eline!("warning: --threads {t} is more than this machine can use: capped to {max} (4 per core, at most 256)");
            Ok(Some(max))
        }
        t => Ok(t),
    }
}

/// Sizes rayon's global pool (plan, matcher, normals) like ONNX Runtime's: `threads` (checked
/// by [`thread_count`] first) or all cores. Only the first call of a process takes effect.
pub fn init_threads(threads: Option<usize>) -> Result<()> {
    if let Some(t) = threads {
        if t == 0 {
            bail!("--threads must be at least 1");
        }
        let _ = rayon::ThreadPoolBuilder::new().num_threads(t).build_global();
    }
    Ok(())
}
