//! Reading a user's files within bounds, and writing outputs atomically.
//!
//! Every reader of the data layer (clouds, images, calibrations, models, a bench's records)
//! gets its bytes from [`read_file`]: the path must name a regular file (a FIFO, a device, a
//! socket or a folder is refused before it is opened, so that nothing blocks or reads without
//! end), no larger than the reader's limit. The size is checked before reading, and the read
//! itself stops one byte past the limit, so a file that grows meanwhile (or a `/proc` file,
//! which reports no size) stays bounded too. [`Limits`] holds every bound, in one place.
//!
//! Outputs go through [`write_atomic`]: the bytes are written to a temporary file in the
//! destination's folder, synced, then renamed over the destination, so a reader never sees a
//! half-written file and an interrupted write leaves the previous file whole.

use std::fs::{File, Metadata, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{Error, Result};

/// Bounds on what the readers accept, each checked before the memory it guards is reserved.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Points per cloud (10 million: a 128-beam LiDAR's sweep holds about 0.3 million).
    pub max_cloud_points: u64,
    /// Bytes of a cloud file (2 GiB).
    pub max_cloud_bytes: u64,
    /// Pixels along either side of an image (16,384).
    pub max_image_side: u32,
    /// Pixels of an image in all (2^26, 8192 x 8192).
    pub max_image_pixels: u64,
    /// Bytes of an image file (256 MiB).
    pub max_image_bytes: u64,
    /// Bytes the image decoder may allocate (1 GiB; a 16-bit RGBA image at the pixel limit
    /// takes 512 MiB).
    pub max_image_alloc: u64,
    /// Bytes of a calibration or another text input (16 MiB).
    pub max_text_bytes: u64,
    /// Bytes of a bench's per-pair records, `pairs.csv` (1 GiB).
    pub max_records_bytes: u64,
    /// Bytes of an ONNX model file (2 GiB, protobuf's limit for a model without external data).
    pub max_model_bytes: u64,
}

impl Limits {
    /// The bounds every reader applies unless it is given others.
    pub const DEFAULT: Limits = Limits {
        max_cloud_points: 10_000_000,
        max_cloud_bytes: 2 << 30,
        max_image_side: 16_384,
        max_image_pixels: 1 << 26,
        max_image_bytes: 256 << 20,
        max_image_alloc: 1 << 30,
        max_text_bytes: 16 << 20,
        max_records_bytes: 1 << 30,
        max_model_bytes: 2 << 30,
    };
}

impl Default for Limits {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// What a path that is not a regular file is, in words.
fn kind_of(meta: &Metadata) -> String {
    let ft = meta.file_type();
    if ft.is_dir() {
        return "a folder".into();
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if ft.is_fifo() {
            return "a FIFO".into();
        }
        if ft.is_socket() {
            return "a socket".into();
        }
        if ft.is_block_device() {
            return "a block device".into();
        }
        if ft.is_char_device() {
            return "a character device".into();
        }
    }
    "not a plain file".into()
}

/// The metadata of `path`, which must be a regular file (symbolic links are followed); the
/// file is not opened, so a FIFO cannot block.
pub fn check_regular(path: &Path) -> Result<Metadata> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::NotRegularFile { path: path.to_path_buf(), kind: kind_of(&meta) });
    }
    Ok(meta)
}

