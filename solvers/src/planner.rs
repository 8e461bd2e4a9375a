//! The `Planner` trait: receding-horizon control from the current belief (paper Algorithm 1's
//! outer loop). A planner may keep warm-start state between the steps of one episode; the harness
//! builds a fresh planner for every rollout.

use nalgebra::DVector;
use rand::RngCore;
use thiserror::Error;

use crate::belief::Belief;

/// Why a plan stopped iterating.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Termination {
    /// `max|δa|` fell below the tolerance.
    Converged,
    /// The iteration cap (`max_iterations`, `max_qp_solves`) was reached before convergence.
    MaxIterations,
    /// No step size gave a real decrease of the cost.
    LineSearchFailed,
    /// Regularisation rose to its cap without a positive definite `Q_uu`.
    RegularisationExhausted,
    /// The inner QP solver failed; the plan is the best feasible one found before.
    QpFailed,
    /// The predicted belief leaves the finite range over the horizon even with zero inputs (a
    /// state far out on an unstable branch); the input is zero, clamped into the bounds.
    NonFiniteNominal,
    /// The planner does not iterate (e.g. random inputs).
    NotIterative,
}

/// What the planner expects to happen over its horizon, for recordings.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PredictedHorizon {
    /// Predicted joint means, `horizon + 1` of them starting at the current belief.
    pub means: Vec<DVector<f64>>,
    /// Predicted `tr(Σθθ)` along the horizon.
    pub theta_traces: Vec<f64>,
}

/// How a plan was found, for the iteration and termination counts of the scores (docs/spec.md §5).
#[derive(Debug, Clone, PartialEq)]
pub struct PlanReport {
    /// Why the planner stopped iterating.
    pub termination: Termination,
    /// Iterations this plan took; 0 for a planner that does not iterate.
    pub iterations: usize,
    /// What the planner predicts over its horizon, if it predicts anything.
    pub predicted: Option<PredictedHorizon>,
}

/// A planner's answer for one step: the input and how it was found.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The input to apply now; always inside the plant's bounds.
    pub action: DVector<f64>,
    /// How the plan was found.
    pub report: PlanReport,
}

impl Plan {
    /// The plan of a planner that does not iterate: `action`, [`Termination::NotIterative`], 0
    /// iterations, no prediction.
    pub fn not_iterative(action: DVector<f64>) -> Self {
        Self {
            action,
            report: PlanReport {
                termination: Termination::NotIterative,
                iterations: 0,
                predicted: None,
            },
        }
    }
}

/// Why a planner gave no input; the harness records it as the seed's typed failure.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PlanError {
    /// The belief or the chosen input is not finite; the text says which.
    #[error("the planner produced no finite input: {0}")]
    NonFinite(String),
    /// A planner written outside Rust raised an error or answered something that is not a plan
    /// (the Python bindings); the text is its message.
    #[error("{0}")]
    Failed(String),
}

/// A receding-horizon planner: one input per step from the current belief (docs/spec.md §4).
///
/// The contract the harness holds every planner to:
/// - `step` counts the episode's steps from 0; the harness builds a fresh planner for every
///   rollout, so a planner may keep warm-start state from one step to the next.
/// - The input must have the plant's `na` entries and lie inside `PlantSpec::bounds`; anything
///   else fails the seed (`FailureKind::ActionOutOfBounds` in the harness), it is never clamped.
/// - Randomness comes only from `rng`, the planner's own stream of the seed: results then
///   depend on nothing but (experiment, seed), and other solvers' numbers do not move.
/// - The report says how the plan was found: a planner that does not iterate reports
///   [`Termination::NotIterative`] and 0 iterations ([`Plan::not_iterative`]); an iterative one
///   the reason it stopped and its iterations, which the scores count.
/// - An error is the seed's typed failure; the run goes on with the other seeds.
pub trait Planner: Send {
    /// Chooses the input for episode step `step` from `belief`. `rng` is the planner's own stream
    /// of the seed, so random planners stay reproducible and never touch the plant's noise.
    fn plan(
        &mut self,
        belief: &Belief,
        step: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Plan, PlanError>;
}
