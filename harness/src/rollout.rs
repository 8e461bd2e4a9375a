//! One episode of one solver on one seed (docs/spec.md §1): the truth is drawn from the prior, the planner
//! acts on the belief, the true plant steps with the seed's noise and the estimator folds in each
//! observation. A failure is typed, names its step and keeps the steps done before it.

use std::time::{Duration, Instant};

use domains::{Gaussian, Plant, sample_gaussian};
use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use solvers::{Belief, Estimator, EstimatorError, Plan, PlanError, Planner, Termination};
use thiserror::Error;

use crate::experiment::Cell;
use crate::registry::{NotApplicable, Solver, SolverEntry};
use crate::serde_float as float;
use crate::streams::{Seed, SeedStreams};

/// What happened in step `t`, the transition from time `t` to `t + 1`.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    pub t: usize,
    pub action: DVector<f64>,
    /// True state at `t + 1`.
    pub state: DVector<f64>,
    /// True parameters at `t + 1`, after any jump.
    pub theta: DVector<f64>,
    pub observation: DVector<f64>,
    pub belief_mean: DVector<f64>,
    /// `diag(Σ)` after the update.
    pub belief_variance: DVector<f64>,
    pub theta_trace: f64,
    /// `log N(θ_true; μθ, Σθθ)`; `None` when Σθθ has no Cholesky factor.
    pub theta_log_density: Option<f64>,
    pub termination: Termination,
    pub iterations: usize,
}

/// Serialised so that per-seed files keep the failure typed (see `persist`).
#[derive(Debug, Clone, PartialEq, Error, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FailureKind {
    #[error("planner: {0}")]
    Planner(#[serde(with = "PlanErrorDef")] PlanError),
    #[error("the action has {given} entries, the plant takes {expected}")]
    ActionWrongSize { given: usize, expected: usize },
    #[error("the action {action:?} is outside the bounds")]
    ActionOutOfBounds {
        #[serde(with = "float::vec")]
        action: Vec<f64>,
    },
    #[error("the true state became non-finite")]
    NonFiniteState,
    #[error("estimator: {0}")]
    Estimator(#[serde(with = "EstimatorErrorDef")] EstimatorError),
    #[error("the belief became non-finite")]
    NonFiniteBelief,
    #[error("the covariance is no longer positive definite")]
    CovarianceNotPositiveDefinite,
}

/// Why a seed stopped early, and in which step.
#[derive(Debug, Clone, PartialEq, Error, Serialize, Deserialize)]
#[error("step {step}: {kind}")]
pub struct Failure {
    pub step: usize,
    pub kind: FailureKind,
}

// serde's mirrors of the solvers' error types, which know nothing of files; the derive checks
// that they list the same variants.
#[derive(Serialize, Deserialize)]
#[serde(remote = "PlanError", rename_all = "kebab-case")]
enum PlanErrorDef {
    NonFinite(String),
}

#[derive(Serialize, Deserialize)]
#[serde(remote = "EstimatorError", rename_all = "kebab-case")]
enum EstimatorErrorDef {
    InnovationNotPositiveDefinite,
    NonFinite,
    CovarianceNotPositiveDefinite,
}

/// Watches a rollout step by step (e.g. a recorder) without the loop knowing what it does.
pub trait RolloutObserver {
    /// Called once before step 0, with the true initial state and parameters and the estimator's
    /// initial belief; not called for a solver that does not apply to the cell.
    fn on_start(&mut self, _state: &DVector<f64>, _theta: &DVector<f64>, _belief: &Belief) {}
    /// Called after step `record.t`, with the estimator's updated belief and the plan applied.
    fn on_step(&mut self, _record: &StepRecord, _belief: &Belief, _plan: &Plan) {}
    /// Called once at the end: with the finished or failed rollout, or why the solver does not
    /// apply to the cell.
    fn on_end(&mut self, _outcome: &Result<Rollout, NotApplicable>) {}
}

/// The observer of runs that record nothing.
pub struct NoObserver;

impl RolloutObserver for NoObserver {}

/// One finished or failed episode.
#[derive(Debug, Clone)]
pub struct Rollout {
    pub seed: Seed,
    pub initial_state: DVector<f64>,
    pub initial_theta: DVector<f64>,
    pub steps: Vec<StepRecord>,
    /// Largest `|x_i|` of the true state over the episode, the initial state included.
    pub max_abs_state: f64,
    pub failure: Option<Failure>,
    pub final_belief: Belief,
    /// Updates where the estimator repaired a covariance left indefinite by rounding.
    pub covariance_repairs: usize,
    /// Wall time spent in `Planner::plan`; never part of the results.
    pub planning_time: Duration,
}

impl Rollout {
    /// True state at time `t` (`0..=steps.len()`).
    pub fn state_at(&self, t: usize) -> &DVector<f64> {
        match t {
            0 => &self.initial_state,
            _ => &self.steps[t - 1].state,
        }
    }

    /// True parameters at the end of the steps done.
    pub fn final_theta(&self) -> &DVector<f64> {
        self.steps.last().map_or(&self.initial_theta, |s| &s.theta)
    }
}

/// Runs `solver` on `seed` of `cell`. `Err` only if the solver does not apply to the cell.
pub fn rollout(
    cell: &Cell,
    solver: &SolverEntry,
    seed: Seed,
    observer: &mut dyn RolloutObserver,
) -> Result<Rollout, NotApplicable> {
    let outcome = cell
        .build_solver_for(solver, seed)
        .map(|built| run_episode(cell, built, seed, observer));
    observer.on_end(&outcome);
    outcome
}

fn run_episode(
    cell: &Cell,
    solver: Solver,
    seed: Seed,
    observer: &mut dyn RolloutObserver,
) -> Rollout {
    let Solver {
        mut planner,
        mut estimator,
    } = solver;
    let mut streams = SeedStreams::new(&cell.streams, seed);
    let (initial_state, initial_theta) = cell.truth(seed);
    let mut rollout = Rollout {
        seed,
        max_abs_state: max_abs(&initial_state),
        initial_state,
        initial_theta,
        steps: Vec::with_capacity(cell.steps),
        failure: None,
        final_belief: estimator.belief().clone(),
        covariance_repairs: 0,
        planning_time: Duration::ZERO,
    };
    let mut episode = Episode {
        cell,
        planner: planner.as_mut(),
        estimator: estimator.as_mut(),
        streams: &mut streams,
        observer,
    };
    rollout.failure = episode.run(&mut rollout).err();
    rollout.final_belief = estimator.belief().clone();
    rollout.covariance_repairs = estimator.covariance_repairs();
    rollout
}

struct Episode<'a> {
    cell: &'a Cell,
    planner: &'a mut dyn Planner,
    estimator: &'a mut dyn Estimator,
    streams: &'a mut SeedStreams,
    observer: &'a mut dyn RolloutObserver,
}

