//! The KITTI odometry writer: `sequences/NN/{image_2,image_3,velodyne}/NNNNNN.*`,
//! `sequences/NN/{calib.txt,times.txt}` and `poses/NN.txt`.
//!
//! - `calib.txt`: `P0:`..`P3:` (3x4 row-major projections of the rectified cameras) and `Tr:`
//!   (velo -> rectified cam0, 3x4 row-major), 12 numbers each, as KITTI prints them.
//! - `times.txt`: one timestamp (seconds) per frame.
//! - `poses/NN.txt`: per frame the 3x4 row-major `cam0`-to-world transform, the world being
//!   frame 0's `cam0`, as KITTI's ground truth.
//! - `velodyne/*.bin`: little-endian float32 `x, y, z, reflectance` per point, Velodyne frame.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, ImageEncoder, RgbImage};
use rayon::prelude::*;
use vp2p_core::geometry::rigid_to_3x4;
use vp2p_core::{PointCloud, Rigid3};

use crate::error::{Result, SynthError};
use crate::street::{Street, FRAME_PERIOD_S};
use crate::{generate_frame, SynthOptions};

/// A number in KITTI's notation: `digits` decimals, a signed two-digit exponent.
pub fn kitti_sci(x: f64, digits: usize) -> String {
    let s = format!("{:.*e}", digits, x);
    let (mantissa, exp) = s.split_once('e').expect("exponent notation");
    let e: i32 = exp.parse().expect("integer exponent");
    format!("{mantissa}e{}{:02}", if e < 0 { '-' } else { '+' }, e.abs())
}

fn line(name: &str, values: &[f64]) -> String {
    let nums: Vec<String> = values.iter().map(|v| kitti_sci(*v, 12)).collect();
    if name.is_empty() {
        nums.join(" ")
    } else {
        format!("{name}: {}", nums.join(" "))
    }
}

fn rigid_12(t: &Rigid3) -> [f64; 12] {
    let m = rigid_to_3x4(t);
    let mut out = [0.0; 12];
    for r in 0..3 {
        for c in 0..4 {
            out[r * 4 + c] = m[(r, c)];
        }
    }
    out
}

/// The text of `calib.txt`.
pub fn calib_text(params: &SynthOptions) -> String {
    let mut s = String::new();
    for (i, p) in params.rig.p.iter().enumerate() {
        s += &line(&format!("P{i}"), p);
        s.push('\n');
    }
    s += &line("Tr", &params.rig.tr());
    s.push('\n');
    s
}

/// The text of `poses/NN.txt` for frames `0..frames`.
pub fn poses_text(street: &Street, params: &SynthOptions, frames: usize) -> String {
    let velo_from_cam0 = params.rig.cam0_from_velo.inverse();
    let world_from_cam0 =
        |f| street.world_from_velo(f, params.lidar.mount_height_m) * velo_from_cam0;
    let first_inv = world_from_cam0(0).inverse();
    (0..frames).map(|f| line("", &rigid_12(&(first_inv * world_from_cam0(f)))) + "\n").collect()
}

/// The text of `times.txt`.
pub fn times_text(frames: usize) -> String {
    (0..frames).map(|f| kitti_sci(f as f64 * FRAME_PERIOD_S, 6) + "\n").collect()
}

/// The bytes of a KITTI `.bin` scan.
pub fn velodyne_bytes(cloud: &PointCloud) -> Vec<u8> {
    let mut out = Vec::with_capacity(cloud.len() * 16);
    for (p, i) in cloud.xyz.iter().zip(&cloud.intensity) {
        for v in [p[0], p[1], p[2], *i] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// PNG bytes of an image.
pub fn png_bytes(img: &RgbImage, path: &Path) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    PngEncoder::new(&mut out)
        .write_image(img.as_raw(), img.width(), img.height(), ExtendedColorType::Rgb8)
        .map_err(|source| SynthError::Image { path: path.to_path_buf(), source })?;
    Ok(out)
}

/// Writes a file atomically (a temporary file renamed over it): a symbolic link already at
/// `path` is replaced, never written through.
fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    vp2p_core::io::file::write_atomic(path, bytes).map_err(|e| match e {
        vp2p_core::Error::Write { source, .. } => SynthError::io(path, source),
        other => SynthError::io(path, std::io::Error::other(other.to_string())),
    })
}

fn mkdir(path: &Path) -> Result<()> {
    fs::create_dir_all(path).map_err(|e| SynthError::io(path, e))
}

/// What [`write_sequence_with`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct SequenceSummary {
    /// `out_dir/sequences/NN`.
    pub dir: PathBuf,
    pub frames: usize,
    pub points: usize,
}

/// Writes `frames` frames of sequence `sequence` (a name such as "00") under `out_dir` in the
/// KITTI odometry layout, frames in parallel; `progress` is called with the number of frames
/// done after each one. The output depends only on the parameters, `seed` and `sequence`.
pub fn write_sequence_with(
    params: &SynthOptions,
    out_dir: &Path,
    sequence: &str,
    frames: usize,
    seed: u64,
    progress: impl Fn(usize) + Sync,
) -> Result<SequenceSummary> {
    if frames == 0 {
        return Err(SynthError::InvalidOptions {
            what: "the number of frames must be positive".into(),
        });
    }
    if sequence.is_empty()
        || !sequence.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(SynthError::InvalidOptions {
            what: format!("sequence name {sequence:?} must be letters, digits, '-' or '_'"),
        });
    }
    let dir = out_dir.join("sequences").join(sequence);
    let cams: Vec<usize> = if params.image_3 { vec![2, 3] } else { vec![2] };
    for c in &cams {
        mkdir(&dir.join(format!("image_{c}")))?;
    }
    mkdir(&dir.join("velodyne"))?;
    mkdir(&out_dir.join("poses"))?;
    let street = Street::new(&params.scene, seed, sequence, frames);
    write(&dir.join("calib.txt"), calib_text(params).as_bytes())?;
    write(&dir.join("times.txt"), times_text(frames).as_bytes())?;
    write(
        &out_dir.join("poses").join(format!("{sequence}.txt")),
        poses_text(&street, params, frames).as_bytes(),
    )?;
    let done = AtomicUsize::new(0);
    let points = (0..frames)
        .into_par_iter()
        .map(|f| -> Result<usize> {
            let frame = generate_frame(&street, params, f);
            let name = format!("{f:06}");
            for (c, img) in &frame.images {
                let path = dir.join(format!("image_{c}")).join(format!("{name}.png"));
                write(&path, &png_bytes(&img.image, &path)?)?;
            }
            write(
                &dir.join("velodyne").join(format!("{name}.bin")),
                &velodyne_bytes(&frame.cloud),
            )?;
            progress(done.fetch_add(1, Ordering::SeqCst) + 1);
            Ok(frame.cloud.len())
        })
        .try_reduce(|| 0, |a, b| Ok(a + b))?;
    Ok(SequenceSummary { dir, frames, points })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_print_as_kitti_does() {
        assert_eq!(kitti_sci(721.5377, 12), "7.215377000000e+02");
        assert_eq!(kitti_sci(0.002745884, 12), "2.745884000000e-03");
        assert_eq!(kitti_sci(0.0, 6), "0.000000e+00");
        assert_eq!(kitti_sci(-387.5744, 6), "-3.875744e+02");
    }
}
