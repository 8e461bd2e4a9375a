//! MPC against the finite-horizon LQR law and a brute-force QP on a linear plant, and inside its
//! bounds on every MIAC cell with the EKF, where it must balance the upright cart-pole better
//! than random inputs.

mod common;

use std::sync::Arc;

use common::{LinearModel, linear_plant, mean, miac_cost, rollout};
use domains::{Domain, LinearPlant, Observability, Plant, build_plant};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use solvers::{
    Belief, Cost, Ekf, Mpc, MpcSettings, Planner, RandomPlanner, Termination, UncertaintyMeasure,
};

const SEEDS: u64 = 150;

fn diagonal_cost(rng: &mut ChaCha8Rng) -> Cost {
    let mut positive = |n: usize| DVector::from_fn(n, |_, _| rng.random_range(0.2..2.0));
    Cost {
        goal: DVector::zeros(3),
        state_weight: positive(3),
        input_weight: positive(2),
        terminal_weight: positive(3),
        measure: UncertaintyMeasure::Quadratic,
        lambda_theta: 0.0,
        lambda_rest: 0.0,
    }
}

/// A belief at `x0` with `θ = 0`, so that the mean dynamics are linear without offset.
fn belief_at(plant: &LinearPlant, x0: &[f64]) -> Belief {
    let mut mean = DVector::zeros(5);
    mean.rows_mut(0, 3).copy_from_slice(x0);
    Belief::new(mean, plant.spec().prior.cov.clone(), 3)
}

/// First input of the finite-horizon LQR law by the Riccati recursion from `P_N = Q_N`.
fn lqr_first_action(model: &LinearModel, cost: &Cost, horizon: usize, x0: &[f64]) -> DVector<f64> {
    let (a, b) = (&model.fx, &model.fa);
    let q = DMatrix::from_diagonal(&cost.state_weight);
    let r = DMatrix::from_diagonal(&cost.input_weight);
    let mut p = DMatrix::from_diagonal(&cost.terminal_weight);
    let mut gain = DMatrix::zeros(2, 3);
    for _ in 0..horizon {
        let btp = b.transpose() * &p;
        gain = (&r + &btp * b).try_inverse().unwrap() * &btp * a;
        p = &q + a.transpose() * &p * a - a.transpose() * &p * b * &gain;
    }
    -gain * DVector::from_column_slice(x0)
}

/// The condensed QP over all inputs, built from matrix powers, solved by projected gradient.
fn projected_gradient_first_action(
    model: &LinearModel,
    cost: &Cost,
    horizon: usize,
    x0: &[f64],
    bound: f64,
) -> DVector<f64> {
    let (nx, na) = (3, 2);
    let nv = horizon * na;
    let mut sensitivity = DMatrix::zeros(horizon * nx, nv);
    let mut free = DVector::zeros(horizon * nx);
    let mut power = DMatrix::identity(nx, nx);
    let powers: Vec<DMatrix<f64>> = (0..=horizon)
        .map(|_| {
            let current = power.clone();
            power = &model.fx * &power;
            current
        })
        .collect();
    for k in 1..=horizon {
        free.rows_mut((k - 1) * nx, nx)
            .copy_from(&(&powers[k] * DVector::from_column_slice(x0)));
        for j in 0..k {
            sensitivity
                .view_mut(((k - 1) * nx, j * na), (nx, na))
                .copy_from(&(&powers[k - 1 - j] * &model.fa));
        }
    }
    let weights = DVector::from_fn(horizon * nx, |row, _| {
        if row / nx + 1 == horizon {
            cost.terminal_weight[row % nx]
        } else {
            cost.state_weight[row % nx]
        }
    });
    let weighted = DMatrix::from_diagonal(&weights);
    let hessian = sensitivity.transpose() * &weighted * &sensitivity
        + DMatrix::from_diagonal(&DVector::from_fn(nv, |v, _| cost.input_weight[v % na]));
    let gradient = sensitivity.transpose() * &weighted * &free;
    let lipschitz = hessian.clone().symmetric_eigen().eigenvalues.max();
    let mut a = DVector::zeros(nv);
    for _ in 0..2_000_000 {
        let next = (&a - (&hessian * &a + &gradient) / lipschitz).map(|v| v.clamp(-bound, bound));
        let moved = (&next - &a).amax();
        a = next;
        if moved < 1e-15 {
            break;
        }
    }
    a.rows(0, na).into_owned()
}

fn plan(mpc: &mut Mpc, belief: &Belief) -> solvers::Plan {
    mpc.plan(belief, 0, &mut ChaCha8Rng::seed_from_u64(0))
        .unwrap()
}

