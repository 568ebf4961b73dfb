//! Where `vp2p bench` gets its frames: a dataset folder of the kind asked for, or synthetic
//! sequences generated in memory by vp2p-synth (what `vp2p synth` would write, frame for frame);
//! and the rig they come from, for registering them whole (`--protocol frames`).

use std::path::Path;
use vp2p_core::names::Shown;

use anyhow::{bail, Result};
use vp2p_core::benchmark::FrameId;
use vp2p_core::ground::GroundPlane;
use vp2p_core::io::calib::CalibKind;
use vp2p_core::io::{Dataset, DatasetKind, Frame};
use vp2p_core::LidarAxes;

use crate::cmd_register::Axes;

/// The `--dataset` kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchDataset {
    KittiOdometry,
    KittiRaw,
    KittiObject,
    Synthetic,
    /// A recording (ROS 2 bag, MCAP): `--bag` and its topics, no root.
    Bag,
}

impl BenchDataset {
    pub fn name(self) -> &'static str {
        match self {
            Self::KittiOdometry => "kitti-odometry",
            Self::KittiRaw => "kitti-raw",
            Self::KittiObject => "kitti-object",
            Self::Synthetic => "synthetic",
            Self::Bag => "bag",
        }
    }
    fn kind(self) -> Option<DatasetKind> {
        match self {
            Self::KittiOdometry => Some(DatasetKind::KittiOdometry),
            Self::KittiRaw => Some(DatasetKind::KittiRaw),
            Self::KittiObject => Some(DatasetKind::KittiObject),
            Self::Synthetic | Self::Bag => None,
        }
    }
    /// The cameras of a pair when none are chosen: the protocol's two colour cameras for KITTI
    /// odometry, the left one elsewhere (the shared raw and object data hold camera 2 only;
    /// synthetic sequences render camera 2 unless asked for 3).
    pub fn default_cameras(self) -> Vec<String> {
        match self {
            Self::KittiOdometry => vec!["2".into(), "3".into()],
            Self::Bag => vec![crate::bench_bag::CAMERA.into()],
            _ => vec!["2".into()],
        }
    }
}

/// The synthetic benchmark's sequences: `b00`, `b01`, ... (the trainer trains on `t00..` and
/// validates on `v00..`, so these streets are held out from both), `frames` frames each, from
/// the generator seed `seed`.
#[derive(Clone, Debug, PartialEq)]
pub struct SyntheticSpec {
    pub sequences: usize,
    pub frames: usize,
    pub seed: u64,
}

impl SyntheticSpec {
    pub fn names(&self) -> Vec<String> {
        (0..self.sequences).map(|i| format!("b{i:02}")).collect()
    }
}

/// How a whole frame of the source is registered, as `vp2p register` (or, for synthetic frames,
/// `vp2p demo`) registers it: the LiDAR axes the calibration's convention gives, and the plane
/// the ground is levelled onto when not the model's own.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameRig {
    pub lidar_axes: LidarAxes,
    pub ground_target: Option<GroundPlane>,
}

/// The calibration a dataset of `kind` holds.
fn calib_kind(kind: DatasetKind) -> CalibKind {
    match kind {
        DatasetKind::KittiOdometry => CalibKind::KittiOdometry,
        DatasetKind::KittiRaw => CalibKind::KittiRaw,
        DatasetKind::KittiObject => CalibKind::KittiObject,
        DatasetKind::NuScenesSample => CalibKind::NuScenes,
    }
}

// One source a run: the dataset's index beside the generated streets.
#[allow(clippy::large_enum_variant)]
pub enum FrameSource {
    Dataset(Dataset),
    Synthetic {
        spec: SyntheticSpec,
        streets: Vec<vp2p_synth::Street>,
        params: vp2p_synth::SynthOptions,
    },
    Bag(crate::bench_bag::BagSource),
}

impl FrameSource {
    /// Opens the source; a root that is no dataset of the kind asked for is an error naming it.
    pub fn open(
        dataset: BenchDataset,
        root: Option<&Path>,
        spec: &SyntheticSpec,
        cameras: &[String],
    ) -> Result<Self> {
        if dataset == BenchDataset::Bag {
            bail!("--dataset bag takes its frames from --bag, see `cmd_bench::bag_source`");
        }
        let Some(kind) = dataset.kind() else {
            if spec.sequences == 0 || spec.frames == 0 {
                bail!("--synthetic-sequences and --synthetic-frames must be positive");
            }
            if let Some(c) = cameras.iter().find(|c| !matches!(c.as_str(), "2" | "3")) {
                bail!("synthetic frames have cameras 2 and 3, not '{c}'");
            }
            let params = vp2p_synth::SynthOptions {
                image_3: cameras.iter().any(|c| c == "3"),
                ..Default::default()
            };
            let streets = spec
                .names()
                .iter()
                .map(|n| vp2p_synth::Street::new(&params.scene, spec.seed, n, spec.frames))
                .collect();
            return Ok(Self::Synthetic { spec: spec.clone(), streets, params });
        };
        let Some(root) = root else { bail!("--dataset {} needs --root", dataset.name()) };
        let ds = Dataset::open(root)?;
        if ds.kind != kind {
            bail!(
                "{}: a {} folder, not {} (--dataset {})",
                root.shown(),
                ds.kind.name(),
                kind.name(),
                dataset.name()
            );
        }
        Ok(Self::Dataset(ds))
    }

