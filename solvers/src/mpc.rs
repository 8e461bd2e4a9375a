//! Certainty-equivalent receding-horizon MPC (docs/spec.md §4 "MPC", §6.4, §6.5): the mean
//! dynamics with `θ = μθ` from `x₀ = μx`, the task's stage and terminal costs (docs/spec.md §3)
//! over `N` steps, box-bounded inputs, solved by sequential quadratic programming with `clarabel`.
//!
//! **Formulation: condensed.** The only constraints are the input bounds, so we eliminate the
//! states: about a nominal `(x̄ₜ, āₜ)` rolled through the nonlinear dynamics, the linearised
//! deviations are `δx = Γ δa` with `Γ` block lower triangular (`Γ_kj = A_k ⋯ A_{j+1} B_j`), and
//! the QP is `min ½ δaᵀ H δa + gᵀ δa` with `H = Γᵀ Q̄ Γ + R̄`, `g = Γᵀ Q̄ (x̄ − x_goal) + R̄ ā`,
//! subject to `a_min − ā ≤ δa ≤ a_max − ā`. That is `N·na` (10 or 20) variables with a box that
//! always contains `δa = 0`, so the QP is never infeasible; the sparse form would carry
//! `N·(nx + na) + nx` variables and `N·nx` equalities for no gain at this horizon. Its weakness,
//! conditioning on unstable dynamics, stays mild over ten steps and clarabel equilibrates `H`.
//!
//! **Globalisation.** `Γ` is the exact Jacobian of the rollout and `H` its Gauss–Newton Hessian
//! (positive definite since `R ≻ 0`), so the QP step is a descent direction of the true cost.
//! A step `ā + α δa` is accepted only if the true (nonlinear) cost decreases, halving `α` from 1;
//! since the box is convex every trial stays inside it. This stops the oscillation that plain
//! re-linearisation shows on the cart-pole. The plan has converged when the full QP step moves no
//! input by more than the tolerance.

use std::sync::Arc;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
};
use domains::{Bounds, Plant};
use nalgebra::{DMatrix, DVector};
use rand::RngCore;
use thiserror::Error;

use crate::{
    Belief, Cost, MpcSettings, Plan, PlanError, PlanReport, Planner, PredictedHorizon, Termination,
};

/// Why a QP of the SQP loop gave no step; the plan falls back to the best feasible one.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MpcError {
    /// clarabel refused the QP's matrices or settings; the text is clarabel's.
    #[error("clarabel rejected the QP data: {0}")]
    Setup(String),
    /// clarabel reported the QP (almost) primal or dual infeasible, with this status.
    #[error("the QP is infeasible ({0:?})")]
    Infeasible(SolverStatus),
    /// clarabel stopped without a solution, with this status.
    #[error("the QP solver failed ({0:?})")]
    SolverFailed(SolverStatus),
}

/// The MPC planner; it keeps its last plan to warm-start the next step.
pub struct Mpc {
    plant: Arc<dyn Plant>,
    cost: Cost,
    settings: MpcSettings,
    bounds: Bounds,
    nx: usize,
    na: usize,
    /// Nominal inputs `ā₀ … ā_{N−1}`, flattened.
    inputs: Vec<f64>,
    /// Whether `inputs` holds the previous step's plan.
    has_plan: bool,
    theta: Vec<f64>,
    /// Nominal states `x̄₀ … x̄_N`, flattened.
    states: Vec<f64>,
    trial_inputs: Vec<f64>,
    trial_states: Vec<f64>,
    qp: CondensedQp,
    last_error: Option<MpcError>,
}

/// Preallocated data of the condensed QP about one nominal trajectory.
struct CondensedQp {
    fx: Vec<DMatrix<f64>>,
    fa: Vec<DMatrix<f64>>,
    ftheta: DMatrix<f64>,
    /// `Γ`, `(N·nx) × (N·na)`.
    gamma: DMatrix<f64>,
    /// `Q̄ Γ`.
    weighted_gamma: DMatrix<f64>,
    /// `Q̄ (x̄ − x_goal)` over `x̄₁ … x̄_N`.
    weighted_deviation: DVector<f64>,
    hessian: DMatrix<f64>,
    gradient: DVector<f64>,
    block: DMatrix<f64>,
    next_block: DMatrix<f64>,
    /// Upper triangle of `H`, dense pattern.
    p: CscMatrix<f64>,
    /// `[I; −I]`: `δa ≤ a_max − ā` and `−δa ≤ ā − a_min`.
    constraints: CscMatrix<f64>,
    rhs: Vec<f64>,
    cones: [SupportedConeT<f64>; 1],
    settings: DefaultSettings<f64>,
    step: Vec<f64>,
}

