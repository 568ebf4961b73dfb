//! Paths as text: a path is bytes (on Unix), a message and a JSON field are text.
//!
//! - [`Shown`] (`path.shown()`, in place of `path.shown()`): a path in a message, on one
//!   line and unambiguous: control characters (NUL, line breaks, escapes) written as `\0`,
//!   `\n`, `\u{1b}`..., bytes that are not UTF-8 as `\xFF`, everything else as it is.
//! - [`path_json`]: a path as a JSON string, lossless when the path is UTF-8 (JSON escapes
//!   its control characters itself), the bytes that are not UTF-8 written as `\xFF` otherwise.
//!   Never fails, unlike serde's `Serialize` for paths (which refuses a non-UTF-8 path, a
//!   panic inside `serde_json::json!`).
//! - [`serialize_path`]: the same for `#[serde(serialize_with = ...)]` fields.

use std::ffi::OsStr;
use std::fmt;
use std::path::Path;

/// The bytes of `s` (on Unix, exactly; elsewhere its lossy UTF-8 form).
fn bytes_of(s: &OsStr) -> std::borrow::Cow<'_, [u8]> {
    #[cfg(unix)]
    {
        use std::os::unix::ffi::OsStrExt;
        std::borrow::Cow::Borrowed(s.as_bytes())
    }
    #[cfg(not(unix))]
    {
        std::borrow::Cow::Owned(s.to_string_lossy().into_owned().into_bytes())
    }
}

/// `bytes` as text: valid UTF-8 kept (its control characters escaped when `controls`), every
/// other byte as `\xNN`.
fn escaped(bytes: &[u8], controls: bool) -> String {
    let mut out = String::with_capacity(bytes.len());
    for chunk in bytes.utf8_chunks() {
        for c in chunk.valid().chars() {
            if controls && c.is_control() {
                out.extend(c.escape_default());
            } else {
                out.push(c);
            }
        }
        for b in chunk.invalid() {
            out.push_str(&format!("\\x{b:02X}"));
        }
    }
    out
}

/// A name (a path, a file name, any `OsStr`) in a message: see the module docs.
pub fn shown_name(s: &OsStr) -> String {
    escaped(&bytes_of(s), true)
}

/// Text read from a file or given by a user (a key, a value, a name) in a message: control
/// characters escaped, so that a message stays on one line.
pub fn shown_text(s: &str) -> String {
    escaped(s.as_bytes(), true)
}

/// A path for [`fmt::Display`], escaped as [`shown_name`].
pub struct ShownPath<'a>(&'a OsStr);

impl fmt::Display for ShownPath<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&shown_name(self.0))
    }
}

/// `path.shown()`: the path in a message, one line, unambiguous (see the module docs).
pub trait Shown {
    fn shown(&self) -> ShownPath<'_>;
}

impl<T: AsRef<OsStr> + ?Sized> Shown for T {
    fn shown(&self) -> ShownPath<'_> {
        ShownPath(self.as_ref())
    }
}

/// `path` as a JSON string: lossless when it is UTF-8, its other bytes as `\xNN` otherwise.
pub fn path_text(path: &Path) -> String {
    match path.to_str() {
        Some(s) => s.to_string(),
        None => escaped(&bytes_of(path.as_os_str()), false),
    }
}

/// [`path_text`] as a JSON value.
pub fn path_json(path: &Path) -> serde_json::Value {
    serde_json::Value::String(path_text(path))
}

/// `#[serde(serialize_with = "crate::names::serialize_path")]`: a path field written as
/// [`path_text`], never an error.
pub fn serialize_path<S: serde::Serializer, P: AsRef<Path>>(
    path: P,
    s: S,
) -> Result<S::Ok, S::Error> {
    s.serialize_str(&path_text(path.as_ref()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(unix)]
    fn non_utf8() -> std::path::PathBuf {
        use std::os::unix::ffi::OsStrExt;
        Path::new(OsStr::from_bytes(b"dir/bad\xff.png")).to_path_buf()
    }

    #[test]
    fn control_characters_escaped_in_messages() {
        assert_eq!(Path::new("a\nb\0c\u{1b}.png").shown().to_string(), "a\\nb\\u{0}c\\u{1b}.png");
        assert_eq!(Path::new("plain/ünï.bin").shown().to_string(), "plain/ünï.bin");
        assert_eq!(shown_text("key\r\nvalue"), "key\\r\\nvalue");
    }

    #[cfg(unix)]
    #[test]
    fn non_utf8_paths_escaped_never_panic() {
        let p = non_utf8();
        assert_eq!(p.shown().to_string(), "dir/bad\\xFF.png");
        assert_eq!(path_json(&p), serde_json::json!("dir/bad\\xFF.png"));
        // UTF-8 paths are lossless, line breaks included (JSON escapes them).
        assert_eq!(path_json(Path::new("a\nb")), serde_json::json!("a\nb"));
        #[derive(serde::Serialize)]
        struct S {
            #[serde(serialize_with = "serialize_path")]
            p: std::path::PathBuf,
        }
        assert_eq!(serde_json::to_string(&S { p }).unwrap(), r#"{"p":"dir/bad\\xFF.png"}"#);
    }
}
