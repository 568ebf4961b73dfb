//! # Inference settings: what runs after the network, in one type
//!
//! [`InferenceSettings`] holds every choice of the registration after the network: the matcher
//! ([`MatchOptions`]: kind and temperature, score threshold, caps, the minimum kept), PnP
//! ([`PnpSettings`]: solver, iterations, threshold, local optimisation, refinement) and the
//! ground levelling ([`GroundSettings`]). The exporter writes the settings a model was validated
//! with into its metadata (`vp2p.inference`, the JSON of [`InferenceSettings::to_json`]); the
//! model's contract reads them back ([`crate::network::ModelContract::inference`]), and
//! `vp2p register`, `vp2p bench`, the embedding API and the trainer's validation all start from
//! there; a model without them is refused (`vp2p-train retune` writes them into it).
//!
//! Names: `*Options` are one algorithm's parameters as its caller passes them
//! ([`MatchOptions`], [`crate::pairs::PairOptions`], [`crate::plan::PlanOptions`],
//! [`crate::pose::PnpRansacOptions`], [`crate::ground::GroundOptions`], the calibration's
//! `FineOptions`, the registration's `RegisterOptions`, the generator's `SynthOptions`);
//! `*Settings` are the recorded, serialisable choice that a model carries and the command line
//! changes ([`InferenceSettings`], [`PnpSettings`], [`GroundSettings`]), resolved into the
//! options of each stage ([`PnpSettings::ransac_options`]).
//!
//! Named presets ([`Preset`]) pick a whole set: `default` (the model's own) or `published`
//! (the paper's inference: arg-max matcher on the first 2,800 pixels and 8,500 points above
//! 0.95, EPnP in RANSAC, 500 iterations, 1 px, no refinement). [`SettingsOverrides`] then
//! changes one field at a time (the command line's flags).
//!
//! The JSON form (every key required but `matcher.temperature`, unknown keys refused):
//! ```json
//! {"matcher": {"kind": "dual_softmax", "temperature": 0.1, "score_threshold": 0.95,
//!              "max_pixels": 2800, "max_points": 8500, "selection": "top_score",
//!              "mutual": false, "min_kept": 256},
//!  "pnp": {"solver": "upright", "max_iterations": 10000, "threshold_px": 1.0,
//!          "local_optimization": false, "refine": false},
//!  "ground": {"level": true, "band_m": 0.03}}
//! ```

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::ground::GroundOptions;
use crate::options::{MatchOptions, Selection};
pub use crate::pose::{PnpSettings, PnpSolver};

/// The matcher's rule for each kept pixel ([`crate::matcher`]); the command line's `--matcher`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum MatcherKind {
    /// Each pixel's point of highest cosine similarity (the published matcher)
    ArgMax,
    /// Each pixel's point of highest dual-softmax score (`--temperature`)
    DualSoftmax,
}

/// The ground levelling of the registration's first stage ([`crate::ground`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundSettings {
    /// Level the cloud's ground onto the model's training plane (when it records one).
    pub level: bool,
    /// Half-width of the band that counts as ground in the fit, metres.
    pub band_m: f64,
}

/// Everything the registration does after the network (module header).
#[derive(Clone, Debug, PartialEq)]
pub struct InferenceSettings {
    pub matcher: MatchOptions,
    pub pnp: PnpSettings,
    pub ground: GroundSettings,
}

/// The matcher section of the JSON form.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MatcherJson {
    kind: MatcherKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    temperature: Option<f64>,
    score_threshold: f64,
    max_pixels: usize,
    max_points: usize,
    selection: SelectionJson,
    mutual: bool,
    min_kept: usize,
}

#[derive(Clone, Copy, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum SelectionJson {
    TopScore,
    FirstInOrder,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SettingsJson {
    matcher: MatcherJson,
    pnp: PnpSettings,
    ground: GroundSettings,
}

/// An `f32` as the `f64` of its shortest decimal form (0.95, not 0.949999988079071), as the
/// JSON gives it.
fn widen(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(x as f64)
}

