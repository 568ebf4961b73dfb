//! PCD (Point Cloud Library) files, `DATA ascii` and `DATA binary`, with fields x, y, z and an
//! optional intensity (`intensity`, `reflectance`, ...). `binary_compressed` is refused with a
//! clear error. Header: VERSION, FIELDS, SIZE, TYPE, COUNT, WIDTH, HEIGHT, VIEWPOINT, POINTS, DATA.

use std::path::Path;

use super::scalar::{read_records, Scalar, XyzILayout};
use super::text::lines_with_offsets;
use crate::cloud::PointCloud;
use crate::error::{Error, Result};

/// Parses a PCD file of at most `max_points` points (the header's count is checked against the
/// cap and the file's size before any point is stored).
pub(crate) fn parse(path: &Path, bytes: &[u8], max_points: u64) -> Result<PointCloud> {
    let header_err = |line: usize, what: String| Error::Header { path: path.to_path_buf(), line, what };
    let (mut fields, mut sizes, mut types, mut counts) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut width, mut height, mut points) = (None::<usize>, None::<usize>, None::<usize>);
    let mut last_line = 0;
    for (n, raw, next) in lines_with_offsets(bytes) {
        last_line = n;
        let line = std::str::from_utf8(raw).map_err(|_| header_err(n, "header is not text".into()))?.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut toks = line.split_whitespace();
        let key = toks.next().unwrap_or("").to_ascii_uppercase();
        let rest: Vec<&str> = toks.collect();
        let num = |what: &str| -> Result<usize> {
            rest.first().and_then(|t| t.parse().ok()).ok_or_else(|| header_err(n, format!("{what} needs a count")))
        };
        match key.as_str() {
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" => fields = rest.iter().map(|s| s.to_string()).collect(),
            "SIZE" => sizes = rest.iter().map(|s| s.parse::<usize>().unwrap_or(0)).collect(),
            "TYPE" => types = rest.iter().map(|s| s.to_ascii_uppercase()).collect(),
            "COUNT" => counts = rest.iter().map(|s| s.parse::<usize>().unwrap_or(0)).collect(),
            "WIDTH" => width = Some(num("WIDTH")?),
            "HEIGHT" => height = Some(num("HEIGHT")?),
            "POINTS" => points = Some(num("POINTS")?),
            "DATA" => {
                let mode = rest.first().copied().unwrap_or("").to_ascii_lowercase();
                let ascii = match mode.as_str() {
                    "ascii" => true,
                    "binary" => false,
                    "binary_compressed" => {
                        return Err(Error::Unsupported {
                            path: path.to_path_buf(),
                            what: "PCD DATA binary_compressed (save as binary or ascii)".into(),
                        })
                    }
                    other => return Err(header_err(n, format!("unknown DATA mode '{other}'"))),
                };
                if fields.is_empty() {
                    return Err(header_err(n, "no FIELDS line before DATA".into()));
                }
                if counts.is_empty() {
                    counts = vec![1; fields.len()];
                }
                if sizes.len() != fields.len() || types.len() != fields.len() || counts.len() != fields.len() {
                    return Err(header_err(
                        n,
                        format!(
                            "FIELDS ({}), SIZE ({}), TYPE ({}) and COUNT ({}) disagree in length",
                            fields.len(),
                            sizes.len(),
                            types.len(),
                            counts.len()
                        ),
                    ));
                }
                let mut layout_fields = Vec::with_capacity(fields.len());
                for i in 0..fields.len() {
                    let scalar = Scalar::from_pcd(&types[i], sizes[i]).ok_or_else(|| {
                        header_err(n, format!("field '{}' has unsupported TYPE {} SIZE {}", fields[i], types[i], sizes[i]))
                    })?;
                    layout_fields.push((fields[i].clone(), scalar, counts[i]));
                }
                let layout = XyzILayout::from_fields(&layout_fields).map_err(|w| header_err(n, w.into()))?;
                let count = match (points, width, height) {
                    (Some(p), _, _) => p,
                    (None, Some(w), Some(h)) => {
                        w.checked_mul(h).ok_or_else(|| header_err(n, format!("WIDTH {w} x HEIGHT {h} overflows")))?
                    }
                    _ => return Err(header_err(n, "neither POINTS nor WIDTH x HEIGHT given".into())),
                };
                return read_records(path, &bytes[next.min(bytes.len())..], next, n + 1, &layout, count, ascii, max_points);
            }
            other => return Err(header_err(n, format!("unknown header line '{other}'"))),
        }
    }
    Err(header_err(last_line, "no DATA line: not a PCD file, or the header is truncated".into()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::Limits;

    fn parse(path: &Path, bytes: &[u8]) -> Result<PointCloud> {
        super::parse(path, bytes, Limits::DEFAULT.max_cloud_points)
    }

    fn header(fields: &str, size: &str, ty: &str, n: usize, data: &str) -> String {
        format!(
            "# .PCD v0.7\nVERSION 0.7\nFIELDS {fields}\nSIZE {size}\nTYPE {ty}\nCOUNT {}\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n",
            vec!["1"; fields.split_whitespace().count()].join(" ")
        )
    }

    #[test]
    fn ascii_and_binary_agree() {
        let p = Path::new("t.pcd");
        let mut a = header("x y z intensity", "4 4 4 4", "F F F F", 2, "ascii");
        a.push_str("1 2 3 0.5\n4 5 6 0.25\n");
        let ca = parse(p, a.as_bytes()).unwrap();
        let mut b = header("x y z intensity", "4 4 4 4", "F F F F", 2, "binary").into_bytes();
        for v in [1.0f32, 2.0, 3.0, 0.5, 4.0, 5.0, 6.0, 0.25] {
            b.extend(v.to_le_bytes());
        }
        assert_eq!(parse(p, &b).unwrap(), ca);
        assert_eq!(ca.xyz[1], [4.0, 5.0, 6.0]);
    }

    #[test]
    fn mixed_types_and_missing_intensity() {
        let p = Path::new("t.pcd");
        let mut b = header("rgb x y z", "4 8 8 8", "U F F F", 1, "binary").into_bytes();
        b.extend(7u32.to_le_bytes());
        for v in [1.5f64, -2.0, 3.0] {
            b.extend(v.to_le_bytes());
        }
        let c = parse(p, &b).unwrap();
        assert_eq!(c.xyz, vec![[1.5, -2.0, 3.0]]);
        assert_eq!(c.intensity, vec![0.0]);
    }

    #[test]
    fn bad_inputs_get_their_errors() {
        let p = Path::new("t.pcd");
        let mut b = header("x y z", "4 4 4", "F F F", 3, "binary").into_bytes();
        b.extend([0u8; 20]);
        assert!(matches!(parse(p, &b), Err(Error::Truncated { .. })));
        let a = header("x y z", "4 4 4", "F F F", 2, "ascii") + "1 2 3\n";
        assert!(matches!(parse(p, a.as_bytes()), Err(Error::Truncated { .. })));
        let a = header("x y z", "4 4 4", "F F F", 1, "ascii") + "1 nan 3\n";
        assert!(matches!(parse(p, a.as_bytes()), Err(Error::NonFinite { .. })));
        let a = header("x y z", "4 4 4", "F F F", 1, "ascii") + "1 two 3\n";
        assert!(matches!(parse(p, a.as_bytes()), Err(Error::Malformed { .. })));
        let a = header("a b c", "4 4 4", "F F F", 1, "ascii") + "1 2 3\n";
        assert!(matches!(parse(p, a.as_bytes()), Err(Error::Header { .. })));
        let a = header("x y z", "4 4", "F F F", 1, "ascii") + "1 2 3\n";
        assert!(matches!(parse(p, a.as_bytes()), Err(Error::Header { .. })));
        assert!(matches!(parse(p, b"VERSION 0.7\nFIELDS x y z\n"), Err(Error::Header { .. })));
        let a = header("x y z", "4 4 4", "F F F", 0, "ascii");
        assert!(matches!(parse(p, a.as_bytes()), Err(Error::EmptyCloud { .. })));
        let a = header("x y z", "4 4 4", "F F F", 1, "binary_compressed");
        assert!(matches!(parse(p, a.as_bytes()), Err(Error::Unsupported { .. })));
    }

    #[test]
    fn huge_counts_are_refused_before_anything_is_reserved() {
        let p = Path::new("t.pcd");
        // Headers announcing far more points than the file holds: the size says so first.
        for n in [1usize << 40, usize::MAX / 2, usize::MAX] {
            let mut b = header("x y z", "4 4 4", "F F F", n, "binary").into_bytes();
            b.extend([0u8; 24]);
            let e = super::parse(p, &b, u64::MAX).unwrap_err();
            assert!(matches!(e, Error::Truncated { .. }), "{e}");
            assert!(e.to_string().contains(&format!("announces {n} points")), "{e}");
            let a = header("x y z", "4 4 4", "F F F", n, "ascii") + "1 2 3\n4 5 6\n";
            let e = super::parse(p, a.as_bytes(), u64::MAX).unwrap_err();
            assert!(matches!(e, Error::Truncated { .. }), "{e}");
            assert!(e.to_string().contains("hold at most 2"), "{e}");
        }
        // WIDTH x HEIGHT that overflows, COUNT that overflows the record, a coordinate of COUNT 0.
        let a = format!("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH {}\nHEIGHT 3\nDATA ascii\n1 2 3\n", usize::MAX);
        assert!(matches!(parse(p, a.as_bytes()), Err(Error::Header { .. })));
        let a = format!("FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 {}\nPOINTS 1\nDATA binary\n", usize::MAX / 2);
        assert!(matches!(parse(p, a.as_bytes()), Err(Error::Header { .. })));
        let a = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 0\nPOINTS 1\nDATA ascii\n1 2\n";
        assert!(matches!(parse(p, a.as_bytes()), Err(Error::Header { .. })));
        // The cap on points per cloud.
        let a = header("x y z", "4 4 4", "F F F", 2, "ascii") + "1 2 3\n4 5 6\n";
        assert!(matches!(super::parse(p, a.as_bytes(), 1), Err(Error::TooManyPoints { count: 2, limit: 1, .. })));
        assert_eq!(super::parse(p, a.as_bytes(), 2).unwrap().len(), 2);
        // An ascii body exactly as short as the count allows, the last line without a break.
        let a = header("x y z", "4 4 4", "F F F", 2, "ascii") + "1 2 3\n4 5 6";
        assert_eq!(parse(p, a.as_bytes()).unwrap().len(), 2);
    }
}
