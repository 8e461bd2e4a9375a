//! Shared by the solvers' tests: a rollout with the harness's structure (truth from the prior,
//! separate noise streams per seed), the catalogue's plants, a linear test plant, and references
//! written independently of `solvers`: the belief dynamics and a plan's belief cost in textbook
//! form, and the condensed LQ problem of a linear plant with its box-constrained minimiser
//! certified by the KKT conditions. The costs are `Cost::sysid` and `Cost::miac`.

#![allow(dead_code)]

use std::sync::Arc;

use domains::{
    Bounds, Dims, Domain, Gaussian, LinearPlant, Observability, Plant, PlantSpec, build_plant,
    sample_gaussian,
};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use solvers::{Belief, Cost, Estimator, EstimatorError, Planner};

/// One seed's independent streams: truth, process noise, observation noise, planner.
pub fn streams(seed: u64) -> [ChaCha8Rng; 4] {
    std::array::from_fn(|k| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(k as u64);
        rng
    })
}

pub struct Outcome {
    pub theta_true: DVector<f64>,
    pub belief: Belief,
    pub actions: Vec<DVector<f64>>,
    /// Fraction of steps whose next true state meets the plant's MIAC objective.
    pub success: f64,
    /// Mean realised stage cost on the true states.
    pub cost: f64,
    /// Summed over the steps: BiLQR's iterations, MPC's QP solves.
    pub planner_iterations: usize,
    /// Largest `|x|` of the true states (docs/spec.md §1 counts seeds past 1e6 as diverged).
    pub max_abs_state: f64,
    /// The estimator's typed failure, which ends the rollout as it ends a harness seed.
    pub failure: Option<(usize, EstimatorError)>,
}

/// Runs `steps` steps of plan → true step with noise → observation → estimator update. The
/// harness's rollout (`harness::rollout`) sits above `solvers` and cannot serve its tests, so
/// they keep one loop of their own, [`rollout_observed`], here without an observer.
pub fn rollout(
    plant: &dyn Plant,
    planner: &mut dyn Planner,
    estimator: &mut dyn Estimator,
    cost: &Cost,
    seed: u64,
    steps: usize,
) -> Outcome {
    rollout_observed(
        plant,
        planner,
        estimator,
        cost,
        seed,
        steps,
        &mut |_, _, _| {},
    )
}

/// [`rollout`], calling `on_update(t, x, estimator)` after each successful estimator update with
/// the true state `x` the update's observation was drawn from.
pub fn rollout_observed(
    plant: &dyn Plant,
    planner: &mut dyn Planner,
    estimator: &mut dyn Estimator,
    cost: &Cost,
    seed: u64,
    steps: usize,
    on_update: &mut dyn FnMut(usize, &DVector<f64>, &dyn Estimator),
) -> Outcome {
    let spec = plant.spec();
    let d = spec.dims;
    let [mut truth, mut process, mut observation, mut planning] = streams(seed);
    let (mut x, theta) = plant.sample_truth(&mut truth);
    let process_noise = Gaussian {
        mean: DVector::zeros(d.nx),
        cov: spec.process_noise.clone(),
    };
    let observation_noise = Gaussian {
        mean: DVector::zeros(d.ny),
        cov: spec.observation_noise.clone(),
    };
    let mut next = DVector::zeros(d.nx);
    let mut o = DVector::zeros(d.ny);
    let (mut successes, mut total_cost, mut planner_iterations) = (0, 0.0, 0);
    let mut actions = Vec::with_capacity(steps);
    let mut failure = None;
    let mut max_abs_state = x.amax();
    for t in 0..steps {
        let plan = planner
            .plan(estimator.belief(), t, &mut planning)
            .unwrap_or_else(|e| panic!("seed {seed} step {t}: {e}"));
        let a = plan.action;
        planner_iterations += plan.report.iterations;
        total_cost += cost.stage(x.as_slice(), a.as_slice());
        plant.step(
            x.as_slice(),
            theta.as_slice(),
            a.as_slice(),
            next.as_mut_slice(),
        );
        x = &next + sample_gaussian(&process_noise, &mut process);
        plant.observe(x.as_slice(), o.as_mut_slice());
        o += sample_gaussian(&observation_noise, &mut observation);
        successes += usize::from(plant.success(x.as_slice()));
        max_abs_state = max_abs_state.max(x.amax());
        actions.push(a);
        if let Err(e) = estimator.update(&actions[t], &o) {
            failure = Some((t, e));
            break;
        }
        on_update(t, &x, &*estimator);
    }
    Outcome {
        theta_true: theta,
        belief: estimator.belief().clone(),
        actions,
        success: successes as f64 / steps as f64,
        cost: total_cost / steps as f64,
        planner_iterations,
        max_abs_state,
        failure,
    }
}