fn invalid(what: String) -> Error {
    Error::InvalidInput { what }
}

/// The most RANSAC iterations: far beyond any use (the pipelines run 500 to 10,000), small
/// enough that a run ends (1.8e19 would run on for ever).
pub const MAX_RANSAC_ITERATIONS: usize = 1_000_000;
/// The widest RANSAC inlier threshold, pixels of the feature grid: wider, every match is an
/// inlier (the grid is some tens of cells across) and the low-support warning never shows.
pub const MAX_THRESHOLD_PX: f64 = 20.0;
/// The widest ground band, metres (a band of a metre takes kerbs and cars for the ground).
pub const MAX_GROUND_BAND_M: f64 = 1.0;

/// The dual-softmax temperature when a switch to that matcher names none.
pub const DEFAULT_TEMPERATURE: f32 = 0.1;

impl Default for InferenceSettings {
    /// This project's pipeline at the published threshold and caps: the dual-softmax matcher
    /// (temperature 0.1, the top scores, at least 256 kept), upright two-point RANSAC without
    /// local optimisation (10,000 iterations, 1 px), no refinement, the ground levelled in a
    /// 3 cm band. (Without local optimisation because over matches that are mostly wrong the
    /// 6-DoF step drifts towards their structure: 40 held-out synthetic pairs,
    /// `examples/match_quality.rs`, 24 within 2 m and 5 deg without it, 21 with it.)
    fn default() -> Self {
        Self {
            matcher: MatchOptions::default(),
            pnp: PnpSettings {
                solver: PnpSolver::Upright,
                max_iterations: 10_000,
                threshold_px: 1.0,
                local_optimization: false,
                refine: false,
            },
            ground: GroundSettings {
                level: true,
                band_m: GroundOptions::default().inlier_threshold_m,
            },
        }
    }
}

impl InferenceSettings {
    /// The published inference (PROTOCOL.md): overlap scores above 0.95, the first 2,800
    /// pixels (raster order) and 8,500 points (in order), each pixel's point of highest cosine
    /// similarity, EPnP in RANSAC with 500 iterations at 1 px, no refinement. The ground
    /// levelling, which the published pairs never needed, is `ground`'s.
    pub fn published(ground: GroundSettings) -> Self {
        Self {
            matcher: MatchOptions {
                score_threshold: 0.95,
                max_pixels: 2800,
                max_points: 8500,
                selection: Selection::FirstInOrder,
                mutual: false,
                min_kept: 0,
                dual_softmax: None,
            },
            pnp: PnpSettings {
                solver: PnpSolver::Epnp,
                max_iterations: 500,
                threshold_px: 1.0,
                local_optimization: false,
                refine: false,
            },
            ground,
        }
    }

    /// The matcher's kind.
    pub fn matcher_kind(&self) -> MatcherKind {
        if self.matcher.dual_softmax.is_some() {
            MatcherKind::DualSoftmax
        } else {
            MatcherKind::ArgMax
        }
    }

    /// Checks every field's range; the error names the field. The one check of these values,
    /// wherever they come from (a flag, a model's metadata, a config): the flags' parsers
    /// use the same bounds.
    pub fn validate(&self) -> Result<()> {
        let (m, p, g) = (&self.matcher, &self.pnp, &self.ground);
        let bad = |what: String| Err(invalid(format!("inference settings: {what}")));
        if !(0.0..=1.0).contains(&m.score_threshold) {
            return bad(format!(
                "matcher.score_threshold {}: an overlap score, in [0, 1]",
                m.score_threshold
            ));
        }
        if m.max_pixels == 0 || m.max_points == 0 {
            return bad(format!(
                "matcher caps {} pixels and {} points: both must be positive",
                m.max_pixels, m.max_points
            ));
        }
        if let Some(t) = m.dual_softmax {
            if !(t.is_finite() && t > 0.0) {
                return bad(format!("matcher.temperature {t}: must be finite and positive"));
            }
        }
        if !(1..=MAX_RANSAC_ITERATIONS).contains(&p.max_iterations) {
            return bad(format!(
                "pnp.max_iterations {}: in [1, {MAX_RANSAC_ITERATIONS}]",
                p.max_iterations
            ));
        }
        if !(p.threshold_px > 0.0 && p.threshold_px <= MAX_THRESHOLD_PX) {
            return bad(format!(
                "pnp.threshold_px {}: in (0, {MAX_THRESHOLD_PX}] pixels",
                p.threshold_px
            ));
        }
        if !(g.band_m > 0.0 && g.band_m <= MAX_GROUND_BAND_M) {
            return bad(format!("ground.band_m {}: in (0, {MAX_GROUND_BAND_M}] metres", g.band_m));
        }
        Ok(())
    }

