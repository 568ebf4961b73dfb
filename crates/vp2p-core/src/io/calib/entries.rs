//! A calibration file's text: `key: values` entries (text formats) or strict JSON.

use std::path::{Path, PathBuf};

use super::check::checked_rigid_3x4;
use crate::error::{Error, Result};
use crate::geometry::Rigid3;
use crate::io::file::{read_file, Limits};
use crate::io::text::{key_values, parse_floats, parse_json_strict};

/// A calibration's text; a leading UTF-8 byte order mark (which some editors write) dropped.
pub(super) fn read_to_string(path: &Path) -> Result<String> {
    let bytes = read_file(path, Limits::DEFAULT.max_text_bytes, "a calibration")?;
    let text = String::from_utf8(bytes).map_err(|_| Error::calib(path, "not a text file"))?;
    Ok(match text.strip_prefix('\u{FEFF}') {
        Some(rest) => rest.to_string(),
        None => text,
    })
}

/// The calibration's JSON, duplicate object keys refused.
pub(super) fn read_json(path: &Path) -> Result<serde_json::Value> {
    parse_json_strict(&read_to_string(path)?)
        .map_err(|err| Error::calib(path, format!("invalid JSON: {err}")))
}

/// Numeric `key: values` of a text calibration (lines that are not numeric are kept out).
pub(super) struct Entries {
    pub(super) path: PathBuf,
    items: Vec<(usize, String, String)>,
}

impl Entries {
    /// Reads `path`; a key given twice is refused.
    pub(super) fn read(path: &Path) -> Result<Self> {
        let items = key_values(&read_to_string(path)?);
        let mut first: std::collections::HashMap<&str, usize> = std::collections::HashMap::new();
        for (line, key, _) in &items {
            if let Some(was) = first.insert(key.as_str(), *line) {
                return Err(Error::Malformed {
                    path: path.to_path_buf(),
                    line: *line,
                    what: format!("'{key}' is given twice (lines {was} and {line})"),
                });
            }
        }
        Ok(Self { path: path.to_path_buf(), items })
    }
    pub(super) fn has(&self, key: &str) -> bool {
        self.items.iter().any(|(_, k, _)| k == key)
    }
    /// The values of `key`, which must number exactly `n`.
    pub(super) fn floats(&self, key: &str, n: usize) -> Result<Vec<f64>> {
        let (line, _, v) = self
            .items
            .iter()
            .find(|(_, k, _)| k == key)
            .ok_or_else(|| Error::calib(&self.path, format!("missing '{key}'")))?;
        let vals = parse_floats(&self.path, *line, v)?;
        if vals.len() != n {
            return Err(Error::Malformed {
                path: self.path.clone(),
                line: *line,
                what: format!("'{key}' has {} values, expected {n}", vals.len()),
            });
        }
        Ok(vals)
    }
    pub(super) fn mat3x4(&self, key: &str) -> Result<[f64; 12]> {
        Ok(self.floats(key, 12)?.try_into().unwrap())
    }
    /// The rigid transform of `key`'s 12 numbers, its rotation checked.
    pub(super) fn rigid(&self, key: &str) -> Result<Rigid3> {
        checked_rigid_3x4(&self.path, &format!("'{key}'"), &self.mat3x4(key)?)
    }
}
