//! BiLQR (Platt et al. 2010, adapted as in the paper's Algorithm 1): receding-horizon iLQR on the
//! belief dynamics `b' = F(b, a)`. Unlike the reference: exact Jacobians of `F`; a Levenberg
//! regularised backward pass gated by Cholesky, Gauss–Newton, with `F`'s second derivatives
//! (DDP), or the first until it misjudges a step and the second after (adaptive); box-constrained
//! inputs by projected Newton; a line search that accepts only a real decrease and also tries the
//! step its measured curvature suggests; warm starts from the previous step's shifted plan; and a
//! typed termination reason. Iterations do not allocate.
//!
//! One iteration: linearise the nominal (`linearise_nominal`, with `curvature.rs`'s per-node
//! terms under DDP), the backward pass (`backward_pass.rs`: per node the Q-function, the gains,
//! the value function), the line search (`line_search.rs`); the Levenberg term rises on a
//! failure of either.

mod backward_pass;
mod belief_dynamics;
mod covariance_map;
mod curvature;
mod line_search;
mod objective;

use std::sync::Arc;

use domains::{Bounds, Plant};
use nalgebra::{DMatrix, DVector};
use rand::RngCore;

pub use belief_dynamics::{BeliefDynamics, BeliefStep, VechLayout};

use crate::box_qp::BoxQp;
use crate::{
    Belief, BilqrModel, BilqrSettings, Cost, Plan, PlanError, PlanReport, Planner,
    PredictedHorizon, Termination, UncertaintyMeasure,
};
use backward_pass::LowRankUpdate;
use covariance_map::CovarianceMapProduct;
use curvature::BeliefCurvature;
use objective::{Derivatives, Objective};

/// The iLQR state of one planner, every buffer sized once.
pub struct Bilqr {
    settings: BilqrSettings,
    problem: Problem,
    trajectories: Trajectories,
    linearisation: Linearisation,
    value: ValueFunction,
    q: QFunction,
    gains: Gains,
    workspace: Workspace,
    /// Nominal cost after the rollout and after each accepted step of the last plan.
    cost_history: Vec<f64>,
}

/// What is optimised: the belief dynamics `F` of a plant, the belief-space cost and the input
/// bounds.
struct Problem {
    plant: Arc<dyn Plant>,
    dynamics: BeliefDynamics,
    objective: Objective,
    bounds: Bounds,
}

/// A belief trajectory with its inputs, the EKF steps between its beliefs, and its cost.
struct Trajectory {
    beliefs: Vec<DVector<f64>>,
    actions: Vec<DVector<f64>>,
    steps: Vec<BeliefStep>,
    cost: f64,
}

impl Trajectory {
    fn new(plant: &dyn Plant, horizon: usize, nb: usize, na: usize) -> Self {
        Self {
            beliefs: vec![DVector::zeros(nb); horizon + 1],
            actions: vec![DVector::zeros(na); horizon],
            steps: vec![BeliefStep::new(plant); horizon],
            cost: f64::INFINITY,
        }
    }
}

/// The nominal `(b̄, ā)` and the rollouts the line search compares with it.
struct Trajectories {
    nominal: Trajectory,
    /// The rollout of the step being tried.
    candidate: Trajectory,
    /// Keeps the accepted step safe while the line search rolls out a refined one over the
    /// candidate.
    spare: Trajectory,
    /// Whether the nominal holds the last plan, to warm-start the next one from.
    has_warm_start: bool,
}

/// The nominal's local model, per node `t`: `δb' = Ã_t δb + B̃_t δa` and the cost's derivatives.
struct Linearisation {
    /// `Ã_t = ∂F/∂b`, nb×nb.
    a_tilde: Vec<DMatrix<f64>>,
    /// `B̃_t = ∂F/∂a`, nb×na.
    b_tilde: Vec<DMatrix<f64>>,
    /// `ℓ_b, ℓ_bb, ℓ_a, ℓ_aa` of each stage, then `ℓ_b, ℓ_bb` of the terminal cost.
    cost: Vec<Derivatives>,
    /// The model of `F`, `auto` resolved for the cost's measure.
    model: BilqrModel,
    /// What `F`'s second derivatives at each node need, if the model may use them.
    curvature: Option<BeliefCurvature>,
    /// Whether the backward pass adds them now (DDP) or not (Gauss–Newton); under the adaptive
    /// model false until Gauss–Newton first misjudges a step, then true for good.
    second_order: bool,
}

