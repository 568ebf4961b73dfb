//! PLY files, `format ascii 1.0`, `binary_little_endian 1.0` and `binary_big_endian 1.0`,
//! reading the `vertex` element's x, y, z (float or double) and optional intensity
//! (`intensity`, CloudCompare's `scalar_Intensity`, ...); other vertex properties (colours,
//! normals) are skipped, and elements after the vertices (Open3D's and CloudCompare's faces)
//! are not read. The vertex element must come first (as every point-cloud writer puts it); list
//! properties on it are refused.

use std::path::Path;

use super::scalar::{read_records, ByteOrder, Encoding, NanPoints, Scalar, XyzILayout};
use super::text::lines_with_offsets;
use crate::cloud::PointCloud;
use crate::error::{Error, Result};

/// Parses a PLY file of at most `max_points` vertices (the header's count is checked against
/// the cap and the file's size before any point is stored).
pub(crate) fn parse(path: &Path, bytes: &[u8], max_points: u64) -> Result<PointCloud> {
    let header_err =
        |line: usize, what: String| Error::Header { path: path.to_path_buf(), line, what };
    let mut encoding = None;
    let mut vertex_count = None::<usize>;
    let mut in_vertex = false;
    let mut seen_element = false;
    let mut props: Vec<(String, Scalar, usize)> = Vec::new();
    let mut last_line = 0;
    for (n, raw, next) in lines_with_offsets(bytes) {
        last_line = n;
        let line = std::str::from_utf8(raw)
            .map_err(|_| header_err(n, "header is not text".into()))?
            .trim();
        if n == 1 {
            if line != "ply" {
                return Err(header_err(1, "does not start with 'ply'".into()));
            }
            continue;
        }
        let toks: Vec<&str> = line.split_whitespace().collect();
        match toks.as_slice() {
            [] | ["comment", ..] | ["obj_info", ..] => {}
            ["format", ..] if encoding.is_some() => {
                return Err(header_err(n, "a second format line".into()))
            }
            ["format", _, version] if *version != "1.0" => {
                return Err(header_err(n, format!("PLY version {version}, not 1.0")))
            }
            ["format", "ascii", _] => encoding = Some(Encoding::Ascii),
            ["format", "binary_little_endian", _] => {
                encoding = Some(Encoding::Binary(ByteOrder::Little))
            }
            ["format", "binary_big_endian", _] => encoding = Some(Encoding::Binary(ByteOrder::Big)),
            ["format", other, ..] => {
                return Err(Error::Unsupported {
                    path: path.to_path_buf(),
                    what: format!("PLY format {other}"),
                })
            }
            ["element", name, count] => {
                let count: usize = count
                    .parse()
                    .map_err(|_| header_err(n, format!("bad element count '{count}'")))?;
                if *name == "vertex" {
                    if vertex_count.is_some() {
                        return Err(header_err(n, "a second vertex element".into()));
                    }
                    if seen_element {
                        return Err(Error::Unsupported {
                            path: path.to_path_buf(),
                            what: "the vertex element is not the first element".into(),
                        });
                    }
                    vertex_count = Some(count);
                    in_vertex = true;
                } else {
                    in_vertex = false;
                }
                seen_element = true;
            }
            ["property", "list", ..] if in_vertex => {
                return Err(Error::Unsupported {
                    path: path.to_path_buf(),
                    what: "list property on vertices".into(),
                })
            }
            ["property", ty, name] if in_vertex => {
                let scalar = Scalar::from_ply(ty)
                    .ok_or_else(|| header_err(n, format!("unknown property type '{ty}'")))?;
                props.push((name.to_string(), scalar, 1));
            }
            ["property", ..] if !seen_element => {
                return Err(header_err(n, "a property before any element".into()))
            }
            ["property", "list", _, _, _] => {}
            ["property", "list", ..] => {
                return Err(header_err(n, format!("unexpected header line '{line}'")))
            }
            ["property", _, _] => {}
            ["end_header"] => {
                let encoding = encoding.ok_or_else(|| header_err(n, "no format line".into()))?;
                let count =
                    vertex_count.ok_or_else(|| header_err(n, "no vertex element".into()))?;
                let layout =
                    XyzILayout::from_fields(&props).map_err(|w| header_err(n, w.into()))?;
                return read_records(
                    path,
                    &bytes[next.min(bytes.len())..],
                    next,
                    n + 1,
                    &layout,
                    count,
                    encoding,
                    max_points,
                    NanPoints::Refuse,
                );
            }
            _ => return Err(header_err(n, format!("unexpected header line '{line}'"))),
        }
    }
    Err(header_err(last_line, "no end_header: not a PLY file, or the header is truncated".into()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::Limits;

    fn parse(path: &Path, bytes: &[u8]) -> Result<PointCloud> {
        super::parse(path, bytes, Limits::DEFAULT.max_cloud_points)
    }

    const HEAD: &str = "ply\nformat {F} 1.0\ncomment made by a test\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty uchar intensity\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n";

    #[test]
    fn header_inconsistencies_are_refused() {
        let p = Path::new("t.ply");
        let ascii = HEAD.replace("{F}", "ascii");
        let rows = "1 2 3 10\n4 5 6 20\n";
        for (from, to, what) in [
            ("property float y\n", "property float x\n", "named twice"),
            (
                "format ascii 1.0\n",
                "format ascii 1.0\nformat binary_little_endian 1.0\n",
                "second format",
            ),
            ("format ascii 1.0\n", "format ascii 2.0\n", "version 2.0"),
            ("element face 0\n", "element vertex 2\n", "second vertex element"),
            ("format ascii 1.0\n", "format ascii 1.0\nproperty float w\n", "before any element"),
            (
                "property list uchar int vertex_indices\n",
                "property list uchar\n",
                "unexpected header line",
            ),
        ] {
            let text = ascii.replacen(from, to, 1) + rows;
            match parse(p, text.as_bytes()) {
                Err(Error::Header { what: w, .. }) => assert!(w.contains(what), "{from:?}: {w}"),
                other => panic!("{from:?} -> {to:?}: {other:?}"),
            }
        }
        // A vertex row with more values than the header's properties.
        assert!(matches!(
            parse(p, (ascii + "1 2 3 10 99\n4 5 6 20\n").as_bytes()),
            Err(Error::Malformed { .. })
        ));
    }

    #[test]
    fn ascii_and_binary_agree() {
        let p = Path::new("t.ply");
        let a = HEAD.replace("{F}", "ascii") + "1 2 3 10\n4 5 6 20\n";
        let ca = parse(p, a.as_bytes()).unwrap();
        let mut b = HEAD.replace("{F}", "binary_little_endian").into_bytes();
        for (xyz, i) in [([1.0f32, 2.0, 3.0], 10u8), ([4.0, 5.0, 6.0], 20)] {
            for v in xyz {
                b.extend(v.to_le_bytes());
            }
            b.push(i);
        }
        assert_eq!(parse(p, &b).unwrap(), ca);
        assert_eq!(ca.intensity, vec![10.0, 20.0]);
    }

    /// Three points with normals, colours and faces, as Open3D's `write_point_cloud` /
    /// `write_triangle_mesh` lays them out (double coordinates and normals, uchar colours, a
    /// face element after the vertices), in `format`.
    fn open3d_style(format: &str) -> Vec<u8> {
        let head = format!(
            "ply\nformat {format} 1.0\ncomment Created by Open3D\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\n\
             property double nx\nproperty double ny\nproperty double nz\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n\
             element face 1\nproperty list uchar uint vertex_indices\nend_header\n"
        );
        let points = [[1.5f64, -2.0, 3.25], [4.0, 5.0, 6.0], [-7.5, 8.0, 0.125]];
        let mut b = head.into_bytes();
        let big = format.ends_with("big_endian");
        for p in points {
            if format == "ascii" {
                b.extend(format!("{} {} {} 0 0 1 255 128 0\n", p[0], p[1], p[2]).bytes());
                continue;
            }
            for v in p.iter().chain(&[0.0, 0.0, 1.0]) {
                b.extend(if big { v.to_be_bytes() } else { v.to_le_bytes() });
            }
            b.extend([255, 128, 0]);
        }
        if format == "ascii" {
            b.extend(b"3 0 1 2\n");
        } else {
            b.push(3);
            for i in 0u32..3 {
                b.extend(if big { i.to_be_bytes() } else { i.to_le_bytes() });
            }
        }
        b
    }

    #[test]
    fn open3d_files_read_in_every_format() {
        let p = Path::new("open3d.ply");
        let c = parse(p, &open3d_style("ascii")).unwrap();
        assert_eq!(c.xyz, vec![[1.5, -2.0, 3.25], [4.0, 5.0, 6.0], [-7.5, 8.0, 0.125]]);
        assert_eq!(c.intensity, vec![0.0; 3]);
        for format in ["binary_little_endian", "binary_big_endian"] {
            assert_eq!(parse(p, &open3d_style(format)).unwrap(), c, "{format}");
        }
    }

    #[test]
    fn cloudcompare_scalar_fields_read_in_either_byte_order() {
        // CloudCompare: float coordinates, colours, then its scalar fields as
        // `scalar_<Name>` (the LiDAR's intensity as scalar_Intensity), and no faces.
        let head = "ply\nformat {F} 1.0\ncomment Author: CloudCompare (TELECOM PARISTECH/EDF R&D)\nobj_info Generated by CloudCompare!\n\
                    element vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\n\
                    property uchar blue\nproperty float scalar_Return_Number\nproperty float scalar_Intensity\nend_header\n";
        let rows = [([1.0f32, 2.0, 3.0], 1.0f32, 0.5f32), ([-4.0, 0.25, 6.5], 2.0, 0.75)];
        let mut cloud = None;
        for (format, big) in [("binary_little_endian", false), ("binary_big_endian", true)] {
            let mut b = head.replace("{F}", format).into_bytes();
            for (xyz, ret, intensity) in rows {
                let enc = |v: f32| if big { v.to_be_bytes() } else { v.to_le_bytes() };
                xyz.iter().for_each(|&v| b.extend(enc(v)));
                b.extend([10, 20, 30]);
                b.extend(enc(ret));
                b.extend(enc(intensity));
            }
            let c = parse(Path::new("cc.ply"), &b).unwrap();
            assert_eq!(
                (c.xyz[1], c.intensity.clone()),
                ([-4.0, 0.25, 6.5], vec![0.5, 0.75]),
                "{format}"
            );
            assert!(cloud.as_ref().is_none_or(|first| *first == c));
            cloud = Some(c);
        }
    }

    #[test]
    fn bad_inputs_get_their_errors() {
        let p = Path::new("t.ply");
        let mut b = HEAD.replace("{F}", "binary_little_endian").into_bytes();
        b.extend([0u8; 14]);
        assert!(matches!(parse(p, &b), Err(Error::Truncated { .. })));
        assert!(matches!(parse(p, b"plx\n"), Err(Error::Header { line: 1, .. })));
        let other = HEAD.replace("{F}", "binary_middle_endian");
        assert!(matches!(parse(p, other.as_bytes()), Err(Error::Unsupported { .. })));
        assert!(matches!(
            parse(p, b"ply\nformat ascii 1.0\nelement vertex 1\n"),
            Err(Error::Header { .. })
        ));
        let a = HEAD.replace("{F}", "ascii") + "1 2 3 10\n4 inf 6 20\n";
        assert!(matches!(parse(p, a.as_bytes()), Err(Error::NonFinite { index: 1, .. })));
        let noz = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n";
        assert!(matches!(parse(p, noz.as_bytes()), Err(Error::Header { .. })));
    }

    #[test]
    fn huge_vertex_counts_are_refused_before_anything_is_reserved() {
        let p = Path::new("t.ply");
        for format in ["ascii", "binary_little_endian"] {
            let head = HEAD
                .replace("{F}", format)
                .replace("element vertex 2", &format!("element vertex {}", usize::MAX));
            let e = super::parse(p, (head + "1 2 3 4\n").as_bytes(), u64::MAX).unwrap_err();
            assert!(matches!(e, Error::Truncated { .. }), "{format}: {e}");
            let head = HEAD
                .replace("{F}", format)
                .replace("element vertex 2", "element vertex 3000000000");
            let e = parse(p, (head + "1 2 3 4\n").as_bytes()).unwrap_err();
            assert!(
                matches!(e, Error::TooManyPoints { count: 3_000_000_000, .. }),
                "{format}: {e}"
            );
        }
    }
}
