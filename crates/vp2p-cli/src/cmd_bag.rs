//! Recordings (ROS 2 bags in MCAP) as the input of `vp2p register --bag`,
//! `vp2p calibrate --bag` and `vp2p bench --dataset bag`: the options naming the topics, the camera (a `CameraInfo` topic or
//! a calibration file) and the pairing tolerance; the pairs loaded as frames.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde_json::{json, Value};
use vp2p_core::io::bag::frames::{self, BagPairs, LoadedPair, PairRef};
use vp2p_core::io::bag::messages::MessageKind;
use vp2p_core::io::bag::pairing::{tolerance_ns, DEFAULT_MAX_SKEW_MS};
use vp2p_core::io::bag::Bag;
use vp2p_core::io::distortion::LensCamera;
use vp2p_core::io::Limits;
use vp2p_core::names::{path_json, Shown};
use vp2p_core::Rigid3;

/// `--max-skew-ms`: a tolerance of at most a day, not negative.
pub fn max_skew_ms(text: &str) -> Result<f64, String> {
    let v: f64 = text.trim().parse().map_err(|e| format!("{e}: expected [0, 86400000] ms"))?;
    tolerance_ns(v).map(|_| v).ok_or_else(|| "outside [0, 86400000] ms".to_string())
}

/// The options of a recording input.
#[derive(clap::Args, Clone, Debug)]
pub struct BagArgs {
    /// A recording (ROS 2 bag, MCAP) to take the image and the scan from, in place of files.
    #[arg(long)]
    pub bag: Option<PathBuf>,
    /// The image topic (sensor_msgs Image or CompressedImage; default: the recording's only one).
    #[arg(long, requires = "bag")]
    pub image_topic: Option<String>,
    /// The scan topic (sensor_msgs PointCloud2; default: the recording's only one).
    #[arg(long, requires = "bag")]
    pub cloud_topic: Option<String>,
    /// The camera's CameraInfo topic (default: the only one, or the one beside the image
    /// topic); `--calib` takes precedence.
    #[arg(long, requires = "bag")]
    pub camera_info_topic: Option<String>,
    /// Pair each image with the nearest scan within this many milliseconds.
    #[arg(long, requires = "bag", default_value_t = DEFAULT_MAX_SKEW_MS, value_parser = max_skew_ms)]
    pub max_skew_ms: f64,
}

/// A recording's pairs, loaded.
pub struct BagFrames {
    pub bag_path: PathBuf,
    pub pairs: BagPairs,
    pub loaded: Vec<LoadedPair>,
    pub camera: LensCamera,
    /// Where the camera came from (a topic or a file).
    pub camera_source: String,
    /// `/tf_static`'s camera-from-LiDAR transform, or why there is none.
    pub tf_cam_from_lidar: std::result::Result<Rigid3, String>,
}

/// The only topic of `kinds`, or the error asking for the flag.
fn only_topic(bag: &Bag, kinds: &[MessageKind], what: &str, flag: &str) -> Result<String> {
    let found: Vec<&str> = bag
        .topics
        .iter()
        .filter(|t| t.readable() && t.kind.is_some_and(|k| kinds.contains(&k)))
        .map(|t| t.name.as_str())
        .collect();
    match found.as_slice() {
        [one] => Ok(one.to_string()),
        [] => bail!("{}: the recording holds no {what} topic", bag.path.shown()),
        many => bail!(
            "{}: {} {what} topics ({}); choose one with {flag}",
            bag.path.shown(),
            many.len(),
            many.join(", ")
        ),
    }
}

impl BagArgs {
    /// Opens the recording and pairs its topics.
    pub fn open(&self) -> Result<(Bag, BagPairs)> {
        let path = self.bag.as_deref().context("--bag is required")?;
        if !path.exists() {
            bail!("{}: no such recording", path.shown());
        }
        let bag = Bag::open(path)?;
        let image_topic = match &self.image_topic {
            Some(t) => t.clone(),
            None => only_topic(
                &bag,
                &[MessageKind::Image, MessageKind::CompressedImage],
                "image",
                "--image-topic",
            )?,
        };
        let cloud_topic = match &self.cloud_topic {
            Some(t) => t.clone(),
            None => only_topic(&bag, &[MessageKind::PointCloud2], "PointCloud2", "--cloud-topic")?,
        };
        let max = tolerance_ns(self.max_skew_ms).context("--max-skew-ms: out of range")?;
        let pairs = BagPairs::new(&bag, &image_topic, &cloud_topic, max)?;
        pairs.require_some(&bag)?;
        Ok((bag, pairs))
    }

