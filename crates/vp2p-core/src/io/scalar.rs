//! Scalar field types of the self-describing cloud formats (PCD, PLY) and a reader of one
//! record's x, y, z and optional intensity.

/// A stored scalar: float, unsigned or signed integer, of `size` bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Scalar {
    F32,
    F64,
    U8,
    U16,
    U32,
    U64,
    I8,
    I16,
    I32,
    I64,
}

impl Scalar {
    /// From PCD's `TYPE` letter and `SIZE`.
    pub(crate) fn from_pcd(kind: &str, size: usize) -> Option<Self> {
        Some(match (kind, size) {
            ("F", 4) => Self::F32,
            ("F", 8) => Self::F64,
            ("U", 1) => Self::U8,
            ("U", 2) => Self::U16,
            ("U", 4) => Self::U32,
            ("U", 8) => Self::U64,
            ("I", 1) => Self::I8,
            ("I", 2) => Self::I16,
            ("I", 4) => Self::I32,
            ("I", 8) => Self::I64,
            _ => return None,
        })
    }

    /// From a PLY property type name.
    pub(crate) fn from_ply(name: &str) -> Option<Self> {
        Some(match name {
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            "uchar" | "uint8" => Self::U8,
            "ushort" | "uint16" => Self::U16,
            "uint" | "uint32" => Self::U32,
            "char" | "int8" => Self::I8,
            "short" | "int16" => Self::I16,
            "int" | "int32" => Self::I32,
            _ => return None,
        })
    }

    pub(crate) fn size(self) -> usize {
        match self {
            Self::U8 | Self::I8 => 1,
            Self::U16 | Self::I16 => 2,
            Self::F32 | Self::U32 | Self::I32 => 4,
            Self::F64 | Self::U64 | Self::I64 => 8,
        }
    }

    /// Decodes a value of the given byte order; `b` holds at least `size()` bytes.
    pub(crate) fn decode(self, b: &[u8], order: ByteOrder) -> f32 {
        let mut w = [0u8; 8];
        let n = self.size();
        w[..n].copy_from_slice(&b[..n]);
        if order == ByteOrder::Big {
            w[..n].reverse();
        }
        let (w2, w4) = ([w[0], w[1]], [w[0], w[1], w[2], w[3]]);
        match self {
            Self::F32 => f32::from_le_bytes(w4),
            Self::F64 => f64::from_le_bytes(w) as f32,
            Self::U8 => w[0] as f32,
            Self::U16 => u16::from_le_bytes(w2) as f32,
            Self::U32 => u32::from_le_bytes(w4) as f32,
            Self::U64 => u64::from_le_bytes(w) as f32,
            Self::I8 => w[0] as i8 as f32,
            Self::I16 => i16::from_le_bytes(w2) as f32,
            Self::I32 => i32::from_le_bytes(w4) as f32,
            Self::I64 => i64::from_le_bytes(w) as f32,
        }
    }
}

/// The byte order of binary records.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum ByteOrder {
    Little,
    Big,
}

/// How the records after a header are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Encoding {
    /// Whitespace-separated numbers, one record a line.
    Ascii,
    /// Packed records of the given byte order.
    Binary(ByteOrder),
}

/// Names under which formats store intensity.
pub(crate) const INTENSITY_NAMES: [&str; 5] =
    ["intensity", "reflectance", "scalar_intensity", "remission", "i"];

/// One field of a record layout: its byte offset in the record, its token index in ascii and
/// the bytes of the whole field (`size x count`).
#[derive(Clone, Copy, Debug)]
pub(crate) struct FieldAt {
    pub byte: usize,
    pub token: usize,
    pub scalar: Scalar,
    pub width: usize,
}

/// Where x, y, z and (optionally) intensity live in a record.
#[derive(Clone, Copy, Debug)]
pub(crate) struct XyzILayout {
    pub xyz: [FieldAt; 3],
    pub intensity: Option<FieldAt>,
    pub record_bytes: usize,
    pub record_tokens: usize,
}

impl XyzILayout {
    /// Builds the layout from `(name, scalar, count)` fields in order; `Err` names the first
    /// missing coordinate, a coordinate (or the intensity) of count 0, or a record too large.
    pub(crate) fn from_fields(fields: &[(String, Scalar, usize)]) -> Result<Self, &'static str> {
        let (mut byte, mut token) = (0usize, 0usize);
        let mut found: [Option<FieldAt>; 4] = [None; 4];
        for (name, scalar, count) in fields {
            let width = scalar.size().checked_mul(*count).ok_or("a field's COUNT is too large")?;
            let at = FieldAt { byte, token, scalar: *scalar, width };
            let lname = name.to_ascii_lowercase();
            let slot = match lname.as_str() {
                "x" => Some(0),
                "y" => Some(1),
                "z" => Some(2),
                n if INTENSITY_NAMES.contains(&n) && found[3].is_none() => Some(3),
                _ => None,
            };
            if let Some(k) = slot {
                if *count == 0 {
                    return Err("a coordinate or intensity field has COUNT 0");
                }
                // `x x y z`: which x would be the point's?
                if k < 3 && found[k].is_some() {
                    return Err("a coordinate field (x, y or z) is named twice");
                }
                found[k] = Some(at);
            }
            byte = byte.checked_add(width).ok_or("the fields' COUNTs are too large")?;
            token = token.checked_add(*count).ok_or("the fields' COUNTs are too large")?;
        }
        let get = |i: usize, name| found[i].ok_or(name);
        Ok(Self {
            xyz: [get(0, "no x field")?, get(1, "no y field")?, get(2, "no z field")?],
            intensity: found[3],
            record_bytes: byte,
            record_tokens: token,
        })
    }

    /// Decodes x, y, z, intensity (0 when absent) from a binary record.
    pub(crate) fn decode_binary(&self, rec: &[u8], order: ByteOrder) -> [f32; 4] {
        let get = |f: &FieldAt| f.scalar.decode(&rec[f.byte..f.byte + f.scalar.size()], order);
        [
            get(&self.xyz[0]),
            get(&self.xyz[1]),
            get(&self.xyz[2]),
            self.intensity.as_ref().map_or(0.0, get),
        ]
    }

    /// Decodes from whitespace-separated ascii tokens; `Err(token)` on an unparsable token.
    pub(crate) fn decode_ascii<'a>(&self, tokens: &[&'a str]) -> Result<[f32; 4], &'a str> {
        let get = |f: &FieldAt| tokens[f.token].parse::<f32>().map_err(|_| tokens[f.token]);
        Ok([
            get(&self.xyz[0])?,
            get(&self.xyz[1])?,
            get(&self.xyz[2])?,
            match &self.intensity {
                Some(f) => get(f)?,
                None => 0.0,
            },
        ])
    }
}

