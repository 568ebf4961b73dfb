//! Benchmarking a registrar over a dataset (`vp2p bench`) under one of two [`Protocol`]s: the
//! published pair protocol (seeded pairs with a random mis-registration, [`evaluate`]), or whole
//! frames registered as `vp2p register` registers them ([`frames`]: the cloud in the LiDAR
//! frame, the estimated `cam_from_lidar` against the frame's ground truth).
//!
//! The reusable, testable parts of a benchmark run, in order:
//! 1. [`select`]: which pairs a run covers: frames of a dataset (or any list of frame ids),
//!    cameras, sequence and frame filters, a limit; in a fixed order, so a seed names the same
//!    pairs in every run.
//! 2. [`evaluate`]: one frame through the pair protocol ([`crate::pairs::make_pair`], eval mode,
//!    the model's pair options) and each model's registrar, into one [`PairRecord`] per model;
//!    a frame that fails to load or a pair that fails to register becomes a record with its
//!    error, never a panic or an abort; [`frames`]: one frame registered whole by each model's
//!    [`FrameRegistrar`], the same records; [`protocol`]: which of the two a run uses.
//! 3. [`csv`]: the per-pair CSV row of a record and back (exact: floats print in their shortest
//!    round-trip form), so a run streams its records to disk as they come.
//! 4. [`resume`]: reading a run's CSV back (tolerating a torn last line), the pairs already
//!    done, and the run's identity (protocol, seed, dataset) that a resumed run must share.
//! 5. [`summary`]: the published table's figures per model over the selected pairs, in
//!    selection order (so the figures do not depend on which thread finished first).
//! 6. [`lock`]: the lock of a run's folder, so that two runs never write one folder.
//! 7. [`shard`]: a stable share of a run's pairs (`--shard K/N`, a job array's task), and
//!    [`merge`]: the shards of a run back into the whole run, refused when they do not fit.
//!
//! A registrar is anything implementing [`PairRegistrar`] (closures included); [`oracle`] is
//! one that matches by the ground truth, to check the harness and bound what PnP can do. A
//! model that registers whole frames also implements [`FrameRegistrar`] (the command line's
//! ONNX models do, through the library's `Registrar`; the oracle does not: it needs a pair).

pub mod csv;
pub mod evaluate;
pub mod frames;
pub mod lock;
pub mod merge;
pub mod oracle;
pub mod protocol;
pub mod record;
pub mod resume;
pub mod select;
pub mod shard;
pub mod summary;

pub use evaluate::{evaluate_frame, BenchModel};
pub use frames::evaluate_whole_frame;
pub use merge::{merge, MergedRun, ShardRun};
pub use protocol::Protocol;
pub use record::{PairRecord, RecordKey, Status};
pub use resume::{ResumeState, RunIdentity};
pub use select::{select_pairs, FrameId, FrameRange, PairJob, Selection};
pub use shard::{Shard, ShardPlan};
pub use summary::{summarise, MetricStats, ModelSummary, TimeMedians};

use crate::error::Result;
use crate::geometry::Rigid3;
use crate::io::Frame;
use crate::pairs::Pair;

/// Stage times of a pair: the pipeline's own ([`crate::times::StageTimes`]). In a record,
/// `total_ms` is the time from the prepared frame to the pose: preprocess (the pair protocol)
/// plus the registrar's stages; `load_ms` (reading and decoding the files, or rendering a
/// synthetic frame) is kept apart and is not in the total.
pub use crate::times::StageTimes;

/// What a registrar found for one pair (or one whole frame).
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    /// The estimated pose whose truth the protocol holds: `cam_from_perturbed` for a pair
    /// ([`Pair::cam_from_perturbed`]), `cam_from_lidar` for a whole frame
    /// ([`Frame::cam_from_lidar`]); `None` when the registrar found no pose (a failed pair,
    /// not an error).
    pub pose: Option<Rigid3>,
    /// RANSAC inliers and the correspondences it was given.
    pub inliers: usize,
    pub correspondences: usize,
    /// The registrar's own stage times. `load_ms` is ignored; for a pair, a zero
    /// `preprocess_ms` means the registrar did not preprocess and the benchmark charges the
    /// pair protocol's time; a zero `total_ms` is replaced by the sum of the stages.
    pub times: StageTimes,
    /// Why there is no pose, when there is none (the record's `error` column); empty otherwise.
    pub message: String,
}

/// Registers a prepared pair (the protocol's image, points and grid intrinsics).
pub trait PairRegistrar: Send + Sync {
    fn register(&self, pair: &Pair) -> Result<Estimate>;
}

impl<F> PairRegistrar for F
where
    F: Fn(&Pair) -> Result<Estimate> + Send + Sync,
{
    fn register(&self, pair: &Pair) -> Result<Estimate> {
        self(pair)
    }
}

/// Registers a whole loaded frame as `vp2p register` does: its image, intrinsics and its cloud
/// in the LiDAR frame (the axis change and the ground levelling are the registrar's own); the
/// estimate's pose is `cam_from_lidar`. The frame's ground truth must not be used.
pub trait FrameRegistrar: Send + Sync {
    fn register_frame(&self, frame: &Frame) -> Result<Estimate>;
}
