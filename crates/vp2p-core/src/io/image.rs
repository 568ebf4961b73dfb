//! Images: PNG and JPEG, decoded to 8-bit RGB.

use std::path::Path;

use image::RgbImage;

use crate::error::{Error, Result};

/// Reads a PNG or JPEG image as 8-bit RGB (grey and 16-bit images are converted).
pub fn read_image(path: &Path) -> Result<RgbImage> {
    let reader = image::ImageReader::open(path).map_err(|e| Error::io(path, e))?;
    let reader = reader.with_guessed_format().map_err(|e| Error::io(path, e))?;
    match reader.format() {
        Some(image::ImageFormat::Png | image::ImageFormat::Jpeg) => {}
        _ => {
            return Err(Error::Unsupported { path: path.to_path_buf(), what: "not a PNG or JPEG image".into() });
        }
    }
    let img = reader.decode().map_err(|source| Error::Image { path: path.to_path_buf(), source })?;
    Ok(img.to_rgb8())
}

/// Reads only the size of an image (width, height), without decoding it.
pub fn read_image_size(path: &Path) -> Result<(u32, u32)> {
    let reader = image::ImageReader::open(path).map_err(|e| Error::io(path, e))?;
    let reader = reader.with_guessed_format().map_err(|e| Error::io(path, e))?;
    reader.into_dimensions().map_err(|source| Error::Image { path: path.to_path_buf(), source })
}

/// Whether a file name looks like an image this reader takes.
pub fn is_image_path(path: &Path) -> bool {
    matches!(
        path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref(),
        Some("png" | "jpg" | "jpeg")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip_and_garbage() {
        let dir = std::env::temp_dir().join(format!("vp2p-img-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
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
        assert!(matches!(read_image(&bad), Err(Error::Image { .. })));
        let txt = dir.join("c.png");
        std::fs::write(&txt, b"hello").unwrap();
        assert!(matches!(read_image(&txt), Err(Error::Image { .. })));
        let other = dir.join("c.txt");
        std::fs::write(&other, b"hello").unwrap();
        assert!(matches!(read_image(&other), Err(Error::Unsupported { .. })));
        assert!(matches!(read_image(&dir.join("missing.png")), Err(Error::Io { .. })));
        std::fs::remove_dir_all(&dir).ok();
    }
}
