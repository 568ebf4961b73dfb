//! # A generic LO-RANSAC loop with MSAC scoring (Torr & Zisserman 2000; Chum, Matas & Kittler,
//! "Locally Optimized RANSAC", DAGM 2003), knowing no geometry.
//!
//! The loop draws uniform random minimal samples (distinct indices, [`crate::rng::Rng`] seeded
//! by [`RansacOptions::seed`]), asks the [`Estimator`] for the models of each sample, scores every
//! model (MSAC: lower is better), and, whenever a model beats the best so far, asks the
//! estimator for a local optimisation of it, kept only when it scores better still.
//!
//! **Stopping rule.** With inlier ratio `w` of the best model and sample size `m`, the number of
//! iterations that draws at least one all-inlier sample with probability `confidence` is
//! `k(w) = ceil(ln(1 - confidence) / ln(1 - w^m))` (Fischler & Bolles 1981). The loop runs while
//! `iteration < clamp(ceil(dyn_num_trials_mult * k(w)), min_iterations, max_iterations)`, `w`
//! updated at each improvement.
//!
//! **Scoring bound.** The estimator is passed the best score so far and may stop scoring a model
//! as soon as its partial sum reaches it (MSAC terms are non-negative, so such a model cannot
//! win): this changes no result, only the time.
//!
//! Cost: `iterations x (solver + models x score)` plus the local optimisations; no allocation
//! in the loop once the model buffer has grown.

use crate::rng::Rng;

/// The MSAC score of a model (sum of truncated squared errors, lower is better) and its number
/// of inliers (error below the threshold).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Score {
    pub msac: f64,
    pub num_inliers: usize,
}

/// What the generic loop needs from a problem.
pub trait Estimator {
    type Model: Clone;
    /// Size of a minimal sample.
    fn sample_size(&self) -> usize;
    /// Number of data points to sample from.
    fn num_data(&self) -> usize;
    /// Appends the models generated from the sample (indices into the data) to `models`.
    fn generate(&mut self, sample: &[usize], models: &mut Vec<Self::Model>);
    /// Scores a model; may return `None` once the partial score reaches `bound` (the model
    /// cannot beat it). Must return `Some` when the full score is below `bound`.
    fn score(&self, model: &Self::Model, bound: f64) -> Option<Score>;
    /// Local optimisation of a model that just became the best (score `score`): a refined model
    /// with its score, or `None` to keep the model as it is. The default does nothing.
    fn local_optimize(
        &mut self,
        _model: &Self::Model,
        _score: &Score,
    ) -> Option<(Self::Model, Score)> {
        None
    }
}

/// Options of [`ransac`].
#[derive(Clone, Debug, PartialEq)]
pub struct RansacOptions {
    /// Hard cap on iterations (samples drawn). Default 10,000.
    pub max_iterations: usize,
    /// Iterations run at least, whatever the stopping rule says. Default 0.
    pub min_iterations: usize,
    /// Probability of having drawn at least one all-inlier sample when stopping. Default 0.99.
    pub confidence: f64,
    /// Multiplier on the stopping rule's iteration count (1 = the textbook rule). Default 1.
    pub dyn_num_trials_mult: f64,
    /// Run the estimator's local optimisation whenever the best model improves. Default true.
    pub local_optimization: bool,
    /// Seed of the sampling RNG. Default 0.
    pub seed: u64,
}

impl Default for RansacOptions {
    fn default() -> Self {
        Self {
            max_iterations: 10_000,
            min_iterations: 0,
            confidence: 0.99,
            dyn_num_trials_mult: 1.0,
            local_optimization: true,
            seed: 0,
        }
    }
}

/// What [`ransac`] did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RansacStats {
    /// Samples drawn.
    pub iterations: usize,
    /// Models the estimator generated (and that were scored).
    pub models_generated: usize,
    /// Times the best model improved.
    pub improvements: usize,
    /// Local optimisations run, and how many of them improved the score.
    pub local_optimizations: usize,
    pub local_optimization_improvements: usize,
    /// Inliers of the best model (0 when none was found), and their share of the data.
    pub num_inliers: usize,
    pub inlier_ratio: f64,
    /// MSAC score of the best model (`f64::INFINITY` when none was found).
    pub best_score: f64,
    /// The iteration budget the stopping rule had reached at the end.
    pub required_iterations: usize,
}

/// `ceil(ln(1 - confidence) / ln(1 - w^m))`, saturated to `usize::MAX` (w = 0) and 0 (w = 1).
pub fn required_iterations(inlier_ratio: f64, sample_size: usize, confidence: f64) -> f64 {
    let w_m = inlier_ratio.clamp(0.0, 1.0).powi(sample_size as i32);
    if w_m >= 1.0 {
        return 0.0;
    }
    if w_m <= 0.0 {
        return f64::INFINITY;
    }
    let num = (1.0 - confidence.clamp(0.0, 1.0 - 1e-16)).ln();
    (num / (-w_m).ln_1p()).ceil().max(0.0)
}

