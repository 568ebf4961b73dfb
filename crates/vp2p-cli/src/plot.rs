//! Error-distribution plots as RGB pictures, drawn with `plotters`: cumulative distributions
//! (one curve per model, the Acc threshold marked) and histograms, panels side by side.
//!
//! Text is set in DejaVu Sans, bundled in `assets/fonts` (its licence beside it) and handed to
//! plotters' ab_glyph renderer, so no system font is looked up and nothing is downloaded.

use std::sync::OnceLock;

use image::RgbImage;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::{RangedCoordf64, RangedCoordu32};
use plotters::coord::Shift;
use plotters::prelude::*;

/// DejaVu Sans 2.37, unmodified (Bitstream Vera licence, DejaVu changes in the public domain).
const FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
/// The family the bundled font is registered under; plotters' default text style asks for it.
pub(crate) const FAMILY: &str = "sans-serif";

/// Model colours, in `--models` order (cycled).
const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
];
const THRESHOLD: RGBColor = RGBColor(200, 30, 30);

pub const PANEL_W: u32 = 640;
pub const PANEL_H: u32 = 440;

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("the bundled plot font cannot be read")]
    Font,
    #[error("cannot draw the plot: {0}")]
    Draw(String),
}

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for PlotError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        PlotError::Draw(e.to_string())
    }
}

pub fn model_color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// A data series: its label, its values (finite ones; a failed pair is left out of `values`
/// but counted in `total`).
pub struct Series<'a> {
    pub label: &'a str,
    pub values: Vec<f64>,
    pub total: usize,
}

/// The x axis of a panel: the quantity ("RTE"), its unit ("m"), the axis' description, the
/// Acc threshold and the range `[0, x_max]`.
pub struct Axis<'a> {
    pub name: &'a str,
    pub unit: &'a str,
    pub label: &'a str,
    pub threshold: f64,
    pub x_max: f64,
}

/// The smallest "nice" number (1, 2 or 5 times a power of ten) at or above `x`.
fn nice_ceil(x: f64) -> f64 {
    if !(x > 0.0) || !x.is_finite() {
        return 1.0;
    }
    let p = 10f64.powf(x.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * p)
        .find(|v| *v >= x * (1.0 - 1e-12))
        .unwrap_or(10.0 * p)
}

/// The x range of a plot: covers the threshold twice over and 90 % of the values, capped at
/// `cap` (beyond it, values are clipped into the last bin or leave the CDF short of 1).
pub fn x_range(series: &[Series], threshold: f64, cap: f64) -> f64 {
    let mut all: Vec<f64> = series.iter().flat_map(|s| s.values.iter().copied()).collect();
    all.sort_by(|a, b| a.total_cmp(b));
    let p90 =
        all.get((all.len() * 9 / 10).min(all.len().saturating_sub(1))).copied().unwrap_or(0.0);
    nice_ceil((p90 * 1.1).max(2.0 * threshold)).min(cap)
}

/// A number as a tick or legend shows it: no trailing zeros beyond what it needs.
fn short(v: f64) -> String {
    let s = format!("{v:.2}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

pub(crate) fn register_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    ok.then_some(()).ok_or(PlotError::Font)
}

/// Draws `panels` side by side, `PANEL_W` x `PANEL_H` each, on white, and returns the picture.
fn figure(
    panels: usize,
    draw: impl FnOnce(Vec<DrawingArea<BitMapBackend, Shift>>) -> Result<(), PlotError>,
) -> Result<RgbImage, PlotError> {
    register_font()?;
    let (w, h) = (PANEL_W * panels.max(1) as u32, PANEL_H);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        draw(root.split_evenly((1, panels.max(1))))?;
        root.present()?;
    }
    RgbImage::from_raw(w, h, buf)
        .ok_or_else(|| PlotError::Draw("the picture buffer has the wrong size".into()))
}

type Chart<'a, 'b, Y> = ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, Y>>;