    /// The camera: `calib` (a calibration file, with or without distortion) when given, else
    /// the CameraInfo topic.
    pub fn camera(
        &self,
        bag: &Bag,
        image_topic: &str,
        calib: Option<&Path>,
    ) -> Result<(LensCamera, String)> {
        if let Some(p) = calib {
            return Ok((vp2p_core::io::lens_calib::read_lens_camera(p)?, p.shown().to_string()));
        }
        let topic = match &self.camera_info_topic {
            Some(t) => t.clone(),
            None => frames::default_camera_info_topic(bag, image_topic).with_context(|| {
                format!(
                    "{}: no CameraInfo topic for '{image_topic}'; name one with --camera-info-topic or give --calib",
                    bag.path.shown()
                )
            })?,
        };
        Ok((frames::camera_from_topic(bag, &topic)?, topic))
    }

    /// Loads `chosen` pairs of the recording.
    pub fn load(
        &self,
        bag: &Bag,
        pairs: BagPairs,
        chosen: &[PairRef],
        calib: Option<&Path>,
    ) -> Result<BagFrames> {
        let (camera, camera_source) = self.camera(bag, &pairs.image_topic, calib)?;
        let loaded = frames::load_pairs(bag, chosen, &camera, "camera", &Limits::DEFAULT)?;
        let first = loaded.first().context("no pair chosen")?;
        let tf_cam_from_lidar = frames::tf_cam_from_lidar(bag, first)?;
        Ok(BagFrames {
            bag_path: bag.path.clone(),
            pairs,
            loaded,
            camera,
            camera_source,
            tf_cam_from_lidar,
        })
    }
}

impl BagFrames {
    /// What a report says of the recording input.
    pub fn report(&self) -> Value {
        let skews: Vec<f64> = self.loaded.iter().map(|l| l.pair.skew_ns as f64 * 1e-6).collect();
        json!({
            "path": path_json(&self.bag_path),
            "pairing": self.pairs.report(),
            "frames_used": self.loaded.len(),
            "skews_ms_of_used": skews,
            "points_dropped_non_finite": self.loaded.iter().map(|l| l.dropped_points).sum::<usize>(),
            "camera": { "source": self.camera_source, "model": self.camera, "undistorted": !self.camera.distortion.is_none() },
            "tf_static_cam_from_lidar": match &self.tf_cam_from_lidar {
                Ok(t) => json!(vp2p_core::geometry::rigid_to_rows(t)),
                Err(why) => json!({ "none": why }),
            },
        })
    }

    /// The lines a text report adds: pairing, camera, dropped points.
    pub fn text(&self) -> String {
        let dropped: usize = self.loaded.iter().map(|l| l.dropped_points).sum();
        let mut s = pairing_text(&self.bag_path, &self.pairs);
        if self.loaded.len() == 1 {
            let l = &self.loaded[0];
            s += &format!(
                "pair: image #{} at {:.3} s, scan #{} ({:+.1} ms)\n",
                l.pair.image_index,
                self.pairs.seconds(&l.pair.image),
                l.pair.scan.ordinal,
                l.pair.skew_ns as f64 * 1e-6
            );
        }
        s += &format!(
            "camera: {} (distortion {}{})\n",
            self.camera_source,
            self.camera.distortion.name(),
            if self.camera.distortion.is_none() {
                ""
            } else {
                ": images undistorted to the pinhole of the same K"
            }
        );
        if dropped > 0 {
            s += &format!("{dropped} scan points with a non-finite coordinate dropped\n");
        }
        s
    }
}

/// The line saying how the recording's images were paired (and how many found no scan).
pub fn pairing_text(bag_path: &Path, pairs: &BagPairs) -> String {
    let r = pairs.report();
    format!(
        "recording {}: {} of {} images paired with '{}' within {:.1} ms (largest skew {:.1} ms, mean {:.1} ms); {} without a scan\n",
        bag_path.shown(),
        r.pairs,
        r.pairs + r.unpaired_images,
        r.cloud_topic,
        r.max_skew_ms,
        r.largest_skew_ms,
        r.mean_abs_skew_ms,
        r.unpaired_images,
    )
}

/// `register --bag`'s pair: by `--index` (of the image topic's messages) or `--time` (seconds
/// from the recording's start), else the first pair.
pub fn choose_one(
    bag: &Bag,
    pairs: &BagPairs,
    index: Option<usize>,
    time: Option<f64>,
) -> Result<PairRef> {
    Ok(match (index, time) {
        (Some(i), _) => pairs.by_index(bag, i)?,
        (None, Some(t)) => pairs.by_time(bag, t)?,
        (None, None) => pairs.pairs[0],
    })
}