/// Runs LO-RANSAC; returns the best model with its score, or `None` when no model was generated
/// (too few data, degenerate samples, everything rejected), and the statistics either way.
pub fn ransac<E: Estimator>(
    estimator: &mut E,
    opts: &RansacOptions,
) -> (Option<(E::Model, Score)>, RansacStats) {
    let mut stats = RansacStats { best_score: f64::INFINITY, ..Default::default() };
    let n = estimator.num_data();
    let m = estimator.sample_size();
    if m == 0 || n < m {
        return (None, stats);
    }
    let mut rng = Rng::new(opts.seed);
    let mut sample = vec![0usize; m];
    let mut models = Vec::new();
    let mut best: Option<(E::Model, Score)> = None;
    let mut budget = opts.max_iterations;
    stats.required_iterations = budget;
    while stats.iterations < budget.max(opts.min_iterations).min(opts.max_iterations) {
        stats.iterations += 1;
        draw_sample(&mut rng, n, &mut sample);
        models.clear();
        estimator.generate(&sample, &mut models);
        stats.models_generated += models.len();
        let mut improved = false;
        for model in &models {
            let bound = best.as_ref().map_or(f64::INFINITY, |b| b.1.msac);
            let Some(score) = estimator.score(model, bound) else { continue };
            if score.msac < bound {
                best = Some((model.clone(), score));
                improved = true;
            }
        }
        if !improved {
            continue;
        }
        stats.improvements += 1;
        if opts.local_optimization {
            let (model, score) = best.clone().expect("improved");
            stats.local_optimizations += 1;
            if let Some((lo_model, lo_score)) = estimator.local_optimize(&model, &score) {
                if lo_score.msac < score.msac {
                    stats.local_optimization_improvements += 1;
                    best = Some((lo_model, lo_score));
                }
            }
        }
        let w = best.as_ref().map_or(0.0, |b| b.1.num_inliers as f64 / n as f64);
        let k = required_iterations(w, m, opts.confidence) * opts.dyn_num_trials_mult.max(0.0);
        budget = if k.is_finite() && k < opts.max_iterations as f64 {
            k.ceil() as usize
        } else {
            opts.max_iterations
        };
        stats.required_iterations = budget;
    }
    if let Some((_, s)) = &best {
        stats.num_inliers = s.num_inliers;
        stats.inlier_ratio = s.num_inliers as f64 / n as f64;
        stats.best_score = s.msac;
    }
    (best, stats)
}

