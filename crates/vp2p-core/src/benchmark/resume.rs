//! Resuming a run: the records its CSV already holds, and the identity it must share.
//!
//! A run writes each record as one whole line and flushes it, so an interrupted run leaves
//! complete lines and at most one torn last line (no line break), which is dropped (and cut
//! off the file before appending). Any other malformed line is an error naming the file and
//! the line, and so is a value out of range (a NaN, an infinity, a negative error or time) or
//! a pair recorded twice (a run never records a pair twice: which record would count?).
//! Pairs already recorded, failed ones included, are not run again.

use crate::names::Shown;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;

use crate::error::{Error, Result};

use super::csv;
use super::protocol::Protocol;
use super::record::{PairRecord, RecordKey};
use super::select::PairJob;
use super::shard::ShardPlan;

/// The records of a run's CSV.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ResumeState {
    /// In file order, each key once.
    pub records: Vec<PairRecord>,
    /// Bytes of the file up to its last complete line.
    pub valid_len: u64,
    /// Whether a torn last line was dropped.
    pub torn_tail: bool,
}

impl ResumeState {
    /// Reads `path` (at most [`crate::io::Limits::max_records_bytes`]); a missing file is an
    /// empty state.
    pub fn read(path: &Path) -> Result<Self> {
        let text = match crate::io::file::read_file(
            path,
            crate::io::Limits::DEFAULT.max_records_bytes,
            "a bench's records",
        ) {
            Ok(bytes) => bytes,
            Err(Error::Io { source, .. }) if source.kind() == std::io::ErrorKind::NotFound => {
                return Ok(Self::default())
            }
            Err(e) => return Err(e),
        };
        let valid_len = text.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        let torn_tail = valid_len < text.len();
        let text = std::str::from_utf8(&text[..valid_len]).map_err(|e| Error::Malformed {
            path: path.to_path_buf(),
            line: 0,
            what: format!("not UTF-8: {e}"),
        })?;
        let mut lines = text.lines();
        let mut state = Self { records: Vec::new(), valid_len: valid_len as u64, torn_tail };
        match lines.next() {
            None => return Ok(state),
            Some(h) => csv::check_header(path, h)?,
        }
        let mut at: HashMap<RecordKey, usize> = HashMap::new(); // key -> its line
        for (i, line) in lines.enumerate() {
            let line = line.trim_end_matches('\r');
            if line.is_empty() {
                continue;
            }
            let r = csv::from_line(line).map_err(|what| Error::Malformed {
                path: path.to_path_buf(),
                line: i + 2,
                what,
            })?;
            if let Some(&first) = at.get(&r.key()) {
                let what = format!(
                    "pair {}/{} camera {} of model '{}' is recorded twice (also line {first})",
                    r.sequence, r.frame, r.camera, r.model
                );
                return Err(Error::Malformed { path: path.to_path_buf(), line: i + 2, what });
            }
            at.insert(r.key(), i + 2);
            state.records.push(r);
        }
        Ok(state)
    }

    /// Cuts a torn last line off the file, so that appending goes on from a complete line.
    pub fn cut_torn_tail(&self, path: &Path) -> Result<()> {
        if !self.torn_tail {
            return Ok(());
        }
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?;
        f.set_len(self.valid_len).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })
    }

    pub fn done(&self) -> HashSet<RecordKey> {
        self.records.iter().map(PairRecord::key).collect()
    }

    /// The jobs still to run, each with the indices (into `models`) of the models that have
    /// no record of it yet; jobs every model has done are left out.
    pub fn pending<'a>(
        &self,
        jobs: &'a [PairJob],
        models: &[String],
    ) -> Vec<(&'a PairJob, Vec<usize>)> {
        let done = self.done();
        jobs.iter()
            .filter_map(|j| {
                let todo: Vec<usize> =
                    (0..models.len()).filter(|&m| !done.contains(&key_of(j, &models[m]))).collect();
                (!todo.is_empty()).then_some((j, todo))
            })
            .collect()
    }
}

