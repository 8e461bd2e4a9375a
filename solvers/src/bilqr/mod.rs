//! BiLQR (Platt et al. 2010, adapted as in the paper's Algorithm 1): receding-horizon iLQR on the
//! belief dynamics `b' = F(b, a)`. Unlike the reference: exact Jacobians of `F`, a Levenberg
//! regularised backward pass gated by Cholesky, box-constrained inputs by projected Newton, a
//! line search that accepts only a real decrease and also tries the step its measured curvature
//! suggests, warm starts from the previous step's shifted plan, and a typed termination reason.
//! Iterations do not allocate.

mod belief_dynamics;
mod covariance_map;
mod objective;

use std::sync::Arc;

use domains::{Bounds, Plant};
use faer::linalg::matmul::triangular::BlockStructure::{Rectangular, TriangularUpper};
use nalgebra::{DMatrix, DVector};
use rand::RngCore;

pub use belief_dynamics::{BeliefDynamics, BeliefStep, VechLayout};

use crate::box_qp::BoxQp;
use crate::dense::{add_product, set_block_product, set_product, transpose_into, view, view_mut};
use crate::{
    Belief, BilqrSettings, Cost, Plan, PlanError, PlanReport, Planner, PredictedHorizon,
    Termination,
};
use covariance_map::CovarianceMapProduct;
use objective::{Derivatives, Objective};

/// A nominal belief trajectory with its inputs, the EKF steps between its beliefs, and its cost.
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

/// The iLQR state of one planner: nominal, candidate and spare trajectories, linearisations,
/// gains and backward-pass buffers, all sized once.
pub struct Bilqr {
    plant: Arc<dyn Plant>,
    settings: BilqrSettings,
    bounds: Bounds,
    dynamics: BeliefDynamics,
    objective: Objective,
    nominal: Trajectory,
    candidate: Trajectory,
    /// Keeps the accepted step safe while the line search rolls out a refined one over the
    /// candidate.
    spare: Trajectory,
    has_warm_start: bool,
    /// Nominal cost after the rollout and after each accepted step of the last plan.
    cost_history: Vec<f64>,
    a_tilde: Vec<DMatrix<f64>>,
    b_tilde: Vec<DMatrix<f64>>,
    feedforward: Vec<DVector<f64>>,
    feedback: Vec<DMatrix<f64>>,
    derivatives: Derivatives,
    box_qp: BoxQp,
    v_b: DVector<f64>,
    v_bb: DMatrix<f64>,
    q_b: DVector<f64>,
    q_a: DVector<f64>,
    /// Only the upper triangle is kept: `V_bb` is built from it.
    q_bb: DMatrix<f64>,
    q_ab: DMatrix<f64>,
    q_aa: DMatrix<f64>,
    q_aa_reg: DMatrix<f64>,
    va: DMatrix<f64>,
    covariance_map: CovarianceMapProduct,
    vb: DMatrix<f64>,
    kq: DMatrix<f64>,
    lower: DVector<f64>,
    upper: DVector<f64>,
    deviation: DVector<f64>,
    q_aa_k: DVector<f64>,
    low_rank: LowRankUpdate,
}

impl Bilqr {
    pub fn new(plant: Arc<dyn Plant>, cost: Cost, settings: BilqrSettings) -> Self {
        let spec = plant.spec();
        let (d, horizon) = (spec.dims, settings.horizon);
        let dynamics = BeliefDynamics::new(plant.as_ref());
        let (nb, na) = (dynamics.belief_len(), d.na);
        Self {
            bounds: spec.bounds.clone(),
            objective: Objective::new(cost, d.n(), d.nx),
            nominal: Trajectory::new(plant.as_ref(), horizon, nb, na),
            candidate: Trajectory::new(plant.as_ref(), horizon, nb, na),
            spare: Trajectory::new(plant.as_ref(), horizon, nb, na),
            has_warm_start: false,
            cost_history: Vec::with_capacity(settings.max_iterations + 1),
            a_tilde: vec![DMatrix::zeros(nb, nb); horizon],
            b_tilde: vec![DMatrix::zeros(nb, na); horizon],
            feedforward: vec![DVector::zeros(na); horizon],
            feedback: vec![DMatrix::zeros(na, nb); horizon],
            derivatives: Derivatives::new(nb, na),
            box_qp: BoxQp::new(na, nb),
            v_b: DVector::zeros(nb),
            v_bb: DMatrix::zeros(nb, nb),
            q_b: DVector::zeros(nb),
            q_a: DVector::zeros(na),
            q_bb: DMatrix::zeros(nb, nb),
            q_ab: DMatrix::zeros(na, nb),
            q_aa: DMatrix::zeros(na, na),
            q_aa_reg: DMatrix::zeros(na, na),
            va: DMatrix::zeros(nb, nb),
            covariance_map: CovarianceMapProduct::new(d.n()),
            vb: DMatrix::zeros(nb, na),
            kq: DMatrix::zeros(na, nb),
            lower: DVector::zeros(na),
            upper: DVector::zeros(na),
            deviation: DVector::zeros(nb),
            q_aa_k: DVector::zeros(na),
            low_rank: LowRankUpdate::new(nb, na),
            dynamics,
            plant,
            settings,
        }
    }