    /// The JSON form (module header).
    pub fn to_json(&self) -> serde_json::Value {
        let m = &self.matcher;
        let json = SettingsJson {
            matcher: MatcherJson {
                kind: self.matcher_kind(),
                temperature: m.dual_softmax.map(widen),
                score_threshold: widen(m.score_threshold),
                max_pixels: m.max_pixels,
                max_points: m.max_points,
                selection: match m.selection {
                    Selection::TopScore => SelectionJson::TopScore,
                    Selection::FirstInOrder => SelectionJson::FirstInOrder,
                },
                mutual: m.mutual,
                min_kept: m.min_kept,
            },
            pnp: self.pnp.clone(),
            ground: self.ground.clone(),
        };
        serde_json::to_value(json).expect("the settings serialise")
    }

    /// Reads the JSON form (module header), checked ([`Self::validate`]).
    pub fn from_json(text: &str) -> Result<Self> {
        let j: SettingsJson =
            serde_json::from_str(text).map_err(|e| invalid(format!("inference settings: {e}")))?;
        let m = j.matcher;
        let dual_softmax = match (m.kind, m.temperature) {
            (MatcherKind::ArgMax, None) => None,
            (MatcherKind::ArgMax, Some(t)) => {
                return Err(invalid(format!(
                    "inference settings: the arg_max matcher has no temperature (given {t})"
                )))
            }
            (MatcherKind::DualSoftmax, t) => Some(t.ok_or_else(|| {
                invalid("inference settings: the dual_softmax matcher needs a temperature".into())
            })? as f32),
        };
        let matcher = MatchOptions {
            score_threshold: m.score_threshold as f32,
            max_pixels: m.max_pixels,
            max_points: m.max_points,
            selection: match m.selection {
                SelectionJson::TopScore => Selection::TopScore,
                SelectionJson::FirstInOrder => Selection::FirstInOrder,
            },
            mutual: m.mutual,
            min_kept: m.min_kept,
            dual_softmax,
        };
        let s = Self { matcher, pnp: j.pnp, ground: j.ground };
        s.validate()?;
        Ok(s)
    }

    /// One line each for the matcher, PnP and the ground levelling, as `vp2p model info`
    /// prints them.
    pub fn describe(&self) -> [String; 3] {
        let (m, p, g) = (&self.matcher, &self.pnp, &self.ground);
        let kind = match m.dual_softmax {
            Some(t) => format!("dual softmax at temperature {t}"),
            None => "arg-max of cosine similarity".into(),
        };
        let order = match m.selection {
            Selection::TopScore => "the highest scores",
            Selection::FirstInOrder => "the first in order",
        };
        let matcher = format!(
            "matcher: {kind}{}; scores above {}, at most {} pixels and {} points ({order}), at least {} kept",
            if m.mutual { ", mutual" } else { "" },
            m.score_threshold,
            m.max_pixels,
            m.max_points,
            m.min_kept
        );
        let solver = match p.solver {
            PnpSolver::Upright => "upright two-point",
            PnpSolver::P3p => "P3P",
            PnpSolver::Epnp => "EPnP (5-point samples, refit on the inliers)",
        };
        let pnp = format!(
            "pnp: {solver} in RANSAC, at most {} iterations, {} px, local optimisation {}, refinement {}",
            p.max_iterations,
            p.threshold_px,
            on_off(p.local_optimization),
            on_off(p.refine)
        );
        let ground = format!("ground levelling: {}, band {} m", on_off(g.level), g.band_m);
        [matcher, pnp, ground]
    }
}

