//! PCD (Point Cloud Library) files, `DATA ascii`, `DATA binary` and `DATA binary_compressed`
//! (see [`super::pcd_compressed`]), with fields x, y, z and an optional intensity
//! (`intensity`, `reflectance`, ...) anywhere among others of any type and count (PCL's `rgb`,
//! `ring`, `timestamp`, normals, descriptors), which are skipped. Header: VERSION, FIELDS,
//! SIZE, TYPE, COUNT, WIDTH, HEIGHT, VIEWPOINT, POINTS, DATA. Points whose x, y and z are all
//! NaN are PCL's "no return" (organised clouds, `is_dense` false) and are skipped; any other
//! non-finite value is an error.

use std::path::Path;

use super::file::Limits;
use super::scalar::{read_records, ByteOrder, Encoding, NanPoints, Scalar, XyzILayout};
use super::text::lines_with_offsets;
use crate::cloud::PointCloud;
use crate::error::{Error, Result};

/// Parses a PCD file within `limits` (the header's count is checked against the cap on points
/// and the file's size, a compressed block's sizes against the cap on cloud bytes, before any
/// point is stored).
pub(crate) fn parse(path: &Path, bytes: &[u8], limits: &Limits) -> Result<PointCloud> {
    let max_points = limits.max_cloud_points;
    let header_err =
        |line: usize, what: String| Error::Header { path: path.to_path_buf(), line, what };
    let (mut fields, mut sizes, mut types, mut counts) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut width, mut height, mut points) = (None::<usize>, None::<usize>, None::<usize>);
    let mut last_line = 0;
    let mut seen: Vec<(String, usize)> = Vec::new();
    for (n, raw, next) in lines_with_offsets(bytes) {
        last_line = n;
        let line = std::str::from_utf8(raw)
            .map_err(|_| header_err(n, "header is not text".into()))?
            .trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut toks = line.split_whitespace();
        let key = toks.next().unwrap_or("").to_ascii_uppercase();
        // A header line given twice: which one holds?
        if let Some((_, was)) = seen.iter().find(|(k, _)| *k == key) {
            return Err(header_err(n, format!("{key} is given twice (lines {was} and {n})")));
        }
        seen.push((key.clone(), n));
        let rest: Vec<&str> = toks.collect();
        let num = |what: &str| -> Result<usize> {
            rest.first()
                .and_then(|t| t.parse().ok())
                .ok_or_else(|| header_err(n, format!("{what} needs a count")))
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
                let (encoding, compressed) = match mode.as_str() {
                    "ascii" => (Encoding::Ascii, false),
                    "binary" => (Encoding::Binary(ByteOrder::Little), false),
                    "binary_compressed" => (Encoding::Binary(ByteOrder::Little), true),
                    other => return Err(header_err(n, format!("unknown DATA mode '{other}'"))),
                };
                if fields.is_empty() {
                    return Err(header_err(n, "no FIELDS line before DATA".into()));
                }
                if counts.is_empty() {
                    counts = vec![1; fields.len()];
                }
                if sizes.len() != fields.len()
                    || types.len() != fields.len()
                    || counts.len() != fields.len()
                {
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
                        header_err(
                            n,
                            format!(
                                "field '{}' has unsupported TYPE {} SIZE {}",
                                fields[i], types[i], sizes[i]
                            ),
                        )
                    })?;
                    layout_fields.push((fields[i].clone(), scalar, counts[i]));
                }
                let layout =
                    XyzILayout::from_fields(&layout_fields).map_err(|w| header_err(n, w.into()))?;
                let count = match (points, width, height) {
                    (Some(p), Some(w), Some(h)) if w.checked_mul(h) != Some(p) => {
                        return Err(header_err(
                            n,
                            format!("WIDTH {w} x HEIGHT {h} disagrees with POINTS {p}"),
                        ));
                    }
                    (Some(p), _, _) => p,
                    (None, Some(w), Some(h)) => w.checked_mul(h).ok_or_else(|| {
                        header_err(n, format!("WIDTH {w} x HEIGHT {h} overflows"))
                    })?,
                    _ => {
                        return Err(header_err(n, "neither POINTS nor WIDTH x HEIGHT given".into()))
                    }
                };
                let body = &bytes[next.min(bytes.len())..];
                if !compressed {
                    return read_records(
                        path,
                        body,
                        next,
                        n + 1,
                        &layout,
                        count,
                        encoding,
                        max_points,
                        NanPoints::SkipNoReturn,
                    );
                }
                if count as u64 > max_points {
                    return Err(Error::TooManyPoints {
                        path: path.to_path_buf(),
                        count: count as u64,
                        limit: max_points,
                    });
                }
                let packed = super::pcd_compressed::unpack(
                    path,
                    body,
                    next,
                    &layout,
                    count,
                    limits.max_cloud_bytes,
                )?;
                return read_records(
                    path,
                    &packed.records,
                    next,
                    n + 1,
                    &packed.layout,
                    count,
                    encoding,
                    max_points,
                    NanPoints::SkipNoReturn,
                );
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
        super::parse(path, bytes, &Limits::DEFAULT)
    }

    fn parse_within(path: &Path, bytes: &[u8], max_cloud_points: u64) -> Result<PointCloud> {
        super::parse(path, bytes, &Limits { max_cloud_points, ..Limits::DEFAULT })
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
    fn header_inconsistencies_and_extra_ascii_values_are_refused() {
        let p = Path::new("t.pcd");
        let header_err = |text: String, what: &str| match parse(p, text.as_bytes()) {
            Err(Error::Header { what: w, .. }) => assert!(w.contains(what), "{w}"),
            other => panic!("{text:?}: {other:?}"),
        };
        // FIELDS x x y z: which x is the point's?
        header_err(
            header("x x y z", "4 4 4 4", "F F F F", 1, "ascii") + "1 2 3 4\n",
            "named twice",
        );
        // WIDTH x HEIGHT disagreeing with POINTS.
        header_err(
            header("x y z", "4 4 4", "F F F", 2, "ascii").replace("WIDTH 2", "WIDTH 5")
                + "1 2 3\n4 5 6\n",
            "disagrees with POINTS",
        );
        // A header line twice.
        header_err(
            header("x y z", "4 4 4", "F F F", 1, "ascii")
                .replace("HEIGHT 1\n", "HEIGHT 1\nHEIGHT 1\n")
                + "1 2 3\n",
            "HEIGHT is given twice",
        );
        // More values on an ASCII row than the header declares.
        let a = header("x y z", "4 4 4", "F F F", 1, "ascii") + "1 2 3 4\n";
        assert!(
            matches!(parse(p, a.as_bytes()), Err(Error::Malformed { line: 12, .. })),
            "{:?}",
            parse(p, a.as_bytes())
        );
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
    }

    #[test]
    fn organised_clouds_skip_their_no_return_points() {
        // A 3 x 2 organised cloud as PCL writes it: cells the sensor saw nothing in are NaN points.
        let p = Path::new("organised.pcd");
        let head = |data: &str| {
            format!("VERSION .7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 3\nHEIGHT 2\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 6\nDATA {data}\n")
        };
        let rows = [
            [1.0, 2.0, 3.0, 0.5],
            [f32::NAN, f32::NAN, f32::NAN, 0.0],
            [4.0, 5.0, 6.0, 0.25],
            [f32::NAN; 4],
            [7.0, 8.0, 9.0, 1.0],
            [f32::NAN, f32::NAN, f32::NAN, f32::NAN],
        ];
        let mut ascii = head("ascii");
        let mut binary = head("binary").into_bytes();
        for r in rows {
            ascii += &format!("{} {} {} {}\n", r[0], r[1], r[2], r[3]);
            binary.extend(r.iter().flat_map(|v| v.to_le_bytes()));
        }
        let c = parse(p, ascii.as_bytes()).unwrap();
        assert_eq!(c.xyz, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]]);
        assert_eq!(c.intensity, vec![0.5, 0.25, 1.0]);
        assert_eq!(parse(p, &binary).unwrap(), c);
        // Only some coordinates NaN, or an Inf: corrupt, not a no-return (the index counts records).
        let half = head("ascii") + "1 2 3 0\nnan 1 nan 0\n1 1 1 0\n1 1 1 0\n1 1 1 0\n1 1 1 0\n";
        assert!(matches!(parse(p, half.as_bytes()), Err(Error::NonFinite { index: 1, .. })));
        let inf = head("ascii") + "1 2 3 0\n1 1 1 0\ninf inf inf 0\n1 1 1 0\n1 1 1 0\n1 1 1 0\n";
        assert!(matches!(parse(p, inf.as_bytes()), Err(Error::NonFinite { index: 2, .. })));
        // Nothing but no-returns: an empty cloud.
        let none = head("ascii") + &"nan nan nan 0\n".repeat(6);
        assert!(matches!(parse(p, none.as_bytes()), Err(Error::EmptyCloud { .. })));
    }

    /// An LZF stream of literal runs only (valid LZF, as liblzf decodes it): control byte
    /// `len - 1`, then up to 32 bytes.
    fn lzf_literals(bytes: &[u8]) -> Vec<u8> {
        bytes
            .chunks(32)
            .flat_map(|c| std::iter::once(c.len() as u8 - 1).chain(c.iter().copied()))
            .collect()
    }

    /// PCL's fields of an Ouster / Velodyne driver cloud: intensity after others, a u16 ring, a
    /// f64 timestamp, a packed rgb float, a field of COUNT 3; and the same `n` points in the three
    /// DATA forms.
    fn pcl_cloud(n: usize) -> [Vec<u8>; 3] {
        let fields: [(&str, &str, usize, usize); 7] = [
            ("rgb", "F", 4, 1),
            ("x", "F", 4, 1),
            ("ring", "U", 2, 1),
            ("y", "F", 4, 1),
            ("z", "F", 8, 1),
            ("timestamp", "F", 8, 1),
            ("intensity", "U", 1, 1),
        ];
        let fields = fields.iter().chain(&[("normal", "F", 4, 3)]).collect::<Vec<_>>();
        let col = |k: usize| {
            fields
                .iter()
                .map(|f| {
                    [f.0.to_string(), f.1.to_string(), f.2.to_string(), f.3.to_string()][k].clone()
                })
                .collect::<Vec<_>>()
                .join(" ")
        };
        let head = |data: &str| {
            format!("VERSION .7\nFIELDS {}\nSIZE {}\nTYPE {}\nCOUNT {}\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n", col(0), col(2), col(1), col(3))
        };
        // Per point and field: its values as text and as little-endian bytes.
        let values = |i: usize| -> Vec<(String, Vec<u8>)> {
            let rgb = f32::from_bits(0x00ff_8000 | i as u32);
            let f = |v: f32| (format!("{v:?}"), v.to_le_bytes().to_vec());
            let d = |v: f64| (format!("{v:?}"), v.to_le_bytes().to_vec());
            let normal = [0.0f32, 0.6, 0.8].iter().flat_map(|v| v.to_le_bytes()).collect();
            vec![
                f(rgb),
                f(i as f32 * 0.5),
                ((i % 64).to_string(), ((i % 64) as u16).to_le_bytes().to_vec()),
                f(-1.25),
                d(i as f64 / 3.0),
                d(1.6e9 + i as f64 * 1e-5),
                ((i % 200).to_string(), vec![(i % 200) as u8]),
                ("0 0.6 0.8".into(), normal),
            ]
        };
        let mut ascii = head("ascii").into_bytes();
        let mut binary = head("binary").into_bytes();
        let mut columns = vec![Vec::new(); fields.len()];
        for i in 0..n {
            let v = values(i);
            ascii.extend(
                v.iter()
                    .map(|(t, _)| t.as_str())
                    .collect::<Vec<_>>()
                    .join(" ")
                    .bytes()
                    .chain(*b"\n"),
            );
            for (k, (_, b)) in v.iter().enumerate() {
                binary.extend(b);
                columns[k].extend(b);
            }
        }
        let soa = columns.concat();
        let mut compressed = head("binary_compressed").into_bytes();
        let packed = lzf_literals(&soa);
        compressed.extend((packed.len() as u32).to_le_bytes());
        compressed.extend((soa.len() as u32).to_le_bytes());
        compressed.extend(packed);
        [ascii, binary, compressed]
    }

    #[test]
    fn pcl_fields_read_alike_in_every_data_form() {
        let p = Path::new("ouster.pcd");
        let [ascii, binary, compressed] = pcl_cloud(40);
        let c = parse(p, &ascii).unwrap();
        assert_eq!(c.len(), 40);
        assert_eq!((c.xyz[3], c.intensity[3]), ([1.5, -1.25, 1.0], 3.0));
        assert_eq!(parse(p, &binary).unwrap(), c);
        assert_eq!(parse(p, &compressed).unwrap(), c);
    }

    #[test]
    fn binary_compressed_written_by_liblzf_reads_as_its_ascii_twin() {
        // Made by tests/data/make_pcl_compressed.py: liblzf's encoder (back-references and
        // literal runs), PCL's layout, fields x y z rgb ring intensity timestamp descriptor[3].
        let compressed = include_bytes!("../../tests/data/pcl_compressed.pcd");
        let ascii = include_bytes!("../../tests/data/pcl_compressed_ascii.pcd");
        let c = parse(Path::new("pcl_compressed.pcd"), compressed).unwrap();
        assert_eq!(c, parse(Path::new("pcl_compressed_ascii.pcd"), ascii).unwrap());
        assert_eq!(c.len(), 50);
        for (i, (xyz, intensity)) in c.xyz.iter().zip(&c.intensity).enumerate() {
            assert_eq!(
                (*xyz, *intensity),
                ([i as f32 * 0.25, 2.0, -1.0 + (i % 5) as f32 * 0.5], (i % 7) as f32)
            );
        }
    }

    #[test]
    fn bad_compressed_blocks_get_their_errors() {
        let p = Path::new("bad.pcd");
        let [_, _, good] = pcl_cloud(4);
        let at = good.windows(18).position(|w| w == b"binary_compressed\n").unwrap() + 18;
        let (head, block) = good.split_at(at);
        let with = |sizes: [u32; 2], data: &[u8]| {
            let mut b = head.to_vec();
            b.extend(sizes[0].to_le_bytes());
            b.extend(sizes[1].to_le_bytes());
            b.extend(data);
            b
        };
        let c = u32::from_le_bytes(block[..4].try_into().unwrap());
        let u = u32::from_le_bytes(block[4..8].try_into().unwrap());
        let data = &block[8..];
        let err = |b: &[u8]| parse(p, b).unwrap_err();
        // The announced size is not points x record.
        let e = err(&with([c, u - 1], data));
        assert!(
            matches!(e, Error::Corrupt { .. })
                && e.to_string().starts_with("bad.pcd: corrupt data at byte"),
            "{e}"
        );
        assert!(
            e.to_string().contains("the header announces 4 points of 43 bytes (172 bytes)"),
            "{e}"
        );
        // The compressed block runs past the file's end; the two sizes are missing.
        assert!(matches!(err(&with([c + 1, u], data)), Error::Truncated { .. }));
        assert!(matches!(err(head), Error::Truncated { .. }));
        assert!(matches!(err(&[head, &block[..5]].concat()), Error::Truncated { .. }));
        // Not LZF; a stream one byte short; a back-reference before the start.
        assert!(matches!(err(&with([c, u], &vec![0xff; data.len()])), Error::Corrupt { .. }));
        assert!(matches!(err(&with([c - 1, u], &data[..data.len() - 1])), Error::Corrupt { .. }));
        assert!(matches!(err(&with([3, u], &[0x20, 0x05, 0x00])), Error::Corrupt { .. }));
        // A bomb: more than LZF can expand so few bytes to, refused before reserving it.
        let mut b =
            b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 300000000\nDATA binary_compressed\n"
                .to_vec();
        b.extend(4u32.to_le_bytes());
        b.extend(3_600_000_000u32.to_le_bytes());
        b.extend([0u8; 4]);
        let e = err(&b);
        assert!(matches!(e, Error::TooManyPoints { .. }), "{e}");
        let e = parse_within(p, &b, u64::MAX).unwrap_err();
        assert!(matches!(e, Error::TooLarge { .. }), "{e}");
        let limits =
            Limits { max_cloud_points: u64::MAX, max_cloud_bytes: u64::MAX, ..Limits::DEFAULT };
        let e = super::parse(p, &b, &limits).unwrap_err();
        assert!(
            e.to_string().contains("4 compressed bytes cannot decompress to 3600000000"),
            "{e}"
        );
    }

    #[test]
    fn huge_counts_are_refused_before_anything_is_reserved() {
        let p = Path::new("t.pcd");
        // Headers announcing far more points than the file holds: the size says so first.
        for n in [1usize << 40, usize::MAX / 2, usize::MAX] {
            let mut b = header("x y z", "4 4 4", "F F F", n, "binary").into_bytes();
            b.extend([0u8; 24]);
            let e = parse_within(p, &b, u64::MAX).unwrap_err();
            assert!(matches!(e, Error::Truncated { .. }), "{e}");
            assert!(e.to_string().contains(&format!("announces {n} points")), "{e}");
            let a = header("x y z", "4 4 4", "F F F", n, "ascii") + "1 2 3\n4 5 6\n";
            let e = parse_within(p, a.as_bytes(), u64::MAX).unwrap_err();
            assert!(matches!(e, Error::Truncated { .. }), "{e}");
            assert!(e.to_string().contains("hold at most 2"), "{e}");
        }
        // WIDTH x HEIGHT that overflows, COUNT that overflows the record, a coordinate of COUNT 0.
        let a = format!(
            "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH {}\nHEIGHT 3\nDATA ascii\n1 2 3\n",
            usize::MAX
        );
        assert!(matches!(parse(p, a.as_bytes()), Err(Error::Header { .. })));
        let a = format!(
            "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 {}\nPOINTS 1\nDATA binary\n",
            usize::MAX / 2
        );
        assert!(matches!(parse(p, a.as_bytes()), Err(Error::Header { .. })));
        let a = "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 0\nPOINTS 1\nDATA ascii\n1 2\n";
        assert!(matches!(parse(p, a.as_bytes()), Err(Error::Header { .. })));
        // The cap on points per cloud.
        let a = header("x y z", "4 4 4", "F F F", 2, "ascii") + "1 2 3\n4 5 6\n";
        assert!(matches!(
            parse_within(p, a.as_bytes(), 1),
            Err(Error::TooManyPoints { count: 2, limit: 1, .. })
        ));
        assert_eq!(parse_within(p, a.as_bytes(), 2).unwrap().len(), 2);
        // An ascii body exactly as short as the count allows, the last line without a break.
        let a = header("x y z", "4 4 4", "F F F", 2, "ascii") + "1 2 3\n4 5 6";
        assert_eq!(parse(p, a.as_bytes()).unwrap().len(), 2);
    }
}