    /// The belief vector `[μ, vech(Σ)]` of a belief.
    pub fn belief_vector(&self, belief: &Belief) -> DVector<f64> {
        let n = self.dynamics.n();
        let mut b = DVector::zeros(self.dynamics.belief_len());
        b.rows_mut(0, n).copy_from(&belief.mean);
        self.dynamics
            .layout()
            .pack(&belief.cov, &mut b.as_mut_slice()[n..]);
        b
    }

    /// The nominal inputs of the last plan, for tests and recordings.
    pub fn planned_actions(&self) -> &[DVector<f64>] {
        &self.nominal.actions
    }

    /// Nominal cost after the rollout and after each accepted step of the last plan.
    pub fn cost_history(&self) -> &[f64] {
        &self.cost_history
    }

    /// Optimises the plan from belief vector `b0`; returns the termination and iterations.
    pub fn optimise(&mut self, b0: &DVector<f64>) -> Result<(Termination, usize), PlanError> {
        if !self.prepare_nominal(b0) {
            return Ok((Termination::NonFiniteNominal, 0));
        }
        self.cost_history.clear();
        self.cost_history.push(self.nominal.cost);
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
            let Some(predicted) = self.backward_pass(levenberg.mu) else {
                if !levenberg.raise() {
                    break Termination::RegularisationExhausted;
                }
                continue;
            };
            let largest_step = self
                .feedforward
                .iter()
                .map(|k| k.amax())
                .fold(0.0, f64::max);
            if largest_step < self.settings.tolerance {
                break Termination::Converged;
            }
            match self.line_search(predicted) {
                Some((change, alpha)) => {
                    linearised = false;
                    self.cost_history.push(self.nominal.cost);
                    if alpha < self.settings.short_step {
                        levenberg.raise_at_most_to_cap();
                    } else {
                        levenberg.lower();
                    }
                    if change < self.settings.tolerance {
                        break Termination::Converged;
                    }
                }
                None => {
                    if !levenberg.raise() {
                        break Termination::LineSearchFailed;
                    }
                }
            }
        };
        Ok((termination, iterations))
    }

    /// Shifts the previous plan by one step (or starts from zero inputs), then rolls it out;
    /// false if not even zero inputs give a finite nominal.
    fn prepare_nominal(&mut self, b0: &DVector<f64>) -> bool {
        let actions = &mut self.nominal.actions;
        if self.has_warm_start {
            actions.rotate_left(1);
            let last = actions.len() - 1;
            if last > 0 {
                let (head, tail) = actions.split_at_mut(last);
                tail[0].copy_from(&head[last - 1]);
            }
        } else {
            for a in actions.iter_mut() {
                a.fill(0.0);
                self.bounds.clamp(a);
            }
        }
        self.nominal.beliefs[0].copy_from(b0);
        if self.rollout_nominal() {
            return true;
        }
        // A warm start that leads to a non-finite belief is dropped for zero inputs.
        for a in self.nominal.actions.iter_mut() {
            a.fill(0.0);
            self.bounds.clamp(a);
        }
        self.rollout_nominal()
    }

    fn rollout_nominal(&mut self) -> bool {
        let plant = self.plant.as_ref();
        let t = &mut self.nominal;
        let mut cost = 0.0;
        for step in 0..t.actions.len() {
            let (done, rest) = t.beliefs.split_at_mut(step + 1);
            if self
                .dynamics
                .step(
                    plant,
                    &mut t.steps[step],
                    &done[step],
                    t.actions[step].as_slice(),
                    &mut rest[0],
                )
                .is_err()
            {
                return false;
            }
            cost += self
                .objective
                .stage(&done[step], t.actions[step].as_slice());
        }
        cost += self.objective.terminal(&t.beliefs[t.actions.len()]);
        t.cost = cost;
        cost.is_finite()
    }

    fn linearise_nominal(&mut self) {
        let plant = self.plant.as_ref();
        let t = &self.nominal;
        for step in 0..t.actions.len() {
            self.dynamics.linearize(
                plant,
                &t.steps[step],
                &t.beliefs[step],
                t.actions[step].as_slice(),
                &mut self.a_tilde[step],
                &mut self.b_tilde[step],
            );
        }
    }

    /// Gains `k_t`, `K_t` with regularisation `mu`; `None` if some `Q_aa + μI` is not positive
    /// definite on the free inputs. Returns the predicted decrease terms `(Σ kᵀQ_a, Σ ½kᵀQ_aa k)`.
    fn backward_pass(&mut self, mu: f64) -> Option<(f64, f64)> {
        let horizon = self.nominal.actions.len();
        self.objective
            .terminal_derivatives(&self.nominal.beliefs[horizon], &mut self.derivatives);
        self.v_b.copy_from(&self.derivatives.l_b);
        self.v_bb.fill(0.0);
        self.v_bb.set_diagonal(&self.derivatives.l_bb);
        let (mut linear, mut quadratic) = (0.0, 0.0);
        for t in (0..horizon).rev() {
            let (a_t, b_t) = (&self.a_tilde[t], &self.b_tilde[t]);
            let action = &self.nominal.actions[t];
            self.objective.stage_derivatives(
                &self.nominal.beliefs[t],
                action.as_slice(),
                &mut self.derivatives,
            );
            // Q-function of the belief-space Gauss–Newton model.
            self.q_b.copy_from(&self.derivatives.l_b);
            self.q_b.gemv_tr(1.0, a_t, &self.v_b, 1.0);
            self.q_a.copy_from(&self.derivatives.l_a);
            self.q_a.gemv_tr(1.0, b_t, &self.v_b, 1.0);
            belief_gauss_newton(
                &self.v_bb,
                a_t,
                &self.dynamics,
                &self.nominal.steps[t],
                &mut self.covariance_map,
                &mut self.va,
                &mut self.q_bb,
            );
            set_product(&mut self.vb, 1.0, view(&self.v_bb), view(b_t));
            for i in 0..self.q_bb.nrows() {
                self.q_bb[(i, i)] += self.derivatives.l_bb[i];
            }
            set_product(&mut self.q_ab, 1.0, view(b_t).transpose(), view(&self.va));
            set_product(&mut self.q_aa, 1.0, view(b_t).transpose(), view(&self.vb));
            for i in 0..self.q_aa.nrows() {
                self.q_aa[(i, i)] += self.derivatives.l_aa[i];
            }
            crate::ekf::symmetrise(&mut self.q_aa);
            self.q_aa_reg.copy_from(&self.q_aa);
            for i in 0..self.q_aa_reg.nrows() {
                self.q_aa_reg[(i, i)] += mu;
            }
            // Box-constrained feedforward from the previous iteration's as the start.
            self.lower.copy_from(&self.bounds.lower);
            self.lower -= action;
            self.upper.copy_from(&self.bounds.upper);
            self.upper -= action;
            let k = &mut self.feedforward[t];
            if self
                .box_qp
                .solve(&self.q_aa_reg, &self.q_a, &self.lower, &self.upper, k)
                .is_err()
            {
                return None;
            }
            self.box_qp.feedback(&self.q_ab, &mut self.feedback[t]);
            let (k, big_k) = (&self.feedforward[t], &self.feedback[t]);
            // Value update valid for any gains (Tassa et al. 2012, eq. 11).
            self.q_aa_k.gemv(1.0, &self.q_aa, k, 0.0);
            linear += k.dot(&self.q_a);
            quadratic += 0.5 * k.dot(&self.q_aa_k);
            self.v_b.copy_from(&self.q_b);
            self.v_b.gemv_tr(1.0, big_k, &self.q_aa_k, 1.0);
            self.v_b.gemv_tr(1.0, big_k, &self.q_a, 1.0);
            self.v_b.gemv_tr(1.0, &self.q_ab, k, 1.0);
            // V_bb = Q_bb + Kᵀ(Q_aa K + Q_ab) + Q_abᵀ K: rank-na terms, upper triangle mirrored
            // so V_bb is exactly symmetric.
            self.kq.copy_from(&self.q_ab);
            add_product(&mut self.kq, 1.0, view(&self.q_aa), view(big_k));
            self.low_rank
                .apply(&self.q_bb, big_k, &self.kq, &self.q_ab, &mut self.v_bb);
        }
        Some((linear, quadratic))
    }

    /// Tries steps from 1 until one passes the Armijo test, each next one at the minimiser of the
    /// parabola fitted to the last trial (kept within `backtrack_min` to `backtrack_max` of it;
    /// `backtrack_max` after a non-finite rollout). Then tries the fitted step of the accepted
    /// one too, makes the cheaper the nominal and returns its largest input change with the
    /// backtracked step size; `None` below `smallest_step`.
    fn line_search(&mut self, (linear, quadratic): (f64, f64)) -> Option<(f64, f64)> {
        let s = &self.settings;
        let (least, most, smallest) = (s.backtrack_min, s.backtrack_max, s.smallest_step);
        let (armijo, ratio, extrapolation) =
            (s.armijo, s.refine_outside_ratio, s.largest_extrapolation);
        let mut alpha = 1.0;
        while alpha >= smallest {
            if !self.rollout_candidate(alpha) {
                alpha *= most;
                continue;
            }
            let decrease = self.nominal.cost - self.candidate.cost;
            let predicted = -(alpha * linear + alpha * alpha * quadratic);
            let fitted = parabola_minimiser(linear, alpha, -decrease);
            if decrease > 0.0 && (predicted <= 0.0 || decrease >= armijo * predicted) {
                if let Some(refined) = fitted.filter(|f| worth_refining(*f, alpha, ratio)) {
                    self.try_refined_step(refined.min(extrapolation * alpha));
                }
                let change = largest_difference(&self.nominal.actions, &self.candidate.actions);
                std::mem::swap(&mut self.nominal, &mut self.candidate);
                return Some((change, alpha));
            }
            alpha = fitted.map_or(most * alpha, |f| f.max(least * alpha).min(most * alpha));
        }
        None
    }

    /// Rolls out step `alpha` and keeps it as the candidate only if it costs less.
    fn try_refined_step(&mut self, alpha: f64) {
        std::mem::swap(&mut self.candidate, &mut self.spare);
        if !self.rollout_candidate(alpha) || self.candidate.cost >= self.spare.cost {
            std::mem::swap(&mut self.candidate, &mut self.spare);
        }
    }

    /// `a_t = clamp(ā_t + α k_t + K_t (b̂_t − b̄_t))` through `F`; false if not finite.
    fn rollout_candidate(&mut self, alpha: f64) -> bool {
        let plant = self.plant.as_ref();
        let c = &mut self.candidate;
        c.beliefs[0].copy_from(&self.nominal.beliefs[0]);
        let mut cost = 0.0;
        for t in 0..c.actions.len() {
            self.deviation.copy_from(&c.beliefs[t]);
            self.deviation -= &self.nominal.beliefs[t];
            let a = &mut c.actions[t];
            a.copy_from(&self.nominal.actions[t]);
            a.axpy(alpha, &self.feedforward[t], 1.0);
            a.gemv(1.0, &self.feedback[t], &self.deviation, 1.0);
            self.bounds.clamp(a);
            let (done, rest) = c.beliefs.split_at_mut(t + 1);
            if self
                .dynamics
                .step(plant, &mut c.steps[t], &done[t], a.as_slice(), &mut rest[0])
                .is_err()
            {
                return false;
            }
            cost += self.objective.stage(&done[t], a.as_slice());
        }
        cost += self.objective.terminal(&c.beliefs[c.actions.len()]);
        c.cost = cost;
        cost.is_finite()
    }

    fn predicted_horizon(&self) -> PredictedHorizon {
        let n = self.dynamics.n();
        let nx = self.dynamics.nx();
        let layout = self.dynamics.layout();
        let theta_trace = |b: &DVector<f64>| -> f64 {
            layout
                .pairs()
                .iter()
                .zip(&b.as_slice()[n..])
                .filter(|((i, j), _)| i == j && *i >= nx)
                .map(|(_, v)| *v)
                .sum()
        };
        PredictedHorizon {
            means: self
                .nominal
                .beliefs
                .iter()
                .map(|b| b.rows(0, n).into_owned())
                .collect(),
            theta_traces: self.nominal.beliefs.iter().map(theta_trace).collect(),
        }
    }
}