/// `V(δb) ≈ V_bᵀ δb + ½ δbᵀ V_bb δb` of the node the backward pass has reached.
struct ValueFunction {
    v_b: DVector<f64>,
    v_bb: DMatrix<f64>,
}

/// `Q(δb, δa)` of one node to second order in `(δb, δa)`, `F` to first order (Gauss–Newton) or
/// second (DDP).
struct QFunction {
    q_b: DVector<f64>,
    q_a: DVector<f64>,
    /// Only the upper triangle is kept: `V_bb` is built from it.
    q_bb: DMatrix<f64>,
    q_ab: DMatrix<f64>,
    q_aa: DMatrix<f64>,
}

/// The policy `δa_t = α k_t + K_t δb_t` about the nominal, clamped into the bounds.
struct Gains {
    /// `k_t`.
    feedforward: Vec<DVector<f64>>,
    /// `K_t`.
    feedback: Vec<DMatrix<f64>>,
}

impl Gains {
    /// `max_t ‖k_t‖∞`.
    fn largest_feedforward(&self) -> f64 {
        self.feedforward
            .iter()
            .map(|k| k.amax())
            .fold(0.0, f64::max)
    }
}

/// Scratch of the backward pass's steps and the candidate's rollout.
struct Workspace {
    /// `V_bb Ã`.
    va: DMatrix<f64>,
    /// `V_bb B̃`.
    vb: DMatrix<f64>,
    covariance_map: CovarianceMapProduct,
    /// `Q_aa + μI`.
    q_aa_reg: DMatrix<f64>,
    /// A copy of `Q_aa + μI` rotated to its eigenvalues.
    eigen_scratch: DMatrix<f64>,
    /// The box of `δa`: the bounds less the nominal input.
    lower: DVector<f64>,
    upper: DVector<f64>,
    box_qp: BoxQp,
    /// `Q_aa k`.
    q_aa_k: DVector<f64>,
    /// `Q_aa K + Q_ab`.
    kq: DMatrix<f64>,
    low_rank: LowRankUpdate,
    /// `δb_t = b̂_t − b̄_t` of the candidate's rollout.
    deviation: DVector<f64>,
}

