//! A recording's image and scan topics as the pipeline's frames: images paired with scans by
//! time ([`pairing`](super::pairing)), the camera from a `CameraInfo` topic or a calibration
//! file, each image decoded (and undistorted to the pinhole camera of the same `K`, see
//! [`crate::io::distortion`]) and each scan unpacked, the LiDAR-to-camera transform of
//! `/tf_static` when the recording has one. Frames are named by their pair's place among the
//! recording's pairs (`0000000000`, ...), as a KITTI drive names its frames by their file.

use std::path::PathBuf;

use rayon::prelude::*;
use serde::Serialize;

use super::messages::{self, MessageKind};
use super::pairing::{pair_by_time, Pairing};
use super::tf::StaticTransforms;
use super::{cdr_error, message_error, Bag, MessageRef};
use crate::error::{Error, Result};
use crate::geometry::Rigid3;
use crate::io::dataset::Frame;
use crate::io::distortion::{LensCamera, Undistorter};
use crate::io::file::Limits;

/// The topic `/tf_static` goes by.
pub const TF_STATIC_TOPIC: &str = "/tf_static";

/// An image message and its scan message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairRef {
    /// The pair's place among the recording's pairs (what a frame is named after).
    pub pair_index: usize,
    /// The image's place among the image topic's messages (what `--index` counts).
    pub image_index: usize,
    pub image: MessageRef,
    pub scan: MessageRef,
    pub skew_ns: i64,
}

/// The pairs of two topics, and the images left without a scan.
#[derive(Clone, Debug)]
pub struct BagPairs {
    pub image_topic: String,
    pub cloud_topic: String,
    pub pairs: Vec<PairRef>,
    /// Images without a scan within the tolerance: the image and the nearest scan's skew.
    pub unpaired: Vec<(MessageRef, Option<i64>)>,
    pub max_skew_ns: i64,
    /// The recording's first message time, nanoseconds (what `--time` counts from).
    pub start_ns: u64,
}

/// What [`BagPairs`] reports, for JSON outputs.
#[derive(Clone, Debug, Serialize)]
pub struct PairingReport {
    pub image_topic: String,
    pub cloud_topic: String,
    pub max_skew_ms: f64,
    pub pairs: usize,
    pub unpaired_images: usize,
    /// Seconds from the recording's start of each unpaired image.
    pub unpaired_times_s: Vec<f64>,
    pub largest_skew_ms: f64,
    pub mean_abs_skew_ms: f64,
}

impl BagPairs {
    /// Pairs the image topic's messages with the cloud topic's (each checked to be a topic of
    /// that kind).
    pub fn new(bag: &Bag, image_topic: &str, cloud_topic: &str, max_skew_ns: i64) -> Result<Self> {
        let it = bag.topic(image_topic)?;
        let ct = bag.topic(cloud_topic)?;
        if !bag.topics[it].kind.is_some_and(MessageKind::is_image) {
            return Err(Error::layout(
                &bag.path,
                format!("topic '{image_topic}' carries '{}', not images", bag.topics[it].schema),
            ));
        }
        if bag.topics[ct].kind != Some(MessageKind::PointCloud2) {
            return Err(Error::layout(
                &bag.path,
                format!(
                    "topic '{cloud_topic}' carries '{}', not PointCloud2 scans",
                    bag.topics[ct].schema
                ),
            ));
        }
        let images = bag.messages_of(it);
        let scans = bag.messages_of(ct);
        let times = |m: &[MessageRef]| m.iter().map(|m| m.time_ns).collect::<Vec<_>>();
        let p: Pairing = pair_by_time(&times(&images), &times(&scans), max_skew_ns);
        Ok(Self {
            image_topic: image_topic.into(),
            cloud_topic: cloud_topic.into(),
            pairs: p
                .pairs
                .iter()
                .enumerate()
                .map(|(k, q)| PairRef {
                    pair_index: k,
                    image_index: q.image,
                    image: images[q.image],
                    scan: scans[q.scan],
                    skew_ns: q.skew_ns,
                })
                .collect(),
            unpaired: p.unpaired.iter().map(|&(i, s)| (images[i], s)).collect(),
            max_skew_ns,
            start_ns: bag.span_ns().map_or(0, |s| s.0),
        })
    }