/// Blocks of 16 or fewer covariance entries (m = n(n+1)/2, so n ≤ 5) are multiplied whole:
/// faer's triangular product copies blocks of 16 aside, and the two extra calls of the blocked
/// form cost more than Ã's zero block saves (cart-pole: 166M → 170M instructions over 31 plans).
const SMALLEST_BLOCKED_COVARIANCE: usize = 17;

/// Joint size from which `V_·Σ Dσ` (`Dσ = Ã_ΣΣ`) goes through `G` (`covariance_map`): `2n³`
/// multiply-adds per row against `m²`. One iteration on the synthetic bilinear plant, dense →
/// through `G`: n = 12: 1.5 → 1.8 ms, 16: 5.0 → 5.3 ms, 20: 16.3 → 15.3 ms, 28: 87 → 71 ms, 44:
/// 1135 → 739 ms. The same for the triangular `Dσᵀ (V Ã)_ΣΣ`, which reads `(V Ã)_ΣΣ` across its
/// rows, measured no faster up to n = 36 and 7% faster at 44, so it stays a product.
const SMALLEST_MAPPED_ROWS: usize = 20;

/// The upper triangle of `Q_bb = Ãᵀ V Ã`, with `va = V Ã`. At belief sizes where it pays, without
/// the products by Ã's zero block (`∂μ'/∂Σ = 0`), with `Ã_ΣΣᵀ (V Ã)_ΣΣ` triangular and, larger
/// still, `V_·Σ Ã_ΣΣ` through `G`: `V Ã = [V Ã_·μ, V_·Σ Ã_ΣΣ]`,
/// `Q_bb = [Ã_·μᵀ (V Ã); Ã_ΣΣᵀ (V Ã)_ΣΣ]`. The first two are two thirds of the operations at the
/// aircraft's size (581M → 486M instructions over 31 plans).
fn belief_gauss_newton(
    v: &DMatrix<f64>,
    a_tilde: &DMatrix<f64>,
    dynamics: &BeliefDynamics,
    step: &BeliefStep,
    covariance_map: &mut CovarianceMapProduct,
    va: &mut DMatrix<f64>,
    q_bb: &mut DMatrix<f64>,
) {
    let (n, m) = (dynamics.n(), dynamics.layout().len());
    let (v, a_tilde) = (view(v), view(a_tilde));
    let (mut va, mut q) = (view_mut(va), view_mut(q_bb));
    if m < SMALLEST_BLOCKED_COVARIANCE {
        set_block_product(va.as_mut(), Rectangular, v, a_tilde);
        set_block_product(q, Rectangular, a_tilde.transpose(), va.as_ref());
        return;
    }
    let (a_mean, a_cov) = (a_tilde.subcols(0, n), a_tilde.submatrix(n, n, m, m));
    set_block_product(va.as_mut().subcols_mut(0, n), Rectangular, v, a_mean);
    if n >= SMALLEST_MAPPED_ROWS {
        let (source, out) = (v.subcols(n, m), va.as_mut().subcols_mut(n, m));
        covariance_map.apply(dynamics.layout(), step, source, out);
    } else {
        let va_cov = va.as_mut().subcols_mut(n, m);
        set_block_product(va_cov, Rectangular, v.subcols(n, m), a_cov);
    }
    let q_mean = q.as_mut().subrows_mut(0, n);
    set_block_product(q_mean, Rectangular, a_mean.transpose(), va.as_ref());
    let (q_cov, va_cov) = (
        q.submatrix_mut(n, n, m, m),
        va.as_ref().submatrix(n, n, m, m),
    );
    set_block_product(q_cov, TriangularUpper, a_cov.transpose(), va_cov);
}