/// The five plants of the catalogue (docs/spec.md §2) with their domains: each domain with each
/// observability it has.
pub fn catalogue_plants() -> Vec<(Domain, Arc<dyn Plant>)> {
    [Domain::Cartpole, Domain::CartpoleUpright, Domain::Aircraft]
        .into_iter()
        .flat_map(|d| {
            [Observability::Full, Observability::Partial]
                .into_iter()
                .filter_map(move |o| build_plant(d, o).ok().map(|p| (d, Arc::from(p))))
        })
        .collect()
}

pub fn mean(values: impl IntoIterator<Item = f64>) -> f64 {
    let (sum, n) = values
        .into_iter()
        .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    sum / n as f64
}

/// The mean and its standard error `sd/√n` (docs/spec.md §5).
pub fn mean_and_standard_error(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let m = mean(values.iter().copied());
    let variance = values.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (n - 1.0);
    (m, (variance / n).sqrt())
}

pub fn random_matrix(rng: &mut ChaCha8Rng, rows: usize, cols: usize, scale: f64) -> DMatrix<f64> {
    DMatrix::from_fn(rows, cols, |_, _| {
        scale * rng.sample::<f64, _>(StandardNormal)
    })
}

pub fn spd(rng: &mut ChaCha8Rng, n: usize) -> DMatrix<f64> {
    let m = random_matrix(rng, n, n, 0.5);
    &m * m.transpose() + DMatrix::identity(n, n) * 0.1
}

/// The matrices of a linear test plant `x' = F_x x + F_θ θ + F_a a`, `o = C x + v`.
pub struct LinearModel {
    pub fx: DMatrix<f64>,
    pub ftheta: DMatrix<f64>,
    pub fa: DMatrix<f64>,
    pub c: DMatrix<f64>,
}

/// A random linear plant with 3 states, 2 parameters, 2 inputs and full observation `C = I`.
/// The prior has no state–parameter cross-covariance and `W_θ = 0`.
pub fn linear_plant(rng: &mut ChaCha8Rng, bound: f64) -> (Arc<LinearPlant>, LinearModel) {
    let dims = Dims {
        nx: 3,
        ntheta: 2,
        na: 2,
        ny: 3,
    };
    let mut prior_cov = DMatrix::zeros(5, 5);
    prior_cov.view_mut((0, 0), (3, 3)).copy_from(&spd(rng, 3));
    prior_cov.view_mut((3, 3), (2, 2)).copy_from(&spd(rng, 2));
    let spec = PlantSpec {
        name: "linear".into(),
        dims,
        prior: Gaussian {
            mean: DVector::from_fn(5, |i, _| 0.3 * i as f64 - 0.5),
            cov: prior_cov,
        },
        process_noise: spd(rng, 3),
        parameter_noise: DMatrix::zeros(2, 2),
        observation_noise: spd(rng, 3),
        bounds: Bounds::symmetric(bound, 2),
        episode_length: 30,
        time_step: 1.0,
        goal: DVector::zeros(3),
    };
    let model = LinearModel {
        fx: random_matrix(rng, 3, 3, 0.4) + DMatrix::identity(3, 3) * 0.9,
        ftheta: random_matrix(rng, 3, 2, 0.3),
        fa: random_matrix(rng, 3, 2, 0.5),
        c: DMatrix::identity(3, 3),
    };
    let plant = LinearPlant::new(
        spec,
        model.fx.clone(),
        model.ftheta.clone(),
        model.fa.clone(),
        model.c.clone(),
    );
    (Arc::new(plant), model)
}