impl Bilqr {
    /// A planner for `plant` under `cost`, every buffer sized once for the horizon.
    pub fn new(plant: Arc<dyn Plant>, cost: Cost, settings: BilqrSettings) -> Self {
        let spec = plant.spec();
        let (d, horizon) = (spec.dims, settings.horizon);
        let dynamics = BeliefDynamics::new(plant.as_ref());
        let (nb, na) = (dynamics.belief_len(), d.na);
        let trajectory = || Trajectory::new(plant.as_ref(), horizon, nb, na);
        let model = model_of(settings.model, cost.measure);
        Self {
            trajectories: Trajectories {
                nominal: trajectory(),
                candidate: trajectory(),
                spare: trajectory(),
                has_warm_start: false,
            },
            linearisation: Linearisation {
                a_tilde: vec![DMatrix::zeros(nb, nb); horizon],
                b_tilde: vec![DMatrix::zeros(nb, na); horizon],
                cost: (0..=horizon).map(|_| Derivatives::new(nb, na)).collect(),
                model,
                curvature: (model != BilqrModel::GaussNewton)
                    .then(|| BeliefCurvature::new(d.n(), d.nx, na, d.ny, horizon)),
                second_order: model == BilqrModel::Ddp,
            },
            value: ValueFunction {
                v_b: DVector::zeros(nb),
                v_bb: DMatrix::zeros(nb, nb),
            },
            q: QFunction {
                q_b: DVector::zeros(nb),
                q_a: DVector::zeros(na),
                q_bb: DMatrix::zeros(nb, nb),
                q_ab: DMatrix::zeros(na, nb),
                q_aa: DMatrix::zeros(na, na),
            },
            gains: Gains {
                feedforward: vec![DVector::zeros(na); horizon],
                feedback: vec![DMatrix::zeros(na, nb); horizon],
            },
            workspace: Workspace {
                va: DMatrix::zeros(nb, nb),
                vb: DMatrix::zeros(nb, na),
                covariance_map: CovarianceMapProduct::new(d.n()),
                q_aa_reg: DMatrix::zeros(na, na),
                eigen_scratch: DMatrix::zeros(na, na),
                lower: DVector::zeros(na),
                upper: DVector::zeros(na),
                box_qp: BoxQp::new(na, nb),
                q_aa_k: DVector::zeros(na),
                kq: DMatrix::zeros(na, nb),
                low_rank: LowRankUpdate::new(nb, na),
                deviation: DVector::zeros(nb),
            },
            cost_history: Vec::with_capacity(settings.max_iterations + 1),
            problem: Problem {
                bounds: spec.bounds.clone(),
                objective: Objective::new(cost, d.n(), d.nx),
                dynamics,
                plant,
            },
            settings,
        }
    }

    /// The belief vector `[μ, vech(Σ)]` of a belief.
    pub fn belief_vector(&self, belief: &Belief) -> DVector<f64> {
        let dynamics = &self.problem.dynamics;
        let n = dynamics.n();
        let mut b = DVector::zeros(dynamics.belief_len());
        b.rows_mut(0, n).copy_from(&belief.mean);
        dynamics
            .layout()
            .pack(&belief.cov, &mut b.as_mut_slice()[n..]);
        b
    }

    /// The nominal inputs of the last plan, for tests and recordings.
    pub fn planned_actions(&self) -> &[DVector<f64>] {
        &self.trajectories.nominal.actions
    }

    /// Nominal cost after the rollout and after each accepted step of the last plan.
    pub fn cost_history(&self) -> &[f64] {
        &self.cost_history
    }

    /// Optimises the plan from belief vector `b0`; returns the termination and iterations.
    pub fn optimise(&mut self, b0: &DVector<f64>) -> (Termination, usize) {
        if !self.prepare_nominal(b0) {
            return (Termination::NonFiniteNominal, 0);
        }
        self.cost_history.clear();
        self.cost_history.push(self.trajectories.nominal.cost);
        let mut levenberg = Levenberg::new(&self.settings);
        let mut iterations = 0;
        let mut linearised = false;
        let termination = loop {
            if iterations == self.settings.max_iterations {
                break Termination::MaxIterations;
            }
            iterations += 1;
            // A rejected step leaves the nominal, and so its linearisation, as it was.
            if !linearised {
                self.linearise_nominal();
                linearised = true;
            }
            let Ok(predicted) = self.backward_pass(levenberg.mu) else {
                if !levenberg.raise() {
                    break Termination::RegularisationExhausted;
                }
                continue;
            };
            if self.gains.largest_feedforward() < self.settings.tolerance {
                break Termination::Converged;
            }
            match self.line_search(predicted) {
                Some(step) => {
                    linearised = false;
                    self.cost_history.push(self.trajectories.nominal.cost);
                    if step.alpha < self.settings.short_step {
                        levenberg.raise_at_most_to_cap();
                        self.take_second_order_if_adaptive();
                    } else {
                        levenberg.lower();
                    }
                    if step.largest_change < self.settings.tolerance {
                        break Termination::Converged;
                    }
                }
                None => {
                    if self.take_second_order_if_adaptive() {
                        // The same nominal again, now with F's second derivatives.
                        linearised = false;
                        continue;
                    }
                    if !levenberg.raise() {
                        break Termination::LineSearchFailed;
                    }
                }
            }
        };
        (termination, iterations)
    }

