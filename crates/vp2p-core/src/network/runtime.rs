//! Finding and loading ONNX Runtime's shared library (ort's `load-dynamic`), once per process.
//!
//! **Search order** ([`locate_library`]):
//! 1. `ORT_DYLIB_PATH`, when set (it must name a file);
//! 2. beside the executable: `libonnxruntime.so` or the newest `libonnxruntime.so.1.*` in the
//!    executable's folder, and in its parent when that folder is `deps` or `examples` (test and
//!    example binaries of a cargo target folder), and in `../lib` when that folder is a `bin`
//!    (an installed `PREFIX/bin/vp2p` with `PREFIX/lib/libonnxruntime.so.*`, as `make install`
//!    lays them out);
//! 3. the project's environments, in every ancestor of the executable's folder and of the
//!    working directory, in this order: `target/ort/onnxruntime/capi/` (a wheel unpacked with
//!    `pip install --target target/ort`) and `.venv/lib/python3*/site-packages/onnxruntime/capi/`
//!    (the project's environment, where `make ort` installs the wheel).
//!
//! Otherwise [`Error::Runtime`] says where it looked and how to install the library. The
//! library must be ONNX Runtime 1.31 or newer (ort 2.0.0-rc.15's API 31).
//!
//! **Telemetry.** Since 1.29, ONNX Runtime on Linux and macOS has a telemetry provider (1DS)
//! that, when its environment is created, writes a persistent device id and an event cache
//! under `~/.cache/Microsoft/DeveloperTools/.onnxruntime/` (`deviceid`, `onnxruntime.db`) and
//! uploads a `ProcessInfo` event. The API's switch (`DisableTelemetryEvents`, ort's
//! `with_telemetry(false)`) takes the environment it disables, so it only comes after all of
//! that. The provider's only full opt-out is the environment variable
//! `ORT_DISABLE_TELEMETRY=1`, read once when the library initialises: [`disable_telemetry`]
//! sets it (the CLI first thing in `main`, [`environment`] again before it loads the library),
//! so that loading a model writes nothing outside the chosen outputs.

use crate::names::Shown;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::error::{Error, Result};

/// The version `make ort` installs.
pub const ORT_VERSION: &str = "1.31.1";

/// How to install the library, for error messages.
pub fn install_hint() -> String {
    format!(
        "install it with `make ort` (in the vp2p repository), or `pip install onnxruntime=={ORT_VERSION}` and set \
         ORT_DYLIB_PATH to its onnxruntime/capi/libonnxruntime.so.{ORT_VERSION}"
    )
}

/// The ONNX Runtime library files in `dir`: `libonnxruntime.so` first, then versioned names,
/// newest first.
fn libraries_in(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
    let mut found: Vec<(Vec<u32>, PathBuf)> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let rest = name.strip_prefix("libonnxruntime.so")?;
            let version: Option<Vec<u32>> = if rest.is_empty() {
                Some(vec![u32::MAX])
            } else {
                rest.strip_prefix('.')?.split('.').map(|p| p.parse().ok()).collect()
            };
            let path = e.path();
            (version.is_some() && path.is_file()).then(|| (version.unwrap_or_default(), path))
        })
        .collect();
    found.sort_by(|a, b| b.0.cmp(&a.0));
    found.into_iter().map(|(_, p)| p).collect()
}

/// `python3*/site-packages/onnxruntime/capi` folders under a virtual environment's `lib/`.
fn venv_capi_dirs(venv: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(venv.join("lib")) else { return Vec::new() };
    let mut dirs: Vec<PathBuf> = entries
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_str().is_some_and(|n| n.starts_with("python3")))
        .map(|e| e.path().join("site-packages/onnxruntime/capi"))
        .filter(|d| d.is_dir())
        .collect();
    dirs.sort();
    dirs.reverse();
    dirs
}