    /// Seconds from the recording's start of a message.
    pub fn seconds(&self, m: &MessageRef) -> f64 {
        (m.time_ns as f64 - self.start_ns as f64) * 1e-9
    }

    /// The pairs, refused when there is none.
    pub fn require_some(&self, bag: &Bag) -> Result<()> {
        if self.pairs.is_empty() {
            let nearest = self
                .unpaired
                .iter()
                .filter_map(|(_, s)| s.map(|s| s.unsigned_abs()))
                .min()
                .map_or("there is no scan".to_string(), |s| {
                    format!("the nearest is {:.1} ms apart", s as f64 * 1e-6)
                });
            return Err(Error::layout(
                &bag.path,
                format!(
                    "no image of '{}' has a scan of '{}' within {:.1} ms ({} images; {nearest}); raise --max-skew-ms if the clocks differ",
                    self.image_topic,
                    self.cloud_topic,
                    self.max_skew_ns as f64 * 1e-6,
                    self.unpaired.len()
                ),
            ));
        }
        Ok(())
    }

    /// The pairs whose image lies within `[start_s, end_s]` (seconds from the recording's start).
    pub fn within(&self, start_s: Option<f64>, end_s: Option<f64>) -> Vec<PairRef> {
        self.pairs
            .iter()
            .filter(|p| {
                let t = self.seconds(&p.image);
                start_s.is_none_or(|s| t >= s) && end_s.is_none_or(|e| t <= e)
            })
            .copied()
            .collect()
    }

    /// The pair of the image topic's `index`-th message; an error when it has no scan.
    pub fn by_index(&self, bag: &Bag, index: usize) -> Result<PairRef> {
        if let Some(p) = self.pairs.iter().find(|p| p.image_index == index) {
            return Ok(*p);
        }
        let count = self.pairs.len() + self.unpaired.len();
        if index >= count {
            return Err(Error::InvalidInput {
                what: format!("--index {index}: topic '{}' holds {count} images", self.image_topic),
            });
        }
        let skew = self.unpaired.iter().find(|(m, _)| m.ordinal == index).and_then(|(_, s)| *s);
        Err(message_error(
            &bag.path,
            &self.image_topic,
            index,
            format!(
                "no scan within {:.1} ms ({})",
                self.max_skew_ns as f64 * 1e-6,
                skew.map_or("no scan at all".into(), |s| format!(
                    "the nearest is {:.1} ms away",
                    s as f64 * 1e-6
                ))
            ),
        ))
    }

    /// The pair whose image is nearest to `seconds` from the recording's start.
    pub fn by_time(&self, bag: &Bag, seconds: f64) -> Result<PairRef> {
        if !seconds.is_finite() {
            return Err(Error::InvalidInput {
                what: format!("--time {seconds}: not a finite number"),
            });
        }
        self.require_some(bag)?;
        let p = self
            .pairs
            .iter()
            .min_by(|a, b| {
                let d = |p: &PairRef| (self.seconds(&p.image) - seconds).abs();
                d(a).total_cmp(&d(b))
            })
            .copied()
            .expect("pairs checked non-empty");
        Ok(p)
    }

    pub fn report(&self) -> PairingReport {
        let skews: Vec<f64> =
            self.pairs.iter().map(|p| p.skew_ns.unsigned_abs() as f64 * 1e-6).collect();
        PairingReport {
            image_topic: self.image_topic.clone(),
            cloud_topic: self.cloud_topic.clone(),
            max_skew_ms: self.max_skew_ns as f64 * 1e-6,
            pairs: self.pairs.len(),
            unpaired_images: self.unpaired.len(),
            unpaired_times_s: self.unpaired.iter().map(|(m, _)| self.seconds(m)).collect(),
            largest_skew_ms: skews.iter().copied().fold(0.0, f64::max),
            mean_abs_skew_ms: if skews.is_empty() {
                0.0
            } else {
                skews.iter().sum::<f64>() / skews.len() as f64
            },
        }
    }
}

