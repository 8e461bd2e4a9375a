//! BiLQR's optimiser: exact on a linear-quadratic problem, with or without active bounds;
//! monotone on every plant, its last cost the plan's independently rolled-out cost, inside the
//! bounds; at a stationary point of the belief cost under every uncertainty measure; and few
//! iterations a plan on the cart-pole's SysID.

mod common;

use std::f64::consts::PI;
use std::sync::Arc;

use common::{
    CondensedLq, box_qp_reference, catalogue_plants, linear_plant, reference_plan_cost, rollout,
};
use domains::{
    BilinearPlant, Bounds, Dims, Domain, Gaussian, LinearPlant, Observability, Plant, PlantSpec,
    build_plant,
};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use solvers::{Belief, Bilqr, BilqrSettings, Cost, Ekf, Planner, Termination, UncertaintyMeasure};

/// A 3-state, 2-input linear plant whose single parameter is known exactly (zero variance), so
/// the covariance does not depend on the inputs and BiLQR reduces to LQR on the mean.
fn known_linear_plant() -> LinearPlant {
    let dims = Dims {
        nx: 3,
        ntheta: 1,
        na: 2,
        ny: 3,
    };
    let mut prior_cov = DMatrix::identity(4, 4) * 0.1;
    prior_cov[(3, 3)] = 0.0;
    let spec = PlantSpec {
        name: "linear-known".into(),
        dims,
        prior: Gaussian {
            mean: DVector::from_vec(vec![1.0, -2.0, 0.5, 0.0]),
            cov: prior_cov,
        },
        process_noise: DMatrix::identity(3, 3) * 0.01,
        parameter_noise: DMatrix::zeros(1, 1),
        observation_noise: DMatrix::identity(3, 3) * 0.1,
        bounds: Bounds::symmetric(1e3, 2),
        episode_length: 30,
        time_step: 1.0,
        goal: DVector::zeros(3),
    };
    #[rustfmt::skip]
    let fx = DMatrix::from_row_slice(3, 3, &[
        1.0, 0.1, 0.0,
        0.0, 1.0, 0.1,
        0.2, -0.1, 0.9,
    ]);
    let fa = DMatrix::from_row_slice(3, 2, &[0.0, 0.1, 0.1, 0.0, 0.05, 0.2]);
    LinearPlant::new(
        spec,
        fx,
        DMatrix::from_element(3, 1, 0.3),
        fa,
        DMatrix::identity(3, 3),
    )
}

fn lqr_cost() -> Cost {
    Cost {
        goal: DVector::zeros(3),
        state_weight: DVector::from_vec(vec![1.0, 2.0, 0.5]),
        input_weight: DVector::from_vec(vec![0.3, 0.7]),
        terminal_weight: DVector::from_vec(vec![5.0, 1.0, 2.0]),
        measure: UncertaintyMeasure::Quadratic,
        lambda_theta: 1.0,
        lambda_rest: 1e-2,
    }
}

/// Finite-horizon LQR actions by the Riccati recursion on `Σ xᵀQx + aᵀRa + x_Nᵀ Q_N x_N`.
fn riccati_plan(
    plant: &LinearPlant,
    cost: &Cost,
    horizon: usize,
    x0: &DVector<f64>,
) -> Vec<DVector<f64>> {
    let d = plant.spec().dims;
    let (mut a, mut ft, mut b) = (
        DMatrix::zeros(3, 3),
        DMatrix::zeros(3, 1),
        DMatrix::zeros(3, 2),
    );
    plant.dynamics_jacobians(&[0.0; 3], &[0.0], &[0.0; 2], &mut a, &mut ft, &mut b);
    let q = DMatrix::from_diagonal(&cost.state_weight);
    let r = DMatrix::from_diagonal(&cost.input_weight);
    let mut p = DMatrix::from_diagonal(&cost.terminal_weight);
    let mut gains = vec![DMatrix::zeros(d.na, d.nx); horizon];
    for t in (0..horizon).rev() {
        let k = (&r + b.transpose() * &p * &b).try_inverse().unwrap() * b.transpose() * &p * &a;
        p = &q + a.transpose() * &p * (&a - &b * &k);
        gains[t] = k;
    }
    let mut x = x0.clone();
    gains
        .iter()
        .map(|k| {
            let u = -k * &x;
            x = &a * &x + &b * &u;
            u
        })
        .collect()
}

