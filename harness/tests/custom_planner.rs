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

/// The same input every step: `fraction` of the way from the lower bound to the upper.
struct Constant {
    action: harness::nalgebra::DVector<f64>,
}

impl Planner for Constant {
    fn plan(&mut self, _: &Belief, _: usize, _: &mut dyn RngCore) -> Result<Plan, PlanError> {
        Ok(Plan::not_iterative(self.action.clone()))
    }
}

/// `constant+ekf`'s own table, `[planner."constant+ekf"]`.
#[derive(serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ConstantSettings {
    fraction: f64,
}

impl Default for ConstantSettings {
    fn default() -> Self {
        Self { fraction: 1.0 }
    }
}

impl harness::SolverSettings for ConstantSettings {
    fn validate(&self) -> Result<(), harness::solvers::SettingsError> {
        match (0.0..=1.0).contains(&self.fraction) {
            true => Ok(()),
            false => Err(harness::solvers::SettingsError {
                field: "fraction".into(),
                value: self.fraction.to_string(),
                allowed: "a number from 0 to 1".into(),
            }),
        }
    }
}

fn with_settings() -> Registry {
    Registry::builtin().with_settings(
        "constant+ekf",
        |c, settings: &ConstantSettings| {
            let Bounds { lower, upper } = &c.plant.spec().bounds;
            Ok(Box::new(Constant {
                action: lower + (upper - lower) * settings.fraction,
            }))
        },
        registry::ekf,
    )
}

fn with_table(table: &str) -> String {
    experiment_toml("cartpole", "full", "sysid", &["constant+ekf"], 2) + table
}

#[test]
fn a_planner_reads_its_own_table_of_the_experiment_file() {
    let registry = with_settings();
    let inputs = |text: &str| -> (Vec<f64>, f64, f64) {
        let e = Experiment::from_toml(text, &registry).unwrap();
        let bounds = &e.cell.plant.spec().bounds;
        let (lower, upper) = (bounds.lower[0], bounds.upper[0]);
        let rollout = common::rollout_of(&e, &registry, "constant+ekf", 0);
        (
            rollout.steps.iter().map(|s| s.action[0]).collect(),
            lower,
            upper,
        )
    };
    let (halfway, lower, upper) = inputs(&with_table(
        "\n[planner.\"constant+ekf\"]\nfraction = 0.5\n",
    ));
    assert!(
        halfway.iter().all(|a| *a == (lower + upper) / 2.0),
        "{halfway:?}"
    );
    // Without its table it runs its defaults.
    let (default, _, upper) = inputs(&with_table(""));
    assert!(default.iter().all(|a| *a == upper), "{default:?}");
}

#[test]
fn a_bad_own_setting_is_one_error_naming_the_field() {
    let registry = with_settings();
    let error = |table: &str| {
        Experiment::from_toml(&with_table(table), &registry)
            .unwrap_err()
            .to_string()
    };
    assert_eq!(
        error("\n[planner.\"constant+ekf\"]\nfraction = 2.0\n"),
        "planner.\"constant+ekf\".fraction = 2 is out of range: a number from 0 to 1"
    );
    let unknown = error("\n[planner.\"constant+ekf\"]\nfractoin = 0.5\n");
    assert!(
        unknown.starts_with("planner.\"constant+ekf\": unknown field `fractoin`"),
        "{unknown}"
    );
    let wrong_type = error("\n[planner.\"constant+ekf\"]\nfraction = \"half\"\n");
    assert!(
        wrong_type.starts_with("planner.\"constant+ekf\": invalid type: string \"half\""),
        "{wrong_type}"
    );
    assert_eq!(
        error("\n[planner.bilqr]\nhorizon = 5\n"),
        "planner.\"bilqr\": no solver of that name reads settings of its own here (bilqr and \
         mpc read [bilqr] and [mpc]); those that do: constant+ekf"
    );
}

#[test]
fn a_sweep_sets_a_planners_own_setting_by_path() {
    let dir = common::scratch_dir("own-settings-sweep");
    let base = dir.join("base.toml");
    std::fs::write(&base, with_table("")).unwrap();
    let sweep = dir.join("fractions.toml");
    std::fs::write(
        &sweep,
        "name = \"fractions\"\nbase = \"base.toml\"\n\n[grid]\n\"planner.constant+ekf.fraction\" = [0.25, 0.75]\n",
    )
    .unwrap();
    let loaded = harness::sweep::load_sweep(&sweep, &with_settings(), None).unwrap();
    let fractions: Vec<f64> = loaded
        .points
        .iter()
        .map(|p| {
            p.experiment.cell.settings.own["constant+ekf"]["fraction"]
                .as_float()
                .unwrap()
        })
        .collect();
    assert_eq!(fractions, [0.25, 0.75]);
    std::fs::write(
        &sweep,
        "name = \"fractions\"\nbase = \"base.toml\"\n\n[grid]\n\"planner.constant+ekf.fraction\" = [0.5, 3]\n",
    )
    .unwrap();
    let err = harness::sweep::load_sweep(&sweep, &with_settings(), None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("axis planner.constant+ekf.fraction = 3: planner.\"constant+ekf\".fraction = 3 is out of range"),
        "{err}"
    );
}
