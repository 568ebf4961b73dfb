//! Overlays that explain themselves: the frame's cloud projected onto its image with each of a
//! few poses ([`vp2p_core::overlay::draw_projection`]), one panel above the other, each under
//! its title, and below them a legend and the depth colour bar with its marks in metres. Text
//! is set in the bundled font of [`crate::plot`].

use anyhow::Result;
use image::{Rgb, RgbImage};
use plotters::prelude::*;
use vp2p_core::io::Frame;
use vp2p_core::overlay::{depth_bar, draw_projection};
use vp2p_core::Rigid3;

use crate::plot::{register_font, PlotError, FAMILY};

/// Height of a panel's title band, of the legend's three lines and of the colour bar, pixels.
const TITLE_H: u32 = 26;
const LEGEND_H: u32 = 64;
const BAR_H: u32 = 14;
const MARKS_H: u32 = 22;
const MARGIN: u32 = 12;
const BACKGROUND: Rgb<u8> = Rgb([24, 24, 24]);

/// The legend's text under the panels.
pub const LEGEND: [&str; 3] = [
    "Each panel: the LiDAR points projected into the image with that panel's cam_from_lidar, coloured by depth.",
    "A right pose puts the points on the objects they hit (poles, car edges, the kerb); a wrong one shifts or turns them.",
    "Depth along the camera's axis, metres:",
];

/// The overlay of `frame` with `panels` (title, pose), points coloured up to `max_depth_m`.
pub fn overlay_figure(
    frame: &Frame,
    panels: &[(&str, &Rigid3)],
    max_depth_m: f32,
) -> Result<RgbImage> {
    let pictures: Vec<(&str, RgbImage)> = panels
        .iter()
        .map(|(title, pose)| {
            let img = draw_projection(
                &frame.image,
                &frame.intrinsics,
                &frame.cloud.xyz,
                pose,
                max_depth_m,
            );
            (*title, img)
        })
        .collect();
    Ok(labelled(&pictures, max_depth_m)?)
}

/// Pictures (title, panel) one above the other under their titles, then the legend and the
/// depth bar from 0 to `max_depth_m`.
pub fn labelled(panels: &[(&str, RgbImage)], max_depth_m: f32) -> Result<RgbImage, PlotError> {
    register_font()?;
    let w = panels.iter().map(|p| p.1.width()).max().unwrap_or(0).max(320);
    let footer = LEGEND_H + BAR_H + MARKS_H + MARGIN;
    let h = panels.iter().map(|p| TITLE_H + p.1.height()).sum::<u32>() + footer;
    let mut out = RgbImage::from_pixel(w, h, BACKGROUND);
    let mut titles = Vec::new();
    let mut y = 0;
    for (title, img) in panels {
        titles.push((*title, y));
        image::imageops::replace(&mut out, img, 0, (y + TITLE_H) as i64);
        y += TITLE_H + img.height();
    }
    let legend_y = y;
    let bar_y = legend_y + LEGEND_H;
    let bar_w = w - 2 * MARGIN;
    image::imageops::replace(&mut out, &depth_bar(bar_w, BAR_H), MARGIN as i64, bar_y as i64);
    let mut buf = out.into_raw();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let text = |size: u32| (FAMILY, size).into_font().color(&WHITE);
        for (title, y) in &titles {
            root.draw(&Text::new(title.to_string(), (MARGIN as i32, *y as i32 + 4), text(17)))?;
        }
        for (k, line) in LEGEND.iter().enumerate() {
            let y = legend_y as i32 + 4 + 19 * k as i32;
            root.draw(&Text::new(line.to_string(), (MARGIN as i32, y), text(14)))?;
        }
        let step = depth_step(max_depth_m);
        let mut d = 0.0f32;
        while d <= max_depth_m + 1e-3 {
            let x = MARGIN as i32 + ((d / max_depth_m) * (bar_w - 1) as f32).round() as i32;
            let label = if d + step > max_depth_m + 1e-3 {
                format!("{d:.0} m+")
            } else {
                format!("{d:.0}")
            };
            let lx = (x - 6).clamp(0, w as i32 - 40);
            root.draw(&Text::new(label, (lx, (bar_y + BAR_H + 3) as i32), text(13)))?;
            d += step;
        }
        root.present()?;
    }
    RgbImage::from_raw(w, h, buf)
        .ok_or_else(|| PlotError::Draw("the picture buffer has the wrong size".into()))
}

/// The spacing of the depth marks: 10 or 20 m, so that 5 to 9 marks fit.
fn depth_step(max_depth_m: f32) -> f32 {
    if max_depth_m > 90.0 {
        (max_depth_m / 4.0 / 10.0).round().max(1.0) * 10.0
    } else if max_depth_m > 45.0 {
        20.0
    } else {
        10.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bright(img: &RgbImage, rows: std::ops::Range<u32>) -> usize {
        rows.flat_map(|y| (0..img.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&c| c > 200))
            .count()
    }

    #[test]
    fn panels_get_titles_a_legend_and_the_depth_bar() {
        let a = RgbImage::from_pixel(400, 100, Rgb([0, 0, 0]));
        let b = RgbImage::from_pixel(400, 100, Rgb([0, 0, 0]));
        let img = labelled(&[("estimate", a), ("ground truth", b)], 80.0).unwrap();
        let panels_h = 2 * (TITLE_H + 100);
        assert_eq!(img.width(), 400);
        assert_eq!(img.height(), panels_h + LEGEND_H + BAR_H + MARKS_H + MARGIN);
        assert!(bright(&img, 0..TITLE_H) > 20, "the first title is written");
        assert!(bright(&img, TITLE_H + 100..2 * TITLE_H + 100) > 20, "the second title");
        assert_eq!(bright(&img, TITLE_H..TITLE_H + 100), 0, "the panel is left as it was");
        assert!(bright(&img, panels_h..panels_h + LEGEND_H) > 50, "the legend is written");
        let bar_y = panels_h + LEGEND_H + BAR_H / 2;
        assert_eq!(*img.get_pixel(MARGIN, bar_y), vp2p_core::overlay::depth_colour(0.0));
        assert_eq!(*img.get_pixel(400 - MARGIN - 1, bar_y), vp2p_core::overlay::depth_colour(1.0));
        let marks = panels_h + LEGEND_H + BAR_H..img.height();
        assert!(bright(&img, marks) > 20, "the depth marks are written");
        assert_eq!(depth_step(80.0), 20.0);
        assert_eq!(depth_step(40.0), 10.0);
    }
}
