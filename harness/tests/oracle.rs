//! The oracle `mpc+oracle` (docs/spec.md §4 "Oracle"): MPC on the EKF that knows the seed's true θ.
//! Its belief keeps θ exact and its plans use it (a wrong θ changes them); it has no θ metrics; it
//! does not apply where θ is not a constant to know; and adding it moves nobody else's numbers.

mod common;

use std::path::Path;

use common::experiment;
use harness::registry::{ORACLE, SolverContext, ekf_knowing_theta, mpc};
use harness::score::SeedOutcome;
use harness::{
    Experiment, ExperimentResults, NoObserver, Registry, RunOptions, Seed, rollout, run,
};
use nalgebra::DVector;

fn trim_cell(registry: &Registry, solvers: &[&str], seeds: u32) -> Experiment {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/table2/aircraft-trim-full.toml");
    let mut e = Experiment::from_toml(&std::fs::read_to_string(path).unwrap(), registry).unwrap();
    e.set_solvers(solvers.iter().map(|s| s.to_string()).collect(), registry)
        .unwrap();
    e.set_seeds(seeds).unwrap();
    e
}

/// The oracle, but handed the true θ plus 0.5 in every entry.
fn with_a_wrong_oracle() -> Registry {
    Registry::builtin().with("mpc+wrong-oracle", mpc, |c: &SolverContext<'_>| {
        let wrong = c.true_theta.map(|t| t.add_scalar(0.5));
        ekf_knowing_theta(&SolverContext {
            true_theta: wrong.as_ref(),
            ..*c
        })
    })
}

#[test]
fn the_oracle_keeps_the_true_theta_and_plans_on_it() {
    let registry = with_a_wrong_oracle();
    let e = trim_cell(&registry, &[ORACLE], 1);
    let get = |name| registry.get(name).unwrap();
    for seed in (0..4).map(Seed) {
        let oracle = rollout(&e.cell, get(ORACLE), seed, &mut NoObserver).unwrap();
        assert_eq!(oracle.failure, None);
        let belief = &oracle.final_belief;
        assert_eq!(belief.theta_mean(), oracle.initial_theta, "seed {seed}");
        assert!(belief.theta_cov().iter().all(|v| *v == 0.0), "seed {seed}");
        assert!(belief.knows_theta());
        assert!(
            belief.cov.view((0, 0), (4, 4)).trace() > 0.0,
            "the state stays uncertain"
        );
        for name in ["mpc+wrong-oracle", "mpc+ekf"] {
            let other = rollout(&e.cell, get(name), seed, &mut NoObserver).unwrap();
            assert_eq!(other.initial_theta, oracle.initial_theta);
            let actions = |r: &harness::Rollout| -> Vec<DVector<f64>> {
                r.steps.iter().map(|s| s.action.clone()).collect()
            };
            assert_ne!(actions(&other), actions(&oracle), "{name}, seed {seed}");
        }
    }
}

#[test]
fn the_oracle_scores_success_and_cost_but_no_theta_metrics() {
    let registry = Registry::builtin();
    let results = run(
        &trim_cell(&registry, &[ORACLE], 3),
        &registry,
        &RunOptions::default(),
    );
    let scored = results.unwrap().solvers[0].outcome.clone().unwrap();
    for seed in &scored.seeds {
        let SeedOutcome::Completed(m) = &seed.outcome else {
            panic!("seed {} failed", seed.seed);
        };
        assert_eq!((m.theta_trace, m.log_density), (None, None));
        assert!(m.success.is_some() && m.cost.is_some());
    }
}

fn not_applicable(e: &Experiment, registry: &Registry) -> String {
    let results = run(e, registry, &RunOptions::default()).unwrap();
    match &results.solvers[0].outcome {
        Ok(_) => panic!("{}: the oracle ran", e.name),
        Err(why) => why.to_string(),
    }
}

#[test]
fn the_oracle_does_not_apply_where_theta_is_not_a_constant_to_know() {
    let registry = Registry::builtin();
    let sysid = experiment(&registry, "aircraft", "full", "sysid", &[ORACLE], 2);
    assert!(not_applicable(&sysid, &registry).contains("MIAC"));
    let miac = common::experiment_toml("cartpole", "full", "miac", &[ORACLE], 2);
    let jumping = miac.clone() + "\n[plant]\n[[plant.parameter_jumps]]\nstep = 5\ndelta = [1.0]\n";
    let jumping = Experiment::from_toml(&jumping, &registry).unwrap();
    assert!(not_applicable(&jumping, &registry).contains("constant"));
    let drifting = miac.clone() + "\n[plant]\nw_theta = [1e-3]\n";
    let drifting = Experiment::from_toml(&drifting, &registry).unwrap();
    assert!(not_applicable(&drifting, &registry).contains("W_θ"));
    let constant = Experiment::from_toml(&miac, &registry).unwrap();
    assert!(
        run(&constant, &registry, &RunOptions::default())
            .unwrap()
            .solvers[0]
            .outcome
            .is_ok()
    );
}

