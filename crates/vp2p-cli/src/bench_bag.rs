//! `vp2p bench --dataset bag`: a recording's time-paired frames as the bench's frames. The
//! recording is indexed once; each pair is decoded when its turn comes (as a dataset's frames
//! are read), never the whole recording's frames at once. The ground truth of every frame is
//! `--calib`'s extrinsic when it holds one, else the `/tf_static` transform between the
//! image's and the scan's frames; a run without either is refused before it starts.

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use vp2p_core::benchmark::FrameId;
use vp2p_core::io::bag::frames::{self, PairRef, TF_STATIC_TOPIC};
use vp2p_core::io::bag::tf::StaticTransforms;
use vp2p_core::io::bag::Bag;
use vp2p_core::io::distortion::LensCamera;
use vp2p_core::io::{Calibration, Frame, Limits};
use vp2p_core::names::Shown;
use vp2p_core::Rigid3;

use crate::cmd_bag::BagArgs;

/// The name of a recording's one camera (as `register --bag` and `calibrate --bag` name it).
pub const CAMERA: &str = "camera";

/// Where the frames' ground truth comes from.
enum Truth {
    /// `--calib`'s extrinsic, for every frame.
    Given(Rigid3),
    /// `/tf_static`, between each pair's image and scan frames.
    Static(StaticTransforms),
}

/// A recording's chosen pairs, the camera and the ground truth.
pub struct BagSource {
    bag: Bag,
    pairs: Vec<PairRef>,
    camera: LensCamera,
    truth: Truth,
    identity: String,
    /// How the images were paired (the line `register --bag` prints).
    pairing: String,
}

/// The chain `/tf_static` gives from the scans' frame to the images', or why there is none.
fn static_truth(s: &StaticTransforms, cam: &str, lidar: &str) -> Result<Rigid3, String> {
    if s.is_empty() {
        return Err(format!("the recording has no {TF_STATIC_TOPIC}"));
    }
    s.target_from_source(cam, lidar).ok_or_else(|| {
        format!("{TF_STATIC_TOPIC} joins no chain from '{lidar}' (the scans' frame) to '{cam}' (the images')")
    })
}

/// The extrinsic `calib` holds for its camera, if any (an intrinsics YAML or JSON holds none).
fn calib_extrinsic(calib: &Path) -> Option<Rigid3> {
    let cal = Calibration::read(calib).ok()?;
    let cam = cal.camera(cal.default_camera()).ok().or_else(|| cal.cameras.first())?;
    cam.cam_from_lidar
}

impl BagSource {
    /// Opens the recording, pairs its topics, keeps the pairs within `start..=end` seconds,
    /// reads the camera and finds the ground truth (from the first pair's frames).
    pub fn open(
        args: &BagArgs,
        start: Option<f64>,
        end: Option<f64>,
        calib: Option<&Path>,
    ) -> Result<Self> {
        let calib: Option<PathBuf> = calib.map(crate::calib_path::calibration_path);
        if let Some(c) = calib.as_deref().filter(|c| !c.exists()) {
            bail!("{}: no such calibration file", c.shown());
        }
        let (bag, pairs) = args.open()?;
        let chosen = pairs.within(start, end);
        if chosen.is_empty() {
            bail!(
                "{}: no pair between {} and {} s (the pairs' images lie at {:.3}..{:.3} s)",
                bag.path.shown(),
                start.map_or("the start".into(), |s| s.to_string()),
                end.map_or("the end".into(), |s| s.to_string()),
                pairs.seconds(&pairs.pairs[0].image),
                pairs.seconds(&pairs.pairs[pairs.pairs.len() - 1].image),
            );
        }
        let (camera, camera_source) = args.camera(&bag, &pairs.image_topic, calib.as_deref())?;
        let given = calib.as_deref().and_then(calib_extrinsic);
        let (truth, truth_source) = match (given, &calib) {
            (Some(t), Some(c)) => (Truth::Given(t), c.shown().to_string()),
            _ => {
                let s = frames::static_transforms(&bag)?;
                let first =
                    frames::load_pairs(&bag, &chosen[..1], &camera, CAMERA, &Limits::DEFAULT)?;
                let first = &first[0];
                if let Err(why) = static_truth(&s, &first.image_frame_id, &first.cloud_frame_id) {
                    bail!(
                        "{}: no ground truth for the bench: {why}; give --calib with the camera-from-LiDAR extrinsic",
                        bag.path.shown()
                    );
                }
                (Truth::Static(s), TF_STATIC_TOPIC.to_string())
            }
        };
        let pairing = crate::cmd_bag::pairing_text(&bag.path, &pairs).trim_end().to_string();
        let path = std::fs::canonicalize(&bag.path).unwrap_or_else(|_| bag.path.clone());
        let identity = format!(
            "{}: images {}, scans {}, within {} ms; camera {camera_source}; ground truth {truth_source}",
            path.shown(),
            pairs.image_topic,
            pairs.cloud_topic,
            args.max_skew_ms,
        );
        Ok(Self { bag, pairs: chosen, camera, truth, identity, pairing })
    }

    /// The frames, one a pair: the sequence the recording's file stem, each named (and
    /// indexed) by its pair's place among the recording's pairs.
    pub fn frame_ids(&self) -> Vec<FrameId> {
        let sequence = self.bag.path.file_stem().and_then(|s| s.to_str()).unwrap_or("").to_string();
        self.pairs
            .iter()
            .enumerate()
            .map(|(source, p)| FrameId {
                sequence: sequence.clone(),
                name: format!("{:010}", p.pair_index),
                index: p.pair_index,
                source,
            })
            .collect()
    }

    /// What a resumed run must share: the recording, its topics, the tolerance, the camera and
    /// the ground truth's source.
    pub fn identity(&self) -> String {
        self.identity.clone()
    }

    /// What to say of the recording once the run starts: how its images were paired.
    pub fn pairing(&self) -> &str {
        &self.pairing
    }

    /// Decodes the pair of frame `id`, its ground truth set.
    pub fn load(&self, id: &FrameId) -> vp2p_core::Result<Frame> {
        let pair = &self.pairs[id.source..=id.source];
        let loaded = frames::load_pairs(&self.bag, pair, &self.camera, CAMERA, &Limits::DEFAULT)?;
        let l = loaded.into_iter().next().expect("one pair loaded");
        let truth = match &self.truth {
            Truth::Given(t) => *t,
            Truth::Static(s) => {
                static_truth(s, &l.image_frame_id, &l.cloud_frame_id).map_err(|what| {
                    vp2p_core::Error::InvalidInput {
                        what: format!("{}: {what}", l.frame.image_path.shown()),
                    }
                })?
            }
        };
        Ok(Frame { cam_from_lidar: Some(truth), ..l.frame })
    }
}
