//! The ranges of the numeric command-line options: clap's `value_parser` for each flag, so a
//! value outside its range is refused before anything runs, with one line naming the flag, the
//! value and the range (exit code 2; see `main`).

use std::fmt::Display;
use std::str::FromStr;

/// `text` as a `T` for which `ok` holds; the error says `range`.
fn within<T>(text: &str, ok: impl Fn(T) -> bool, range: &str) -> Result<T, String>
where
    T: FromStr + Copy,
    T::Err: Display,
{
    let value: T = text.trim().parse().map_err(|e| format!("{e}: expected {range}"))?;
    if ok(value) {
        Ok(value)
    } else {
        Err(format!("outside {range}"))
    }
}

/// `--score-threshold`: an overlap score, a probability.
pub fn score_threshold(text: &str) -> Result<f32, String> {
    within(text, |v: f32| (0.0..=1.0).contains(&v), "[0, 1]")
}

/// `--ground-band-m`: the half-width of the ground band, metres (a LiDAR's range noise is a
/// few centimetres; a band of a metre takes kerbs and cars for the ground).
pub fn ground_band_m(text: &str) -> Result<f64, String> {
    use vp2p_core::settings::MAX_GROUND_BAND_M as MAX;
    within(text, |v: f64| v > 0.0 && v <= MAX, &format!("(0, {MAX}] metres"))
}

/// `--ransac-iterations`: the bound of [`vp2p_core::settings::InferenceSettings::validate`].
pub fn ransac_iterations(text: &str) -> Result<usize, String> {
    use vp2p_core::settings::MAX_RANSAC_ITERATIONS as MAX;
    within(text, |v: usize| (1..=MAX).contains(&v), &format!("[1, {MAX}] iterations"))
}

/// `--ransac-threshold-px`: wider than the bound, every match is an inlier.
pub fn ransac_threshold_px(text: &str) -> Result<f64, String> {
    use vp2p_core::settings::MAX_THRESHOLD_PX as MAX;
    within(text, |v: f64| v > 0.0 && v <= MAX, &format!("(0, {MAX}] pixels"))
}

/// `--max-pixels`, `--max-points`: at least one.
pub fn cap(text: &str) -> Result<usize, String> {
    within(text, |v: usize| v >= 1, "a whole number, at least 1")
}

/// `--limit`: at least one pair.
pub fn limit(text: &str) -> Result<usize, String> {
    within(text, |v: usize| v >= 1, "a whole number of pairs, at least 1")
}

/// The most synthetic sequences a bench generates.
pub const MAX_SYNTHETIC_SEQUENCES: usize = 10_000;
/// The most frames of one synthetic sequence (its street is laid out, in memory, for all of
/// them): 10,000 s of driving at 10 Hz.
pub const MAX_SEQUENCE_FRAMES: usize = 100_000;

/// `--synthetic-sequences`.
pub fn synthetic_sequences(text: &str) -> Result<usize, String> {
    within(
        text,
        |v: usize| (1..=MAX_SYNTHETIC_SEQUENCES).contains(&v),
        &format!("[1, {MAX_SYNTHETIC_SEQUENCES}] sequences"),
    )
}

/// `--synthetic-frames` of `vp2p bench`, `--frames` of `vp2p synth`: frames of one sequence.
pub fn sequence_frames(text: &str) -> Result<usize, String> {
    within(
        text,
        |v: usize| (1..=MAX_SEQUENCE_FRAMES).contains(&v),
        &format!("[1, {MAX_SEQUENCE_FRAMES}] frames"),
    )
}

/// `--focal-scale` of `vp2p synth`: the synthetic camera's focal length against KITTI's.
pub fn focal_scale(text: &str) -> Result<f64, String> {
    within(text, |v: f64| (0.25..=4.0).contains(&v), "[0.25, 4]")
}

/// `--prior-deg` of `vp2p calibrate`: how far the search may turn from the guess.
pub fn prior_deg(text: &str) -> Result<f64, String> {
    within(text, |v: f64| v > 0.0 && v <= 45.0, "(0, 45] degrees")
}

/// `--prior-m`: how far the search may move from the guess.
pub fn prior_m(text: &str) -> Result<f64, String> {
    within(text, |v: f64| v > 0.0 && v <= 5.0, "(0, 5] metres")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_inside_pass_values_outside_name_the_range() {
        assert_eq!(score_threshold("0.95"), Ok(0.95));
        assert_eq!(score_threshold("0"), Ok(0.0));
        for bad in ["1.5", "-0.1", "NaN", "inf"] {
            assert_eq!(score_threshold(bad), Err("outside [0, 1]".into()), "{bad}");
        }
        assert!(score_threshold("high").unwrap_err().ends_with("expected [0, 1]"));
        assert_eq!(ground_band_m("0.03"), Ok(0.03));
        assert!(ground_band_m("0").is_err() && ground_band_m("2").is_err());
        assert_eq!(limit("1"), Ok(1));
        assert!(limit("0").unwrap_err().contains("at least 1"));
        assert!(limit("-3").unwrap_err().contains("expected a whole number"));
        assert!(synthetic_sequences("0").is_err() && synthetic_sequences("10001").is_err());
        assert_eq!(sequence_frames("100000"), Ok(100_000));
        assert!(sequence_frames("100001").unwrap_err().contains("[1, 100000] frames"));
    }
}