#[test]
fn one_iteration_reaches_lqr_on_linear_quadratic_problem() {
    let plant = known_linear_plant();
    let cost = lqr_cost();
    let x0 = plant.spec().prior.mean.rows(0, 3).into_owned();
    let expected = riccati_plan(&plant, &cost, 10, &x0);
    let prior = Belief::from_prior(&plant.spec().prior, 3);
    let settings = BilqrSettings {
        max_iterations: 1,
        ..BilqrSettings::default()
    };
    let mut bilqr = Bilqr::new(Arc::new(plant), cost, settings);
    let b0 = bilqr.belief_vector(&prior);
    let (_, iterations) = bilqr.optimise(&b0);
    assert_eq!(iterations, 1);
    for (t, (got, want)) in bilqr.planned_actions().iter().zip(&expected).enumerate() {
        let err = (got - want).amax();
        assert!(err < 1e-9, "step {t}: BiLQR {got} vs LQR {want}");
    }
}

/// The SysID and MIAC costs of docs/spec.md §3 on `domain` under `measure`.
fn paper_costs(domain: Domain, plant: &dyn Plant, measure: UncertaintyMeasure) -> Vec<Cost> {
    let goal = &plant.spec().goal;
    [
        Cost::sysid(domain, goal.clone()),
        Cost::miac(domain, goal.clone()),
    ]
    .into_iter()
    .map(|cost| Cost { measure, ..cost })
    .collect()
}

/// Every plan, cold or warm: a non-empty cost history whose last entry is what the returned plan
/// costs when rolled out independently (`common::reference_plan_cost`), never rising, and an
/// input inside the bounds.
#[test]
fn accepted_iterations_never_raise_the_cost_and_actions_stay_in_bounds() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut worst = 0.0_f64;
    for (domain, plant) in catalogue_plants() {
        for measure in [
            UncertaintyMeasure::Quadratic,
            UncertaintyMeasure::Trace,
            UncertaintyMeasure::Logdet,
        ] {
            for cost in paper_costs(domain, plant.as_ref(), measure) {
                let spec = plant.spec().clone();
                let settings = BilqrSettings::default();
                let mut bilqr = Bilqr::new(plant.clone(), cost.clone(), settings.clone());
                let mut belief = Belief::from_prior(&spec.prior, spec.dims.nx);
                for step in 0..3 {
                    let plan = bilqr.plan(&belief, step, &mut rng).unwrap();
                    let history = bilqr.cost_history();
                    // An empty history would pass the monotonicity check below unseen.
                    let Some(last) = history.last() else {
                        panic!("{} step {step}: empty cost history", spec.name);
                    };
                    let actions = bilqr.planned_actions();
                    assert_eq!(actions.len(), settings.horizon);
                    let realised = reference_plan_cost(plant.as_ref(), &cost, &belief, actions);
                    worst = worst.max((last - realised).abs() / realised.abs());
                    assert!(
                        (last - realised).abs() <= 1e-12 * realised.abs(),
                        "{} {measure:?} step {step}: last cost {last} but the plan costs {realised}",
                        spec.name
                    );
                    for pair in history.windows(2) {
                        assert!(
                            pair[1] < pair[0],
                            "{}: cost rose {} → {}",
                            spec.name,
                            pair[0],
                            pair[1]
                        );
                    }
                    assert!(
                        spec.bounds.contains(&plan.action),
                        "{}: {} out of bounds",
                        spec.name,
                        plan.action
                    );
                    // Move the belief a little so the warm start is exercised.
                    belief.mean[1] += 0.05 * PI;
                }
            }
        }
    }
    println!("largest relative difference of the last cost from the rollout: {worst:.1e}");
}