impl Mpc {
    /// An MPC planner for `cost` on `plant`'s mean dynamics, with the horizon, tolerance and QP
    /// cap of `settings`.
    pub fn new(plant: Arc<dyn Plant>, cost: Cost, settings: MpcSettings) -> Self {
        let spec = plant.spec();
        let d = spec.dims;
        let horizon = settings.horizon;
        let qp = CondensedQp::new(d.nx, d.ntheta, d.na, horizon);
        Self {
            bounds: spec.bounds.clone(),
            nx: d.nx,
            na: d.na,
            inputs: vec![0.0; horizon * d.na],
            has_plan: false,
            theta: vec![0.0; d.ntheta],
            states: vec![0.0; (horizon + 1) * d.nx],
            trial_inputs: vec![0.0; horizon * d.na],
            trial_states: vec![0.0; (horizon + 1) * d.nx],
            qp,
            last_error: None,
            plant,
            cost,
            settings,
        }
    }

    /// The QP failure of the last plan, if its termination was `QpFailed`.
    pub fn last_error(&self) -> Option<&MpcError> {
        self.last_error.as_ref()
    }

    /// Warm start: the previous plan shifted by one step with its last input repeated, or zeros
    /// (clamped into the box) at the first call.
    fn warm_start(&mut self) {
        let na = self.na;
        if self.has_plan {
            // Shifting left leaves the old last input in the last slot, repeated.
            self.inputs.copy_within(na.., 0);
        } else {
            self.inputs.fill(0.0);
        }
        clamp_inputs(&mut self.inputs, &self.bounds);
    }

    /// The SQP loop from the warm start; leaves the best plan in `self.inputs`.
    fn optimise(&mut self) -> (Termination, usize) {
        let plant = self.plant.as_ref();
        let theta = self.theta.as_slice();
        let nx = self.nx;
        self.trial_states[..nx].copy_from_slice(&self.states[..nx]);
        let mut cost = rollout(
            plant,
            &self.cost,
            theta,
            &self.inputs,
            &mut self.states,
            self.nx,
            self.na,
        );
        let mut solves = 0;
        while solves < self.settings.max_qp_solves {
            self.qp.linearise(
                plant,
                &self.cost,
                theta,
                &self.states,
                &self.inputs,
                self.nx,
                self.na,
            );
            let solved = self.qp.solve(&self.inputs, &self.bounds);
            solves += 1;
            if let Err(e) = solved {
                self.last_error = Some(e);
                return (Termination::QpFailed, solves);
            }
            let full_move = self.qp.step.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            let mut alpha = 1.0;
            let accepted = loop {
                for ((t, a), s) in self
                    .trial_inputs
                    .iter_mut()
                    .zip(&self.inputs)
                    .zip(&self.qp.step)
                {
                    *t = a + alpha * s;
                }
                // Only a guard against the interior-point solver's 1e-9 slack at a bound.
                clamp_inputs(&mut self.trial_inputs, &self.bounds);
                let trial = rollout(
                    plant,
                    &self.cost,
                    theta,
                    &self.trial_inputs,
                    &mut self.trial_states,
                    self.nx,
                    self.na,
                );
                if trial < cost {
                    cost = trial;
                    break true;
                }
                alpha *= 0.5;
                if alpha * full_move <= self.settings.tolerance {
                    break false;
                }
            };
            if accepted {
                std::mem::swap(&mut self.inputs, &mut self.trial_inputs);
                std::mem::swap(&mut self.states, &mut self.trial_states);
            }
            if full_move <= self.settings.tolerance {
                return (Termination::Converged, solves);
            }
            if !accepted {
                return (Termination::LineSearchFailed, solves);
            }
        }
        (Termination::MaxIterations, solves)
    }