/// One transition of the belief dynamics in textbook form (docs/spec.md §4 "BiLQR"): the mean
/// through `f̄`, the covariance through the EKF predict and the Joseph update with the
/// maximum-likelihood observation, from the plant's Jacobians alone and written independently of
/// `solvers`' buffers.
pub fn reference_belief_step(
    plant: &dyn Plant,
    mean: &DVector<f64>,
    cov: &DMatrix<f64>,
    a: &[f64],
) -> (DVector<f64>, DMatrix<f64>) {
    let spec = plant.spec();
    let d = spec.dims;
    let (nx, n) = (d.nx, d.n());
    let (x, theta) = mean.as_slice().split_at(nx);
    let mut next = mean.clone();
    plant.step(x, theta, a, &mut next.as_mut_slice()[..nx]);
    let (mut fx, mut ftheta, mut fa) = (
        DMatrix::zeros(nx, nx),
        DMatrix::zeros(nx, d.ntheta),
        DMatrix::zeros(nx, d.na),
    );
    plant.dynamics_jacobians(x, theta, a, &mut fx, &mut ftheta, &mut fa);
    let mut jacobian = DMatrix::identity(n, n);
    jacobian.view_mut((0, 0), (nx, nx)).copy_from(&fx);
    jacobian
        .view_mut((0, nx), (nx, d.ntheta))
        .copy_from(&ftheta);
    let predicted = &jacobian * cov * jacobian.transpose() + spec.joint_process_noise();
    let mut gx = DMatrix::zeros(d.ny, nx);
    plant.observation_jacobian(&next.as_slice()[..nx], &mut gx);
    let mut c = DMatrix::zeros(d.ny, n);
    c.view_mut((0, 0), (d.ny, nx)).copy_from(&gx);
    let v = &spec.observation_noise;
    let s = &c * &predicted * c.transpose() + v;
    let gain = &predicted * c.transpose() * s.cholesky().expect("S ≻ 0").inverse();
    let l = DMatrix::identity(n, n) - &gain * &c;
    let posterior = &l * &predicted * l.transpose() + &gain * v * gain.transpose();
    (next, posterior)
}

/// The belief-space cost of `actions` from `belief` (docs/spec.md §3): stage costs on the predicted
/// means and inputs, the terminal mean cost, and `Cost::uncertainty` of the final covariance as a
/// full matrix. Infinite where logdet meets a Σθθ that is not positive definite.
pub fn reference_plan_cost(
    plant: &dyn Plant,
    cost: &Cost,
    belief: &Belief,
    actions: &[DVector<f64>],
) -> f64 {
    let nx = plant.spec().dims.nx;
    let (mut mean, mut cov) = (belief.mean.clone(), belief.cov.clone());
    let mut total = 0.0;
    for a in actions {
        total += cost.stage(&mean.as_slice()[..nx], a.as_slice());
        (mean, cov) = reference_belief_step(plant, &mean, &cov, a.as_slice());
    }
    total += cost.terminal_state(&mean.as_slice()[..nx]);
    total + cost.uncertainty(&cov, nx).unwrap_or(f64::INFINITY)
}

/// The control problem of a linear plant over `horizon` steps from `x0` with the parameters
/// held at `theta`, condensed onto the stacked inputs `u = [a₀; …; a_{N−1}]`: the stacked states
/// `[x₁; …; x_N]` are `free + Γ u`, and the task's cost is `2 (½ uᵀ H u + gᵀ u)` plus a constant.
pub struct CondensedLq {
    pub sensitivity: DMatrix<f64>,
    pub free: DVector<f64>,
    pub hessian: DMatrix<f64>,
    pub gradient: DVector<f64>,
    pub nx: usize,
    pub na: usize,
}

