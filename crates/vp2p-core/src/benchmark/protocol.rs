//! The protocol of a run: the published pair protocol (each frame's seeded pair, with its
//! random mis-registration, through each model's [`super::PairRegistrar`]:
//! [`super::evaluate`]) or whole frames (each frame registered as `vp2p register` registers it,
//! through each model's [`super::FrameRegistrar`]: [`super::frames`]). A run's records are of
//! one protocol: it is part of the run's identity ([`super::RunIdentity`]).

use crate::error::{Error, Result};
use crate::io::Frame;

use super::evaluate::{evaluate_frame, BenchModel};
use super::frames::evaluate_whole_frame;
use super::record::PairRecord;
use super::select::PairJob;

/// How a run registers its (frame, camera) jobs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    /// The published pair protocol (runs recorded before the protocol was chosen used it).
    #[default]
    Pairs,
    /// Whole frames, as `vp2p register` registers them.
    Frames,
}

impl Protocol {
    pub const NAMES: [&'static str; 2] = ["pairs", "frames"];

    /// The name, as `--protocol` takes it and `run.json` records it.
    pub fn name(self) -> &'static str {
        match self {
            Protocol::Pairs => "pairs",
            Protocol::Frames => "frames",
        }
    }

    /// Refuses a model that cannot run under this protocol: under `frames`, one without a
    /// [`super::FrameRegistrar`] (the oracle, which matches by a pair's ground truth).
    pub fn check_models(self, models: &[BenchModel]) -> Result<()> {
        match (self, models.iter().find(|m| m.frame_registrar.is_none())) {
            (Protocol::Frames, Some(m)) => Err(Error::InvalidInput {
                what: format!(
                    "model '{}' cannot register whole frames (--protocol frames): it needs the pair protocol",
                    m.label
                ),
            }),
            _ => Ok(()),
        }
    }

    /// The records of `job` under every model: its pair seeded by `seed` ([`evaluate_frame`]),
    /// or the whole frame ([`evaluate_whole_frame`]; the registrars hold their own seed).
    pub fn evaluate(
        self,
        job: &PairJob,
        seed: u64,
        frame: Result<Frame>,
        load_ms: f64,
        models: &[BenchModel],
    ) -> Vec<PairRecord> {
        match self {
            Protocol::Pairs => evaluate_frame(job, seed, frame, load_ms, models),
            Protocol::Frames => evaluate_whole_frame(job, frame, load_ms, models),
        }
    }
}

impl std::fmt::Display for Protocol {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Protocol {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "pairs" => Ok(Protocol::Pairs),
            "frames" => Ok(Protocol::Frames),
            _ => Err(Error::InvalidInput {
                what: format!(
                    "unknown protocol '{}' (expected {})",
                    crate::names::shown_text(s),
                    Protocol::NAMES.join(" or ")
                ),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::super::oracle::OracleRegistrar;
    use super::*;
    use crate::pairs::PairOptions;

    #[test]
    fn names_round_trip_and_older_runs_read_as_pairs() {
        for p in [Protocol::Pairs, Protocol::Frames] {
            assert_eq!(p.name().parse::<Protocol>().unwrap(), p);
            assert_eq!(serde_json::to_string(&p).unwrap(), format!("\"{p}\""));
        }
        assert_eq!(Protocol::default(), Protocol::Pairs);
        let e = "frame".parse::<Protocol>().unwrap_err().to_string();
        assert!(e.contains("unknown protocol 'frame' (expected pairs or frames)"), "{e}");
    }

    #[test]
    fn a_model_without_a_frame_registrar_is_refused_under_frames_only() {
        let oracle = BenchModel {
            label: "oracle".into(),
            pair_options: PairOptions::default(),
            registrar: Arc::new(OracleRegistrar::default()),
            frame_registrar: None,
        };
        assert!(Protocol::Pairs.check_models(std::slice::from_ref(&oracle)).is_ok());
        let e = Protocol::Frames.check_models(&[oracle]).unwrap_err().to_string();
        assert!(e.contains("model 'oracle' cannot register whole frames"), "{e}");
    }
}