    fn predicted(&self) -> PredictedHorizon {
        let theta = self.theta.as_slice();
        let means = self
            .states
            .chunks(self.nx)
            .map(|x| DVector::from_iterator(x.len() + theta.len(), x.iter().chain(theta).copied()))
            .collect();
        // Certainty equivalence propagates no covariance, so there is no Σθθ to predict.
        PredictedHorizon {
            means,
            theta_traces: Vec::new(),
        }
    }
}

fn clamp_inputs(inputs: &mut [f64], bounds: &Bounds) {
    for chunk in inputs.chunks_mut(bounds.lower.len()) {
        for ((v, lo), hi) in chunk.iter_mut().zip(&bounds.lower).zip(&bounds.upper) {
            *v = v.clamp(*lo, *hi);
        }
    }
}

/// Rolls `inputs` through the nonlinear mean dynamics from `states[..nx]` and returns the cost
/// `Σₜ ℓ(x̄ₜ, āₜ) + ℓ_N(x̄_N)`; non-finite rollouts cost `+∞` so that no step accepts them.
fn rollout(
    plant: &dyn Plant,
    cost: &Cost,
    theta: &[f64],
    inputs: &[f64],
    states: &mut [f64],
    nx: usize,
    na: usize,
) -> f64 {
    let mut total = 0.0;
    for (t, a) in inputs.chunks(na).enumerate() {
        let (done, next) = states.split_at_mut((t + 1) * nx);
        let x = &done[t * nx..];
        total += cost.stage(x, a);
        plant.step(x, theta, a, &mut next[..nx]);
    }
    total += cost.terminal_state(&states[states.len() - nx..]);
    if total.is_finite() {
        total
    } else {
        f64::INFINITY
    }
}

impl CondensedQp {
    fn new(nx: usize, ntheta: usize, na: usize, horizon: usize) -> Self {
        let nv = horizon * na;
        let mut colptr = Vec::with_capacity(nv + 1);
        let mut rowval = Vec::with_capacity(nv * (nv + 1) / 2);
        colptr.push(0);
        for j in 0..nv {
            rowval.extend(0..=j);
            colptr.push(rowval.len());
        }
        let nnz = rowval.len();
        let p = CscMatrix::new(nv, nv, colptr, rowval, vec![0.0; nnz]);
        let constraints = CscMatrix::new(
            2 * nv,
            nv,
            (0..=nv).map(|j| 2 * j).collect(),
            (0..nv).flat_map(|j| [j, nv + j]).collect(),
            (0..nv).flat_map(|_| [1.0, -1.0]).collect(),
        );
        let settings = DefaultSettings {
            verbose: false,
            ..DefaultSettings::default()
        };
        Self {
            fx: vec![DMatrix::zeros(nx, nx); horizon],
            fa: vec![DMatrix::zeros(nx, na); horizon],
            ftheta: DMatrix::zeros(nx, ntheta),
            gamma: DMatrix::zeros(horizon * nx, nv),
            weighted_gamma: DMatrix::zeros(horizon * nx, nv),
            weighted_deviation: DVector::zeros(horizon * nx),
            hessian: DMatrix::zeros(nv, nv),
            gradient: DVector::zeros(nv),
            block: DMatrix::zeros(nx, na),
            next_block: DMatrix::zeros(nx, na),
            p,
            constraints,
            rhs: vec![0.0; 2 * nv],
            cones: [NonnegativeConeT(2 * nv)],
            settings,
            step: vec![0.0; nv],
        }
    }

