//! Images: PNG and JPEG, decoded to 8-bit RGB.
//!
//! Within [`Limits`]: the file's size is checked before it is read, the image's width and
//! height (from its header) before it is decoded, and the decoder's allocations are capped.
//! A truncated file is refused, not decoded in part: a JPEG must run to its end-of-image marker
//! (the decoder itself would fill the missing rows), a PNG to its `IEND` chunk.

use std::io::Cursor;
use std::path::Path;

use image::{DynamicImage, ImageDecoder, ImageFormat, RgbImage};

use super::file::{read_file, Limits};
use crate::error::{Error, Result};

/// Reads a PNG or JPEG image as 8-bit RGB (grey and 16-bit images are converted), within the
/// default [`Limits`].
pub fn read_image(path: &Path) -> Result<RgbImage> {
    read_image_with(path, &Limits::DEFAULT)
}

/// [`read_image`] within `limits` (file size, pixels a side and in all, decoder memory).
pub fn read_image_with(path: &Path, limits: &Limits) -> Result<RgbImage> {
    let bytes = read_file(path, limits.max_image_bytes, "an image")?;
    decode_image(path, &bytes, limits)
}

/// A PNG or JPEG already in memory (a recording's compressed image) decoded as 8-bit RGB, with
/// [`read_image_with`]'s checks; `path` names it in errors.
pub fn decode_image(path: &Path, bytes: &[u8], limits: &Limits) -> Result<RgbImage> {
    let decoder = checked_decoder(path, bytes, limits)?;
    let img = DynamicImage::from_decoder(decoder)
        .map_err(|source| Error::Image { path: path.to_path_buf(), source })?;
    Ok(img.into_rgb8())
}

/// Reads only the size of an image (width, height), without decoding it.
pub fn read_image_size(path: &Path) -> Result<(u32, u32)> {
    let limits = Limits::DEFAULT;
    let bytes = read_file(path, limits.max_image_bytes, "an image")?;
    let size = checked_decoder(path, &bytes, &limits)?.dimensions();
    Ok(size)
}

/// The decoder of a complete PNG or JPEG whose size is within `limits`; nothing decoded yet.
fn checked_decoder<'a>(
    path: &Path,
    bytes: &'a [u8],
    limits: &Limits,
) -> Result<impl ImageDecoder + 'a> {
    let image_err = |source| Error::Image { path: path.to_path_buf(), source };
    // The content decides; the name (`.png`, `.jpg`) only when the content is no known format,
    // so that a damaged file gets the decoder's word on it.
    let mut reader = image::ImageReader::new(Cursor::new(bytes));
    if let Ok(named) = ImageFormat::from_path(path) {
        reader.set_format(named);
    }
    let reader = reader.with_guessed_format().map_err(|e| Error::io(path, e))?;
    let format = reader.format();
    if !matches!(format, Some(ImageFormat::Png | ImageFormat::Jpeg)) {
        return Err(Error::Unsupported {
            path: path.to_path_buf(),
            what: "not a PNG or JPEG image".into(),
        });
    }
    // The crate's limits too (width, height, memory), should a header lie about the size.
    let mut decoder_limits = image::Limits::default();
    decoder_limits.max_image_width = Some(limits.max_image_side);
    decoder_limits.max_image_height = Some(limits.max_image_side);
    decoder_limits.max_alloc = Some(limits.max_image_alloc);
    let decoder = reader.into_decoder().map_err(image_err)?;
    let (width, height) = decoder.dimensions();
    check_size(path, width, height, limits)?;
    match format {
        Some(ImageFormat::Jpeg) => {
            jpeg_end(bytes).map(|_| ()).map_err(|offset| Error::Truncated {
                path: path.to_path_buf(),
                offset: offset as u64,
                what: "the JPEG data end before their end-of-image marker".into(),
            })?
        }
        _ => png_end(bytes).map(|_| ()).map_err(|offset| Error::Truncated {
            path: path.to_path_buf(),
            offset: offset as u64,
            what: "the PNG file ends before its IEND chunk".into(),
        })?,
    }
    let mut decoder = decoder;
    decoder.set_limits(decoder_limits).map_err(image_err)?;
    Ok(decoder)
}

