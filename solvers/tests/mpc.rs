//! MPC against the finite-horizon LQR law and, over its whole plan, the reference box-constrained
//! QP on a linear plant; inside its bounds on every MIAC cell with the EKF, where it must balance
//! the upright cart-pole about as well as measured, far better than random inputs.

mod common;

use std::sync::Arc;

use common::{
    CondensedLq, LinearModel, box_qp_reference, catalogue_plants, linear_plant,
    mean_and_standard_error, rollout,
};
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

/// The whole plan, not only its first input: the predicted states and the inputs they imply
/// against the reference QP's, on a problem whose bounds hold well into the horizon, with the
/// SQP's termination. On a linear plant the first QP is the exact problem, so a second solve
/// finds nothing left to move.
#[test]
fn mpc_plan_matches_reference_qp_with_bounds_active_late_in_the_horizon() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    // Held at a bound through step 4, free after it (at 0.4 every input saturates).
    let bound = 2.5;
    let (plant, model) = linear_plant(&mut rng, bound);
    let cost = diagonal_cost(&mut rng);
    let settings = MpcSettings::default();
    let horizon = settings.horizon;
    let x0 = [2.0, -3.0, 1.0];
    let qp = CondensedLq::new(&model, &cost, horizon, &x0, &[0.0, 0.0]);
    let (reference, active) = box_qp_reference(&qp.hessian, &qp.gradient, bound);
    let active_steps: Vec<usize> = (0..horizon)
        .filter(|t| active[t * 2] || active[t * 2 + 1])
        .collect();
    assert!(
        active_steps.iter().any(|t| *t >= 3) && active.iter().any(|a| !a),
        "the test needs bounds active beyond step 2 and some free inputs: active at {active_steps:?}"
    );

    let mut mpc = Mpc::new(plant.clone(), cost.clone(), settings.clone());
    let planned = plan(&mut mpc, &belief_at(&plant, &x0));
    let means = planned.report.predicted.unwrap().means;
    assert_eq!(means.len(), horizon + 1);
    let states = DVector::from_iterator(
        horizon * 3,
        means[1..]
            .iter()
            .flat_map(|m| m.rows(0, 3).iter().copied().collect::<Vec<_>>()),
    );
    let reference_states = qp.states(&reference);
    let state_error = (&states - &reference_states).amax();
    assert!(
        state_error < 1e-6,
        "predicted states differ from the reference QP's by {state_error:e}"
    );
    // F_a has full column rank, so consecutive predicted states give the planned inputs.
    let pseudo_inverse =
        (model.fa.transpose() * &model.fa).try_inverse().unwrap() * model.fa.transpose();
    for t in 0..horizon {
        let x = means[t].rows(0, 3);
        let next = means[t + 1].rows(0, 3);
        let input = &pseudo_inverse * (next - &model.fx * x);
        let expected = reference.rows(t * 2, 2);
        let error = (&input - expected).amax();
        assert!(
            error < 1e-6 && input.amax() <= bound + 1e-9,
            "step {t}: MPC {input} vs reference {expected}: {error:e}"
        );
    }
    let first = (&planned.action - reference.rows(0, 2)).amax();
    assert!(first < 1e-6, "first input differs by {first:e}");
    assert_eq!(planned.report.termination, Termination::Converged);
    assert_eq!(planned.report.iterations, 2, "QP solves");
    println!("MPC against the reference QP: states {state_error:.1e}, first input {first:.1e}");
}

fn ekf_rollout(
    domain: Domain,
    plant: &Arc<dyn Plant>,
    planner: &mut dyn Planner,
    seed: u64,
) -> common::Outcome {
    let spec = plant.spec();
    let mut ekf = Ekf::new(plant.clone(), Belief::from_prior(&spec.prior, spec.dims.nx));
    let cost = Cost::miac(domain, spec.goal.clone());
    rollout(
        plant.as_ref(),
        planner,
        &mut ekf,
        &cost,
        seed,
        spec.episode_length,
    )
}

fn mpc_rollout(domain: Domain, plant: &Arc<dyn Plant>, seed: u64) -> common::Outcome {
    let cost = Cost::miac(domain, plant.spec().goal.clone());
    let mut mpc = Mpc::new(plant.clone(), cost, MpcSettings::default());
    ekf_rollout(domain, plant, &mut mpc, seed)
}

#[test]
fn mpc_keeps_every_action_within_bounds_on_every_miac_cell() {
    for (domain, plant) in catalogue_plants() {
        let bounds = &plant.spec().bounds;
        let mut failures = 0;
        for seed in 0..SEEDS {
            let outcome = mpc_rollout(domain, &plant, seed);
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

/// Measured on these 150 seeds: MPC + EKF 0.906 (standard error 0.021), Random + EKF 0.089
/// (0.006). Each bound sits about five standard errors from its value, so a controller that
/// merely beats random inputs fails.
#[test]
fn mpc_with_ekf_balances_upright_cartpole_far_better_than_random() {
    let plant: Arc<dyn Plant> =
        Arc::from(build_plant(Domain::CartpoleUpright, Observability::Full).unwrap());
    let mpc: Vec<f64> = (0..SEEDS)
        .map(|seed| mpc_rollout(Domain::CartpoleUpright, &plant, seed).success)
        .collect();
    let random: Vec<f64> = (0..SEEDS)
        .map(|seed| {
            let mut planner = RandomPlanner::new(plant.spec().bounds.clone());
            ekf_rollout(Domain::CartpoleUpright, &plant, &mut planner, seed).success
        })
        .collect();
    let (mpc, mpc_se) = mean_and_standard_error(&mpc);
    let (random, random_se) = mean_and_standard_error(&random);
    println!(
        "success: MPC + EKF {mpc:.4} ± {mpc_se:.4}, Random + EKF {random:.4} ± {random_se:.4}"
    );
    assert!(
        mpc > 0.8 && random < 0.12,
        "success: MPC + EKF {mpc:.3}, Random + EKF {random:.3}"
    );
}
