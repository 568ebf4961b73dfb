//! Error-distribution plots as PNG pictures, drawn into an `RgbImage` with the built-in font:
//! cumulative distributions (one curve per model, the Acc threshold marked) and histograms.

use image::{Rgb, RgbImage};

use crate::font::{draw_text, draw_text_up, text_width, GLYPH_H};

const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const BLACK: Rgb<u8> = Rgb([20, 20, 20]);
const GREY: Rgb<u8> = Rgb([215, 215, 215]);
const RED: Rgb<u8> = Rgb([200, 30, 30]);
/// Model colours, in `--models` order (cycled).
const PALETTE: [Rgb<u8>; 6] = [Rgb([31, 119, 180]), Rgb([255, 127, 14]), Rgb([44, 160, 44]), Rgb([148, 103, 189]), Rgb([140, 86, 75]), Rgb([227, 119, 194])];

pub fn model_color(i: usize) -> Rgb<u8> {
    PALETTE[i % PALETTE.len()]
}

/// A data series: its label, its values (finite ones; a failed pair is left out of `values`
/// but counted in `total`).
pub struct Series<'a> {
    pub label: &'a str,
    pub values: Vec<f64>,
    pub total: usize,
}

/// The smallest "nice" number (1, 2 or 5 times a power of ten) at or above `x`.
fn nice_ceil(x: f64) -> f64 {
    if !(x > 0.0) || !x.is_finite() {
        return 1.0;
    }
    let p = 10f64.powf(x.log10().floor());
    [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * p).find(|v| *v >= x * (1.0 - 1e-12)).unwrap_or(10.0 * p)
}

/// The x range of a plot: covers the threshold twice over and 90 % of the values, capped at
/// `cap` (beyond it, values are clipped into the last bin or leave the CDF short of 1).
pub fn x_range(series: &[Series], threshold: f64, cap: f64) -> f64 {
    let mut all: Vec<f64> = series.iter().flat_map(|s| s.values.iter().copied()).collect();
    all.sort_by(|a, b| a.total_cmp(b));
    let p90 = all.get((all.len() * 9 / 10).min(all.len().saturating_sub(1))).copied().unwrap_or(0.0);
    nice_ceil((p90 * 1.1).max(2.0 * threshold)).min(cap)
}

/// The plot area of a panel and its data ranges.
struct Axes {
    x0: i64,
    y0: i64,
    w: i64,
    h: i64,
    x_max: f64,
    y_max: f64,
}