/// Refuses an image beyond `limits`' pixels a side or in all.
fn check_size(path: &Path, width: u32, height: u32, limits: &Limits) -> Result<()> {
    let too_large =
        |what: String| Err(Error::ImageTooLarge { path: path.to_path_buf(), width, height, what });
    if width > limits.max_image_side || height > limits.max_image_side {
        return too_large(format!("the {} pixels a side an image may have", limits.max_image_side));
    }
    if width as u64 * height as u64 > limits.max_image_pixels {
        return too_large(format!("the {} pixels an image may have", limits.max_image_pixels));
    }
    Ok(())
}

/// Where JPEG data end: the offset just past their end-of-image marker, or `Err(offset)` where
/// they stop before it. Marker segments are walked from the start-of-image marker, each skipped
/// by its length (so an EXIF thumbnail's own markers, inside APP1, do not count); the
/// entropy-coded data after each start-of-scan run to the next marker that is neither a
/// stuffed `FF 00` nor a restart marker. Bytes after the end-of-image marker are allowed.
fn jpeg_end(bytes: &[u8]) -> std::result::Result<usize, usize> {
    let len = bytes.len();
    if !bytes.starts_with(&[0xFF, 0xD8]) {
        return Err(0);
    }
    let mut i = 2;
    loop {
        if i >= len {
            return Err(len);
        }
        if bytes[i] != 0xFF {
            return Err(i);
        }
        while i < len && bytes[i] == 0xFF {
            i += 1; // fill bytes
        }
        let Some(&code) = bytes.get(i) else { return Err(len) };
        i += 1;
        match code {
            0xD9 => return Ok(i),
            0x01 | 0xD0..=0xD7 => continue, // markers without a segment
            0x00 => return Err(i - 2),
            _ => {
                let Some(seg) = bytes.get(i..i + 2) else { return Err(len) };
                let seg = u16::from_be_bytes([seg[0], seg[1]]) as usize;
                if seg < 2 {
                    return Err(i);
                }
                i += seg;
                if i > len {
                    return Err(len);
                }
                if code == 0xDA {
                    loop {
                        let Some(k) = bytes[i..].iter().position(|&b| b == 0xFF) else {
                            return Err(len);
                        };
                        i += k;
                        match bytes.get(i + 1) {
                            None => return Err(len),
                            Some(0x00 | 0xD0..=0xD7) => i += 2,
                            Some(0xFF) => i += 1,
                            Some(_) => break,
                        }
                    }
                }
            }
        }
    }
}

/// Where a PNG file ends: the offset just past its `IEND` chunk, or `Err(offset)` where its
/// chunks stop before it (chunks are walked by their lengths from the signature).
fn png_end(bytes: &[u8]) -> std::result::Result<usize, usize> {
    const SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
    if !bytes.starts_with(&SIGNATURE) {
        return Err(0);
    }
    let mut i = SIGNATURE.len();
    loop {
        let Some(head) = bytes.get(i..i + 8) else { return Err(bytes.len()) };
        let n = u32::from_be_bytes([head[0], head[1], head[2], head[3]]) as usize;
        let end = i.checked_add(12 + n).filter(|&e| e <= bytes.len()).ok_or(bytes.len())?;
        if &head[4..8] == b"IEND" {
            return Ok(end);
        }
        i = end;
    }
}

/// Whether a file name looks like an image this reader takes.
pub fn is_image_path(path: &Path) -> bool {
    matches!(
        path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref(),
        Some("png" | "jpg" | "jpeg")
    )
}