/// A panel's chart: its title, the x axis over `[0, x_max]` and `y` up the side, a light grid
/// and both axes described.
fn chart<'a, 'b, Y: Ranged + ValueFormatter<Y::ValueType>>(
    area: &'a DrawingArea<BitMapBackend<'b>, Shift>,
    title: &str,
    x_label: &str,
    x_max: f64,
    y: Y,
    y_label: &str,
) -> Result<Chart<'a, 'b, Y>, PlotError> {
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FAMILY, 20))
        .margin(14)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(RangedCoordf64::from(0.0..x_max), y)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .axis_desc_style((FAMILY, 15))
        .label_style((FAMILY, 13))
        .x_label_formatter(&|v| short(*v))
        .light_line_style(BLACK.mix(0.04))
        .bold_line_style(BLACK.mix(0.15))
        .draw()?;
    Ok(chart)
}

fn legend<'a, 'b: 'a, Y: Ranged>(
    chart: &mut Chart<'a, 'b, Y>,
    position: SeriesLabelPosition,
) -> Result<(), PlotError> {
    chart
        .configure_series_labels()
        .position(position)
        .label_font((FAMILY, 14))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.4))
        .draw()?;
    Ok(())
}

/// The threshold as a dashed vertical line over `[0, y_top]`, with its legend entry.
fn draw_threshold<Y: Ranged>(
    chart: &mut Chart<Y>,
    axis: &Axis,
    y_bottom: Y::ValueType,
    y_top: Y::ValueType,
) -> Result<(), PlotError>
where
    Y::ValueType: Clone + 'static,
{
    let t = axis.threshold;
    chart
        .draw_series(DashedLineSeries::new(
            [(t, y_bottom), (t, y_top)],
            6,
            4,
            THRESHOLD.stroke_width(2),
        ))?
        .label(format!("Acc threshold ({} < {} {})", axis.name, short(t), axis.unit))
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], THRESHOLD.stroke_width(2)));
    Ok(())
}

/// The cumulative share of a series' pairs (failed ones counted, as infinite errors) with an
/// error at or below x, as the corners of a step curve over `[0, x_max]`.
fn cdf_steps(s: &Series, x_max: f64) -> Vec<(f64, f64)> {
    let mut v = s.values.clone();
    v.sort_by(|a, b| a.total_cmp(b));
    let n = s.total.max(1) as f64;
    let mut pts = vec![(0.0, 0.0)];
    for (k, x) in v.iter().enumerate().take_while(|(_, x)| **x <= x_max) {
        let prev = pts.last().map_or(0.0, |p| p.1);
        pts.push((*x, prev));
        pts.push((*x, (k + 1) as f64 / n));
    }
    let last = pts.last().map_or(0.0, |p| p.1);
    pts.push((x_max, last));
    pts
}

/// Per-bin counts: `bins` bins over `[0, x_max]`, values beyond it in the last.
fn bin_counts(values: &[f64], x_max: f64, bins: usize) -> Vec<u32> {
    let mut counts = vec![0u32; bins];
    for v in values {
        let b = ((v / x_max) * bins as f64).floor();
        counts[(b.max(0.0) as usize).min(bins - 1)] += 1;
    }
    counts
}

/// Cumulative distributions, one panel per axis: the share of all pairs with an error below x,
/// one curve per series (labelled in the legend), the Acc threshold dashed.
pub fn cdf_figure(panels: &[(&[Series], Axis)]) -> Result<RgbImage, PlotError> {
    figure(panels.len(), |areas| {
        for (area, (series, axis)) in areas.iter().zip(panels) {
            let mut chart = chart(
                area,
                &format!("{}: cumulative share of pairs", axis.name),
                axis.label,
                axis.x_max,
                RangedCoordf64::from(0.0..1.0),
                "share of pairs (failed ones count)",
            )?;
            for (i, s) in series.iter().enumerate() {
                let c = model_color(i);
                chart
                    .draw_series(LineSeries::new(cdf_steps(s, axis.x_max), c.stroke_width(2)))?
                    .label(format!("{} ({} pairs)", s.label, s.total))
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2))
                    });
            }
            draw_threshold(&mut chart, axis, 0.0, 1.0)?;
            legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        }
        Ok(())
    })
}

/// One panel of a score profile: `points` `(offset, score)` along one axis, the result at 0.
pub struct Profile<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub points: Vec<(f64, f64)>,
}