/// The folders searched, in order (module header, steps 2 and 3).
pub fn search_dirs() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    let exe_dir = std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf));
    if let Some(d) = &exe_dir {
        dirs.push(d.clone());
        if d.file_name().is_some_and(|n| n == "deps" || n == "examples") {
            if let Some(p) = d.parent() {
                dirs.push(p.to_path_buf());
            }
        }
        if d.file_name().is_some_and(|n| n == "bin") {
            if let Some(p) = d.parent() {
                dirs.push(p.join("lib"));
            }
        }
    }
    let mut roots: Vec<PathBuf> = Vec::new();
    for start in exe_dir.into_iter().chain(std::env::current_dir().ok()) {
        for a in start.ancestors() {
            if !roots.iter().any(|r| r == a) {
                roots.push(a.to_path_buf());
            }
        }
    }
    for r in &roots {
        dirs.push(r.join("target/ort/onnxruntime/capi"));
        dirs.extend(venv_capi_dirs(&r.join(".venv")));
    }
    dirs
}

/// The library to load (module header), or an error saying where it looked.
pub fn locate_library() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(Error::Runtime {
                what: format!("ORT_DYLIB_PATH={} is not a file; {}", p.shown(), install_hint()),
            })
        };
    }
    let dirs = search_dirs();
    for d in &dirs {
        if let Some(lib) = libraries_in(d).into_iter().next() {
            return Ok(lib);
        }
    }
    Err(Error::Runtime {
        what: format!(
            "the shared library libonnxruntime.so was not found (ORT_DYLIB_PATH is unset; looked beside the executable, \
             in target/ort and in .venv); {}",
            install_hint()
        ),
    })
}

/// The environment variable ONNX Runtime's POSIX telemetry provider reads before it writes
/// or sends anything (see the module docs).
pub const TELEMETRY_OPT_OUT: &str = "ORT_DISABLE_TELEMETRY";

/// Sets [`TELEMETRY_OPT_OUT`] to `1` for this process unless it is set already. Call it
/// before other threads run (it changes the process's environment); [`environment`] calls it
/// too, before it loads the library.
pub fn disable_telemetry() {
    if std::env::var_os(TELEMETRY_OPT_OUT).is_none() {
        std::env::set_var(TELEMETRY_OPT_OUT, "1");
    }
}

static ENVIRONMENT: OnceLock<
    std::result::Result<(PathBuf, ort::environment::Environment), String>,
> = OnceLock::new();

/// Loads the library (first call) and returns the process's ONNX Runtime environment and the
/// library's path.
pub fn environment() -> Result<(&'static Path, &'static ort::environment::Environment)> {
    let entry = ENVIRONMENT.get_or_init(|| {
        disable_telemetry();
        let path = locate_library().map_err(|e| match e {
            Error::Runtime { what } => what,
            other => other.to_string(),
        })?;
        let builder = ort::init_from(&path)
            .map_err(|e| format!("{}: cannot load: {e}; {}", path.shown(), install_hint()))?;
        let env = builder
            .with_name("vp2p")
            .with_telemetry(false)
            .build()
            .map_err(|e| format!("{}: cannot start: {e}", path.shown()))?;
        Ok((path, env))
    });
    match entry {
        Ok((p, env)) => Ok((p.as_path(), env)),
        Err(what) => Err(Error::Runtime { what: what.clone() }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn picks_the_plain_name_then_the_newest_version() {
        let d = std::env::temp_dir().join(format!("vp2p-ort-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        for n in [
            "libonnxruntime.so.1.9.0",
            "libonnxruntime.so.1.31.1",
            "libonnxruntime.so.1.31.1.bak",
            "libonnxruntime_providers_shared.so",
        ] {
            std::fs::write(d.join(n), b"").unwrap();
        }
        assert_eq!(
            libraries_in(&d),
            vec![d.join("libonnxruntime.so.1.31.1"), d.join("libonnxruntime.so.1.9.0")]
        );
        std::fs::write(d.join("libonnxruntime.so"), b"").unwrap();
        assert_eq!(libraries_in(&d)[0], d.join("libonnxruntime.so"));
        std::fs::remove_dir_all(&d).ok();
        assert!(install_hint().contains("make ort") && install_hint().contains("ORT_DYLIB_PATH"));
    }
}