impl Axes {
    fn px(&self, x: f64) -> i64 {
        self.x0 + ((x / self.x_max).clamp(0.0, 1.0) * self.w as f64).round() as i64
    }
    fn py(&self, y: f64) -> i64 {
        self.y0 + self.h - ((y / self.y_max).clamp(0.0, 1.0) * self.h as f64).round() as i64
    }
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn line(img: &mut RgbImage, (x0, y0): (i64, i64), (x1, y1): (i64, i64), c: Rgb<u8>, thick: i64) {
    let n = (x1 - x0).abs().max((y1 - y0).abs()).max(1);
    for k in 0..=n {
        let (x, y) = (x0 + (x1 - x0) * k / n, y0 + (y1 - y0) * k / n);
        for d in 0..thick {
            for e in 0..thick {
                put(img, x + d - thick / 2, y + e - thick / 2, c);
            }
        }
    }
}

fn fill(img: &mut RgbImage, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb<u8>) {
    for y in y0.min(y1)..y0.max(y1) {
        for x in x0.min(x1)..x0.max(x1) {
            put(img, x, y, c);
        }
    }
}

fn tick_text(v: f64) -> String {
    if v == v.round() {
        format!("{v:.0}")
    } else if (v * 10.0 - (v * 10.0).round()).abs() < 1e-9 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// Draws the frame, grid, ticks, title and axis labels of a panel whose outer box is
/// `(left, top, width, height)`.
fn draw_axes(img: &mut RgbImage, (left, top, width, height): (i64, i64, i64, i64), x_max: f64, y_max: f64, title: &str, x_label: &str, y_label: &str) -> Axes {
    let ax = Axes { x0: left + 64, y0: top + 34, w: width - 84, h: height - 84, x_max, y_max };
    let (xs, ys) = (nice_ceil(x_max / 6.0), nice_ceil(y_max / 5.0));
    let mut k = 0.0;
    while k <= x_max * (1.0 + 1e-9) {
        let x = ax.px(k);
        line(img, (x, ax.y0), (x, ax.y0 + ax.h), GREY, 1);
        let t = tick_text(k);
        draw_text(img, x - text_width(&t, 1) as i64 / 2, ax.y0 + ax.h + 6, &t, 1, BLACK);
        k += xs;
    }
    let mut k = 0.0;
    while k <= y_max * (1.0 + 1e-9) {
        let y = ax.py(k);
        line(img, (ax.x0, y), (ax.x0 + ax.w, y), GREY, 1);
        let t = tick_text(k);
        draw_text(img, ax.x0 - 6 - text_width(&t, 1) as i64, y - GLYPH_H as i64 / 2, &t, 1, BLACK);
        k += ys;
    }
    line(img, (ax.x0, ax.y0 + ax.h), (ax.x0 + ax.w, ax.y0 + ax.h), BLACK, 1);
    line(img, (ax.x0, ax.y0), (ax.x0, ax.y0 + ax.h), BLACK, 1);
    draw_text(img, left + (width - text_width(title, 2) as i64) / 2, top + 8, title, 2, BLACK);
    draw_text(img, ax.x0 + (ax.w - text_width(x_label, 1) as i64) / 2, ax.y0 + ax.h + 22, x_label, 1, BLACK);
    draw_text_up(img, left + 8, ax.y0 + (ax.h + text_width(y_label, 1) as i64) / 2, y_label, 1, BLACK);
    ax
}

fn threshold_line(img: &mut RgbImage, ax: &Axes, threshold: f64) {
    let x = ax.px(threshold);
    let mut y = ax.y0;
    while y < ax.y0 + ax.h {
        line(img, (x, y), (x, (y + 4).min(ax.y0 + ax.h)), RED, 1);
        y += 8;
    }
    draw_text(img, x + 4, ax.y0 + ax.h - 12, &format!("ACC < {}", tick_text(threshold)), 1, RED);
}

/// A cumulative-distribution panel: the share of all pairs (failed ones included, as infinite
/// errors) with an error below x, one curve per series.
pub fn draw_cdf(img: &mut RgbImage, rect: (i64, i64, i64, i64), series: &[Series], title: &str, x_label: &str, threshold: f64, x_max: f64) {
    let ax = draw_axes(img, rect, x_max, 1.0, title, x_label, "SHARE OF PAIRS");
    threshold_line(img, &ax, threshold);
    for (i, s) in series.iter().enumerate() {
        let mut v = s.values.clone();
        v.sort_by(|a, b| a.total_cmp(b));
        let n = s.total.max(1) as f64;
        let c = model_color(i);
        let mut prev = (ax.px(0.0), ax.py(0.0));
        for (k, x) in v.iter().enumerate() {
            if *x > x_max {
                break;
            }
            let step = (ax.px(*x), prev.1);
            line(img, prev, step, c, 2);
            let up = (step.0, ax.py((k + 1) as f64 / n));
            line(img, step, up, c, 2);
            prev = up;
        }
        line(img, prev, (ax.px(x_max), prev.1), c, 2);
        // Legend, top-left inside the plot.
        let ly = ax.y0 + 8 + i as i64 * 14;
        fill(img, ax.x0 + 8, ly, ax.x0 + 22, ly + 7, c);
        draw_text(img, ax.x0 + 28, ly, s.label, 1, BLACK);
    }
}

/// A histogram panel of one series: `bins` bins over `[0, x_max]`, values beyond in the last.
pub fn draw_histogram(img: &mut RgbImage, rect: (i64, i64, i64, i64), s: &Series, color: Rgb<u8>, title: &str, x_label: &str, threshold: f64, x_max: f64, bins: usize) {
    let mut counts = vec![0usize; bins];
    for v in &s.values {
        let b = ((v / x_max) * bins as f64).floor();
        counts[(b.max(0.0) as usize).min(bins - 1)] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(0).max(1) as f64;
    let ax = draw_axes(img, rect, x_max, nice_ceil(top * 1.05), title, x_label, "PAIRS");
    for (b, &c) in counts.iter().enumerate() {
        let (xa, xb) = (ax.px(b as f64 * x_max / bins as f64), ax.px((b + 1) as f64 * x_max / bins as f64));
        fill(img, xa + 1, ax.py(c as f64), xb, ax.py(0.0), color);
    }
    threshold_line(img, &ax, threshold);
    let failed = s.total - s.values.len();
    let note = format!("{} PAIRS, {} WITHOUT A POSE, LAST BIN >= {}", s.total, failed, tick_text(x_max * (bins - 1) as f64 / bins as f64));
    draw_text(img, ax.x0 + 8, ax.y0 + 18, &note, 1, BLACK);
}

/// A white picture for `cols` panels side by side.
pub fn canvas(cols: u32) -> RgbImage {
    RgbImage::from_pixel(PANEL_W * cols, PANEL_H, WHITE)
}

pub const PANEL_W: u32 = 560;
pub const PANEL_H: u32 = 400;

/// The outer box of panel `i`.
pub fn panel(i: u32) -> (i64, i64, i64, i64) {
    ((i * PANEL_W) as i64, 0, PANEL_W as i64, PANEL_H as i64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_numbers_and_ranges() {
        assert_eq!(nice_ceil(3.2), 5.0);
        assert_eq!(nice_ceil(0.7), 1.0);
        assert_eq!(nice_ceil(11.0), 20.0);
        assert_eq!(nice_ceil(0.0), 1.0);
        let s = [Series { label: "a", values: vec![0.1, 0.2, 50.0], total: 4 }];
        assert_eq!(x_range(&s, 2.0, 20.0), 20.0);
        let s = [Series { label: "a", values: vec![0.1; 10], total: 10 }];
        assert_eq!(x_range(&s, 2.0, 20.0), 5.0);
    }

    #[test]
    fn plots_draw_without_panicking_on_odd_data() {
        let mut img = canvas(2);
        let empty = Series { label: "none", values: vec![], total: 0 };
        draw_cdf(&mut img, panel(0), &[empty], "RTE", "RTE (M)", 2.0, 5.0);
        let s = Series { label: "m", values: vec![0.0, 1.0, 100.0, 3.0], total: 5 };
        draw_histogram(&mut img, panel(1), &s, model_color(0), "RRE", "RRE (DEG)", 5.0, 10.0, 20);
        assert!(img.pixels().any(|p| *p == model_color(0)));
    }
}
