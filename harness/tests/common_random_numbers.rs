//! Common random numbers (docs/spec.md §5): every solver of a cell sees the same truth and the same
//! process and observation noise on each seed, and adding a solver changes nobody else's numbers.

mod common;

use common::{experiment, plan};
use harness::solvers::{Belief, Plan, PlanError, Planner, Termination};
use harness::{
    Experiment, ExperimentResults, NoObserver, Registry, RunOptions, Seed, SolverEntry,
    registry::ekf, rollout, run,
};
use nalgebra::DVector;
use rand::RngCore;

/// Always the input 0, so its trajectories differ from random inputs' while its noise must not.
struct Zero(usize);

impl Planner for Zero {
    fn plan(&mut self, _: &Belief, _: usize, _: &mut dyn RngCore) -> Result<Plan, PlanError> {
        Ok(plan(DVector::zeros(self.0), Termination::NotIterative, 0))
    }
}

struct Noise {
    process: DVector<f64>,
    observation: DVector<f64>,
    scale: f64,
}

fn registry() -> Registry {
    Registry::builtin().with(
        "zero+ekf",
        |c| Ok(Box::new(Zero(c.plant.spec().dims.na))),
        ekf,
    )
}

/// Per step, the process noise `x' − f(x, a, θ)` and observation noise `o − g(x')` a rollout saw,
/// and the size of `x'`, which bounds the rounding of these differences.
fn noises(e: &Experiment, solver: &SolverEntry, seed: Seed) -> Vec<Noise> {
    let plant = e.cell.plant.as_ref();
    let r = rollout(&e.cell, solver, seed, &mut NoObserver).unwrap();
    assert_eq!(r.failure, None);
    let dims = plant.spec().dims;
    r.steps
        .iter()
        .enumerate()
        .map(|(t, step)| {
            let theta = if t == 0 {
                &r.initial_theta
            } else {
                &r.steps[t - 1].theta
            };
            let mut f = DVector::zeros(dims.nx);
            plant.step(
                r.state_at(t).as_slice(),
                theta.as_slice(),
                step.action.as_slice(),
                f.as_mut_slice(),
            );
            let mut g = DVector::zeros(dims.ny);
            plant.observe(step.state.as_slice(), g.as_mut_slice());
            Noise {
                process: &step.state - f,
                observation: &step.observation - g,
                scale: 1.0 + step.state.amax(),
            }
        })
        .collect()
}

#[test]
fn solvers_of_a_cell_see_the_same_truth_and_noise() {
    let registry = registry();
    let (random, zero) = (
        registry.get("random+ekf").unwrap(),
        registry.get("zero+ekf").unwrap(),
    );
    for (domain, observability) in [("cartpole", "partial"), ("aircraft", "full")] {
        let e = experiment(
            &registry,
            domain,
            observability,
            "sysid",
            &["random+ekf"],
            1,
        );
        let mut truths = Vec::new();
        for seed in (0..10).map(Seed) {
            let a = rollout(&e.cell, random, seed, &mut NoObserver).unwrap();
            let b = rollout(&e.cell, zero, seed, &mut NoObserver).unwrap();
            assert_eq!(a.initial_state, b.initial_state, "{domain} seed {seed}");
            assert_eq!(a.initial_theta, b.initial_theta, "{domain} seed {seed}");
            assert_ne!(a.steps[0].action, b.steps[0].action);
            for (t, (na, nb)) in noises(&e, random, seed)
                .iter()
                .zip(&noises(&e, zero, seed))
                .enumerate()
            {
                let tolerance = 1e-13 * na.scale.max(nb.scale);
                let at = format!("{domain} seed {seed} step {t}");
                assert!(
                    (&na.process - &nb.process).amax() <= tolerance,
                    "{at}: process noise"
                );
                assert!(
                    (&na.observation - &nb.observation).amax() <= tolerance,
                    "{at}: observation"
                );
            }
            truths.push(a.initial_theta);
        }
        truths.dedup();
        assert_eq!(truths.len(), 10, "every seed draws its own truth");
    }
}

#[test]
fn adding_a_solver_changes_no_other_solvers_results() {
    let registry = registry();
    let alone = experiment(
        &registry,
        "aircraft",
        "partial",
        "miac",
        &["random+ekf"],
        30,
    );
    let paired = experiment(
        &registry,
        "aircraft",
        "partial",
        "miac",
        &["zero+ekf", "random+ekf"],
        30,
    );
    let options = RunOptions::default();
    let alone = run(&alone, &registry, &options).unwrap();
    let paired = run(&paired, &registry, &options).unwrap();
    let seeds =
        |r: &ExperimentResults, i: usize| r.solvers[i].outcome.as_ref().unwrap().seeds.clone();
    assert_eq!(paired.solvers[1].solver, "random+ekf");
    assert_eq!(seeds(&alone, 0), seeds(&paired, 1));
    assert_ne!(seeds(&paired, 0), seeds(&paired, 1));
}