/// Score profiles, `columns` panels a row: each a curve with the result marked at offset 0.
pub fn profile_figure(panels: &[Profile], columns: usize) -> Result<RgbImage, PlotError> {
    register_font()?;
    let columns = columns.max(1);
    let rows = panels.len().div_ceil(columns).max(1);
    let (w, h) = (PANEL_W * columns as u32, PANEL_H * rows as u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        for (area, p) in root.split_evenly((rows, columns)).iter().zip(panels) {
            let x_lo = p.points.iter().map(|q| q.0).fold(f64::INFINITY, f64::min);
            let x_hi = p.points.iter().map(|q| q.0).fold(f64::NEG_INFINITY, f64::max);
            let y_lo = p
                .points
                .iter()
                .map(|q| q.1)
                .filter(|y| y.is_finite())
                .fold(f64::INFINITY, f64::min);
            let y_hi = p
                .points
                .iter()
                .map(|q| q.1)
                .filter(|y| y.is_finite())
                .fold(f64::NEG_INFINITY, f64::max);
            // Also when a bound is NaN.
            #[allow(clippy::nonminimal_bool)]
            if !(x_lo < x_hi) || !(y_lo.is_finite() && y_hi.is_finite()) {
                continue;
            }
            let pad = ((y_hi - y_lo) * 0.08).max(1e-6);
            let mut chart = ChartBuilder::on(area)
                .caption(p.title, (FAMILY, 20))
                .margin(14)
                .x_label_area_size(48)
                .y_label_area_size(64)
                .build_cartesian_2d(x_lo..x_hi, (y_lo - pad)..(y_hi + pad))?;
            chart
                .configure_mesh()
                .x_desc(p.x_label)
                .y_desc("score (edge correlation)")
                .axis_desc_style((FAMILY, 15))
                .label_style((FAMILY, 13))
                .light_line_style(BLACK.mix(0.04))
                .bold_line_style(BLACK.mix(0.15))
                .draw()?;
            chart.draw_series(LineSeries::new(
                p.points.iter().copied(),
                model_color(0).stroke_width(2),
            ))?;
            chart.draw_series(DashedLineSeries::new(
                [(0.0, y_lo - pad), (0.0, y_hi + pad)],
                6,
                4,
                THRESHOLD.stroke_width(2),
            ))?;
        }
        root.present()?;
    }
    RgbImage::from_raw(w, h, buf)
        .ok_or_else(|| PlotError::Draw("the picture buffer has the wrong size".into()))
}