/// The whole of the regular file `path`, at most `limit` bytes; `what` says what the file is
/// for, in the error (`"a calibration"`).
pub fn read_file(path: &Path, limit: u64, what: &str) -> Result<Vec<u8>> {
    let too_large =
        |len: u64| Error::TooLarge { path: path.to_path_buf(), len, limit, what: what.to_string() };
    let meta = check_regular(path)?;
    if meta.len() > limit {
        return Err(too_large(meta.len()));
    }
    let mut file = File::open(path).map_err(|e| Error::io(path, e))?;
    // The file that was opened, should the path have changed since.
    let meta = file.metadata().map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::NotRegularFile { path: path.to_path_buf(), kind: kind_of(&meta) });
    }
    if meta.len() > limit {
        return Err(too_large(meta.len()));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    Read::by_ref(&mut file)
        .take(limit.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > limit {
        return Err(too_large(bytes.len() as u64));
    }
    Ok(bytes)
}

/// [`read_file`] as UTF-8 text; text that is not UTF-8 is [`Error::Malformed`].
pub fn read_text(path: &Path, limit: u64, what: &str) -> Result<String> {
    String::from_utf8(read_file(path, limit, what)?).map_err(|e| Error::Malformed {
        path: path.to_path_buf(),
        line: 0,
        what: format!("not UTF-8 text (at byte {})", e.utf8_error().valid_up_to()),
    })
}

/// Writes `bytes` to `path` atomically: to a temporary file beside it (`.NAME.tmp-PID-N`),
/// synced, then renamed over `path`. On failure the temporary file is removed and `path` is
/// as it was. The folder must exist.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let fail = |source: std::io::Error| Error::Write { path: path.to_path_buf(), source };
    let name = path.file_name().ok_or_else(|| {
        fail(std::io::Error::new(std::io::ErrorKind::InvalidInput, "the path names no file"))
    })?;
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let tmp =
        dir.join(temp_name(name, std::process::id(), COUNTER.fetch_add(1, Ordering::Relaxed)));
    let written = (|| {
        let mut f = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    written.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        fail(e)
    })
}

/// The most bytes of an output's name its temporary name keeps: with `.`, `.tmp-`, a process
/// id and a counter it stays within the 255 bytes a file name may have (NAME_MAX), so that an
/// output of a legal 255-byte name can be written.
const TEMP_NAME_KEEP: usize = 200;

/// `.NAME.tmp-PID-N` for an output named `name`, `NAME` cut to [`TEMP_NAME_KEEP`] bytes.
fn temp_name(name: &std::ffi::OsStr, pid: u32, n: u64) -> std::ffi::OsString {
    #[cfg(unix)]
    let kept = {
        use std::os::unix::ffi::OsStrExt;
        let b = name.as_bytes();
        std::ffi::OsStr::from_bytes(&b[..b.len().min(TEMP_NAME_KEEP)]).to_os_string()
    };
    #[cfg(not(unix))]
    let kept = std::ffi::OsString::from(
        name.to_string_lossy().chars().take(TEMP_NAME_KEEP / 4).collect::<String>(),
    );
    let mut t = std::ffi::OsString::from(".");
    t.push(kept);
    t.push(format!(".tmp-{pid}-{n}"));
    t
}

/// Refuses a symbolic link at `path`, where an output is about to be opened in place (not
/// replaced by a rename): written through, a link would land outside the chosen output.
pub fn refuse_link(path: &Path) -> Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => Err(Error::Write {
            path: path.to_path_buf(),
            source: std::io::Error::other("it is a symbolic link: refusing to write through it"),
        }),
        _ => Ok(()),
    }
}

/// Opens the existing file `path` for appending, never through a symbolic link.
pub fn open_append(path: &Path) -> Result<std::fs::File> {
    refuse_link(path)?;
    OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(|e| Error::Write { path: path.to_path_buf(), source: e })
}

/// Creates `path` empty (a regular file there is replaced), never through a symbolic link:
/// the file is created anew (`O_EXCL`), which no link can redirect.
pub fn create_fresh(path: &Path) -> Result<std::fs::File> {
    refuse_link(path)?;
    let fail = |e| Error::Write { path: path.to_path_buf(), source: e };
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(fail(e)),
        _ => {}
    }
    OpenOptions::new().write(true).create_new(true).open(path).map_err(fail)
}

/// `ELOOP`: too many levels of symbolic links (Linux, and the BSDs' 62).
#[cfg(target_os = "linux")]
const ELOOP: i32 = 40;
#[cfg(not(target_os = "linux"))]
const ELOOP: i32 = 62;

