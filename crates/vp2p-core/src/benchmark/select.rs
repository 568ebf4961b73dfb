//! Which pairs a benchmark run covers, in a fixed order.
//!
//! A run is a list of frames (a dataset's, in its sequence then file order, or generated ones)
//! times a list of cameras, filtered by sequence and by frame index, cut at a limit. The order
//! is frames first, then cameras, so `--limit N` always takes the same first N pairs and a
//! longer run extends a shorter one.

use std::str::FromStr;

use crate::error::{Error, Result};
use crate::io::FrameRef;

/// A frame a run can load: its sequence, name and index in the sequence, and its position in
/// the source's own list (what the loader is given back).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FrameId {
    pub sequence: String,
    pub name: String,
    /// Position of the frame in its sequence (what `--frames a..b` filters).
    pub index: usize,
    /// Position in the source's list of frames.
    pub source: usize,
}

impl FrameId {
    /// The frames of a dataset, in its order.
    pub fn of_dataset(frames: &[FrameRef]) -> Vec<FrameId> {
        frames
            .iter()
            .enumerate()
            .map(|(source, f)| FrameId {
                sequence: f.sequence.clone(),
                name: f.name.clone(),
                index: f.index,
                source,
            })
            .collect()
    }
}

/// A half-open range of frame indices within each sequence: `a..b`, `a..`, `..b`, or `a` alone.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameRange {
    pub start: usize,
    pub end: Option<usize>,
}

impl FrameRange {
    pub fn contains(&self, index: usize) -> bool {
        index >= self.start && self.end.is_none_or(|e| index < e)
    }
}

impl FromStr for FrameRange {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        let bad = |what: &str| Error::InvalidInput {
            what: format!("frame range '{s}': {what} (expected a..b, a.., ..b or a)"),
        };
        let num = |t: &str| {
            t.trim().parse::<usize>().map_err(|_| bad(&format!("'{t}' is not a frame index")))
        };
        let range = match s.split_once("..") {
            None => {
                let a = num(s)?;
                FrameRange { start: a, end: Some(a + 1) }
            }
            Some((a, b)) => FrameRange {
                start: if a.trim().is_empty() { 0 } else { num(a)? },
                end: if b.trim().is_empty() { None } else { Some(num(b)?) },
            },
        };
        if range.end.is_some_and(|e| e <= range.start) {
            return Err(bad("empty range"));
        }
        Ok(range)
    }
}

/// The filters of a run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Selection {
    /// Sequences to keep (all when `None`). A name matches a sequence equal to it, or a KITTI
    /// raw drive folder holding `drive_<name>` (`0001` for `2011_09_26_drive_0001_sync`).
    pub sequences: Option<Vec<String>>,
    /// Frame indices to keep within each sequence.
    pub frames: Option<FrameRange>,
    /// Cameras of each frame, in order (the protocol uses KITTI's `2` and `3`).
    pub cameras: Vec<String>,
    /// At most this many pairs (the first ones in order).
    pub limit: Option<usize>,
}

impl Default for Selection {
    fn default() -> Self {
        Self { sequences: None, frames: None, cameras: vec!["2".into()], limit: None }
    }
}

/// One pair of a run: a frame and a camera, at position `pair` of the run's order.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct PairJob {
    pub pair: usize,
    pub frame: FrameId,
    pub camera: String,
}

fn sequence_matches(filter: &str, sequence: &str) -> bool {
    filter == sequence || sequence.contains(&format!("drive_{filter}"))
}