    /// Under the adaptive model, after Gauss–Newton misjudged a step: the backward pass takes
    /// `F`'s second derivatives from the next linearisation on, in this plan and the later ones.
    /// True if it did not before.
    fn take_second_order_if_adaptive(&mut self) -> bool {
        let model = &mut self.linearisation;
        let switches = model.model == BilqrModel::Adaptive && !model.second_order;
        model.second_order |= switches;
        switches
    }

    /// Shifts the previous plan by one step (or starts from `first_inputs`, by default zero),
    /// then rolls it out;
    /// false if not even zero inputs give a finite nominal.
    fn prepare_nominal(&mut self, b0: &DVector<f64>) -> bool {
        let bounds = &self.problem.bounds;
        let nominal = &mut self.trajectories.nominal;
        let actions = &mut nominal.actions;
        if self.trajectories.has_warm_start {
            actions.rotate_left(1);
            let last = actions.len() - 1;
            if last > 0 {
                let (head, tail) = actions.split_at_mut(last);
                tail[0].copy_from(&head[last - 1]);
            }
        } else {
            for a in actions.iter_mut() {
                match &self.settings.first_inputs {
                    Some(first) => a.copy_from_slice(first),
                    None => a.fill(0.0),
                }
                bounds.clamp(a);
            }
        }
        nominal.beliefs[0].copy_from(b0);
        if self.rollout_nominal() {
            return true;
        }
        // A warm start that leads to a non-finite belief is dropped for zero inputs.
        for a in self.trajectories.nominal.actions.iter_mut() {
            a.fill(0.0);
            self.problem.bounds.clamp(a);
        }
        self.rollout_nominal()
    }

    /// `b̄_{t+1} = F(b̄_t, ā_t)` and the nominal's cost; false if not finite.
    fn rollout_nominal(&mut self) -> bool {
        let Problem {
            plant,
            dynamics,
            objective,
            ..
        } = &mut self.problem;
        let t = &mut self.trajectories.nominal;
        let mut cost = 0.0;
        for step in 0..t.actions.len() {
            let (done, rest) = t.beliefs.split_at_mut(step + 1);
            if dynamics
                .step(
                    plant.as_ref(),
                    &mut t.steps[step],
                    &done[step],
                    t.actions[step].as_slice(),
                    &mut rest[0],
                )
                .is_err()
            {
                return false;
            }
            cost += objective.stage(&done[step], t.actions[step].as_slice());
        }
        cost += objective.terminal(&t.beliefs[t.actions.len()]);
        t.cost = cost;
        cost.is_finite()
    }

    /// `Ã_t`, `B̃_t`, the cost's derivatives and, under DDP, the terms of `F`'s second
    /// derivatives along the nominal.
    fn linearise_nominal(&mut self) {
        let Problem {
            plant,
            dynamics,
            objective,
            ..
        } = &mut self.problem;
        let (t, model) = (&mut self.trajectories.nominal, &mut self.linearisation);
        let horizon = t.actions.len();
        for step in 0..horizon {
            let transition = &mut t.steps[step];
            dynamics.linearize(
                plant.as_ref(),
                transition,
                &mut model.a_tilde[step],
                &mut model.b_tilde[step],
            );
            let (belief, action) = (&t.beliefs[step], t.actions[step].as_slice());
            objective.stage_derivatives(belief, action, &mut model.cost[step]);
            if let (Some(curvature), true) = (&mut model.curvature, model.second_order) {
                curvature.prepare(step, transition);
            }
        }
        objective.terminal_derivatives(&t.beliefs[horizon], &mut model.cost[horizon]);
    }