/// Creates the folder `path` (and its parents); a path that exists but is no folder, a
/// symbolic link loop among them, is named as such (not "File exists").
pub fn create_folder(path: &Path) -> Result<()> {
    let fail = |what: String| Error::Write {
        path: path.to_path_buf(),
        source: std::io::Error::other(what),
    };
    match std::fs::create_dir_all(path) {
        Ok(()) => Ok(()),
        Err(e) => match (std::fs::symlink_metadata(path), std::fs::metadata(path)) {
            (Ok(l), Err(m)) if l.file_type().is_symlink() => {
                Err(fail(if m.raw_os_error() == Some(ELOOP) {
                    "a symbolic link loop, not a folder".into()
                } else {
                    format!("a symbolic link to nothing usable ({m}), not a folder")
                }))
            }
            (_, Ok(m)) if !m.is_dir() => Err(fail(format!(
                "{}, not a folder",
                if m.is_file() { "a file".into() } else { kind_of(&m) }
            ))),
            _ => Err(fail(format!("cannot create the folder: {e}"))),
        },
    }
}

/// `path` made absolute with its symbolic links resolved: the file's own canonical path when
/// it exists, else its folder's joined with its name (else `path` made absolute).
pub fn resolved(path: &Path) -> PathBuf {
    if let Ok(p) = std::fs::canonicalize(path) {
        return p;
    }
    if let (Some(dir), Some(name)) = (path.parent(), path.file_name()) {
        let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
        if let Ok(d) = std::fs::canonicalize(dir) {
            return d.join(name);
        }
    }
    std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf())
}

/// Whether two paths name the same file: the same resolved path, or (on Unix) the same device
/// and inode (hard links).
pub fn same_file(a: &Path, b: &Path) -> bool {
    if resolved(a) == resolved(b) {
        return true;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if let (Ok(x), Ok(y)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            return x.dev() == y.dev() && x.ino() == y.ino();
        }
    }
    false
}

