//! Scores of docs/spec.md §5: per seed at the final step `tr(Σθθ)` and `log p(θ̂)`, for MIAC the realised
//! cost and success on the true states, and per solver the mean ± standard error over the seeds
//! that did not fail, with the failed and diverged seeds counted beside them. Each seed also keeps
//! its θ estimate step by step, for the plots of docs/spec.md §5.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use solvers::Termination;

use crate::experiment::Cell;
use crate::experiment::Task;
use crate::rollout::{Failure, FailureKind, Rollout};
use crate::serde_float as float;
use crate::streams::Seed;

/// docs/spec.md §1: a seed whose true state passes this is reported as diverged, not failed.
pub const DIVERGENCE_THRESHOLD: f64 = 1e6;

/// The metrics of a seed that ran all its steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FinalMetrics {
    /// `tr(Σθθ)` at the final step; `None` when the estimator knows θ (the oracle).
    #[serde(with = "float::option")]
    pub theta_trace: Option<f64>,
    /// `log N(θ_true; μθ, Σθθ)` at the final step; `None` when the estimator knows θ.
    #[serde(with = "float::option")]
    pub log_density: Option<f64>,
    /// MIAC: mean of `(x_t − x_goal)ᵀ Q (x_t − x_goal) + a_tᵀ R a_t` over the steps, `x_t` the
    /// true state `a_t` was applied in.
    #[serde(with = "float::option")]
    pub cost: Option<f64>,
    /// MIAC: fraction of steps whose resulting true state passes the plant's success test.
    #[serde(with = "float::option")]
    pub success: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SeedOutcome {
    Completed(FinalMetrics),
    Failed(Failure),
}

/// The estimator's θ belief and the true θ at time `t + 1`, after step `t`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThetaStep {
    /// `μθ`.
    #[serde(with = "float::vec")]
    pub mean: Vec<f64>,
    /// `diag(Σθθ)`.
    #[serde(with = "float::vec")]
    pub variance: Vec<f64>,
    #[serde(with = "float::vec")]
    pub truth: Vec<f64>,
    /// `log N(θ_true; μθ, Σθθ)`; `None` when Σθθ has no Cholesky factor.
    #[serde(with = "float::option")]
    pub log_density: Option<f64>,
}

/// One seed's results; everything but `outcome` covers the steps done, failed or not.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedScore {
    pub seed: Seed,
    pub steps_completed: usize,
    #[serde(with = "float")]
    pub max_abs_state: f64,
    pub diverged: bool,
    pub covariance_repairs: usize,
    pub terminations: BTreeMap<Termination, usize>,
    /// Mean planner iterations per step; `None` if no step was done.
    #[serde(with = "float::option")]
    pub mean_iterations: Option<f64>,
    pub outcome: SeedOutcome,
    /// One entry per step done.
    pub theta: Vec<ThetaStep>,
}

pub fn score_rollout(cell: &Cell, rollout: &Rollout) -> SeedScore {
    let steps = &rollout.steps;
    let mut terminations = BTreeMap::new();
    for step in steps {
        *terminations.entry(step.termination).or_insert(0) += 1;
    }
    let mean_iterations = mean(steps.iter().map(|s| s.iterations as f64));
    let outcome = match &rollout.failure {
        Some(failure) => SeedOutcome::Failed(failure.clone()),
        None => final_metrics(cell, rollout),
    };
    let nx = cell.plant.spec().dims.nx;
    let theta = steps
        .iter()
        .map(|step| ThetaStep {
            mean: step.belief_mean.as_slice()[nx..].to_vec(),
            variance: step.belief_variance.as_slice()[nx..].to_vec(),
            truth: step.theta.as_slice().to_vec(),
            log_density: step.theta_log_density,
        })
        .collect();
    SeedScore {
        seed: rollout.seed,
        steps_completed: steps.len(),
        max_abs_state: rollout.max_abs_state,
        diverged: rollout.max_abs_state > DIVERGENCE_THRESHOLD,
        covariance_repairs: rollout.covariance_repairs,
        terminations,
        mean_iterations,
        outcome,
        theta,
    }
}

