//! Helpers for line-oriented text formats (headers, calibration files).

use std::path::Path;

use crate::error::{Error, Result};

/// Splits `bytes` into lines, returning each line with its byte offset of the next line.
/// Yields `(line_number_1_based, line_without_newline, offset_after_line)`.
pub(crate) fn lines_with_offsets(bytes: &[u8]) -> impl Iterator<Item = (usize, &[u8], usize)> {
    let mut pos = 0;
    let mut line_no = 0;
    std::iter::from_fn(move || {
        if pos >= bytes.len() {
            return None;
        }
        let end = bytes[pos..].iter().position(|&b| b == b'\n').map_or(bytes.len(), |i| pos + i);
        let mut line = &bytes[pos..end];
        if line.last() == Some(&b'\r') {
            line = &line[..line.len() - 1];
        }
        pos = end + 1;
        line_no += 1;
        Some((line_no, line, pos))
    })
}

/// Parses whitespace-separated floats; errors name the file, line and token.
pub(crate) fn parse_floats(path: &Path, line: usize, text: &str) -> Result<Vec<f64>> {
    text.split_whitespace()
        .map(|tok| {
            tok.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| Error::Malformed {
                path: path.to_path_buf(),
                line,
                what: format!("'{tok}' is not a finite number"),
            })
        })
        .collect()
}

/// `key: values` lines of a calibration file, in file order, with line numbers.
pub(crate) fn key_values(text: &str) -> Vec<(usize, String, String)> {
    text.lines()
        .enumerate()
        .filter_map(|(i, l)| {
            let l = l.trim();
            if l.is_empty() || l.starts_with('#') {
                return None;
            }
            let (k, v) = l.split_once(':').or_else(|| l.split_once('='))?;
            Some((i + 1, k.trim().to_string(), v.trim().to_string()))
        })
        .collect()
}