/// A fresh, empty folder `vp2p-<prefix>-<pid>-<name>` in the temporary directory, for unit tests.
#[cfg(test)]
pub(crate) fn test_dir(prefix: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vp2p-{prefix}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp_dir(name: &str) -> PathBuf {
        test_dir("file", name)
    }

    #[test]
    fn reads_regular_files_within_the_limit_only() {
        let d = tmp_dir("read");
        let p = d.join("a.txt");
        std::fs::write(&p, b"0123456789").unwrap();
        assert_eq!(read_file(&p, 10, "a test").unwrap(), b"0123456789");
        assert_eq!(read_text(&p, 10, "a test").unwrap(), "0123456789");
        let e = read_file(&p, 9, "a calibration").unwrap_err();
        assert!(matches!(e, Error::TooLarge { len: 10, limit: 9, .. }), "{e}");
        assert!(
            e.to_string().contains("a.txt: too large: 10 bytes")
                && e.to_string().contains("a calibration"),
            "{e}"
        );
        let e = read_file(&d, 100, "a test").unwrap_err();
        assert!(matches!(&e, Error::NotRegularFile { kind, .. } if kind == "a folder"), "{e}");
        assert!(matches!(read_file(&d.join("missing"), 100, "a test"), Err(Error::Io { .. })));
        std::fs::write(&p, [0xff, 0xfe]).unwrap();
        assert!(matches!(read_text(&p, 10, "a test"), Err(Error::Malformed { .. })));
        std::fs::remove_dir_all(&d).ok();
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn devices_fifos_and_endless_files_are_refused_without_blocking() {
        let d = tmp_dir("special");
        let fifo = d.join("fifo");
        let made = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .map(|s| s.success())
            .unwrap_or(false);
        if made {
            let e = read_file(&fifo, 100, "a test").unwrap_err();
            assert!(e.to_string().contains("not a regular file (a FIFO)"), "{e}");
        }
        let e = read_file(Path::new("/dev/zero"), 100, "a test").unwrap_err();
        assert!(
            e.to_string().contains("/dev/zero: not a regular file (a character device)"),
            "{e}"
        );
        // A regular file that reports no size and reads on: stopped at the limit.
        if Path::new("/proc/self/status").is_file() {
            assert!(matches!(
                read_file(Path::new("/proc/self/status"), 10, "a test"),
                Err(Error::TooLarge { len: 11, .. })
            ));
        }
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn atomic_writes_replace_whole_files_and_leave_nothing_behind() {
        let d = tmp_dir("write");
        let p = d.join("out.json");
        write_atomic(&p, b"first").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        // A destination that is a folder: an error, the folder untouched, no temporary left.
        let sub = d.join("sub");
        std::fs::create_dir_all(&sub).unwrap();
        assert!(matches!(write_atomic(&sub, b"x"), Err(Error::Write { .. })));
        assert!(matches!(
            write_atomic(&d.join("no-such-folder/x.json"), b"x"),
            Err(Error::Write { .. })
        ));
        let names: Vec<String> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names.len(), 2, "{names:?}");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn a_255_byte_output_name_is_written_its_temporary_name_is_shorter() {
        let d = tmp_dir("long-name");
        let name = "n".repeat(250) + ".json";
        assert_eq!(name.len(), 255);
        write_atomic(&d.join(&name), b"x").unwrap();
        assert_eq!(std::fs::read(d.join(&name)).unwrap(), b"x");
        assert!(temp_name(std::ffi::OsStr::new(&name), u32::MAX, u64::MAX).len() <= 255);
        std::fs::remove_dir_all(&d).ok();
    }

    #[cfg(unix)]
    #[test]
    fn symlink_loops_and_links_are_named_never_written_through() {
        let d = tmp_dir("links");
        let looped = d.join("loop");
        std::os::unix::fs::symlink(&looped, &looped).unwrap();
        let e = create_folder(&looped).unwrap_err().to_string();
        assert!(e.contains("symbolic link loop") && !e.contains("File exists"), "{e}");
        let e = create_folder(&looped.join("sub")).unwrap_err().to_string();
        assert!(!e.contains("File exists"), "{e}");
        std::fs::write(d.join("file"), b"x").unwrap();
        let e = create_folder(&d.join("file")).unwrap_err().to_string();
        assert!(e.contains("a file, not a folder"), "{e}");
        // A link (even a dangling one) where a file is created or appended to: refused, its
        // target untouched.
        let target = d.join("elsewhere.csv");
        std::fs::write(&target, b"keep").unwrap();
        let link = d.join("pairs.csv");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        assert!(open_append(&link).unwrap_err().to_string().contains("symbolic link"));
        assert!(create_fresh(&link).unwrap_err().to_string().contains("symbolic link"));
        let dangling = d.join("dangling.csv");
        std::os::unix::fs::symlink(d.join("nowhere.csv"), &dangling).unwrap();
        assert!(create_fresh(&dangling).is_err());
        assert!(!d.join("nowhere.csv").exists());
        assert_eq!(std::fs::read(&target).unwrap(), b"keep");
        // A regular file is replaced.
        std::fs::write(d.join("plain.csv"), b"old").unwrap();
        create_fresh(&d.join("plain.csv")).unwrap();
        assert_eq!(std::fs::read(d.join("plain.csv")).unwrap(), b"");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn same_file_sees_through_dots_links_and_missing_outputs() {
        let d = tmp_dir("same");
        let a = d.join("a.png");
        std::fs::write(&a, b"x").unwrap();
        std::fs::create_dir_all(d.join("sub")).unwrap();
        assert!(same_file(&a, &d.join("sub/../a.png")));
        assert!(!same_file(&a, &d.join("b.png")));
        assert!(
            same_file(&d.join("new.json"), &d.join("sub/../new.json")),
            "two outputs yet to be written"
        );
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(&a, d.join("link.png")).unwrap();
            assert!(same_file(&a, &d.join("link.png")));
            std::fs::hard_link(&a, d.join("hard.png")).unwrap();
            assert!(same_file(&a, &d.join("hard.png")));
        }
        std::fs::remove_dir_all(&d).ok();
    }
}