    /// Builds `Γ`, `H` and `g` about the nominal trajectory.
    #[allow(clippy::too_many_arguments)]
    fn linearise(
        &mut self,
        plant: &dyn Plant,
        cost: &Cost,
        theta: &[f64],
        states: &[f64],
        inputs: &[f64],
        nx: usize,
        na: usize,
    ) {
        let horizon = self.fx.len();
        for t in 0..horizon {
            plant.dynamics_jacobians(
                &states[t * nx..(t + 1) * nx],
                theta,
                &inputs[t * na..(t + 1) * na],
                &mut self.fx[t],
                &mut self.ftheta,
                &mut self.fa[t],
            );
        }
        // Column block j: ∂x̄_{k+1}/∂ā_j = A_k ⋯ A_{j+1} B_j for k ≥ j, zero above.
        self.gamma.fill(0.0);
        for j in 0..horizon {
            self.block.copy_from(&self.fa[j]);
            for k in j..horizon {
                if k > j {
                    self.next_block.gemm(1.0, &self.fx[k], &self.block, 0.0);
                    std::mem::swap(&mut self.block, &mut self.next_block);
                }
                self.gamma
                    .view_mut((k * nx, j * na), (nx, na))
                    .copy_from(&self.block);
            }
        }
        for k in 0..horizon {
            let weight = if k + 1 == horizon {
                &cost.terminal_weight
            } else {
                &cost.state_weight
            };
            let x = &states[(k + 1) * nx..(k + 2) * nx];
            for i in 0..nx {
                let row = k * nx + i;
                self.weighted_deviation[row] = weight[i] * (x[i] - cost.goal[i]);
                for c in 0..self.gamma.ncols() {
                    self.weighted_gamma[(row, c)] = weight[i] * self.gamma[(row, c)];
                }
            }
        }
        self.hessian
            .gemm_tr(1.0, &self.gamma, &self.weighted_gamma, 0.0);
        self.gradient
            .gemv_tr(1.0, &self.gamma, &self.weighted_deviation, 0.0);
        for (v, a) in inputs.iter().enumerate() {
            let r = cost.input_weight[v % na];
            self.hessian[(v, v)] += r;
            self.gradient[v] += r * a;
        }
    }

    /// Solves for `δa` into `self.step`.
    fn solve(&mut self, inputs: &[f64], bounds: &Bounds) -> Result<(), MpcError> {
        let nv = self.step.len();
        let na = bounds.lower.len();
        // On diverging aircraft seeds g reaches 1e12 beside R = 1; the minimiser is unchanged by
        // a common scale, and clarabel's equilibration alone then misreads the QP as infeasible.
        let scale = self.hessian.amax().max(self.gradient.amax());
        let mut k = 0;
        for j in 0..nv {
            for i in 0..=j {
                // Symmetrise against rounding in the product Γᵀ Q̄ Γ.
                self.p.nzval[k] = 0.5 * (self.hessian[(i, j)] + self.hessian[(j, i)]) / scale;
                k += 1;
            }
        }
        self.gradient /= scale;
        for (v, a) in inputs.iter().enumerate() {
            self.rhs[v] = bounds.upper[v % na] - a;
            self.rhs[nv + v] = a - bounds.lower[v % na];
        }
        let mut solver = DefaultSolver::new(
            &self.p,
            self.gradient.as_slice(),
            &self.constraints,
            &self.rhs,
            &self.cones,
            self.settings.clone(),
        )
        .map_err(|e| MpcError::Setup(e.to_string()))?;
        solver.solve();
        let status = solver.solution.status;
        match status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                self.step.copy_from_slice(&solver.solution.x);
                Ok(())
            }
            SolverStatus::PrimalInfeasible
            | SolverStatus::AlmostPrimalInfeasible
            | SolverStatus::DualInfeasible
            | SolverStatus::AlmostDualInfeasible => Err(MpcError::Infeasible(status)),
            _ => Err(MpcError::SolverFailed(status)),
        }
    }
}

impl Planner for Mpc {
    fn plan(
        &mut self,
        belief: &Belief,
        _step: usize,
        _rng: &mut dyn RngCore,
    ) -> Result<Plan, PlanError> {
        if !belief.is_finite() {
            return Err(PlanError::NonFinite("the belief is not finite".into()));
        }
        self.last_error = None;
        self.warm_start();
        self.states[..self.nx].copy_from_slice(belief.state_mean().as_slice());
        self.theta.copy_from_slice(belief.theta_mean().as_slice());
        let (termination, iterations) = self.optimise();
        self.has_plan = true;
        let action = DVector::from_column_slice(&self.inputs[..self.na]);
        Ok(Plan {
            action,
            report: PlanReport {
                termination,
                iterations,
                predicted: Some(self.predicted()),
            },
        })
    }
}
