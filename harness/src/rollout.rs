//! One episode of one solver on one seed (docs/spec.md §1): the truth is drawn from the prior, the planner
//! acts on the belief, the true plant steps with the seed's noise and the estimator folds in each
//! observation. A failure is typed, names its step and keeps the steps done before it.

use std::borrow::Borrow;
use std::time::{Duration, Instant};

use domains::{Gaussian, Plant, sample_gaussian};
use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use solvers::{Belief, Estimator, EstimatorError, Plan, PlanError, Termination};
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
    #[error("the action {action:?} is not finite")]
    NonFiniteAction {
        #[serde(with = "float::vec")]
        action: Vec<f64>,
    },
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
    Failed(String),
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
        estimator,
    } = solver;
    let mut episode = Episode::start(cell, seed, estimator);
    observer.on_start(&episode.state, &episode.theta, episode.estimator.belief());
    for t in 0..cell.steps {
        let started = Instant::now();
        let planned = planner.plan(episode.estimator.belief(), t, &mut episode.streams.planner);
        episode.rollout.planning_time += started.elapsed();
        let plan = match planned {
            Ok(plan) => plan,
            Err(e) => {
                episode.fail(FailureKind::Planner(e));
                break;
            }
        };
        if episode.apply(&plan).is_err() {
            break;
        }
        let record = episode.steps().last().expect("the step just done");
        observer.on_step(record, episode.estimator.belief(), &plan);
    }
    episode.finish()
}

/// One episode of a cell's seed driven from outside a planner, one action at a time: the seed's
/// truth and noise streams, the true plant, and the estimator folding in each observation. The
/// harness's rollouts and the Python bindings' Gymnasium environment both step through it, so an
/// agent's episode `k` meets exactly the plant and the noise of every solver's seed `k`. It
/// borrows its cell (`&Cell`) or shares it (`Arc<Cell>`, for an environment that outlives the
/// caller's borrow).
pub struct Episode<C: Borrow<Cell>> {
    cell: C,
    estimator: Box<dyn Estimator>,
    streams: SeedStreams,
    process_noise: Gaussian,
    observation_noise: Gaussian,
    state: DVector<f64>,
    theta: DVector<f64>,
    rollout: Rollout,
}

impl<C: Borrow<Cell>> Episode<C> {
    /// Seed `seed` of `cell` at time 0, with `estimator` at its initial belief.
    pub fn start(cell: C, seed: Seed, estimator: Box<dyn Estimator>) -> Self {
        let zero_mean = |cov: &nalgebra::DMatrix<f64>| Gaussian {
            mean: DVector::zeros(cov.nrows()),
            cov: cov.clone(),
        };
        let borrowed: &Cell = cell.borrow();
        let spec = borrowed.plant.spec();
        let process_noise = zero_mean(&spec.process_noise);
        let observation_noise = zero_mean(&spec.observation_noise);
        let streams = SeedStreams::new(&borrowed.streams, seed);
        let (initial_state, initial_theta) = borrowed.truth(seed);
        let steps = borrowed.steps;
        Self {
            cell,
            streams,
            process_noise,
            observation_noise,
            state: initial_state.clone(),
            theta: initial_theta.clone(),
            rollout: Rollout {
                seed,
                max_abs_state: max_abs(&initial_state),
                initial_state,
                initial_theta,
                steps: Vec::with_capacity(steps),
                failure: None,
                final_belief: estimator.belief().clone(),
                covariance_repairs: 0,
                planning_time: Duration::ZERO,
            },
            estimator,
        }
    }

    /// The estimator's current belief.
    pub fn belief(&self) -> &Belief {
        self.estimator.belief()
    }

    /// The true state and parameters now; only the truth's side (scores, an environment's
    /// observation model) may read them.
    pub fn truth(&self) -> (&DVector<f64>, &DVector<f64>) {
        (&self.state, &self.theta)
    }

    /// The steps done so far.
    pub fn steps(&self) -> &[StepRecord] {
        &self.rollout.steps
    }

    /// Whether every step of the cell is done or the episode failed.
    pub fn is_over(&self) -> bool {
        self.rollout.failure.is_some() || self.rollout.steps.len() == self.cell.borrow().steps
    }

    /// Applies `plan` in the next step: the true plant moves with the seed's noise, is
    /// observed, and the estimator folds the observation in. A failure ends the episode; a
    /// step done is the last of [`Self::steps`].
    ///
    /// # Panics
    /// If the episode is already over.
    pub fn apply(&mut self, plan: &Plan) -> Result<(), Failure> {
        assert!(!self.is_over(), "the episode is over");
        match self.transition(plan) {
            Ok(record) => {
                self.rollout.steps.push(record);
                Ok(())
            }
            Err(kind) => Err(self.fail(kind)),
        }
    }

    fn fail(&mut self, kind: FailureKind) -> Failure {
        let failure = Failure {
            step: self.rollout.steps.len(),
            kind,
        };
        self.rollout.failure = Some(failure.clone());
        failure
    }

    fn transition(&mut self, plan: &Plan) -> Result<StepRecord, FailureKind> {
        let cell: &Cell = self.cell.borrow();
        let plant = cell.plant.as_ref();
        let spec = plant.spec();
        let t = self.rollout.steps.len();
        check_action(plant, &plan.action)?;
        let mut next = DVector::zeros(spec.dims.nx);
        plant.step(
            self.state.as_slice(),
            self.theta.as_slice(),
            plan.action.as_slice(),
            next.as_mut_slice(),
        );
        next += sample_gaussian(&self.process_noise, &mut self.streams.process_noise);
        if !next.iter().all(|v| v.is_finite()) {
            return Err(FailureKind::NonFiniteState);
        }
        for jump in cell.parameter_jumps.iter().filter(|j| j.step == t + 1) {
            self.theta += &jump.delta;
        }
        self.rollout.max_abs_state = self.rollout.max_abs_state.max(max_abs(&next));
        let mut observation = DVector::zeros(spec.dims.ny);
        plant.observe(next.as_slice(), observation.as_mut_slice());
        observation +=
            sample_gaussian(&self.observation_noise, &mut self.streams.observation_noise);
        self.estimator
            .update(&plan.action, &observation)
            .map_err(FailureKind::Estimator)?;
        let belief = self.estimator.belief();
        check_belief(belief)?;
        self.state = next;
        Ok(StepRecord {
            t,
            action: plan.action.clone(),
            state: self.state.clone(),
            theta: self.theta.clone(),
            observation,
            belief_mean: belief.mean.clone(),
            belief_variance: belief.cov.diagonal(),
            theta_trace: belief.theta_trace(),
            theta_log_density: belief.theta_log_density(self.theta.as_slice()).ok(),
            termination: plan.report.termination,
            iterations: plan.report.iterations,
        })
    }

    /// The episode as a rollout, with the estimator's final belief: what [`score_rollout`]
    /// scores.
    ///
    /// [`score_rollout`]: crate::score::score_rollout
    pub fn finish(mut self) -> Rollout {
        self.rollout.final_belief = self.estimator.belief().clone();
        self.rollout.covariance_repairs = self.estimator.covariance_repairs();
        self.rollout
    }

    /// A copy of the rollout so far, as [`Self::finish`] would give it now.
    pub fn rollout_so_far(&self) -> Rollout {
        Rollout {
            final_belief: self.estimator.belief().clone(),
            covariance_repairs: self.estimator.covariance_repairs(),
            ..self.rollout.clone()
        }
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
    if !action.iter().all(|v| v.is_finite()) {
        return Err(FailureKind::NonFiniteAction {
            action: action.iter().copied().collect(),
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