impl CondensedLq {
    pub fn new(
        model: &LinearModel,
        cost: &Cost,
        horizon: usize,
        x0: &[f64],
        theta: &[f64],
    ) -> Self {
        let (nx, na) = model.fa.shape();
        let drift = &model.ftheta * DVector::from_column_slice(theta);
        let mut free = DVector::zeros(horizon * nx);
        let mut x = DVector::from_column_slice(x0);
        for k in 0..horizon {
            x = &model.fx * &x + &drift;
            free.rows_mut(k * nx, nx).copy_from(&x);
        }
        // Block (k, j) of Γ is ∂x_{k+1}/∂a_j = F_x^{k−j} F_a for j ≤ k.
        let mut sensitivity = DMatrix::zeros(horizon * nx, horizon * na);
        let mut block = model.fa.clone();
        for lag in 0..horizon {
            for j in 0..horizon - lag {
                sensitivity
                    .view_mut(((j + lag) * nx, j * na), (nx, na))
                    .copy_from(&block);
            }
            block = &model.fx * block;
        }
        let weights = DVector::from_fn(horizon * nx, |row, _| {
            if row / nx + 1 == horizon {
                cost.terminal_weight[row % nx]
            } else {
                cost.state_weight[row % nx]
            }
        });
        let goal = DVector::from_fn(horizon * nx, |row, _| cost.goal[row % nx]);
        let weighted = DMatrix::from_diagonal(&weights) * &sensitivity;
        let input_weights = DVector::from_fn(horizon * na, |v, _| cost.input_weight[v % na]);
        let hessian = sensitivity.transpose() * &weighted + DMatrix::from_diagonal(&input_weights);
        let gradient = weighted.transpose() * (&free - goal);
        Self {
            sensitivity,
            free,
            hessian,
            gradient,
            nx,
            na,
        }
    }

    /// The stacked states `[x₁; …; x_N]` under the stacked inputs `u`.
    pub fn states(&self, u: &DVector<f64>) -> DVector<f64> {
        &self.free + &self.sensitivity * u
    }
}

/// The minimiser of `½ uᵀ H u + gᵀ u` on `−bound ≤ u ≤ bound` for positive definite `H`, and
/// which entries sit at a bound. Projected gradient finds the active set; one linear solve on the
/// free entries then gives the minimiser to rounding, and the KKT conditions certify it.
pub fn box_qp_reference(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    bound: f64,
) -> (DVector<f64>, Vec<bool>) {
    let nv = g.len();
    let step = 1.0 / h.clone().symmetric_eigen().eigenvalues.max();
    let mut u = DVector::zeros(nv);
    for iteration in 1..=1_000_000 {
        u = (&u - (h * &u + g) * step).map(|v| v.clamp(-bound, bound));
        if iteration % 100 != 0 {
            continue;
        }
        let active: Vec<bool> = u.iter().map(|v| v.abs() == bound).collect();
        if let Some(solution) = solve_on_free_set(h, g, bound, &u, &active) {
            return (solution, active);
        }
    }
    panic!("projected gradient did not settle on an active set");
}

/// `u` with its free entries solved exactly, if that satisfies the KKT conditions.
fn solve_on_free_set(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    bound: f64,
    u: &DVector<f64>,
    active: &[bool],
) -> Option<DVector<f64>> {
    let free: Vec<usize> = (0..u.len()).filter(|i| !active[*i]).collect();
    let mut solution = u.clone();
    if !free.is_empty() {
        let h_ff = h.select_rows(&free).select_columns(&free);
        let mut rhs = -(g + h * u).select_rows(&free);
        rhs += &h_ff * u.select_rows(&free);
        let u_f = h_ff.cholesky()?.solve(&rhs);
        for (slot, i) in free.iter().enumerate() {
            solution[*i] = u_f[slot];
        }
    }
    let gradient = h * &solution + g;
    let tolerance = 1e-10 * g.amax().max(1.0);
    let kkt = (0..u.len()).all(|i| {
        if !active[i] {
            solution[i].abs() <= bound && gradient[i].abs() <= tolerance
        } else if solution[i] > 0.0 {
            gradient[i] <= tolerance
        } else {
            gradient[i] >= -tolerance
        }
    });
    kkt.then_some(solution)
}