#[test]
fn adding_the_oracle_changes_no_other_solvers_results() {
    let registry = Registry::builtin();
    let others = ["mpc+regression", "mpc+ekf", "random+ekf"];
    let with_oracle = [ORACLE, "mpc+regression", "mpc+ekf", "random+ekf"];
    let options = RunOptions::default();
    let alone = run(&trim_cell(&registry, &others, 10), &registry, &options).unwrap();
    let paired = run(&trim_cell(&registry, &with_oracle, 10), &registry, &options).unwrap();
    let seeds = |r: &ExperimentResults, name: &str| {
        let solver = r.solvers.iter().find(|s| s.solver == name).unwrap();
        solver.outcome.as_ref().unwrap().seeds.clone()
    };
    for name in others {
        assert_eq!(seeds(&alone, name), seeds(&paired, name), "{name}");
    }
    assert_ne!(seeds(&paired, ORACLE), seeds(&paired, "mpc+ekf"));
}

#[test]
fn a_cell_whose_oracle_fails_is_marked_not_winnable_in_both_tables() {
    use harness::paper::tables::{self, NOT_WINNABLE_MARK, TABLE_TWO, WINNABLE_SUCCESS};
    use harness::run::CellResults;
    let registry = Registry::builtin();
    let solvers = ["mpc+ekf", ORACLE];
    let cell = |e: Experiment| {
        let results = run(&e, &registry, &RunOptions::default()).unwrap();
        CellResults {
            experiment: e,
            results,
        }
    };
    let paper = experiment(&registry, "aircraft", "full", "miac", &solvers, 4);
    let (paper, trim) = (cell(paper), cell(trim_cell(&registry, &solvers, 4)));
    let success = |c: &CellResults| {
        let oracle = c
            .results
            .solvers
            .iter()
            .find(|s| s.solver == ORACLE)
            .unwrap();
        let summary = &oracle.outcome.as_ref().unwrap().summary;
        summary
            .metric(harness::score::Metric::Success)
            .unwrap()
            .mean
    };
    assert!(success(&paper) < WINNABLE_SUCCESS, "{}", success(&paper));
    assert!(success(&trim) >= WINNABLE_SUCCESS, "{}", success(&trim));
    assert!(tables::not_winnable(&paper) && !tables::not_winnable(&trim));

    let markdown = tables::markdown(TABLE_TWO, &[&paper, &trim]);
    assert!(
        markdown.contains(&format!("aircraft full{NOT_WINNABLE_MARK} success")),
        "{markdown}"
    );
    assert!(
        markdown.contains("aircraft-trim full success"),
        "{markdown}"
    );
    assert!(!markdown.contains(&format!("aircraft-trim full{NOT_WINNABLE_MARK}")));
    assert!(markdown.contains("Not winnable as posed"), "{markdown}");
    assert!(!tables::markdown(TABLE_TWO, &[&trim]).contains("Not winnable"));
    let latex = tables::latex(TABLE_TWO, &[&paper, &trim]);
    assert!(latex.contains(r"{aircraft full$^\dagger$}"), "{latex}");
    assert!(latex.contains(r"{aircraft-trim full}"), "{latex}");
    assert!(
        latex.contains(r"\footnotesize $^\dagger$ Not winnable"),
        "{latex}"
    );
}

/// `I + δt A` of the aircraft (docs/spec.md §2.2) at the true θ: column 1 of `A` is `θ_A`, the
/// others are known.
fn discrete_dynamics(theta: &DVector<f64>) -> nalgebra::DMatrix<f64> {
    let known = [
        [0.0, 0.0, 0.0, 0.0],
        [0.0, -0.1, -0.5, 0.0],
        [-9.81, 1.0, -0.1, 1.0],
        [0.0, 0.0, 0.0, 0.0],
    ];
    nalgebra::DMatrix::from_fn(4, 4, |i, j| {
        let a = if j == 0 { theta[i] } else { known[j][i] };
        f64::from(u8::from(i == j)) + 0.1 * a
    })
}

#[test]
fn the_trim_prior_still_draws_unstable_plants() {
    let e = trim_cell(&Registry::builtin(), &[ORACLE], 150);
    let unstable = (0..150)
        .filter(|&seed| {
            let (_, theta) = e.cell.truth(Seed(seed));
            // The integrator x[3] keeps an eigenvalue of exactly 1; any other beyond it grows.
            let largest = discrete_dynamics(&theta)
                .complex_eigenvalues()
                .iter()
                .map(|v| v.norm())
                .filter(|r| (r - 1.0).abs() > 1e-9)
                .fold(0.0, f64::max);
            largest > 1.0
        })
        .count();
    eprintln!("unstable true plants: {unstable} of 150");
    assert!(unstable >= 100, "{unstable} of 150");
}