fn final_metrics(cell: &Cell, rollout: &Rollout) -> SeedOutcome {
    let belief = &rollout.final_belief;
    let knows_theta = belief.knows_theta();
    let log_density = match belief.theta_log_density(rollout.final_theta().as_slice()) {
        _ if knows_theta => None,
        Ok(value) => Some(value),
        Err(_) => {
            return SeedOutcome::Failed(Failure {
                step: rollout.steps.len(),
                kind: FailureKind::CovarianceNotPositiveDefinite,
            });
        }
    };
    let miac = cell.task == Task::Miac;
    let plant = cell.plant.as_ref();
    let cost = miac
        .then(|| {
            mean(rollout.steps.iter().enumerate().map(|(t, step)| {
                cell.cost
                    .stage(rollout.state_at(t).as_slice(), step.action.as_slice())
            }))
        })
        .flatten();
    let success = miac
        .then(|| {
            mean(
                rollout
                    .steps
                    .iter()
                    .map(|step| f64::from(u8::from(plant.success(step.state.as_slice())))),
            )
        })
        .flatten();
    SeedOutcome::Completed(FinalMetrics {
        theta_trace: (!knows_theta).then(|| belief.theta_trace()),
        log_density,
        cost,
        success,
    })
}

/// The metrics of docs/spec.md §5: the one list that summaries, result files, tables and paired
/// tests iterate. A new metric is a variant here and a field of [`FinalMetrics`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Metric {
    ThetaTrace,
    LogDensity,
    Cost,
    Success,
}

impl Metric {
    /// In the order of every table and file.
    pub const ALL: [Metric; 4] = [
        Metric::ThetaTrace,
        Metric::LogDensity,
        Metric::Cost,
        Metric::Success,
    ];

    /// The metrics a task scores: SysID the final belief, MIAC also the cost and success.
    pub const fn of_task(task: Task) -> &'static [Metric] {
        const SCORED_BY_BOTH: usize = 2;
        match task {
            Task::Sysid => Self::ALL.split_at(SCORED_BY_BOTH).0,
            Task::Miac => &Self::ALL,
        }
    }

    /// Its name in result files and fixtures.
    pub fn key(self) -> &'static str {
        match self {
            Metric::ThetaTrace => "theta_trace",
            Metric::LogDensity => "log_density",
            Metric::Cost => "cost",
            Metric::Success => "success",
        }
    }

    fn index(self) -> usize {
        self as usize
    }

    pub fn value(self, metrics: &FinalMetrics) -> Option<f64> {
        match self {
            Metric::ThetaTrace => metrics.theta_trace,
            Metric::LogDensity => metrics.log_density,
            Metric::Cost => metrics.cost,
            Metric::Success => metrics.success,
        }
    }

    pub fn higher_is_better(self) -> bool {
        matches!(self, Metric::LogDensity | Metric::Success)
    }

    /// The column heading in Markdown.
    pub fn markdown(self) -> &'static str {
        match self {
            Metric::ThetaTrace => "tr(Σθθ)",
            Metric::LogDensity => "log p(θ̂)",
            Metric::Cost => "cost",
            Metric::Success => "success",
        }
    }

    /// The column heading in LaTeX, in the paper's notation.
    pub fn latex(self) -> &'static str {
        match self {
            Metric::ThetaTrace => r"$\mathrm{tr}(\Sigma_{\theta\theta,T})$",
            Metric::LogDensity => r"$\log p_{\hat\theta,T}$",
            Metric::Cost => "cost",
            Metric::Success => "success",
        }
    }
}

/// Mean and standard error `sd/√n` (sample sd); `se` is `None` for fewer than two values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanSe {
    pub mean: f64,
    pub se: Option<f64>,
    pub n: usize,
}

