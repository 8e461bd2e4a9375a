//! Rollout failures are typed and keep the steps done before them (docs/spec.md §1, §5), and parameter
//! jumps change the true θ from their step on.

mod common;

use common::{experiment_toml, plan, rollout_of};
use harness::Metric;
use harness::solvers::{Belief, Plan, PlanError, Planner, Termination};
use harness::{Experiment, FailureKind, Registry, RunOptions, SeedOutcome, registry, run};
use nalgebra::DVector;
use rand::RngCore;

/// Plays 0 for `good_steps` steps, then `then`.
struct Misbehaves {
    good_steps: usize,
    then: Result<f64, PlanError>,
}

impl Planner for Misbehaves {
    fn plan(&mut self, _: &Belief, step: usize, _: &mut dyn RngCore) -> Result<Plan, PlanError> {
        let value = if step < self.good_steps {
            0.0
        } else {
            self.then.clone()?
        };
        Ok(plan(
            DVector::from_element(1, value),
            Termination::NotIterative,
            0,
        ))
    }
}

fn registry() -> Registry {
    Registry::builtin()
        .with(
            "out-of-bounds",
            |_| {
                Ok(Box::new(Misbehaves {
                    good_steps: 5,
                    then: Ok(10.5),
                }))
            },
            registry::ekf,
        )
        .with(
            "erring",
            |_| {
                Ok(Box::new(Misbehaves {
                    good_steps: 3,
                    then: Err(PlanError::NonFinite("test".into())),
                }))
            },
            registry::ekf,
        )
}

fn cartpole(extra: &str, solvers: &[&str]) -> Experiment {
    let text = experiment_toml("cartpole", "full", "sysid", solvers, 4) + extra;
    Experiment::from_toml(&text, &registry()).unwrap()
}

#[test]
fn an_action_outside_the_bounds_fails_the_seed_and_keeps_its_earlier_steps() {
    let e = cartpole("", &["out-of-bounds"]);
    let r = rollout_of(&e, &registry(), "out-of-bounds", 0);
    let failure = r.failure.unwrap();
    assert_eq!(failure.step, 5);
    assert_eq!(
        failure.kind,
        FailureKind::ActionOutOfBounds { action: vec![10.5] }
    );
    assert_eq!(r.steps.len(), 5);
}

#[test]
fn a_planner_error_fails_only_its_seeds_and_the_run_goes_on() {
    let e = cartpole("", &["erring", "random+ekf"]);
    let results = run(&e, &registry(), &RunOptions::default()).unwrap();
    let erring = results.solvers[0].outcome.as_ref().unwrap();
    assert_eq!(erring.summary.failed.len(), 4);
    assert_eq!(erring.summary.metric(Metric::ThetaTrace), None);
    for seed in &erring.seeds {
        assert_eq!(seed.steps_completed, 3);
        let SeedOutcome::Failed(failure) = &seed.outcome else {
            panic!("seed {} did not fail", seed.seed)
        };
        assert!(matches!(failure.kind, FailureKind::Planner(_)));
        assert_eq!(failure.step, 3);
    }
    let random = results.solvers[1].outcome.as_ref().unwrap();
    assert!(random.summary.failed.is_empty());
}

#[test]
fn a_parameter_jump_changes_the_true_theta_from_its_step_on() {
    let jump = "\n[plant]\nw_theta = [1e-3]\n[[plant.parameter_jumps]]\nstep = 20\ndelta = [1.0]\n";
    let e = cartpole(jump, &["random+ekf"]);
    let r = rollout_of(&e, &registry(), "random+ekf", 2);
    assert_eq!(r.failure, None);
    let theta0 = r.initial_theta[0];
    // steps[t] holds the truth at time t + 1.
    assert_eq!(r.steps[18].theta[0], theta0);
    assert_eq!(r.steps[19].theta[0], theta0 + 1.0);
    assert_eq!(r.final_theta()[0], theta0 + 1.0);
}