/// Mean iterations per plan of closed-loop cart-pole SysID rollouts (30 steps, 2 seeds; every
/// plan after a rollout's first is warm-started).
fn warm_sysid_iterations(observability: Observability) -> f64 {
    let plant: Arc<dyn Plant> = Arc::from(build_plant(Domain::Cartpole, observability).unwrap());
    let spec = plant.spec().clone();
    let sysid = Cost::sysid(Domain::Cartpole, spec.goal.clone());
    const SEEDS: u64 = 2;
    const STEPS: usize = 30;
    let iterations: usize = (0..SEEDS)
        .map(|seed| {
            let mut bilqr = Bilqr::new(plant.clone(), sysid.clone(), BilqrSettings::default());
            let mut ekf = Ekf::new(plant.clone(), Belief::from_prior(&spec.prior, spec.dims.nx));
            let outcome = rollout(plant.as_ref(), &mut bilqr, &mut ekf, &sysid, seed, STEPS);
            assert!(
                outcome.failure.is_none(),
                "seed {seed}: {:?}",
                outcome.failure
            );
            outcome.planner_iterations
        })
        .sum();
    iterations as f64 / (SEEDS as usize * STEPS) as f64
}

/// The Gauss–Newton model misjudges SysID's curvature along a step by a steady factor, so with
/// halving alone these plans converged linearly: 7.05 iterations a plan with full observation,
/// 19.8 with partial. With the line search's fitted step: 4.38 and 12.7.
#[test]
fn fitted_steps_keep_cartpole_sysid_plans_short() {
    for (observability, most) in [(Observability::Full, 5.5), (Observability::Partial, 15.0)] {
        let mean = warm_sysid_iterations(observability);
        assert!(mean <= most, "{observability:?}: {mean} iterations a plan");
    }
}

/// On a linear plant the covariance depends on neither the inputs nor the mean, so BiLQR's
/// problem is the box-constrained LQ problem of the mean plus a constant: the whole plan must be
/// the reference QP's minimiser, here with bounds held at every step and some inputs free.
#[test]
fn bilqr_plan_matches_reference_qp_with_active_bounds_on_linear_plant() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let bound = 2.5;
    let (plant, model) = linear_plant(&mut rng, bound);
    let cost = Cost {
        goal: DVector::from_vec(vec![0.3, -0.2, 0.1]),
        state_weight: DVector::from_vec(vec![1.3, 0.4, 0.9]),
        input_weight: DVector::from_vec(vec![0.2, 0.5]),
        terminal_weight: DVector::from_vec(vec![2.0, 1.5, 0.7]),
        measure: UncertaintyMeasure::Quadratic,
        lambda_theta: 1.0,
        lambda_rest: 0.1,
    };
    let settings = BilqrSettings {
        tolerance: 1e-10,
        ..BilqrSettings::default()
    };
    let horizon = settings.horizon;
    let x0 = [2.0, -3.0, 1.0];
    let mut belief = Belief::from_prior(&plant.spec().prior, 3);
    belief.mean.rows_mut(0, 3).copy_from_slice(&x0);
    let theta = belief.theta_mean().iter().copied().collect::<Vec<_>>();
    let qp = CondensedLq::new(&model, &cost, horizon, &x0, &theta);
    let (reference, active) = box_qp_reference(&qp.hessian, &qp.gradient, bound);
    let active_steps: Vec<usize> = (0..horizon)
        .filter(|t| active[t * 2] || active[t * 2 + 1])
        .collect();
    assert!(
        active_steps.iter().any(|t| *t >= 3) && active.iter().any(|a| !a),
        "the test needs bounds active beyond step 2 and some free inputs: active at {active_steps:?}"
    );

    let mut bilqr = Bilqr::new(plant.clone(), cost, settings);
    let b0 = bilqr.belief_vector(&belief);
    let (termination, iterations) = bilqr.optimise(&b0);
    let plan = bilqr.planned_actions();
    assert_eq!(plan.len(), horizon);
    let mut worst = 0.0_f64;
    for (t, a) in plan.iter().enumerate() {
        let expected = reference.rows(t * 2, 2);
        let error = (a - expected).amax();
        worst = worst.max(error);
        assert!(
            error < 1e-6,
            "step {t}: BiLQR {a} vs reference {expected}: {error:e} (active at {active_steps:?})"
        );
    }
    assert_eq!(
        termination,
        Termination::Converged,
        "after {iterations} iterations"
    );
    println!(
        "BiLQR against the reference QP: {worst:.1e} after {iterations} iterations, active at steps {active_steps:?}"
    );
}