impl Episode<'_> {
    fn run(&mut self, rollout: &mut Rollout) -> Result<(), Failure> {
        let plant = self.cell.plant.as_ref();
        let spec = plant.spec();
        let zero_mean = |cov: &nalgebra::DMatrix<f64>| Gaussian {
            mean: DVector::zeros(cov.nrows()),
            cov: cov.clone(),
        };
        let process_noise = zero_mean(&spec.process_noise);
        let observation_noise = zero_mean(&spec.observation_noise);
        let mut state = rollout.initial_state.clone();
        let mut theta = rollout.initial_theta.clone();
        self.observer
            .on_start(&state, &theta, self.estimator.belief());
        for t in 0..self.cell.steps {
            let fail = |kind| Failure { step: t, kind };
            let started = Instant::now();
            let planned = self
                .planner
                .plan(self.estimator.belief(), t, &mut self.streams.planner);
            rollout.planning_time += started.elapsed();
            let plan = planned.map_err(|e| fail(FailureKind::Planner(e)))?;
            check_action(plant, &plan.action).map_err(fail)?;

            let mut next = DVector::zeros(spec.dims.nx);
            plant.step(
                state.as_slice(),
                theta.as_slice(),
                plan.action.as_slice(),
                next.as_mut_slice(),
            );
            next += sample_gaussian(&process_noise, &mut self.streams.process_noise);
            if !next.iter().all(|v| v.is_finite()) {
                return Err(fail(FailureKind::NonFiniteState));
            }
            for jump in self.cell.parameter_jumps.iter().filter(|j| j.step == t + 1) {
                theta += &jump.delta;
            }
            rollout.max_abs_state = rollout.max_abs_state.max(max_abs(&next));
            let mut observation = DVector::zeros(spec.dims.ny);
            plant.observe(next.as_slice(), observation.as_mut_slice());
            observation += sample_gaussian(&observation_noise, &mut self.streams.observation_noise);

            self.estimator
                .update(&plan.action, &observation)
                .map_err(|e| fail(FailureKind::Estimator(e)))?;
            let belief = self.estimator.belief();
            check_belief(belief).map_err(fail)?;
            state = next;
            let record = StepRecord {
                t,
                action: plan.action.clone(),
                state: state.clone(),
                theta: theta.clone(),
                observation,
                belief_mean: belief.mean.clone(),
                belief_variance: belief.cov.diagonal(),
                theta_trace: belief.theta_trace(),
                theta_log_density: belief.theta_log_density(theta.as_slice()).ok(),
                termination: plan.report.termination,
                iterations: plan.report.iterations,
            };
            self.observer.on_step(&record, belief, &plan);
            rollout.steps.push(record);
        }
        Ok(())
    }
}

/// The harness's own guard: a planner written anywhere must keep its action inside the bounds.
fn check_action(plant: &dyn Plant, action: &DVector<f64>) -> Result<(), FailureKind> {
    let bounds = &plant.spec().bounds;
    if action.len() != bounds.lower.len() {
        return Err(FailureKind::ActionWrongSize {
            given: action.len(),
            expected: bounds.lower.len(),
        });
    }
    if !bounds.contains(action) {
        return Err(FailureKind::ActionOutOfBounds {
            action: action.iter().copied().collect(),
        });
    }
    Ok(())
}

/// docs/spec.md §1's failure test, applied to any estimator; components known exactly (the
/// oracle's θ) are left out of the definiteness test.
fn check_belief(belief: &Belief) -> Result<(), FailureKind> {
    if !belief.is_finite() {
        return Err(FailureKind::NonFiniteBelief);
    }
    if !belief.is_positive_definite() {
        return Err(FailureKind::CovarianceNotPositiveDefinite);
    }
    Ok(())
}

fn max_abs(x: &DVector<f64>) -> f64 {
    x.iter().fold(0.0, |m, v| m.max(v.abs()))
}