/// What a reader does with a point whose x, y and z are all NaN.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum NanPoints {
    /// An error, like any other non-finite value.
    Refuse,
    /// Skipped: PCL's "no return" (an organised cloud keeps a NaN point in every cell the
    /// sensor saw nothing in). A point with only some coordinates NaN, or an Inf, is still an
    /// error.
    SkipNoReturn,
}

/// Decodes `count` records of `layout` from `body` (which starts at byte `body_offset` and line
/// `first_line` of the file), in binary (either byte order) or ascii form, checking finiteness
/// (all-NaN points as `nan_points` says; the index in an error counts the file's records).
/// `count` is checked before anything is reserved: against `max_points`, then against what
/// `body` can hold (binary: `count` whole records; ascii: a line of at least one character and
/// one separator per value).
#[allow(clippy::too_many_arguments)]
pub(crate) fn read_records(
    path: &std::path::Path,
    body: &[u8],
    body_offset: usize,
    first_line: usize,
    layout: &XyzILayout,
    count: usize,
    encoding: Encoding,
    max_points: u64,
    nan_points: NanPoints,
) -> crate::Result<crate::PointCloud> {
    let ascii = encoding == Encoding::Ascii;
    use crate::error::Error;
    if count as u64 > max_points {
        return Err(Error::TooManyPoints {
            path: path.to_path_buf(),
            count: count as u64,
            limit: max_points,
        });
    }
    let end = (body_offset + body.len()) as u64;
    if ascii {
        let most = (body.len() + 1) / (2 * layout.record_tokens.max(1));
        if count > most {
            return Err(Error::Truncated {
                path: path.to_path_buf(),
                offset: end,
                what: format!("the header announces {count} points, the {} bytes after the header hold at most {most}", body.len()),
            });
        }
    } else {
        let need = count.checked_mul(layout.record_bytes);
        if need.is_none_or(|need| body.len() < need) {
            let whole = body.len() / layout.record_bytes.max(1);
            let need = need.map_or_else(|| "more than 2^64".to_string(), |n| n.to_string());
            return Err(Error::Truncated {
                path: path.to_path_buf(),
                offset: end,
                what: format!(
                    "the header announces {count} points of {} bytes ({need} bytes), {} bytes remain ({whole} whole points)",
                    layout.record_bytes,
                    body.len()
                ),
            });
        }
    }
    let mut cloud =
        crate::PointCloud { xyz: Vec::with_capacity(count), intensity: Vec::with_capacity(count) };
    let mut push = |i: usize, offset: usize, v: [f32; 4]| -> crate::Result<()> {
        if nan_points == NanPoints::SkipNoReturn && v[..3].iter().all(|c| c.is_nan()) {
            return Ok(());
        }
        super::point_checks::check_finite(path, i, offset as u64, &v)?;
        cloud.xyz.push([v[0], v[1], v[2]]);
        cloud.intensity.push(v[3]);
        Ok(())
    };
    if ascii {
        let mut rows = super::text::lines_with_offsets(body)
            .filter(|(_, l, _)| !l.iter().all(u8::is_ascii_whitespace));
        let mut offset = body_offset;
        for i in 0..count {
            let Some((n, line, next)) = rows.next() else {
                return Err(Error::Truncated {
                    path: path.to_path_buf(),
                    offset: (body_offset + body.len()) as u64,
                    what: format!("the header announces {count} points, the file ends after {i}"),
                });
            };
            let line_no = first_line + n - 1;
            let text = std::str::from_utf8(line).map_err(|_| Error::Malformed {
                path: path.to_path_buf(),
                line: line_no,
                what: "not valid text".into(),
            })?;
            let tokens: Vec<&str> = text.split_whitespace().collect();
            // Fewer values is a short row; more is not the header's layout either.
            if tokens.len() != layout.record_tokens {
                return Err(Error::Malformed {
                    path: path.to_path_buf(),
                    line: line_no,
                    what: format!(
                        "{} values where the header declares {}",
                        tokens.len(),
                        layout.record_tokens
                    ),
                });
            }
            let v = layout.decode_ascii(&tokens).map_err(|tok| Error::Malformed {
                path: path.to_path_buf(),
                line: line_no,
                what: format!("'{tok}' is not a number"),
            })?;
            push(i, offset, v)?;
            offset = body_offset + next;
        }
    } else if let Encoding::Binary(order) = encoding {
        let need = count * layout.record_bytes;
        for (i, rec) in body[..need].chunks_exact(layout.record_bytes).enumerate() {
            push(i, body_offset + i * layout.record_bytes, layout.decode_binary(rec, order))?;
        }
    }
    super::point_checks::non_empty(path, cloud)
}
