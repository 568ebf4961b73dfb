//! What the commands write: standard output without panicking when the reader goes away
//! (`vp2p ... | head`), and files, written atomically (`vp2p_core::io::write_atomic`) and
//! never over an input.

use std::io::Write;
use std::path::Path;
use vp2p_core::names::Shown;

use anyhow::{bail, Context, Result};
use vp2p_core::io::file::same_file;

/// Prints `text` to stdout; a closed pipe ends the output quietly, any other write error
/// (a full disk, `> /dev/full`, an I/O error) fails the command: a result that was never
/// written is not a success.
pub fn print(text: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|_| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
            Err(anyhow::anyhow!("standard output: cannot write: {e}"))
        }
        _ => Ok(()),
    }
}

/// Refuses outputs that name an input or one another: `outputs` and `inputs` are pairs of
/// what the path is (`--overlay`, `the image`) and the path. Paths are compared resolved
/// (`.`, `..` and links followed; hard links by their inode).
pub fn check_outputs(outputs: &[(&str, &Path)], inputs: &[(&str, &Path)]) -> Result<()> {
    for (i, (flag, out)) in outputs.iter().enumerate() {
        if let Some((what, input)) = inputs.iter().find(|(_, input)| same_file(out, input)) {
            bail!(
                "{}: {flag} names {what} {}: refusing to overwrite an input",
                out.shown(),
                input.shown()
            );
        }
        if let Some((other, _)) = outputs[..i].iter().find(|(_, o)| same_file(out, o)) {
            bail!("{}: {flag} and {other} name the same file", out.shown());
        }
    }
    Ok(())
}

/// Refuses an output path that names no file (`dir/`, `..`, empty): said before any work.
pub fn check_file_name(flag: &str, path: &Path) -> Result<()> {
    let name = path.file_name();
    if name.is_none() || path.as_os_str().as_encoded_bytes().ends_with(b"/") {
        bail!("{flag} {}: names no file", path.shown());
    }
    Ok(())
}

/// Refuses a picture's name whose extension asks for no format this tool writes (`.png`,
/// `.jpg`, `.jpeg`): said before any work, not after the registration.
pub fn check_image_name(flag: &str, path: &Path) -> Result<()> {
    match image::ImageFormat::from_path(path) {
        Ok(image::ImageFormat::Png | image::ImageFormat::Jpeg) => Ok(()),
        _ => bail!("{flag} {}: a picture's name must end in .png, .jpg or .jpeg", path.shown()),
    }
}

/// Writes `bytes` to `path` atomically (a temporary file beside it, then renamed over it),
/// creating its folder first.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        vp2p_core::io::file::create_folder(d)?;
    }
    Ok(vp2p_core::io::write_atomic(path, bytes)?)
}

/// Writes an image in the format its name asks for (`.png`, `.jpg`), atomically.
pub fn write_image(path: &Path, img: &image::RgbImage) -> Result<()> {
    let format = image::ImageFormat::from_path(path)
        .with_context(|| format!("{}: cannot write the image", path.shown()))?;
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), format)
        .with_context(|| format!("{}: cannot encode the image", path.shown()))?;
    write_file(path, &bytes)
}

/// Makes a write past the file-size limit (`ulimit -f`) an error that the checked writes
/// report (EFBIG, "File too large"), instead of the SIGXFSZ that ends the process silently.
pub fn report_file_size_limit() {
    // SIGXFSZ is 25 on these architectures' Linux (not on MIPS or SPARC).
    #[cfg(all(
        target_os = "linux",
        any(
            target_arch = "x86_64",
            target_arch = "x86",
            target_arch = "aarch64",
            target_arch = "arm",
            target_arch = "riscv64"
        )
    ))]
    {
        extern "C" {
            fn signal(signum: i32, handler: usize) -> usize;
        }
        const SIGXFSZ: i32 = 25;
        const SIG_IGN: usize = 1;
        // SAFETY: setting a signal's disposition to "ignore" before any thread starts; no
        // handler code runs.
        unsafe {
            signal(SIGXFSZ, SIG_IGN);
        }
    }
}