/// A PNG file of a few dozen bytes whose header announces an 8-bit grey image of `w x h`
/// pixels (its IDAT holds a few bytes only): a decoder that trusts the header before checking
/// its limits reserves `w * h` bytes. For tests and fuzzing seeds.
#[doc(hidden)]
pub fn png_announcing(w: u32, h: u32) -> Vec<u8> {
    fn crc32(bytes: &[u8]) -> u32 {
        let mut c = !0u32;
        for &b in bytes {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            }
        }
        !c
    }
    let mut out = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
    let mut chunk = |kind: &[u8; 4], data: &[u8]| {
        out.extend((data.len() as u32).to_be_bytes());
        let body = [kind.as_slice(), data].concat();
        out.extend(&body);
        out.extend(crc32(&body).to_be_bytes());
    };
    chunk(b"IHDR", &[w.to_be_bytes().as_slice(), &h.to_be_bytes(), &[8, 0, 0, 0, 0]].concat());
    chunk(b"IDAT", &[0x78, 0x9C, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01]);
    chunk(b"IEND", &[]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp_dir(name: &str) -> std::path::PathBuf {
        crate::io::file::test_dir("img", name)
    }

    /// A noisy image, so that the compressed data are not trivially short.
    fn noise(w: u32, h: u32) -> RgbImage {
        let mut rng = crate::rng::Rng::new(3);
        RgbImage::from_fn(w, h, |_, _| {
            image::Rgb([rng.below(256) as u8, rng.below(256) as u8, rng.below(256) as u8])
        })
    }

    #[test]
    fn decoder_errors_are_one_line() {
        // Found by fuzzing (target `image`): an empty or cut JPEG got the decoder's message
        // with two line breaks at its end.
        let dir = crate::io::file::test_dir("image", "one-line");
        let jpeg = {
            let mut out = std::io::Cursor::new(Vec::new());
            image::RgbImage::new(8, 8).write_to(&mut out, ImageFormat::Jpeg).unwrap();
            out.into_inner()
        };
        for (name, bytes) in
            [("empty.jpg", &[][..]), ("cut.jpg", &jpeg[..4]), ("empty.png", &[][..])]
        {
            let path = dir.join(name);
            std::fs::write(&path, bytes).unwrap();
            let e = read_image(&path).unwrap_err().to_string();
            assert!(
                e.starts_with(&path.display().to_string()) && !e.contains('\n'),
                "{name}: {e:?}"
            );
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn errors_quoting_json_keys_are_one_line() {
        // Found by fuzzing (target `contract`): a metadata JSON key holding an escaped line
        // break was quoted raw; calib.json keys (camera names) go the same way.
        let e = Error::Model { path: "m.onnx".into(), what: "unknown pair option 'a\nb'".into() }
            .to_string();
        assert_eq!(e, "m.onnx: unknown pair option 'a b'");
        let e = Error::calib("calib.json", "CAM\n_FRONT.cam2img is not a 3x3 matrix").to_string();
        assert_eq!(e, "calib.json: bad calibration: CAM _FRONT.cam2img is not a 3x3 matrix");
    }

    #[test]
    fn roundtrip_and_garbage() {
        let dir = tmp_dir("garbage");
        let png = dir.join("a.png");
        let mut img = RgbImage::new(8, 4);
        img.put_pixel(3, 2, image::Rgb([10, 20, 30]));
        img.save(&png).unwrap();
        let back = read_image(&png).unwrap();
        assert_eq!(back, img);
        assert_eq!(read_image_size(&png).unwrap(), (8, 4));
        let bad = dir.join("b.png");
        let bytes = std::fs::read(&png).unwrap();
        std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
        assert!(matches!(read_image(&bad), Err(Error::Image { .. } | Error::Truncated { .. })));
        let txt = dir.join("c.png");
        std::fs::write(&txt, b"hello").unwrap();
        assert!(matches!(read_image(&txt), Err(Error::Image { .. })));
        let other = dir.join("c.txt");
        std::fs::write(&other, b"hello").unwrap();
        assert!(matches!(read_image(&other), Err(Error::Unsupported { .. })));
        assert!(matches!(read_image(&dir.join("missing.png")), Err(Error::Io { .. })));
        assert!(matches!(read_image(&dir), Err(Error::NotRegularFile { .. })));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn every_truncation_of_a_png_or_jpeg_is_refused() {
        let dir = tmp_dir("truncated");
        let img = noise(40, 24);
        let mut jpeg = Vec::new();
        img.write_to(&mut Cursor::new(&mut jpeg), ImageFormat::Jpeg).unwrap();
        let mut png = Vec::new();
        DynamicImage::ImageRgb8(img.clone())
            .write_to(&mut Cursor::new(&mut png), ImageFormat::Png)
            .unwrap();
        for (name, bytes) in [("t.jpg", &jpeg), ("t.png", &png)] {
            let p = dir.join(name);
            std::fs::write(&p, bytes).unwrap();
            let whole = read_image(&p).unwrap();
            assert_eq!(whole.dimensions(), (40, 24));
            // Trailing bytes after the end are allowed.
            std::fs::write(&p, [bytes.as_slice(), b"trailer"].concat()).unwrap();
            assert_eq!(read_image(&p).unwrap(), whole);
            for cut in 0..bytes.len() {
                std::fs::write(&p, &bytes[..cut]).unwrap();
                let r = read_image(&p);
                assert!(r.is_err(), "{name} cut at {cut} of {} bytes decoded", bytes.len());
                assert!(!r.unwrap_err().to_string().is_empty());
            }
            std::fs::write(&p, &bytes[..bytes.len() - 2]).unwrap();
            let e = read_image(&p).unwrap_err();
            assert!(matches!(e, Error::Truncated { .. }), "{e}");
            assert!(
                e.to_string().contains(name) && e.to_string().contains("truncated at byte"),
                "{e}"
            );
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn jpeg_markers_inside_a_thumbnail_do_not_end_the_image() {
        // SOI, an APP1 segment whose payload holds a whole small JPEG (SOI ... EOI), then the
        // main image's frame cut before its end: still truncated.
        let inner = [0xFF, 0xD8, 0xFF, 0xD9];
        let mut app1 = vec![0xFF, 0xE1];
        app1.extend(((inner.len() + 2) as u16).to_be_bytes());
        app1.extend(inner);
        let mut data = vec![0xFF, 0xD8];
        data.extend(&app1);
        data.extend([0xFF, 0xDA, 0x00, 0x02, 0x12, 0xFF, 0x00, 0x34, 0xFF, 0xD0, 0x56]);
        assert_eq!(jpeg_end(&data), Err(data.len()));
        data.extend([0xFF, 0xD9]);
        assert_eq!(jpeg_end(&data), Ok(data.len()));
    }

    #[test]
    fn oversized_images_are_refused_before_they_are_decoded() {
        let dir = tmp_dir("large");
        // A grey PNG whose header announces 20000 x 20000 pixels (400 MB decoded): refused from
        // its header, before any pixel data are looked at.
        let p = dir.join("huge.png");
        std::fs::write(&p, png_announcing(20_000, 20_000)).unwrap();
        let t = std::time::Instant::now();
        let e = read_image(&p).unwrap_err();
        assert!(matches!(e, Error::ImageTooLarge { width: 20_000, height: 20_000, .. }), "{e}");
        assert!(
            e.to_string().contains(
                "huge.png: image is 20000 x 20000 pixels, more than the 16384 pixels a side"
            ),
            "{e}"
        );
        assert!(matches!(read_image_size(&p), Err(Error::ImageTooLarge { .. })));
        assert!(t.elapsed().as_secs_f64() < 5.0, "refused from the header");
        // Within the sides but beyond the pixel count, and a custom limit.
        let small = dir.join("small.png");
        noise(30, 20).save(&small).unwrap();
        let tight = Limits { max_image_pixels: 599, ..Limits::DEFAULT };
        let e = read_image_with(&small, &tight).unwrap_err();
        assert!(e.to_string().contains("more than the 599 pixels an image may have"), "{e}");
        assert!(
            read_image_with(&small, &Limits { max_image_pixels: 600, ..Limits::DEFAULT }).is_ok()
        );
        let e = read_image_with(&small, &Limits { max_image_bytes: 10, ..Limits::DEFAULT })
            .unwrap_err();
        assert!(matches!(e, Error::TooLarge { .. }), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
