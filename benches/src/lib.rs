//! Shared set-up of the benchmarks: the five plants, the paper's costs and realistic beliefs
//! (an EKF run under random inputs), so each layer is timed on the states it meets in a rollout.

use std::sync::Arc;

use domains::{Domain, Observability, Plant, build_plant};
use nalgebra::DVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use solvers::{Belief, Cost, Ekf, Estimator, Planner, RandomPlanner, UncertaintyMeasure};

pub fn plant(domain: Domain, observability: Observability) -> Arc<dyn Plant> {
    Arc::from(build_plant(domain, observability).expect("a catalogued plant"))
}

/// SPEC §3 SysID cost of a plant.
pub fn sysid_cost(plant: &dyn Plant, measure: UncertaintyMeasure) -> Cost {
    let spec = plant.spec();
    let (nx, na) = (spec.dims.nx, spec.dims.na);
    let weight = if spec.name.starts_with("cartpole") {
        1e-4
    } else {
        1e-5
    };
    Cost {
        goal: spec.goal.clone(),
        state_weight: DVector::zeros(nx),
        input_weight: DVector::from_element(na, weight),
        terminal_weight: DVector::zeros(nx),
        measure,
        lambda_theta: 1.0,
        lambda_rest: weight,
    }
}

/// SPEC §3 MIAC cost of a plant (the cart-pole row also serves cartpole-upright).
pub fn miac_cost(plant: &dyn Plant, measure: UncertaintyMeasure) -> Cost {
    let spec = plant.spec();
    let diagonal = |v: &[f64]| DVector::from_column_slice(v);
    let base = Cost {
        measure,
        goal: spec.goal.clone(),
        ..sysid_cost(plant, measure)
    };
    if spec.name.starts_with("cartpole") {
        Cost {
            state_weight: diagonal(&[1e-10, 0.1, 1e-10, 0.1]),
            input_weight: diagonal(&[0.05]),
            terminal_weight: diagonal(&[1e-4, 0.1, 1e-4, 0.1]),
            ..base
        }
    } else {
        Cost {
            state_weight: diagonal(&[10.0, 50.0, 100.0, 10.0]),
            input_weight: diagonal(&[1.0, 10.0]),
            terminal_weight: diagonal(&[10.0, 50.0, 100.0, 10.0]),
            lambda_theta: 10.0,
            lambda_rest: 0.1,
            ..base
        }
    }
}

/// Beliefs of one EKF episode under random inputs, without noise on the observations, so the
/// sequence is fixed and plausible.
pub fn belief_sequence(plant: &Arc<dyn Plant>, steps: usize) -> Vec<Belief> {
    let spec = plant.spec();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let (mut x, theta) = plant.sample_truth(&mut rng);
    let mut ekf = Ekf::new(plant.clone(), Belief::from_prior(&spec.prior, spec.dims.nx));
    let mut random = RandomPlanner::new(spec.bounds.clone());
    let mut beliefs = vec![ekf.belief().clone()];
    let mut next = x.clone();
    let mut o = DVector::zeros(spec.dims.ny);
    for step in 0..steps {
        let a = random
            .plan(ekf.belief(), step, &mut rng)
            .expect("random plans")
            .action;
        plant.step(
            x.as_slice(),
            theta.as_slice(),
            a.as_slice(),
            next.as_mut_slice(),
        );
        x.copy_from(&next);
        plant.observe(x.as_slice(), o.as_mut_slice());
        if ekf.update(&a, &o).is_err() {
            break;
        }
        beliefs.push(ekf.belief().clone());
    }
    beliefs
}