/// Histograms of one series, one panel per axis, `bins` bins over `[0, x_max]` (values beyond
/// in the last, as the x axis says), in colour `color`; the legend says how many pairs had no
/// pose.
pub fn histogram_figure(
    panels: &[(&Series, Axis)],
    color: RGBColor,
    bins: usize,
) -> Result<RgbImage, PlotError> {
    figure(panels.len(), |areas| {
        for (area, (s, axis)) in areas.iter().zip(panels) {
            let counts = bin_counts(&s.values, axis.x_max, bins);
            let top = counts.iter().copied().max().unwrap_or(0).max(1);
            let y_top = top + top / 10 + 1;
            let width = axis.x_max / bins as f64;
            let x_label = format!(
                "{}; the last bin holds all >= {} {}",
                axis.label,
                short(axis.x_max - width),
                axis.unit
            );
            let mut chart = chart(
                area,
                &format!("{}: {}", axis.name, s.label),
                &x_label,
                axis.x_max,
                RangedCoordu32::from(0..y_top),
                "pairs",
            )?;
            chart
                .draw_series(counts.iter().enumerate().filter(|(_, c)| **c > 0).map(|(b, &c)| {
                    Rectangle::new(
                        [(b as f64 * width, 0), ((b + 1) as f64 * width, c)],
                        color.filled(),
                    )
                }))?
                .label(format!("{} pairs, {} without a pose", s.total, s.total - s.values.len()))
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 20, y + 5)], color.filled())
                });
            draw_threshold(&mut chart, axis, 0, y_top)?;
            legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axis(x_max: f64) -> Axis<'static> {
        Axis { name: "RTE", unit: "m", label: "RTE (m)", threshold: 2.0, x_max }
    }

    fn is_colour(p: &image::Rgb<u8>, c: RGBColor) -> bool {
        p.0 == [c.0, c.1, c.2]
    }

    /// Pixels in `rows` of the picture darker than light grey: text, axes and curves.
    fn dark_pixels(img: &RgbImage, rows: std::ops::Range<u32>) -> usize {
        rows.flat_map(|y| (0..img.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&v| v < 100))
            .count()
    }

    #[test]
    fn nice_numbers_ranges_and_short_numbers() {
        assert_eq!(nice_ceil(3.2), 5.0);
        assert_eq!(nice_ceil(0.7), 1.0);
        assert_eq!(nice_ceil(11.0), 20.0);
        assert_eq!(nice_ceil(0.0), 1.0);
        let s = [Series { label: "a", values: vec![0.1, 0.2, 50.0], total: 4 }];
        assert_eq!(x_range(&s, 2.0, 20.0), 20.0);
        let s = [Series { label: "a", values: vec![0.1; 10], total: 10 }];
        assert_eq!(x_range(&s, 2.0, 20.0), 5.0);
        assert_eq!(
            (short(2.0).as_str(), short(0.25).as_str(), short(4.5).as_str()),
            ("2", "0.25", "4.5")
        );
    }

    #[test]
    fn cdf_counts_failed_pairs_and_stops_at_the_range() {
        let s = Series { label: "m", values: vec![3.0, 1.0, 9.0], total: 4 };
        let pts = cdf_steps(&s, 5.0);
        assert_eq!(
            pts,
            vec![(0.0, 0.0), (1.0, 0.0), (1.0, 0.25), (3.0, 0.25), (3.0, 0.5), (5.0, 0.5)]
        );
        assert!(pts.windows(2).all(|w| w[1].0 >= w[0].0 && w[1].1 >= w[0].1));
        assert_eq!(
            cdf_steps(&Series { label: "none", values: vec![], total: 0 }, 5.0),
            vec![(0.0, 0.0), (5.0, 0.0)]
        );
    }

    #[test]
    fn bins_clip_into_the_last() {
        assert_eq!(bin_counts(&[0.0, 0.4, 0.6, 1.0, 100.0, -1.0], 1.0, 2), vec![3, 3]);
    }

    #[test]
    fn cdf_figure_has_its_size_text_curves_and_depends_on_the_data() {
        let a = [
            Series { label: "oracle", values: vec![0.1, 0.5, 1.5, 3.0], total: 5 },
            Series { label: "small", values: vec![2.5, 4.0], total: 5 },
        ];
        let img = cdf_figure(&[(&a, axis(5.0)), (&a, axis(5.0))]).unwrap();
        assert_eq!(img.dimensions(), (2 * PANEL_W, PANEL_H));
        for i in 0..a.len() {
            assert!(
                img.pixels().filter(|p| is_colour(p, model_color(i))).count() > 100,
                "curve {i} drawn"
            );
        }
        assert!(img.pixels().filter(|p| is_colour(p, THRESHOLD)).count() > 50, "threshold drawn");
        assert!(dark_pixels(&img, 0..40) > 200, "the titles are set in the bundled font");
        let b = [
            Series { label: "oracle", values: vec![0.1, 0.2, 0.3, 0.4], total: 4 },
            Series { label: "small", values: vec![2.5, 4.0], total: 5 },
        ];
        assert_ne!(
            img,
            cdf_figure(&[(&b, axis(5.0)), (&a, axis(5.0))]).unwrap(),
            "other data, another picture"
        );
    }

    #[test]
    fn histogram_figure_draws_bars_in_the_colour_and_takes_odd_data() {
        let s = Series { label: "m", values: vec![0.0, 1.0, 1.1, 100.0, 3.0], total: 6 };
        let img = histogram_figure(&[(&s, axis(10.0))], model_color(2), 20).unwrap();
        assert_eq!(img.dimensions(), (PANEL_W, PANEL_H));
        assert!(img.pixels().filter(|p| is_colour(p, model_color(2))).count() > 500, "bars drawn");
        assert!(dark_pixels(&img, 0..40) > 100, "title drawn");
        let t = Series { label: "m", values: vec![5.0, 5.1, 5.2], total: 3 };
        assert_ne!(img, histogram_figure(&[(&t, axis(10.0))], model_color(2), 20).unwrap());
        let empty = Series { label: "none", values: vec![], total: 0 };
        assert_eq!(
            histogram_figure(&[(&empty, axis(1.0))], model_color(0), 40).unwrap().dimensions(),
            (PANEL_W, PANEL_H)
        );
        assert_eq!(cdf_figure(&[(&[empty], axis(1.0))]).unwrap().dimensions(), (PANEL_W, PANEL_H));
    }
}
