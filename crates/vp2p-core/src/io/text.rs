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

/// Parses JSON like `serde_json::from_str`, but an object that gives a key twice is an error
/// (serde_json keeps the last value silently).
pub(crate) fn parse_json_strict(text: &str) -> serde_json::Result<serde_json::Value> {
    serde_json::from_str::<StrictJson>(text).map(|v| v.0)
}

struct StrictJson(serde_json::Value);

impl<'de> serde::Deserialize<'de> for StrictJson {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        d.deserialize_any(StrictVisitor).map(StrictJson)
    }
}

struct StrictVisitor;

impl<'de> serde::de::Visitor<'de> for StrictVisitor {
    type Value = serde_json::Value;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E>(self, v: bool) -> std::result::Result<Self::Value, E> {
        Ok(v.into())
    }
    fn visit_i64<E>(self, v: i64) -> std::result::Result<Self::Value, E> {
        Ok(v.into())
    }
    fn visit_u64<E>(self, v: u64) -> std::result::Result<Self::Value, E> {
        Ok(v.into())
    }
    fn visit_f64<E>(self, v: f64) -> std::result::Result<Self::Value, E> {
        Ok(serde_json::Number::from_f64(v)
            .map_or(serde_json::Value::Null, serde_json::Value::Number))
    }
    fn visit_str<E>(self, v: &str) -> std::result::Result<Self::Value, E> {
        Ok(v.into())
    }
    fn visit_string<E>(self, v: String) -> std::result::Result<Self::Value, E> {
        Ok(v.into())
    }
    fn visit_unit<E>(self) -> std::result::Result<Self::Value, E> {
        Ok(serde_json::Value::Null)
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(
        self,
        mut seq: A,
    ) -> std::result::Result<Self::Value, A::Error> {
        let mut v = Vec::new();
        while let Some(StrictJson(x)) = seq.next_element()? {
            v.push(x);
        }
        Ok(serde_json::Value::Array(v))
    }
    fn visit_map<A: serde::de::MapAccess<'de>>(
        self,
        mut map: A,
    ) -> std::result::Result<Self::Value, A::Error> {
        let mut m = serde_json::Map::new();
        while let Some(key) = map.next_key::<String>()? {
            if m.contains_key(&key) {
                return Err(serde::de::Error::custom(format!("the key '{key}' is given twice")));
            }
            let StrictJson(x) = map.next_value()?;
            m.insert(key, x);
        }
        Ok(serde_json::Value::Object(m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strict_json_refuses_repeated_keys_at_any_depth() {
        let v = parse_json_strict(r#"{"a": [1, -2, 2.5, "x", null, true, {"b": {}}]}"#).unwrap();
        assert_eq!(v, serde_json::json!({"a": [1, -2, 2.5, "x", null, true, {"b": {}}]}));
        let e = parse_json_strict("{\"a\": 1,\n \"a\": 2}").unwrap_err().to_string();
        assert!(e.contains("the key 'a' is given twice") && e.contains("line 2"), "{e}");
        assert!(parse_json_strict(r#"{"a": [{"b": 1, "b": 1}]}"#).is_err());
        assert!(
            parse_json_strict(r#"{"a": 1, "b": {"a": 2}}"#).is_ok(),
            "the same key in two objects"
        );
    }
}