    /// Every frame, in order.
    pub fn frame_ids(&self) -> Vec<FrameId> {
        match self {
            Self::Dataset(ds) => FrameId::of_dataset(ds.frames()),
            Self::Synthetic { spec, .. } => spec
                .names()
                .iter()
                .flat_map(|s| (0..spec.frames).map(move |i| (s.clone(), i)))
                .enumerate()
                .map(|(source, (sequence, index))| FrameId {
                    sequence,
                    name: format!("{index:06}"),
                    index,
                    source,
                })
                .collect(),
            Self::Bag(b) => b.frame_ids(),
        }
    }

    /// The cameras of `cameras` that have no image in the first frame of any sequence, each
    /// with the image it looked for (the first sequence's); none for synthetic frames, which
    /// render every camera asked for.
    pub fn cameras_without_images(&self, cameras: &[String]) -> Vec<(String, std::path::PathBuf)> {
        let Self::Dataset(ds) = self else { return Vec::new() };
        let mut firsts: Vec<&vp2p_core::io::FrameRef> = Vec::new();
        for f in ds.frames() {
            if firsts.last().is_none_or(|l| l.sequence != f.sequence) {
                firsts.push(f);
            }
        }
        cameras
            .iter()
            .filter_map(|c| {
                let paths: Vec<_> = firsts.iter().filter_map(|f| f.image_path(c).ok()).collect();
                let absent = paths.len() == firsts.len() && paths.iter().all(|p| !p.exists());
                (absent && !paths.is_empty()).then(|| (c.clone(), paths[0].clone()))
            })
            .collect()
    }

    /// What to say of the source when the run starts (a recording's pairing), none for others.
    pub fn notes(&self) -> Vec<String> {
        match self {
            Self::Bag(b) => vec![b.pairing().to_string()],
            _ => Vec::new(),
        }
    }

    /// The rig of the frames: a dataset's LiDAR axes by its calibration's convention (what
    /// `vp2p register --calib` assumes), the model's ground plane; synthetic frames with KITTI's
    /// axes, levelled onto the synthetic rig's ground (what `vp2p demo` does).
    pub fn rig(&self) -> FrameRig {
        match self {
            Self::Dataset(ds) => FrameRig {
                lidar_axes: Axes::of_calibration(calib_kind(ds.kind))
                    .unwrap_or(Axes::ForwardLeftUp)
                    .into(),
                ground_target: None,
            },
            Self::Synthetic { params, .. } => FrameRig {
                lidar_axes: LidarAxes::ForwardLeftUp,
                ground_target: vp2p_synth::rig_ground_plane(params),
            },
            // A recording's LiDAR frame follows ROS's convention (REP 103), as `register --bag`
            // takes it.
            Self::Bag(_) => FrameRig { lidar_axes: LidarAxes::ForwardLeftUp, ground_target: None },
        }
    }

    /// What a resumed run must share: the dataset's folder, or the generator's settings.
    pub fn identity(&self) -> String {
        match self {
            Self::Dataset(ds) => std::fs::canonicalize(&ds.root)
                .unwrap_or_else(|_| ds.root.clone())
                .shown()
                .to_string(),
            Self::Synthetic { spec, .. } => format!(
                "vp2p-synth seed {}, sequences {}, {} frames each",
                spec.seed,
                spec.names().join(","),
                spec.frames
            ),
            Self::Bag(b) => b.identity(),
        }
    }

    /// Loads (or renders) frame `id` with the image of `camera`.
    pub fn load(&self, id: &FrameId, camera: &str) -> vp2p_core::Result<Frame> {
        match self {
            Self::Dataset(ds) => ds.load(&ds.frames()[id.source], camera),
            Self::Synthetic { spec, streets, params } => {
                let cam: usize = if camera == "3" { 3 } else { 2 };
                Ok(vp2p_synth::generate_core_frame(
                    &streets[id.source / spec.frames],
                    params,
                    id.index,
                    cam,
                ))
            }
            Self::Bag(b) => b.load(id),
        }
    }
}