/// `sample.len()` distinct indices in `[0, n)`, uniformly (rejection of repeats).
fn draw_sample(rng: &mut Rng, n: usize, sample: &mut [usize]) {
    for k in 0..sample.len() {
        loop {
            let i = rng.below(n as u64) as usize;
            if !sample[..k].contains(&i) {
                sample[k] = i;
                break;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A mock: data are numbers, the model a constant fitted to a 1-point sample; MSAC with
    /// threshold 1 around the model. Inliers lie within 0.1 of 5, outliers far away.
    struct Constant {
        data: Vec<f64>,
        lo_calls: usize,
        generated: usize,
    }

    impl Estimator for Constant {
        type Model = f64;
        fn sample_size(&self) -> usize {
            1
        }
        fn num_data(&self) -> usize {
            self.data.len()
        }
        fn generate(&mut self, sample: &[usize], models: &mut Vec<f64>) {
            self.generated += 1;
            models.push(self.data[sample[0]]);
        }
        fn score(&self, model: &f64, bound: f64) -> Option<Score> {
            let mut s = Score { msac: 0.0, num_inliers: 0 };
            for x in &self.data {
                let e2 = (x - model).powi(2);
                if e2 < 1.0 {
                    s.msac += e2;
                    s.num_inliers += 1;
                } else {
                    s.msac += 1.0;
                }
                if s.msac >= bound {
                    return None;
                }
            }
            Some(s)
        }
        fn local_optimize(&mut self, model: &f64, _: &Score) -> Option<(f64, Score)> {
            self.lo_calls += 1;
            // The mean of the inliers.
            let inl: Vec<f64> =
                self.data.iter().copied().filter(|x| (x - model).powi(2) < 1.0).collect();
            let mean = inl.iter().sum::<f64>() / inl.len() as f64;
            let s = self.score(&mean, f64::INFINITY)?;
            Some((mean, s))
        }
    }

    fn mock(inliers: usize, outliers: usize) -> Constant {
        let mut data = Vec::new();
        for i in 0..inliers {
            data.push(5.0 + 0.1 * ((i as f64 * 0.37).sin()));
        }
        for i in 0..outliers {
            data.push(100.0 + 10.0 * i as f64);
        }
        Constant { data, lo_calls: 0, generated: 0 }
    }

    #[test]
    fn required_iterations_formula() {
        assert_eq!(required_iterations(0.5, 1, 0.99), 7.0); // ln 0.01 / ln 0.5 = 6.64
        assert_eq!(required_iterations(1.0, 3, 0.99), 0.0);
        assert!(required_iterations(0.0, 3, 0.99).is_infinite());
        let k = required_iterations(0.1, 3, 0.99);
        assert!((k - 4603.0).abs() <= 1.0, "{k}");
    }

    #[test]
    fn stopping_rule_on_mock() {
        // 30 inliers among 100: once an inlier is drawn (w = 0.3), k = ceil(ln .01 / ln .7) = 13.
        for seed in 0..20 {
            let mut est = mock(30, 70);
            let opts = RansacOptions { seed, ..Default::default() };
            let (best, stats) = ransac(&mut est, &opts);
            let (model, score) = best.expect("model");
            assert!((model - 5.0).abs() < 0.1);
            assert_eq!(score.num_inliers, 30);
            assert_eq!(stats.required_iterations, 13);
            // The iteration that first draws an inlier (replaying the sampler), after which
            // the budget is 13: the loop stops at max(first, 13).
            let mut rng = Rng::new(seed);
            let mut s = [0usize; 1];
            let mut first = 0;
            loop {
                first += 1;
                draw_sample(&mut rng, 100, &mut s);
                if s[0] < 30 {
                    break;
                }
            }
            assert_eq!(stats.iterations, first.max(13), "seed {seed}");
            assert_eq!(est.generated, stats.iterations);
            assert_eq!(stats.local_optimizations, stats.improvements);
            assert_eq!(est.lo_calls, stats.local_optimizations);
        }
    }

    #[test]
    fn stopping_iterations_match_first_hit() {
        // With a deterministic seed, the run stops at max(first improvement iteration, k).
        let mut est = mock(30, 70);
        let (_, stats) = ransac(&mut est, &RansacOptions { seed: 3, ..Default::default() });
        assert!(stats.iterations >= 13);
        // Multiplier and min_iterations.
        let mut est = mock(30, 70);
        let (_, stats) = ransac(
            &mut est,
            &RansacOptions { seed: 3, dyn_num_trials_mult: 2.0, ..Default::default() },
        );
        assert_eq!(stats.required_iterations, 26);
        assert!(stats.iterations >= 26);
        let mut est = mock(30, 70);
        let (_, stats) =
            ransac(&mut est, &RansacOptions { seed: 3, min_iterations: 50, ..Default::default() });
        assert_eq!(stats.iterations, 50);
        let mut est = mock(30, 70);
        let (_, stats) =
            ransac(&mut est, &RansacOptions { seed: 3, max_iterations: 5, ..Default::default() });
        assert!(stats.iterations <= 5);
    }

    #[test]
    fn all_inliers_stop_after_one_iteration() {
        let mut est = mock(50, 0);
        let (best, stats) = ransac(&mut est, &RansacOptions::default());
        assert!(best.is_some());
        assert_eq!(stats.iterations, 1);
        assert_eq!(stats.inlier_ratio, 1.0);
    }

    #[test]
    fn deterministic_per_seed() {
        let run = |seed| {
            let mut est = mock(20, 80);
            let (b, s) = ransac(
                &mut est,
                &RansacOptions { seed, local_optimization: false, ..Default::default() },
            );
            (b.map(|b| b.0), s.iterations)
        };
        assert_eq!(run(9), run(9));
    }

    #[test]
    fn no_data_or_no_models() {
        let mut est = mock(0, 0);
        let (best, stats) = ransac(&mut est, &RansacOptions::default());
        assert!(best.is_none());
        assert_eq!(stats.iterations, 0);
        assert!(stats.best_score.is_infinite());

        struct Nothing;
        impl Estimator for Nothing {
            type Model = ();
            fn sample_size(&self) -> usize {
                2
            }
            fn num_data(&self) -> usize {
                10
            }
            fn generate(&mut self, _: &[usize], _: &mut Vec<()>) {}
            fn score(&self, _: &(), _: f64) -> Option<Score> {
                unreachable!()
            }
        }
        let (best, stats) =
            ransac(&mut Nothing, &RansacOptions { max_iterations: 100, ..Default::default() });
        assert!(best.is_none());
        assert_eq!(stats.iterations, 100);
        assert_eq!(stats.num_inliers, 0);
    }

    #[test]
    fn samples_are_distinct() {
        let mut rng = Rng::new(1);
        let mut s = [0usize; 5];
        for _ in 0..1000 {
            draw_sample(&mut rng, 6, &mut s);
            let mut t = s;
            t.sort();
            assert!(t.windows(2).all(|w| w[0] != w[1]) && t[4] < 6);
        }
    }
}
