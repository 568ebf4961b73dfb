//! The record of one pair under one model: what the benchmark writes per line.

use crate::metrics::PoseError;

use super::StageTimes;

/// How a pair ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// A pose was estimated (good or bad: see the errors).
    Posed,
    /// The registrar ran but found no pose.
    NoPose,
    /// The frame failed to load, the pair protocol or the registrar returned an error.
    Error,
}

impl Status {
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Posed => "posed",
            Status::NoPose => "no_pose",
            Status::Error => "error",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "posed" => Some(Status::Posed),
            "no_pose" => Some(Status::NoPose),
            "error" => Some(Status::Error),
            _ => None,
        }
    }
}

/// What identifies a record within a run: the model and the pair.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RecordKey {
    pub model: String,
    pub sequence: String,
    pub frame: String,
    pub camera: String,
}

/// One pair under one model.
#[derive(Clone, Debug, PartialEq)]
pub struct PairRecord {
    pub model: String,
    pub sequence: String,
    pub frame: String,
    pub camera: String,
    pub status: Status,
    /// The errors against the truth, when a pose was estimated.
    pub pose_error: Option<PoseError>,
    pub inliers: usize,
    pub correspondences: usize,
    /// Stage times; for an [`Status::Error`] record, what ran before the error.
    pub times: StageTimes,
    /// The error's message, for an [`Status::Error`] record (one line).
    pub message: String,
}

impl PairRecord {
    pub fn key(&self) -> RecordKey {
        RecordKey {
            model: self.model.clone(),
            sequence: self.sequence.clone(),
            frame: self.frame.clone(),
            camera: self.camera.clone(),
        }
    }

    /// Whether the pair counts as registered under the published thresholds.
    pub fn success(&self) -> bool {
        self.pose_error.is_some_and(|e| e.success())
    }
}