/// The key of `job` under `model`.
pub fn key_of(job: &PairJob, model: &str) -> RecordKey {
    RecordKey {
        model: model.to_string(),
        sequence: job.frame.sequence.clone(),
        frame: job.frame.name.clone(),
        camera: job.camera.clone(),
    }
}

/// What a resumed run must share with the run it continues (`run.json` of the output folder).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RunIdentity {
    /// The protocol of the run's records (runs recorded before it was chosen: the pairs).
    #[serde(default)]
    pub protocol: Protocol,
    /// The dataset kind (`kitti-raw`, `synthetic`...).
    pub dataset: String,
    /// Where the frames come from: the dataset root, or the synthetic generator's settings.
    pub source: String,
    /// The pair protocol's seed.
    pub seed: u64,
    /// Per model label, its pair options (as text); a label already in the run must keep them.
    pub models: BTreeMap<String, String>,
    /// The PnP-RANSAC minimal solver (as text: one for all models, or `label: solver` each;
    /// runs recorded before it was chosen used P3P).
    #[serde(default = "solver_of_older_runs")]
    pub solver: String,
    /// Per model label, the inference settings it ran with (the JSON of
    /// [`crate::settings::InferenceSettings::to_json`]; empty in runs recorded before them); a
    /// label already in the run must keep them.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub settings: BTreeMap<String, serde_json::Value>,
    /// The shard a run of `--shard K/N` covers, and its pairs; absent for a whole run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<ShardPlan>,
}

fn solver_of_older_runs() -> String {
    "p3p".into()
}

impl RunIdentity {
    /// Checks that a run of `self` may continue the run recorded in `path` as `recorded`; the
    /// error names the file and what differs. New models may join.
    pub fn check_continues(&self, recorded: &RunIdentity, path: &Path) -> Result<()> {
        let differ = |what: &str, was: &str, now: &str| {
            Err(Error::InvalidInput {
                what: format!(
                    "{}: cannot resume: the run was made with {what} {was}, not {now}",
                    path.shown()
                ),
            })
        };
        if self.protocol != recorded.protocol {
            return differ("--protocol", recorded.protocol.name(), self.protocol.name());
        }
        if self.dataset != recorded.dataset {
            return differ("dataset", &recorded.dataset, &self.dataset);
        }
        if self.source != recorded.source {
            return differ("frames from", &recorded.source, &self.source);
        }
        if self.seed != recorded.seed {
            return differ("seed", &recorded.seed.to_string(), &self.seed.to_string());
        }
        if self.solver != recorded.solver {
            return differ("the PnP solver", &recorded.solver, &self.solver);
        }
        let share = |id: &RunIdentity| {
            id.shard.as_ref().map_or_else(
                || "the whole run".to_string(),
                |p| format!("shard {} of {}", p.shard, p.selection),
            )
        };
        if share(self) != share(recorded)
            || self.shard.as_ref().map(|p| &p.jobs) != recorded.shard.as_ref().map(|p| &p.jobs)
        {
            return differ("the pairs of", &share(recorded), &share(self));
        }
        for (label, opts) in &self.models {
            if let Some(was) = recorded.models.get(label) {
                if was != opts {
                    return differ(&format!("model '{label}' under pair options"), was, opts);
                }
            }
        }
        for (label, settings) in &self.settings {
            if let Some(was) = recorded.settings.get(label) {
                if was != settings {
                    return differ(
                        &format!("model '{label}' under the inference settings"),
                        &was.to_string(),
                        &settings.to_string(),
                    );
                }
            }
        }
        Ok(())
    }

    /// The identity of the merged run (the recorded models and the new ones).
    pub fn merged(&self, recorded: &RunIdentity) -> RunIdentity {
        let mut models = recorded.models.clone();
        models.extend(self.models.clone());
        let mut settings = recorded.settings.clone();
        settings.extend(self.settings.clone());
        RunIdentity { models, settings, ..self.clone() }
    }
}