/// Central differences of the independently rolled-out belief cost in every input of a plan.
fn plan_cost_gradient(
    plant: &dyn Plant,
    cost: &Cost,
    belief: &Belief,
    plan: &[DVector<f64>],
) -> Vec<DVector<f64>> {
    let mut actions = plan.to_vec();
    let mut gradient = plan.to_vec();
    for t in 0..plan.len() {
        for i in 0..plan[t].len() {
            let h = 1e-6;
            actions[t][i] = plan[t][i] + h;
            let plus = reference_plan_cost(plant, cost, belief, &actions);
            actions[t][i] = plan[t][i] - h;
            let minus = reference_plan_cost(plant, cost, belief, &actions);
            actions[t][i] = plan[t][i];
            gradient[t][i] = (plus - minus) / (2.0 * h);
        }
    }
    gradient
}

/// A converged plan is a stationary point of the belief cost, rolled out independently and
/// differentiated by central differences, under each uncertainty measure: zero slope in every
/// free input, and a slope holding every clamped input against its bound. On the bilinear plant
/// the inputs move `Σ'` (they buy information), so the plan BiLQR converges to moves off that
/// point if the gradient of `H(Σθθ)` in vech coordinates is wrong or `B̃` lacks `∂Σ'/∂a`. The
/// input weight leaves most inputs free (19 of 20 under logdet, all under the others).
#[test]
fn converged_plans_are_stationary_points_of_the_belief_cost_for_every_measure() {
    let plant: Arc<dyn Plant> = Arc::new(BilinearPlant::synthetic(3, 2, 4, 3));
    let spec = plant.spec().clone();
    let belief = Belief::from_prior(&spec.prior, spec.dims.nx);
    let settings = BilqrSettings {
        tolerance: 1e-9,
        max_iterations: 1000,
        ..BilqrSettings::default()
    };
    for measure in [
        UncertaintyMeasure::Quadratic,
        UncertaintyMeasure::Trace,
        UncertaintyMeasure::Logdet,
    ] {
        let cost = Cost {
            goal: spec.goal.clone(),
            state_weight: DVector::zeros(3),
            input_weight: DVector::from_element(2, 0.3),
            terminal_weight: DVector::zeros(3),
            measure,
            lambda_theta: 1.0,
            lambda_rest: 1e-3,
        };
        let mut bilqr = Bilqr::new(plant.clone(), cost.clone(), settings.clone());
        let (termination, iterations) = bilqr.optimise(&bilqr.belief_vector(&belief));
        let plan = bilqr.planned_actions().to_vec();
        let zeros = vec![DVector::zeros(2); plan.len()];
        let initial = plan_cost_gradient(plant.as_ref(), &cost, &belief, &zeros);
        let scale = initial.iter().map(|g| g.amax()).fold(0.0, f64::max);
        let tolerance = 1e-5 * scale;
        let gradient = plan_cost_gradient(plant.as_ref(), &cost, &belief, &plan);
        let (mut free, mut worst) = (0, 0.0_f64);
        for (t, (a, g)) in plan.iter().zip(&gradient).enumerate() {
            for i in 0..a.len() {
                let (lo, hi) = (spec.bounds.lower[i], spec.bounds.upper[i]);
                // At a bound the slope may only push outwards: g ≤ 0 at the upper, g ≥ 0 at the
                // lower one.
                let violation = if a[i] >= hi {
                    g[i]
                } else if a[i] <= lo {
                    -g[i]
                } else {
                    free += 1;
                    g[i].abs()
                };
                worst = worst.max(violation);
                assert!(
                    violation <= tolerance,
                    "{measure:?}: input {i} at step {t} = {} has slope {} (scale {scale:.2e})",
                    a[i],
                    g[i]
                );
            }
        }
        assert_eq!(termination, Termination::Converged, "{measure:?}");
        let inputs = plan.len() * spec.dims.na;
        assert!(
            2 * free > inputs,
            "{measure:?}: only {free} of {inputs} inputs free"
        );
        println!(
            "{measure:?}: {iterations} iterations, {free} free inputs, slope {worst:.1e} against {scale:.1e} at zero inputs"
        );
    }
}
