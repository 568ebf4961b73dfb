//! PCD `DATA binary_compressed`, PCL's compressed form: after the header line, the compressed
//! size and the uncompressed size (little-endian u32 each), then an LZF stream that
//! decompresses to the points stored field by field (structure of arrays: every point's first
//! field, then every point's second field, ...). Sizes are checked before anything is
//! reserved: the uncompressed size must be the header's points times its record size, within
//! the cloud byte cap and within what LZF can expand the compressed bytes to.

use std::path::Path;

use super::scalar::{FieldAt, XyzILayout};
use crate::error::{Error, Result};

/// Bytes one LZF input byte can expand to at most: a 3-byte back-reference copies 264 bytes.
const LZF_MAX_RATIO: u64 = 88;

/// The points of a compressed block, gathered into packed records of x, y, z (and intensity)
/// and the layout of those records.
pub(crate) struct Unpacked {
    pub records: Vec<u8>,
    pub layout: XyzILayout,
}

/// Decompresses the block `data` (at byte `offset` of the file) holding `count` points of
/// `layout`, and gathers their x, y, z and intensity. `count` must already be within the cap on
/// points; `max_bytes` bounds the decompressed block.
pub(crate) fn unpack(
    path: &Path,
    data: &[u8],
    offset: usize,
    layout: &XyzILayout,
    count: usize,
    max_bytes: u64,
) -> Result<Unpacked> {
    let corrupt = |at: usize, what: String| Error::Corrupt {
        path: path.to_path_buf(),
        offset: (offset + at) as u64,
        what,
    };
    let (Some(c), Some(u)) = (data.get(0..4), data.get(4..8)) else {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            offset: (offset + data.len()) as u64,
            what: "binary_compressed data ends before its two sizes (8 bytes)".into(),
        });
    };
    let compressed = u32::from_le_bytes(c.try_into().unwrap_or_default()) as u64;
    let uncompressed = u32::from_le_bytes(u.try_into().unwrap_or_default()) as u64;
    let expected = (count as u64).checked_mul(layout.record_bytes as u64);
    if expected != Some(uncompressed) {
        let expected = expected.map_or_else(|| "more than 2^64".to_string(), |n| n.to_string());
        return Err(corrupt(
            4,
            format!(
                "the header announces {count} points of {} bytes ({expected} bytes), the compressed block says {uncompressed} bytes",
                layout.record_bytes
            ),
        ));
    }
    if uncompressed > max_bytes {
        return Err(Error::TooLarge {
            path: path.to_path_buf(),
            len: uncompressed,
            limit: max_bytes,
            what: "a decompressed cloud".into(),
        });
    }
    let body = &data[8..];
    if compressed > body.len() as u64 {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            offset: (offset + data.len()) as u64,
            what: format!(
                "the compressed block announces {compressed} bytes, {} remain",
                body.len()
            ),
        });
    }
    if uncompressed > compressed.saturating_mul(LZF_MAX_RATIO) {
        return Err(corrupt(
            0,
            format!("{compressed} compressed bytes cannot decompress to {uncompressed}"),
        ));
    }
    let mut soa = Vec::new();
    soa.try_reserve_exact(uncompressed as usize).map_err(|_| Error::TooLarge {
        path: path.to_path_buf(),
        len: uncompressed,
        limit: max_bytes,
        what: "a decompressed cloud (no memory for it)".into(),
    })?;
    soa.resize(uncompressed as usize, 0);
    match lzf_rust::decompress(&body[..compressed as usize], &mut soa) {
        Ok(n) if n as u64 == uncompressed => {}
        Ok(n) => {
            return Err(corrupt(
                8,
                format!(
                    "the LZF block decompresses to {n} bytes, not the {uncompressed} announced"
                ),
            ))
        }
        Err(e) => return Err(corrupt(8, format!("the LZF block does not decompress ({e})"))),
    }
    gather(&soa, layout, count).map_err(|w| corrupt(8, w.into()))
}

/// Packs x, y, z and intensity of every point of the structure-of-arrays block `soa` into
/// records of their own (little-endian, as PCL writes them).
fn gather(soa: &[u8], layout: &XyzILayout, count: usize) -> Result<Unpacked, &'static str> {
    let picked: Vec<&FieldAt> = layout.xyz.iter().chain(layout.intensity.iter()).collect();
    let mut fields = Vec::with_capacity(picked.len());
    for (f, name) in picked.iter().zip(["x", "y", "z", "intensity"]) {
        fields.push((name.to_string(), f.scalar, 1));
    }
    let packed = XyzILayout::from_fields(&fields)?;
    let mut records = Vec::with_capacity(count * packed.record_bytes);
    for i in 0..count {
        for f in &picked {
            let at = count * f.byte + i * f.width;
            records.extend_from_slice(&soa[at..at + f.scalar.size()]);
        }
    }
    Ok(Unpacked { records, layout: packed })
}