    fn predicted_horizon(&self) -> PredictedHorizon {
        let dynamics = &self.problem.dynamics;
        let n = dynamics.n();
        let nx = dynamics.nx();
        let layout = dynamics.layout();
        let theta_trace = |b: &DVector<f64>| -> f64 {
            layout
                .pairs()
                .iter()
                .zip(&b.as_slice()[n..])
                .filter(|((i, j), _)| i == j && *i >= nx)
                .map(|(_, v)| *v)
                .sum()
        };
        let beliefs = &self.trajectories.nominal.beliefs;
        PredictedHorizon {
            means: beliefs.iter().map(|b| b.rows(0, n).into_owned()).collect(),
            theta_traces: beliefs.iter().map(theta_trace).collect(),
        }
    }
}

/// The model `auto` stands for under `measure`: Gauss–Newton under the quadratic measure,
/// adaptive under trace and logdet, which have no curvature of their own in `Σ`.
fn model_of(model: BilqrModel, measure: UncertaintyMeasure) -> BilqrModel {
    match (model, measure) {
        (BilqrModel::Auto, UncertaintyMeasure::Quadratic) => BilqrModel::GaussNewton,
        (BilqrModel::Auto, _) => BilqrModel::Adaptive,
        (model, _) => model,
    }
}

/// The Levenberg term μ of `Q_aa + μI` under the schedule of Tassa et al. (2012): μ starts at 0,
/// and its factor grows geometrically over consecutive failures and shrinks over successes.
struct Levenberg {
    mu: f64,
    factor: f64,
    /// `mu_min`, `mu_max` and `mu_factor` of the settings.
    min: f64,
    max: f64,
    growth: f64,
}

impl Levenberg {
    fn new(settings: &BilqrSettings) -> Self {
        Self {
            mu: 0.0,
            factor: 1.0,
            min: settings.mu_min,
            max: settings.mu_max,
            growth: settings.mu_factor,
        }
    }

    /// Raises μ after a failure; false once it passes its cap.
    fn raise(&mut self) -> bool {
        self.factor = (self.factor * self.growth).max(self.growth);
        self.mu = (self.mu * self.factor).max(self.min);
        self.mu <= self.max
    }

    /// Raises μ as after a failure but keeps it at the cap, for a step that was accepted.
    fn raise_at_most_to_cap(&mut self) {
        if !self.raise() {
            self.mu = self.max;
        }
    }

    /// Lowers μ after a successful step; below its smallest value it switches off.
    fn lower(&mut self) {
        self.factor = (self.factor / self.growth).min(1.0 / self.growth);
        self.mu *= self.factor;
        if self.mu < self.min {
            self.mu = 0.0;
        }
    }
}

impl Planner for Bilqr {
    fn plan(
        &mut self,
        belief: &Belief,
        _step: usize,
        _rng: &mut dyn RngCore,
    ) -> Result<Plan, PlanError> {
        let b0 = self.belief_vector(belief);
        let (termination, iterations) = self.optimise(&b0);
        self.trajectories.has_warm_start = true;
        let action = self.trajectories.nominal.actions[0].clone();
        if action.iter().any(|v| !v.is_finite()) {
            return Err(PlanError::NonFinite(format!("{action:?}")));
        }
        Ok(Plan {
            action,
            report: PlanReport {
                termination,
                iterations,
                predicted: Some(self.predicted_horizon()),
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::Levenberg;
    use crate::BilqrSettings;

    #[test]
    fn levenberg_term_grows_geometrically_and_switches_off_below_its_smallest_value() {
        let mut levenberg = Levenberg::new(&BilqrSettings::default());
        assert!(levenberg.raise());
        assert_eq!((levenberg.mu, levenberg.factor), (1e-6, 1.6));
        assert!(levenberg.raise());
        assert_eq!(levenberg.factor, 1.6 * 1.6);
        assert_eq!(levenberg.mu, 1e-6 * (1.6 * 1.6));
        levenberg.lower();
        assert_eq!(levenberg.factor, 1.0 / 1.6);
        levenberg.lower();
        assert_eq!(levenberg.mu, 0.0);
        while levenberg.raise() {}
        assert!(levenberg.mu > 1e10);
        levenberg.raise_at_most_to_cap();
        assert_eq!(levenberg.mu, 1e10);
    }
}