fn on_off(b: bool) -> &'static str {
    if b {
        "on"
    } else {
        "off"
    }
}

/// A named set of inference settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Preset {
    /// The model's own settings (its metadata).
    #[default]
    Default,
    /// The paper's inference ([`InferenceSettings::published`]).
    Published,
}

impl Preset {
    pub const NAMES: [&'static str; 2] = ["default", "published"];

    /// The settings of this preset for a model whose own settings are `model`.
    pub fn settings(self, model: &InferenceSettings) -> InferenceSettings {
        match self {
            Preset::Default => model.clone(),
            Preset::Published => InferenceSettings::published(model.ground.clone()),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Preset::Default => "default",
            Preset::Published => "published",
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Preset {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "default" => Ok(Preset::Default),
            "published" => Ok(Preset::Published),
            _ => {
                Err(invalid(format!("unknown preset '{s}' (known: {})", Preset::NAMES.join(", "))))
            }
        }
    }
}

/// Changes to single fields of a set of settings (`None`: keep it).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SettingsOverrides {
    pub matcher: Option<MatcherKind>,
    pub temperature: Option<f32>,
    pub score_threshold: Option<f32>,
    pub max_pixels: Option<usize>,
    pub max_points: Option<usize>,
    pub min_kept: Option<usize>,
    pub solver: Option<PnpSolver>,
    pub max_iterations: Option<usize>,
    pub threshold_px: Option<f64>,
    pub local_optimization: Option<bool>,
    pub refine: Option<bool>,
    pub level_ground: Option<bool>,
    pub ground_band_m: Option<f64>,
}

impl SettingsOverrides {
    /// `base` with the given fields replaced, checked ([`InferenceSettings::validate`]). A
    /// switch to the dual softmax without a temperature takes [`DEFAULT_TEMPERATURE`]; a
    /// temperature for the arg-max matcher is an error.
    pub fn apply(&self, base: &InferenceSettings) -> Result<InferenceSettings> {
        let mut s = base.clone();
        let m = &mut s.matcher;
        match self.matcher {
            Some(MatcherKind::ArgMax) => m.dual_softmax = None,
            Some(MatcherKind::DualSoftmax) => {
                m.dual_softmax = Some(m.dual_softmax.unwrap_or(DEFAULT_TEMPERATURE))
            }
            None => {}
        }
        if let Some(t) = self.temperature {
            if m.dual_softmax.is_none() {
                return Err(invalid(format!("a temperature ({t}) is for the dual-softmax matcher; these settings use the arg-max matcher")));
            }
            m.dual_softmax = Some(t);
        }
        set(&mut m.score_threshold, self.score_threshold);
        set(&mut m.max_pixels, self.max_pixels);
        set(&mut m.max_points, self.max_points);
        set(&mut m.min_kept, self.min_kept);
        let p = &mut s.pnp;
        set(&mut p.solver, self.solver);
        set(&mut p.max_iterations, self.max_iterations);
        set(&mut p.threshold_px, self.threshold_px);
        set(&mut p.local_optimization, self.local_optimization);
        set(&mut p.refine, self.refine);
        set(&mut s.ground.level, self.level_ground);
        set(&mut s.ground.band_m, self.ground_band_m);
        s.validate()?;
        Ok(s)
    }
}

fn set<T>(field: &mut T, value: Option<T>) {
    if let Some(v) = value {
        *field = v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::PnpRansacOptions;

    #[test]
    fn json_round_trip_and_refusals() {
        for s in [
            InferenceSettings::default(),
            InferenceSettings::published(GroundSettings { level: false, band_m: 0.05 }),
        ] {
            let text = s.to_json().to_string();
            assert_eq!(InferenceSettings::from_json(&text).unwrap(), s, "{text}");
        }
        let text = InferenceSettings::default().to_json().to_string();
        assert!(
            text.contains(r#""kind":"dual_softmax""#) && text.contains(r#""solver":"upright""#),
            "{text}"
        );
        assert!(
            text.contains(r#""score_threshold":0.95,"#) && text.contains(r#""temperature":0.1"#),
            "{text}"
        );
        let refuse = |from: &str, to: &str, says: &str| {
            let e =
                InferenceSettings::from_json(&text.replacen(from, to, 1)).unwrap_err().to_string();
            assert!(e.contains(says), "{from} -> {to}: {e}");
        };
        refuse(r#""band_m""#, r#""band_mm""#, "band_mm");
        refuse(r#""kind":"dual_softmax""#, r#""kind":"arg_max""#, "no temperature");
        refuse(r#""temperature":0.1"#, r#""temperature":-1.0"#, "temperature");
        refuse(r#""solver":"upright""#, r#""solver":"dlt""#, "dlt");
        refuse(r#""max_iterations":10000"#, r#""max_iterations":0"#, "max_iterations");
        refuse(r#""threshold_px":1.0"#, r#""threshold_px":0.0"#, "threshold_px");
        assert!(InferenceSettings::from_json("[]").is_err());
    }

    #[test]
    fn presets_and_overrides() {
        let mut model = InferenceSettings::default();
        (model.matcher.score_threshold, model.matcher.max_pixels) = (0.9, 1000);
        (model.matcher.max_points, model.pnp.threshold_px) = (4000, 1.5);
        assert_eq!(Preset::Default.settings(&model), model);
        let published = Preset::Published.settings(&model);
        assert_eq!(
            (published.matcher_kind(), published.matcher.selection, published.matcher.min_kept),
            (MatcherKind::ArgMax, Selection::FirstInOrder, 0)
        );
        assert_eq!(
            (
                published.pnp.solver,
                published.pnp.max_iterations,
                published.pnp.threshold_px,
                published.pnp.refine
            ),
            (PnpSolver::Epnp, 500, 1.0, false)
        );
        assert_eq!(published.ground, model.ground);
        assert_eq!("published".parse::<Preset>().unwrap(), Preset::Published);
        assert!("paper".parse::<Preset>().unwrap_err().to_string().contains("default, published"));

        // One field at a time; the rest as it was.
        let o = SettingsOverrides {
            solver: Some(PnpSolver::P3p),
            refine: Some(true),
            ..Default::default()
        };
        let s = o.apply(&model).unwrap();
        assert_eq!((s.pnp.solver, s.pnp.refine), (PnpSolver::P3p, true));
        assert_eq!(
            (s.matcher.clone(), s.pnp.threshold_px, s.ground.clone()),
            (model.matcher.clone(), 1.5, model.ground.clone())
        );
        let dual =
            SettingsOverrides { matcher: Some(MatcherKind::DualSoftmax), ..Default::default() }
                .apply(&published)
                .unwrap();
        assert_eq!(dual.matcher.dual_softmax, Some(DEFAULT_TEMPERATURE));
        let t = SettingsOverrides { temperature: Some(0.05), ..Default::default() };
        assert_eq!(t.apply(&model).unwrap().matcher.dual_softmax, Some(0.05));
        assert!(t.apply(&published).unwrap_err().to_string().contains("arg-max"));
        assert!(SettingsOverrides { ground_band_m: Some(-1.0), ..Default::default() }
            .apply(&model)
            .unwrap_err()
            .to_string()
            .contains("band_m"));
    }

    #[test]
    fn published_settings_give_the_published_ransac() {
        let published = InferenceSettings::published(GroundSettings { level: true, band_m: 0.03 });
        assert_eq!(published.pnp.ransac_options(0), PnpRansacOptions::published_epnp());
        let ours = InferenceSettings::default().pnp.ransac_options(7);
        assert_eq!(
            (ours.solver, ours.ransac.local_optimization, ours.lo_max_iterations, ours.ransac.seed),
            (PnpSolver::Upright, false, 0, 7)
        );
        assert_eq!(
            (ours.ransac.max_iterations, ours.final_refinement.is_none(), ours.min_num_inliers),
            (10_000, true, 6)
        );
    }
}