/// The backward pass's update of `V_bb` by rank-na terms, with its buffers sized once.
struct LowRankUpdate {
    x_t: DMatrix<f64>,
    z_t: DMatrix<f64>,
    /// The two sums of one column, nb each.
    sums: Vec<f64>,
}

impl LowRankUpdate {
    fn new(nb: usize, na: usize) -> Self {
        Self {
            x_t: DMatrix::zeros(nb, na),
            z_t: DMatrix::zeros(nb, na),
            sums: vec![0.0; 2 * nb],
        }
    }

    /// `out = base + Xᵀ Y + Zᵀ X` for thin `X`, `Y`, `Z` (na×nb), computed on the upper
    /// triangle and mirrored. `X` and `Z` are read transposed, so that, column by column, the two
    /// rank-na sums run over contiguous rows with the input index outermost.
    fn apply(
        &mut self,
        base: &DMatrix<f64>,
        x: &DMatrix<f64>,
        y: &DMatrix<f64>,
        z: &DMatrix<f64>,
        out: &mut DMatrix<f64>,
    ) {
        let (rank, nb) = x.shape();
        transpose_into(&mut self.x_t, x);
        transpose_into(&mut self.z_t, z);
        let (xs, ys) = (x.as_slice(), y.as_slice());
        let (x_t, z_t) = (self.x_t.as_slice(), self.z_t.as_slice());
        let (base, out) = (base.as_slice(), out.as_mut_slice());
        let (xy, zx) = self.sums.split_at_mut(nb);
        for j in 0..nb {
            let (xy, zx) = (&mut xy[..=j], &mut zx[..=j]);
            xy.fill(0.0);
            zx.fill(0.0);
            for r in 0..rank {
                let (y_rj, x_rj) = (ys[j * rank + r], xs[j * rank + r]);
                let (x_r, z_r) = (&x_t[r * nb..=r * nb + j], &z_t[r * nb..=r * nb + j]);
                let rows = x_r.iter().zip(z_r);
                for ((a, b), (x_ri, z_ri)) in xy.iter_mut().zip(zx.iter_mut()).zip(rows) {
                    *a += x_ri * y_rj;
                    *b += z_ri * x_rj;
                }
            }
            for (i, (a, b)) in xy.iter().zip(zx.iter()).enumerate() {
                let v = base[j * nb + i] + a + b;
                out[j * nb + i] = v;
                out[i * nb + j] = v;
            }
        }
    }
}