/// The camera of a `CameraInfo` topic: its first message (every later one must agree).
pub fn camera_from_topic(bag: &Bag, topic: &str) -> Result<LensCamera> {
    let t = bag.topic(topic)?;
    if bag.topics[t].kind != Some(MessageKind::CameraInfo) {
        return Err(Error::layout(
            &bag.path,
            format!("topic '{topic}' carries '{}', not CameraInfo", bag.topics[t].schema),
        ));
    }
    let msgs = bag.messages_of(t);
    let first = msgs
        .first()
        .ok_or_else(|| Error::layout(&bag.path, format!("topic '{topic}' is empty")))?;
    let data = bag.payloads(&[first.index])?;
    let m = messages::read_camera_info(&data[&first.index])
        .map_err(|e| cdr_error(&bag.path, topic, 0, e))?;
    super::camera_info::lens_camera(&m).map_err(|e| Error::calib(bag.message_name(first), e))
}

/// The `CameraInfo` topic to use when none is named: the only one, or the one beside the image
/// topic (`.../image_raw` and `.../camera_info`).
pub fn default_camera_info_topic(bag: &Bag, image_topic: &str) -> Option<String> {
    let infos: Vec<&str> = bag
        .topics
        .iter()
        .filter(|t| t.kind == Some(MessageKind::CameraInfo))
        .map(|t| t.name.as_str())
        .collect();
    if infos.len() == 1 {
        return Some(infos[0].to_string());
    }
    let mut ns = image_topic.to_string();
    while let Some(i) = ns.rfind('/') {
        ns.truncate(i);
        let candidate = format!("{ns}/camera_info");
        if infos.contains(&candidate.as_str()) {
            return Some(candidate);
        }
    }
    None
}

/// One pair loaded.
pub struct LoadedPair {
    pub frame: Frame,
    pub pair: PairRef,
    /// Points of the scan dropped for a non-finite coordinate.
    pub dropped_points: usize,
    /// The header `frame_id`s of the image and the scan.
    pub image_frame_id: String,
    pub cloud_frame_id: String,
}

/// Decodes the chosen pairs into frames for `camera` (named `camera_name`): images as 8-bit
/// RGB, undistorted once when the camera has distortion; every image must have the camera's
/// size (or the first image's, when the camera states none).
pub fn load_pairs(
    bag: &Bag,
    pairs: &[PairRef],
    camera: &LensCamera,
    camera_name: &str,
    limits: &Limits,
) -> Result<Vec<LoadedPair>> {
    let mut wanted: Vec<usize> = pairs.iter().flat_map(|p| [p.image.index, p.scan.index]).collect();
    wanted.sort_unstable();
    wanted.dedup();
    let payloads = bag.payloads(&wanted)?;
    let sequence = bag.path.file_stem().and_then(|s| s.to_str()).unwrap_or("").to_string();
    let decoded: Vec<Result<(image::RgbImage, String, super::pointcloud2::UnpackedCloud, String)>> =
        pairs
            .par_iter()
            .map(|p| {
                let (image, image_frame) =
                    decode_image(bag, &p.image, &payloads[&p.image.index], limits)?;
                let (cloud, cloud_frame) =
                    decode_cloud(bag, &p.scan, &payloads[&p.scan.index], limits)?;
                Ok((image, image_frame, cloud, cloud_frame))
            })
            .collect();
    let mut out = Vec::with_capacity(pairs.len());
    let mut undistorter: Option<Undistorter> = None;
    let mut size: Option<(u32, u32)> = camera.image_size;
    for (p, d) in pairs.iter().zip(decoded) {
        let (image, image_frame_id, cloud, cloud_frame_id) = d?;
        let image_path = bag.message_name(&p.image);
        let (w, h) = image.dimensions();
        match size {
            Some(s) if s != (w, h) => {
                return Err(Error::layout(
                    image_path,
                    format!("image is {w}x{h} but the camera is for {}x{}", s.0, s.1),
                ))
            }
            _ => size = Some((w, h)),
        }
        let intrinsics = camera
            .pinhole(camera_name)
            .intrinsics_for_image(w, h)
            .map_err(|e| Error::calib(&image_path, format!("camera {camera_name}: {e}")))?;
        let image = if camera.distortion.is_none() {
            image
        } else {
            if undistorter.is_none() {
                undistorter = Some(Undistorter::new(camera.k(), &camera.distortion, w, h)?);
            }
            undistorter.as_ref().expect("made above").apply(&image)?
        };
        out.push(LoadedPair {
            frame: Frame {
                sequence: sequence.clone(),
                // The pair's place, as a KITTI drive names its frames: the fine stage's
                // sampling is seeded by frame names, so a drive and its recording agree.
                name: format!("{:010}", p.pair_index),
                camera: camera_name.to_string(),
                image,
                cloud: cloud.cloud,
                intrinsics,
                cam_from_lidar: None,
                image_path,
                cloud_path: bag.message_name(&p.scan),
            },
            pair: *p,
            dropped_points: cloud.dropped_non_finite,
            image_frame_id,
            cloud_frame_id,
        });
    }
    Ok(out)
}

