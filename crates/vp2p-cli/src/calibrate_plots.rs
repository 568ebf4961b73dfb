//! `vp2p calibrate`'s pictures: a few frames' overlays before and after, and the score along
//! each of the six axes around the result (so that a person sees the peak, or its absence).

use std::path::Path;

use anyhow::Result;
use rayon::prelude::*;
use vp2p_core::calibrate::score::FrameData;
use vp2p_core::calibrate::search::pose_at;
use vp2p_core::calibrate::{blurred_fields, select_samples};
use vp2p_core::io::Frame;
use vp2p_core::Rigid3;

use crate::plot::{profile_figure, Profile};

/// Overlays of up to three frames (first, middle, last): the start above, the result below.
pub fn write_overlays(
    out: &Path,
    frames: &[Frame],
    initial: &Rigid3,
    result: &Rigid3,
) -> Result<()> {
    let n = frames.len();
    let mut picks = vec![0, n / 2, n - 1];
    picks.dedup();
    for i in picks {
        let f = &frames[i];
        let img = crate::overlay_figure::overlay_figure(
            f,
            &[
                (
                    format!("start: the guess calibration began from (frame {})", f.name).as_str(),
                    initial,
                ),
                ("result: the calibrated cam_from_lidar", result),
            ],
            60.0,
        )?;
        crate::output::write_image(&out.join(format!("overlay_{}.png", f.name)), &img)?;
    }
    Ok(())
}

/// The score along each axis, +-3 deg and +-0.3 m around `result`, at a 4-pixel blur.
pub fn write_score_plot(path: &Path, data: &[FrameData], result: &Rigid3) -> Result<()> {
    let samples = select_samples(data, result, &Default::default(), 0);
    let fields = blurred_fields(data, 4.0);
    let intr: Vec<_> = data.iter().map(|d| d.intrinsics).collect();
    let names = [
        ("rotation about x (pitch)", "offset, degrees"),
        ("rotation about y (yaw)", "offset, degrees"),
        ("rotation about z (roll, optical axis)", "offset, degrees"),
        ("translation along x (right)", "offset, metres"),
        ("translation along y (down)", "offset, metres"),
        ("translation along z (optical axis)", "offset, metres"),
    ];
    let panels: Vec<Profile> = (0..6)
        .into_par_iter()
        .map(|a| {
            let span = if a < 3 { 3.0 } else { 0.3 };
            let points = (-30..=30)
                .map(|k| {
                    let mut x = [0.0; 6];
                    x[a] = span * k as f64 / 30.0;
                    (
                        x[a],
                        vp2p_core::calibrate::score::score(
                            &samples,
                            &fields,
                            &intr,
                            &pose_at(result, &x),
                        )
                        .0,
                    )
                })
                .collect();
            Profile { title: names[a].0, x_label: names[a].1, points }
        })
        .collect();
    let img = profile_figure(&panels, 3)?;
    crate::output::write_image(path, &img)
}