/// The pairs of `frames` under `sel`, in order. A sequence filter naming no sequence of the
/// source is an error that lists the ones there are; so is an empty camera list.
pub fn select_pairs(frames: &[FrameId], sel: &Selection) -> Result<Vec<PairJob>> {
    if sel.cameras.is_empty() {
        return Err(Error::InvalidInput { what: "no camera selected".into() });
    }
    if let Some(seqs) = &sel.sequences {
        for s in seqs {
            if !frames.iter().any(|f| sequence_matches(s, &f.sequence)) {
                let mut known: Vec<&str> = frames.iter().map(|f| f.sequence.as_str()).collect();
                known.dedup();
                return Err(Error::InvalidInput {
                    what: format!("no sequence '{s}' (there are: {})", known.join(", ")),
                });
            }
        }
    }
    let mut jobs = Vec::new();
    let limit = sel.limit.unwrap_or(usize::MAX);
    'frames: for f in frames {
        if !sel
            .sequences
            .as_ref()
            .is_none_or(|seqs| seqs.iter().any(|s| sequence_matches(s, &f.sequence)))
        {
            continue;
        }
        if !sel.frames.is_none_or(|r| r.contains(f.index)) {
            continue;
        }
        for camera in &sel.cameras {
            if jobs.len() >= limit {
                break 'frames;
            }
            jobs.push(PairJob { pair: jobs.len(), frame: f.clone(), camera: camera.clone() });
        }
    }
    Ok(jobs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames() -> Vec<FrameId> {
        let mut v = Vec::new();
        for seq in ["09", "10"] {
            for i in 0..5 {
                v.push(FrameId {
                    sequence: seq.into(),
                    name: format!("{i:06}"),
                    index: i,
                    source: v.len(),
                });
            }
        }
        v
    }

    fn keys(jobs: &[PairJob]) -> Vec<String> {
        jobs.iter().map(|j| format!("{}/{}/{}", j.frame.sequence, j.frame.name, j.camera)).collect()
    }

    #[test]
    fn order_is_frames_then_cameras_and_deterministic() {
        let sel = Selection { cameras: vec!["2".into(), "3".into()], ..Default::default() };
        let a = select_pairs(&frames(), &sel).unwrap();
        assert_eq!(a.len(), 20);
        assert_eq!(keys(&a[..3]), ["09/000000/2", "09/000000/3", "09/000001/2"]);
        assert!(a.iter().enumerate().all(|(i, j)| j.pair == i));
        assert_eq!(a, select_pairs(&frames(), &sel).unwrap());
        // A limit takes a prefix of the longer run.
        let short = select_pairs(&frames(), &Selection { limit: Some(7), ..sel.clone() }).unwrap();
        assert_eq!(short[..], a[..7]);
    }

    #[test]
    fn filters_by_sequence_and_frame_range() {
        let sel = Selection {
            sequences: Some(vec!["10".into()]),
            frames: Some("1..3".parse().unwrap()),
            ..Default::default()
        };
        assert_eq!(keys(&select_pairs(&frames(), &sel).unwrap()), ["10/000001/2", "10/000002/2"]);
        let err = select_pairs(
            &frames(),
            &Selection { sequences: Some(vec!["11".into()]), ..Default::default() },
        )
        .unwrap_err();
        assert!(err.to_string().contains("no sequence '11' (there are: 09, 10)"), "{err}");
        let raw = vec![FrameId {
            sequence: "2011_09_26_drive_0001_sync".into(),
            name: "0000000000".into(),
            index: 0,
            source: 0,
        }];
        assert_eq!(
            select_pairs(
                &raw,
                &Selection { sequences: Some(vec!["0001".into()]), ..Default::default() }
            )
            .unwrap()
            .len(),
            1
        );
    }

    #[test]
    fn frame_ranges_parse() {
        assert_eq!("3..7".parse::<FrameRange>().unwrap(), FrameRange { start: 3, end: Some(7) });
        assert_eq!("3..".parse::<FrameRange>().unwrap(), FrameRange { start: 3, end: None });
        assert_eq!("..2".parse::<FrameRange>().unwrap(), FrameRange { start: 0, end: Some(2) });
        assert_eq!("5".parse::<FrameRange>().unwrap(), FrameRange { start: 5, end: Some(6) });
        for bad in ["7..3", "a..b", "", "1..1"] {
            assert!(bad.parse::<FrameRange>().is_err(), "{bad}");
        }
    }
}