/// The minimiser of the parabola through the cost at step 0 with slope `linear` (the model's
/// slope, exact when no input bound is active and μ = 0) and the measured `cost_change` at step
/// `alpha`; infinite if that parabola is not convex, `None` unless `linear` is a finite descent
/// slope.
fn parabola_minimiser(linear: f64, alpha: f64, cost_change: f64) -> Option<f64> {
    if !(linear < 0.0 && linear.is_finite()) {
        return None;
    }
    let curvature = (cost_change - linear * alpha) / (alpha * alpha);
    Some(if curvature > 0.0 {
        -linear / (2.0 * curvature)
    } else {
        f64::INFINITY
    })
}

/// The largest change of any input between two input sequences.
fn largest_difference(old: &[DVector<f64>], new: &[DVector<f64>]) -> f64 {
    old.iter()
        .zip(new)
        .flat_map(|(o, n)| o.iter().zip(n.iter()).map(|(a, b)| (a - b).abs()))
        .fold(0.0, f64::max)
}

/// Whether the fitted step lies outside `[ratio α, α / ratio]` and so is worth a rollout. The
/// Gauss–Newton model misjudges the curvature of the belief cost consistently along a plan's
/// step (cart-pole SysID: realised over predicted decrease 1.54 for ten iterations in a row, or
/// 0.2 with the step overshooting), and without the fitted step those plans converge linearly.
fn worth_refining(fitted: f64, alpha: f64, ratio: f64) -> bool {
    !(ratio * alpha..=alpha / ratio).contains(&fitted)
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
        let (termination, iterations) = self.optimise(&b0)?;
        self.has_warm_start = true;
        let action = self.nominal.actions[0].clone();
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
    use super::{Levenberg, parabola_minimiser};
    use crate::BilqrSettings;

    #[test]
    fn parabola_minimiser_finds_the_vertex_from_any_trial_step() {
        // φ(α) = 3 − 2α + 0.4α², vertex at 2.5.
        let change = |alpha: f64| -2.0 * alpha + 0.4 * alpha * alpha;
        for alpha in [0.1, 1.0, 2.5, 4.0] {
            let fitted = parabola_minimiser(-2.0, alpha, change(alpha)).unwrap();
            assert!((fitted - 2.5).abs() < 1e-12, "from {alpha}: {fitted}");
        }
        assert_eq!(parabola_minimiser(-2.0, 1.0, -2.5), Some(f64::INFINITY));
        assert_eq!(parabola_minimiser(0.5, 1.0, 0.1), None);
        assert_eq!(parabola_minimiser(0.0, 1.0, 0.1), None);
        assert_eq!(parabola_minimiser(f64::NEG_INFINITY, 1.0, 0.1), None);
        assert_eq!(parabola_minimiser(f64::NAN, 1.0, 0.1), None);
    }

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