#[cfg(test)]
mod tests {
    use super::super::record::Status;
    use super::super::select::FrameId;
    use super::super::StageTimes;
    use super::*;

    fn rec(model: &str, frame: &str) -> PairRecord {
        PairRecord {
            model: model.into(),
            sequence: "b00".into(),
            frame: frame.into(),
            camera: "2".into(),
            status: Status::NoPose,
            pose_error: None,
            inliers: 0,
            correspondences: 3,
            times: StageTimes::default(),
            message: String::new(),
        }
    }

    /// A record whose load time is `t`.
    fn with_load_time(t: f64) -> PairRecord {
        let mut r = rec("c", "000007");
        r.times = StageTimes::from_array([t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        r
    }

    fn job(i: usize) -> PairJob {
        PairJob {
            pair: i,
            frame: FrameId { sequence: "b00".into(), name: format!("{i:06}"), index: i, source: i },
            camera: "2".into(),
        }
    }

    #[test]
    fn resume_skips_done_pairs_and_drops_a_torn_tail() {
        let dir = std::env::temp_dir().join(format!("vp2p-resume-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("pairs.csv");
        assert_eq!(ResumeState::read(&path).unwrap(), ResumeState::default());
        let full = format!(
            "{}{}{}",
            csv::header(),
            csv::to_line(&rec("a", "000000")),
            csv::to_line(&rec("b", "000000"))
        );
        let torn = csv::to_line(&rec("a", "000001"));
        std::fs::write(&path, format!("{full}{}", &torn[..torn.len() - 5])).unwrap();
        let state = ResumeState::read(&path).unwrap();
        assert!(state.torn_tail);
        assert_eq!(state.records, vec![rec("a", "000000"), rec("b", "000000")]);
        state.cut_torn_tail(&path).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), full);

        let jobs: Vec<PairJob> = (0..3).map(job).collect();
        let models = vec!["a".to_string(), "b".to_string()];
        let pending = state.pending(&jobs, &models);
        assert_eq!(pending.len(), 2);
        assert_eq!((pending[0].0.pair, pending[0].1.clone()), (1, vec![0, 1]));
        // A model that joins runs every pair.
        let pending = state.pending(&jobs, &["c".to_string()]);
        assert_eq!(pending.len(), 3);

        // A malformed line in the middle is an error naming the file and the line.
        std::fs::write(&path, format!("{full}garbage\n{torn}")).unwrap();
        let err = ResumeState::read(&path).unwrap_err().to_string();
        assert!(err.contains("pairs.csv") && err.contains("line 4"), "{err}");
        // Values that would corrupt the summary, and a pair recorded twice, name file and line.
        let posed = |rte: &str| {
            let mut r = rec("a", "000009");
            r.status = super::super::record::Status::Posed;
            r.pose_error =
                Some(crate::metrics::PoseError { rte_m: 0.5, rre_deg: 1.0, rre_geodesic_deg: 1.0 });
            csv::to_line(&r).replacen("0.5", rte, 1)
        };
        for bad in ["NaN", "inf", "-0.5", "-inf"] {
            std::fs::write(&path, format!("{full}{}", posed(bad))).unwrap();
            let err = ResumeState::read(&path).unwrap_err().to_string();
            assert!(
                err.contains("pairs.csv") && err.contains("line 4") && err.contains("rte_m"),
                "{bad}: {err}"
            );
        }
        let negative_time = csv::to_line(&with_load_time(-1.0));
        std::fs::write(&path, format!("{full}{negative_time}")).unwrap();
        assert!(ResumeState::read(&path).unwrap_err().to_string().contains("line 4"));
        std::fs::write(&path, format!("{full}{}", csv::to_line(&rec("b", "000000")))).unwrap();
        let err = ResumeState::read(&path).unwrap_err().to_string();
        assert!(
            err.contains("pairs.csv")
                && err.contains("line 4")
                && err.contains("recorded twice (also line 3)"),
            "{err}"
        );
        std::fs::write(&path, "model,foo\n").unwrap();
        assert!(ResumeState::read(&path).unwrap_err().to_string().contains("not a vp2p bench CSV"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn identity_checks_name_the_difference() {
        let id = |seed: u64, opts: &str| RunIdentity {
            protocol: Protocol::Pairs,
            dataset: "synthetic".into(),
            source: "b00".into(),
            seed,
            models: [("m".to_string(), opts.to_string())].into(),
            solver: "upright".into(),
            settings: [("m".to_string(), serde_json::json!({"pnp": opts}))].into(),
            shard: None,
        };
        let p = Path::new("out/run.json");
        assert!(id(0, "x").check_continues(&id(0, "x"), p).is_ok());
        let e = id(1, "x").check_continues(&id(0, "x"), p).unwrap_err().to_string();
        assert!(e.contains("out/run.json") && e.contains("seed 0, not 1"), "{e}");
        assert!(id(0, "y").check_continues(&id(0, "x"), p).is_err());
        let mut other = id(0, "y");
        other.models = [("n".to_string(), "y".to_string())].into();
        other.settings = [("n".to_string(), serde_json::json!({"pnp": "y"}))].into();
        assert!(other.check_continues(&id(0, "x"), p).is_ok());
        assert_eq!(other.merged(&id(0, "x")).models.len(), 2);
        // The same pair options under other inference settings.
        let resettled = RunIdentity {
            settings: [("m".to_string(), serde_json::json!({"pnp": "z"}))].into(),
            ..id(0, "x")
        };
        let e = resettled.check_continues(&id(0, "x"), p).unwrap_err().to_string();
        assert!(
            e.contains(
                "model 'm' under the inference settings {\"pnp\":\"x\"}, not {\"pnp\":\"z\"}"
            ),
            "{e}"
        );
        let p3p = RunIdentity { solver: "p3p".into(), ..id(0, "x") };
        let e = id(0, "x").check_continues(&p3p, p).unwrap_err().to_string();
        assert!(e.contains("PnP solver p3p, not upright"), "{e}");
        // A run file from before the solver was recorded: P3P.
        let old: RunIdentity = serde_json::from_str(
            r#"{"dataset": "synthetic", "source": "b00", "seed": 0, "models": {}}"#,
        )
        .unwrap();
        assert_eq!((old.solver.as_str(), old.protocol), ("p3p", Protocol::Pairs));
        // Records of one protocol are not continued under the other.
        let frames = RunIdentity { protocol: Protocol::Frames, ..id(0, "x") };
        let e = frames.check_continues(&id(0, "x"), p).unwrap_err().to_string();
        assert!(
            e.contains(
                "out/run.json: cannot resume: the run was made with --protocol pairs, not frames"
            ),
            "{e}"
        );
        assert!(frames.check_continues(&frames, p).is_ok());
        // A shard continues only as the same shard of the same pairs.
        let plan = |k: usize| super::super::shard::ShardPlan {
            shard: super::super::shard::Shard::new(k, 3).unwrap(),
            selection: "all".into(),
            selected: 9,
            cameras: vec!["2".into()],
            labels: vec!["m".into()],
            latency: false,
            threads: 2,
            jobs: Vec::new(),
        };
        let shard = |k: usize| RunIdentity { shard: Some(plan(k)), ..id(0, "x") };
        assert!(shard(1).check_continues(&shard(1), p).is_ok());
        let e = shard(2).check_continues(&shard(1), p).unwrap_err().to_string();
        assert!(e.contains("the pairs of shard 1/3 of all, not shard 2/3 of all"), "{e}");
        let e = id(0, "x").check_continues(&shard(1), p).unwrap_err().to_string();
        assert!(e.contains("not the whole run"), "{e}");
    }
}
