//! Pictures of a registration: the cloud projected onto the image with a pose, coloured by depth.
//!
//! [`draw_projection`] darkens the image (so the points stand out), projects every point with
//! `cam_from_lidar` and the image's intrinsics, and paints it as a small square coloured by its
//! depth (near red, through yellow and green, to far blue at `max_depth_m`), far points first so
//! near ones stay visible. [`stack_vertical`] puts pictures one above the other (the estimate
//! above the ground truth, in `vp2p register --overlay`); [`depth_bar`] is the colour map's key,
//! which the tool sets under the panels with their titles and its depth marks.

use image::{Rgb, RgbImage};
use nalgebra::Point3;

use crate::geometry::{Intrinsics, Rigid3};

/// The depth colour map: `t` in [0, 1] from red (near) to blue (far), a jet-like ramp.
pub fn depth_colour(t: f32) -> Rgb<u8> {
    // Jet, read from its bright red (x = 0.875) down to its bright blue (x = 0.125).
    let x = 0.875 - 0.75 * t.clamp(0.0, 1.0);
    let ch = |c: f32| ((1.5 - (4.0 * x - c).abs()).clamp(0.0, 1.0) * 255.0).round() as u8;
    Rgb([ch(3.0), ch(2.0), ch(1.0)])
}

/// The depth at which [`draw_projection`]'s colours reach blue in the tool's overlays, metres.
pub const OVERLAY_MAX_DEPTH_M: f32 = 80.0;

/// The key of [`depth_colour`]: `width` x `height` pixels, near (red) on the left to far (blue)
/// on the right, column `x` the colour of depth `x / (width - 1)` of the range.
pub fn depth_bar(width: u32, height: u32) -> RgbImage {
    let span = width.saturating_sub(1).max(1) as f32;
    RgbImage::from_fn(width.max(1), height.max(1), |x, _| depth_colour(x as f32 / span))
}

/// The image with `points` (LiDAR frame) projected by `cam_from_lidar` (module header).
pub fn draw_projection(
    image: &RgbImage,
    intrinsics: &Intrinsics,
    points: &[[f32; 3]],
    cam_from_lidar: &Rigid3,
    max_depth_m: f32,
) -> RgbImage {
    let mut out = image.clone();
    for p in out.pixels_mut() {
        *p = Rgb(p.0.map(|v| (v as f32 * 0.45) as u8));
    }
    let (w, h) = out.dimensions();
    let r = ((w.max(h) as f32 / 600.0).round() as i64).max(1);
    let mut proj: Vec<(f32, i64, i64)> = points
        .iter()
        .filter_map(|p| {
            let q = cam_from_lidar * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let uv = intrinsics.project(&q)?;
            let (u, v) = (uv.x.floor(), uv.y.floor());
            (u >= 0.0 && v >= 0.0 && u < w as f64 && v < h as f64)
                .then(|| (q.z as f32, u as i64, v as i64))
        })
        .collect();
    proj.sort_by(|a, b| b.0.total_cmp(&a.0));
    let max_depth = if max_depth_m > 0.0 { max_depth_m } else { 80.0 };
    for (z, u, v) in proj {
        let c = depth_colour(z / max_depth);
        for y in (v - r + 1).max(0)..=(v + r - 1).min(h as i64 - 1) {
            for x in (u - r + 1).max(0)..=(u + r - 1).min(w as i64 - 1) {
                out.put_pixel(x as u32, y as u32, c);
            }
        }
    }
    out
}

/// The pictures one above the other, separated by a white band of `gap` rows; narrower ones are
/// padded with black on the right.
pub fn stack_vertical(images: &[&RgbImage], gap: u32) -> RgbImage {
    let w = images.iter().map(|i| i.width()).max().unwrap_or(0);
    let h = images.iter().map(|i| i.height()).sum::<u32>()
        + gap * images.len().saturating_sub(1) as u32;
    let mut out = RgbImage::new(w.max(1), h.max(1));
    let mut y0 = 0;
    for (k, img) in images.iter().enumerate() {
        if k > 0 {
            for y in y0..y0 + gap {
                for x in 0..w {
                    out.put_pixel(x, y, Rgb([255, 255, 255]));
                }
            }
            y0 += gap;
        }
        image::imageops::replace(&mut out, *img, 0, y0 as i64);
        y0 += img.height();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn colours_run_from_red_to_blue_and_points_land_where_they_project() {
        let near = depth_colour(0.0);
        let far = depth_colour(1.0);
        assert!(near[0] > 200 && near[2] < 50, "{near:?}");
        assert!(far[2] > 200 && far[0] < 50, "{far:?}");
        let k = Intrinsics::new(100.0, 100.0, 50.0, 25.0, 100, 50).unwrap();
        let img = RgbImage::from_pixel(100, 50, Rgb([200, 200, 200]));
        let pose = crate::geometry::yaw_about_y(0.0, Vector3::zeros());
        let out = draw_projection(&img, &k, &[[0.0, 0.0, 5.0], [0.0, 0.0, -5.0]], &pose, 80.0);
        assert_eq!(*out.get_pixel(50, 25), depth_colour(5.0 / 80.0));
        assert_eq!(out.get_pixel(10, 10)[0], 90);
        let s = stack_vertical(&[&out, &img], 4);
        assert_eq!(s.dimensions(), (100, 104));
        assert_eq!(*s.get_pixel(3, 51), Rgb([255, 255, 255]));
        assert_eq!(*s.get_pixel(3, 60), Rgb([200, 200, 200]));
        let bar = depth_bar(81, 3);
        assert_eq!(*bar.get_pixel(0, 2), near);
        assert_eq!(*bar.get_pixel(80, 0), far);
        assert_eq!(*bar.get_pixel(5, 1), depth_colour(5.0 / 80.0));
    }
}
