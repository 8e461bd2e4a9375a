//! The registry is open to crates outside the workspace: a planner defined here is registered
//! under its own name and scored side by side with Random + EKF, and a solver that does not apply
//! shows "–" without being a failure.

mod common;

use common::{experiment_toml, plan};
use harness::domains::Bounds;
use harness::score::Metric;
use harness::solvers::{Belief, Plan, PlanError, Planner, Termination};
use harness::{Experiment, NotApplicable, Registry, RunOptions, output, registry, run};
use rand::RngCore;

/// Full force one way on even steps and the other way on odd steps.
struct BangBang {
    bounds: Bounds,
}

impl Planner for BangBang {
    fn plan(&mut self, _: &Belief, step: usize, _: &mut dyn RngCore) -> Result<Plan, PlanError> {
        let action = if step.is_multiple_of(2) {
            self.bounds.upper.clone()
        } else {
            self.bounds.lower.clone()
        };
        Ok(plan(action, Termination::Converged, 1))
    }
}

fn registry() -> Registry {
    Registry::builtin()
        .with(
            "bang-bang+ekf",
            |c| {
                Ok(Box::new(BangBang {
                    bounds: c.plant.spec().bounds.clone(),
                }))
            },
            registry::ekf,
        )
        .with("random+oracle", registry::random, |_| {
            Err(NotApplicable("needs an oracle this cell lacks".into()))
        })
}

fn load(solvers: &[&str]) -> Experiment {
    let text = experiment_toml("cartpole", "full", "miac", solvers, 20);
    Experiment::from_toml(&text, &registry()).unwrap()
}

#[test]
fn a_planner_from_outside_the_workspace_is_scored_beside_random_ekf() {
    let e = load(&["random+ekf", "bang-bang+ekf"]);
    let results = run(&e, &registry(), &RunOptions::default()).unwrap();
    let names: Vec<&str> = results.solvers.iter().map(|s| s.solver.as_str()).collect();
    assert_eq!(names, ["random+ekf", "bang-bang+ekf"]);
    for solver in &results.solvers {
        let summary = &solver.outcome.as_ref().unwrap().summary;
        assert_eq!(summary.seeds, 20);
        // Full force can spin the pole up until the EKF fails; such seeds are kept, not scored.
        assert_eq!(
            summary.metric(Metric::Cost).unwrap().n,
            20 - summary.failed.len()
        );
        assert!(summary.metric(Metric::Success).is_some());
    }
    let bang = &results.solvers[1].outcome.as_ref().unwrap().summary;
    let steps: usize = results.solvers[1]
        .outcome
        .as_ref()
        .unwrap()
        .seeds
        .iter()
        .map(|s| s.steps_completed)
        .sum();
    assert_eq!(bang.terminations[&Termination::Converged], steps);
    assert_eq!(bang.mean_iterations.unwrap().mean, 1.0);
    let summary = output::summary_markdown(&e, &results);
    let row = summary
        .lines()
        .find(|l| l.starts_with("| bang-bang+ekf |"))
        .unwrap();
    assert!(row.contains(" ± "), "{row}");
}

#[test]
fn a_solver_that_does_not_apply_shows_a_dash_and_is_not_a_failure() {
    let e = load(&["random+oracle", "random+ekf"]);
    let results = run(&e, &registry(), &RunOptions::default()).unwrap();
    assert_eq!(
        results.solvers[0].outcome.as_ref().unwrap_err(),
        &NotApplicable("needs an oracle this cell lacks".into())
    );
    assert!(results.solvers[1].outcome.is_ok());
    let summary = output::summary_markdown(&e, &results);
    assert!(
        summary.contains("| random+oracle | – | – | – | – | – | – |"),
        "{summary}"
    );
    assert!(summary.contains("- random+oracle: needs an oracle this cell lacks"));
    assert!(!summary.contains("Failed seeds"));
}

#[test]
fn an_unregistered_solver_name_is_refused_with_the_known_ones() {
    let text = experiment_toml("cartpole", "full", "sysid", &["bang-bang+ekf"], 2);
    let err = Experiment::from_toml(&text, &Registry::builtin()).unwrap_err();
    assert_eq!(
        err.to_string(),
        "solvers: \"bang-bang+ekf\" is not available; known: bilqr, random+ekf, regression, mpc+ekf, mpc+regression, mpc+oracle"
    );
}
