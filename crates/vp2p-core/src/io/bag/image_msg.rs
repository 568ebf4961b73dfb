//! A recording's image messages as 8-bit RGB: `sensor_msgs/Image` in `rgb8`, `bgr8`, `rgba8`,
//! `bgra8`, `mono8` or `mono16` (alpha dropped; grey repeated in the three channels; 16-bit
//! grey by its high byte), rows `step` bytes apart; `sensor_msgs/CompressedImage` holding a
//! PNG or a JPEG, decoded with the checks of [`crate::io::image`].

use std::path::Path;

use image::RgbImage;

use super::messages::{CompressedImageMsg, ImageMsg};
use crate::error::{Error, Result};
use crate::io::file::Limits;

/// The encodings [`raw_to_rgb`] takes, and their bytes per pixel.
pub const ENCODINGS: [(&str, usize); 6] =
    [("rgb8", 3), ("bgr8", 3), ("rgba8", 4), ("bgra8", 4), ("mono8", 1), ("mono16", 2)];

/// A raw image message as RGB; `source` names the message in errors.
pub fn raw_to_rgb(m: &ImageMsg, source: &Path, limits: &Limits) -> Result<RgbImage> {
    let bad = |what: String| Err(Error::Corrupt { path: source.to_path_buf(), offset: 0, what });
    let Some(&(_, bpp)) = ENCODINGS.iter().find(|(e, _)| *e == m.encoding) else {
        return Err(Error::Unsupported {
            path: source.to_path_buf(),
            what: format!(
                "image encoding '{}' (known: {})",
                m.encoding,
                ENCODINGS.map(|(e, _)| e).join(", ")
            ),
        });
    };
    let (w, h) = (m.width, m.height);
    if w == 0 || h == 0 {
        return bad(format!("the image is {w} x {h} pixels"));
    }
    if w > limits.max_image_side
        || h > limits.max_image_side
        || w as u64 * h as u64 > limits.max_image_pixels
    {
        return Err(Error::ImageTooLarge {
            path: source.to_path_buf(),
            width: w,
            height: h,
            what: format!("the {} pixels an image may have", limits.max_image_pixels),
        });
    }
    let row = w as u64 * bpp as u64;
    if (m.step as u64) < row {
        return bad(format!("step {} is shorter than a row of {w} {} pixels", m.step, m.encoding));
    }
    let need = (h as u64 - 1) * m.step as u64 + row;
    if (m.data.len() as u64) < need {
        return bad(format!(
            "data holds {} bytes, fewer than the {need} of {h} rows of {w} {} pixels",
            m.data.len(),
            m.encoding
        ));
    }
    let mut out = RgbImage::new(w, h);
    let buf: &mut [u8] = &mut out;
    for y in 0..h as usize {
        let src = &m.data[y * m.step as usize..][..row as usize];
        let dst = &mut buf[y * w as usize * 3..][..w as usize * 3];
        match m.encoding.as_str() {
            "rgb8" => dst.copy_from_slice(src),
            "bgr8" | "bgra8" | "rgba8" => {
                for (d, s) in dst.chunks_exact_mut(3).zip(src.chunks_exact(bpp)) {
                    if m.encoding.starts_with('b') {
                        d.copy_from_slice(&[s[2], s[1], s[0]]);
                    } else {
                        d.copy_from_slice(&s[..3]);
                    }
                }
            }
            "mono8" => {
                for (d, &s) in dst.chunks_exact_mut(3).zip(src) {
                    d.fill(s);
                }
            }
            _ => {
                for (d, s) in dst.chunks_exact_mut(3).zip(src.chunks_exact(2)) {
                    let v = if m.is_bigendian {
                        u16::from_be_bytes([s[0], s[1]])
                    } else {
                        u16::from_le_bytes([s[0], s[1]])
                    };
                    d.fill((v >> 8) as u8);
                }
            }
        }
    }
    Ok(out)
}

/// A compressed image message (PNG or JPEG, whatever its `format` says) as RGB.
pub fn compressed_to_rgb(
    m: &CompressedImageMsg,
    source: &Path,
    limits: &Limits,
) -> Result<RgbImage> {
    crate::io::image::decode_image(source, m.data, limits)
}

#[cfg(test)]
mod tests {
    use super::super::messages::Header;
    use super::*;

    fn msg<'a>(encoding: &str, w: u32, h: u32, step: u32, data: &'a [u8]) -> ImageMsg<'a> {
        ImageMsg {
            header: Header { sec: 0, nanosec: 0, frame_id: String::new() },
            height: h,
            width: w,
            encoding: encoding.into(),
            is_bigendian: false,
            step,
            data,
        }
    }

    #[test]
    fn every_encoding_gives_the_same_rgb() {
        let src = Path::new("t");
        let l = Limits::DEFAULT;
        // Two rows of two pixels, each row padded by 1 byte.
        let rgb = [[10u8, 20, 30], [40, 50, 60], [70, 80, 90], [100, 110, 120]];
        let want: Vec<u8> = rgb.concat();
        let pack = |f: &dyn Fn(&[u8; 3]) -> Vec<u8>, bpp: usize| {
            let mut d = Vec::new();
            for row in rgb.chunks(2) {
                for p in row {
                    d.extend(f(p));
                }
                d.push(0xff);
            }
            (d, (2 * bpp + 1) as u32)
        };
        for (enc, f, bpp) in [
            ("rgb8", &(|p: &[u8; 3]| p.to_vec()) as &dyn Fn(&[u8; 3]) -> Vec<u8>, 3),
            ("bgr8", &|p: &[u8; 3]| vec![p[2], p[1], p[0]], 3),
            ("rgba8", &|p: &[u8; 3]| vec![p[0], p[1], p[2], 7], 4),
            ("bgra8", &|p: &[u8; 3]| vec![p[2], p[1], p[0], 7], 4),
        ] {
            let (d, step) = pack(f, bpp);
            let img = raw_to_rgb(&msg(enc, 2, 2, step, &d), src, &l).unwrap();
            assert_eq!(img.as_raw(), &want, "{enc}");
        }
        let img = raw_to_rgb(&msg("mono8", 2, 1, 2, &[5, 250]), src, &l).unwrap();
        assert_eq!(img.as_raw(), &vec![5, 5, 5, 250, 250, 250]);
        let mono16 = [0x34u8, 0x12, 0xff, 0xab];
        let img = raw_to_rgb(&msg("mono16", 2, 1, 4, &mono16), src, &l).unwrap();
        assert_eq!(img.as_raw(), &vec![0x12, 0x12, 0x12, 0xab, 0xab, 0xab]);
    }

    #[test]
    fn refuses_unknown_encodings_short_data_and_short_steps() {
        let src = Path::new("t");
        let l = Limits::DEFAULT;
        let e = raw_to_rgb(&msg("yuv422", 1, 1, 2, &[0, 0]), src, &l).unwrap_err();
        assert!(e.to_string().contains("image encoding 'yuv422'"), "{e}");
        let e = raw_to_rgb(&msg("rgb8", 2, 2, 6, &[0; 11]), src, &l).unwrap_err();
        assert!(e.to_string().contains("fewer than the 12"), "{e}");
        let e = raw_to_rgb(&msg("rgb8", 2, 2, 5, &[0; 12]), src, &l).unwrap_err();
        assert!(e.to_string().contains("step 5"), "{e}");
        let e = raw_to_rgb(&msg("rgb8", 100_000, 100_000, 300_000, &[]), src, &l).unwrap_err();
        assert!(matches!(e, Error::ImageTooLarge { .. }), "{e}");
    }
}