fn decode_image(
    bag: &Bag,
    m: &MessageRef,
    data: &[u8],
    limits: &Limits,
) -> Result<(image::RgbImage, String)> {
    let topic = &bag.topics[m.topic];
    let name = bag.message_name(m);
    let cdr = |e| cdr_error(&bag.path, &topic.name, m.ordinal, e);
    match topic.kind {
        Some(MessageKind::Image) => {
            let msg = messages::read_image(data).map_err(cdr)?;
            Ok((super::image_msg::raw_to_rgb(&msg, &name, limits)?, msg.header.frame_id))
        }
        _ => {
            let msg = messages::read_compressed_image(data).map_err(cdr)?;
            Ok((super::image_msg::compressed_to_rgb(&msg, &name, limits)?, msg.header.frame_id))
        }
    }
}

fn decode_cloud(
    bag: &Bag,
    m: &MessageRef,
    data: &[u8],
    limits: &Limits,
) -> Result<(super::pointcloud2::UnpackedCloud, String)> {
    let topic = &bag.topics[m.topic];
    let msg = messages::read_point_cloud2(data)
        .map_err(|e| cdr_error(&bag.path, &topic.name, m.ordinal, e))?;
    let cloud = super::pointcloud2::unpack(&msg, limits.max_cloud_points)
        .map_err(|e| message_error(&bag.path, &topic.name, m.ordinal, e))?;
    if cloud.cloud.is_empty() {
        return Err(Error::EmptyCloud { path: bag.message_name(m) });
    }
    Ok((cloud, msg.header.frame_id))
}

/// The recording's static transforms (every message of [`TF_STATIC_TOPIC`]).
pub fn static_transforms(bag: &Bag) -> Result<StaticTransforms> {
    let mut s = StaticTransforms::default();
    let Some(t) = bag.topics.iter().position(|t| t.name == TF_STATIC_TOPIC) else { return Ok(s) };
    if !bag.topics[t].readable() || bag.topics[t].kind != Some(MessageKind::TfMessage) {
        return Ok(s);
    }
    let msgs = bag.messages_of(t);
    let data = bag.payloads(&msgs.iter().map(|m| m.index).collect::<Vec<_>>())?;
    for m in &msgs {
        let ts = messages::read_tf_message(&data[&m.index])
            .map_err(|e| cdr_error(&bag.path, TF_STATIC_TOPIC, m.ordinal, e))?;
        s.add(&ts).map_err(|e| message_error(&bag.path, TF_STATIC_TOPIC, m.ordinal, e))?;
    }
    Ok(s)
}

/// The camera-from-LiDAR transform `/tf_static` gives for the frames of `first` (its image's
/// and scan's `frame_id`), or why there is none.
pub fn tf_cam_from_lidar(
    bag: &Bag,
    first: &LoadedPair,
) -> Result<std::result::Result<Rigid3, String>> {
    let s = static_transforms(bag)?;
    if s.is_empty() {
        return Ok(Err(format!("the recording has no {TF_STATIC_TOPIC}")));
    }
    let (cam, lidar) = (&first.image_frame_id, &first.cloud_frame_id);
    Ok(s.target_from_source(cam, lidar).ok_or_else(|| {
        format!("{TF_STATIC_TOPIC} joins no chain from '{lidar}' (the scans' frame) to '{cam}' (the images')")
    }))
}

/// The pseudo-path of a recording's camera (for outputs that name their inputs).
pub fn camera_source(bag: &Bag, topic: &str) -> PathBuf {
    let mut name = bag.path.as_os_str().to_os_string();
    name.push(format!(":{topic}"));
    PathBuf::from(name)
}