#[test]
fn mpc_matches_lqr_on_unconstrained_linear_plant() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (plant, model) = linear_plant(&mut rng, 1e3);
    let cost = diagonal_cost(&mut rng);
    let settings = MpcSettings::default();
    let mut mpc = Mpc::new(plant.clone(), cost.clone(), settings.clone());
    // The second state exercises the shifted warm start.
    for x0 in [[1.0, -2.0, 0.5], [-0.3, 0.8, 1.5]] {
        let planned = plan(&mut mpc, &belief_at(&plant, &x0));
        let lqr = lqr_first_action(&model, &cost, settings.horizon, &x0);
        let error = (&planned.action - &lqr).amax();
        assert!(
            error < 1e-6,
            "MPC {} vs LQR {lqr}: {error:e}",
            planned.action
        );
        assert_eq!(planned.report.termination, Termination::Converged);
    }
}

#[test]
fn mpc_matches_projected_gradient_qp_with_active_bounds() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let bound = 0.4;
    let (plant, model) = linear_plant(&mut rng, bound);
    let cost = diagonal_cost(&mut rng);
    let settings = MpcSettings::default();
    let x0 = [2.0, -3.0, 1.0];
    let unconstrained = lqr_first_action(&model, &cost, settings.horizon, &x0);
    assert!(
        unconstrained.amax() > bound,
        "bounds must be active: {unconstrained}"
    );
    let mut mpc = Mpc::new(plant.clone(), cost.clone(), settings.clone());
    let planned = plan(&mut mpc, &belief_at(&plant, &x0));
    let reference = projected_gradient_first_action(&model, &cost, settings.horizon, &x0, bound);
    let error = (&planned.action - &reference).amax();
    assert!(
        error < 1e-5,
        "MPC {} vs projected gradient {reference}: {error:e}",
        planned.action
    );
}

fn miac_plants() -> Vec<Arc<dyn Plant>> {
    [
        (Domain::Cartpole, Observability::Full),
        (Domain::Cartpole, Observability::Partial),
        (Domain::CartpoleUpright, Observability::Full),
        (Domain::Aircraft, Observability::Full),
        (Domain::Aircraft, Observability::Partial),
    ]
    .into_iter()
    .map(|(d, o)| Arc::from(build_plant(d, o).unwrap()))
    .collect()
}

fn ekf_rollout(plant: &Arc<dyn Plant>, planner: &mut dyn Planner, seed: u64) -> common::Outcome {
    let spec = plant.spec();
    let mut ekf = Ekf::new(plant.clone(), Belief::from_prior(&spec.prior, spec.dims.nx));
    let cost = miac_cost(plant.as_ref());
    rollout(
        plant.as_ref(),
        planner,
        &mut ekf,
        &cost,
        seed,
        spec.episode_length,
    )
}

fn mpc_rollout(plant: &Arc<dyn Plant>, seed: u64) -> common::Outcome {
    let cost = miac_cost(plant.as_ref());
    let mut mpc = Mpc::new(plant.clone(), cost, MpcSettings::default());
    ekf_rollout(plant, &mut mpc, seed)
}

#[test]
fn mpc_keeps_every_action_within_bounds_on_every_miac_cell() {
    for plant in miac_plants() {
        let bounds = &plant.spec().bounds;
        let mut failures = 0;
        for seed in 0..SEEDS {
            let outcome = mpc_rollout(&plant, seed);
            failures += usize::from(outcome.failure.is_some());
            for (t, a) in outcome.actions.iter().enumerate() {
                assert!(
                    bounds.contains(a),
                    "{} seed {seed} step {t}: {a} is outside the bounds",
                    plant.spec().name
                );
            }
        }
        println!(
            "{}: EKF failed in {failures} of {SEEDS} seeds",
            plant.spec().name
        );
    }
}

#[test]
fn mpc_with_ekf_balances_upright_cartpole_better_than_random() {
    let plant: Arc<dyn Plant> =
        Arc::from(build_plant(Domain::CartpoleUpright, Observability::Full).unwrap());
    let mpc = mean((0..SEEDS).map(|seed| mpc_rollout(&plant, seed).success));
    let random = mean((0..SEEDS).map(|seed| {
        let mut planner = RandomPlanner::new(plant.spec().bounds.clone());
        ekf_rollout(&plant, &mut planner, seed).success
    }));
    assert!(
        mpc > random,
        "success: MPC + EKF {mpc:.3}, Random + EKF {random:.3}"
    );
}
