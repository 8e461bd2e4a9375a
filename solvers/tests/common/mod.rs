//! Shared by the MPC, regression and BiLQR tests: a rollout with the harness's structure (truth
//! from the prior, separate noise streams per seed), the MIAC costs of SPEC §3 and a linear test
//! plant.

#![allow(dead_code)]

use std::sync::Arc;

use domains::{Bounds, Dims, Gaussian, LinearPlant, Plant, PlantSpec, sample_gaussian};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use solvers::{Belief, Cost, Estimator, EstimatorError, Planner, UncertaintyMeasure};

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
    /// Largest `|x|` of the true states (SPEC §1 counts seeds past 1e6 as diverged).
    pub max_abs_state: f64,
    /// The estimator's typed failure, which ends the rollout as it ends a harness seed.
    pub failure: Option<(usize, EstimatorError)>,
}

/// Runs `steps` steps of plan → true step with noise → observation → estimator update.
pub fn rollout(
    plant: &dyn Plant,
    planner: &mut dyn Planner,
    estimator: &mut dyn Estimator,
    cost: &Cost,
    seed: u64,
    steps: usize,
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

/// The MIAC costs of SPEC §3, goal from the plant.
pub fn miac_cost(plant: &dyn Plant) -> Cost {
    let diag = |v: &[f64]| DVector::from_row_slice(v);
    let goal = plant.spec().goal.clone();
    if plant.spec().name.starts_with("cartpole") {
        Cost {
            goal,
            state_weight: diag(&[1e-10, 0.1, 1e-10, 0.1]),
            input_weight: diag(&[0.05]),
            terminal_weight: diag(&[1e-4, 0.1, 1e-4, 0.1]),
            measure: UncertaintyMeasure::Quadratic,
            lambda_theta: 1.0,
            lambda_rest: 1e-4,
        }
    } else {
        Cost {
            goal,
            state_weight: diag(&[10.0, 50.0, 100.0, 10.0]),
            input_weight: diag(&[1.0, 10.0]),
            terminal_weight: diag(&[10.0, 50.0, 100.0, 10.0]),
            measure: UncertaintyMeasure::Quadratic,
            lambda_theta: 10.0,
            lambda_rest: 0.1,
        }
    }
}

pub fn mean(values: impl IntoIterator<Item = f64>) -> f64 {
    let (sum, n) = values
        .into_iter()
        .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    sum / n as f64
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