impl MeanSe {
    pub fn of(values: impl Iterator<Item = f64>) -> Option<Self> {
        let values: Vec<f64> = values.collect();
        let n = values.len();
        let mean = mean(values.iter().copied())?;
        let se = (n >= 2).then(|| {
            let ss: f64 = values.iter().map(|v| (v - mean) * (v - mean)).sum();
            (ss / (n - 1) as f64).sqrt() / (n as f64).sqrt()
        });
        Some(Self { mean, se, n })
    }
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// One solver of a cell, over all its seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct SolverSummary {
    pub seeds: usize,
    pub failed: Vec<(Seed, Failure)>,
    /// Seeds (failed or not) whose true state passed [`DIVERGENCE_THRESHOLD`].
    pub diverged: usize,
    /// Seeds where the estimator had to repair its covariance at least once.
    pub repaired: usize,
    /// Each metric of [`Metric::ALL`], in its order; read with [`SolverSummary::metric`].
    pub metrics: [Option<MeanSe>; Metric::ALL.len()],
    pub max_abs_state: Option<MeanSe>,
    pub mean_iterations: Option<MeanSe>,
    pub terminations: BTreeMap<Termination, usize>,
}

impl SolverSummary {
    /// The mean ± standard error of `metric` over the completed seeds.
    pub fn metric(&self, metric: Metric) -> Option<MeanSe> {
        self.metrics[metric.index()]
    }

    pub fn of(scores: &[SeedScore]) -> Self {
        let completed: Vec<(&SeedScore, &FinalMetrics)> = scores
            .iter()
            .filter_map(|s| match &s.outcome {
                SeedOutcome::Completed(m) => Some((s, m)),
                SeedOutcome::Failed(_) => None,
            })
            .collect();
        let over = |metric: fn(&SeedScore, &FinalMetrics) -> Option<f64>| {
            MeanSe::of(completed.iter().filter_map(|(s, m)| metric(s, m)))
        };
        let mut terminations = BTreeMap::new();
        for (termination, count) in scores.iter().flat_map(|s| &s.terminations) {
            *terminations.entry(*termination).or_insert(0) += count;
        }
        Self {
            seeds: scores.len(),
            failed: scores
                .iter()
                .filter_map(|s| match &s.outcome {
                    SeedOutcome::Failed(f) => Some((s.seed, f.clone())),
                    SeedOutcome::Completed(_) => None,
                })
                .collect(),
            diverged: scores.iter().filter(|s| s.diverged).count(),
            repaired: scores.iter().filter(|s| s.covariance_repairs > 0).count(),
            metrics: Metric::ALL
                .map(|metric| MeanSe::of(completed.iter().filter_map(|(_, m)| metric.value(m)))),
            max_abs_state: over(|s, _| Some(s.max_abs_state)),
            mean_iterations: over(|s, _| s.mean_iterations),
            terminations,
        }
    }
}

/// The completed seeds' values of `metric`.
pub fn values(seeds: &[SeedScore], metric: Metric) -> Vec<f64> {
    seeds
        .iter()
        .filter_map(|s| match &s.outcome {
            SeedOutcome::Completed(m) => metric.value(m),
            SeedOutcome::Failed(_) => None,
        })
        .collect()
}

/// The `q`-quantile of `values` (`0 ≤ q ≤ 1`), interpolated linearly between order statistics;
/// `None` if there is no value that is a number.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| !v.is_nan()).collect();
    sorted.sort_by(f64::total_cmp);
    let last = sorted.len().checked_sub(1)?;
    let at = q.clamp(0.0, 1.0) * last as f64;
    let (below, above) = (at.floor() as usize, at.ceil() as usize);
    Some(sorted[below] + (at - below as f64) * (sorted[above] - sorted[below]))
}

/// The median of `values` (the mean of the middle two for an even count).
pub fn median(values: &[f64]) -> Option<f64> {
    quantile(values, 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_error_is_sample_sd_over_root_n() {
        let m = MeanSe::of([1.0, 2.0, 3.0, 4.0].into_iter()).unwrap();
        assert_eq!(m.mean, 2.5);
        let sd = (5.0f64 / 3.0).sqrt();
        assert!((m.se.unwrap() - sd / 2.0).abs() < 1e-15);
        assert_eq!(MeanSe::of([7.0].into_iter()).unwrap().se, None);
        assert_eq!(MeanSe::of(std::iter::empty()), None);
    }

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&[]), None);
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0, 5.0], 0.25), Some(2.0));
        assert_eq!(quantile(&[1.0, 2.0], 0.25), Some(1.25));
    }
}
