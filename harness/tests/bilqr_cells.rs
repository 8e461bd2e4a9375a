//! BiLQR over 150 seeds of every plant and task (docs/spec.md §4): every action inside the bounds and
//! finite, every plan that cannot converge says why, and the rollout goes on. Estimator failures
//! (the EKF losing a state that spins up, or its belief leaving the truth under partial
//! observation) are the estimator's, listed, and rare.

mod common;

use common::{PLANTS, experiment};
use harness::{FailureKind, Registry, RunOptions, SeedOutcome, run};

/// At most this many of a cell's 150 seeds may end in an estimator failure.
const MAX_ESTIMATOR_FAILURES: usize = 3;

#[test]
fn bilqr_actions_stay_finite_and_in_bounds_on_every_cell() {
    let registry = Registry::builtin();
    let mut planner_faults = Vec::new();
    for (domain, observability) in PLANTS {
        for task in ["sysid", "miac"] {
            let e = experiment(&registry, domain, observability, task, &["bilqr"], 150);
            let results = run(&e, &registry, &RunOptions::default()).unwrap();
            let scored = results.solvers[0].outcome.as_ref().unwrap();
            println!(
                "{domain}-{observability} {task}: failed {}, diverged {}, terminations {:?}",
                scored.summary.failed.len(),
                scored.summary.diverged,
                scored.summary.terminations
            );
            for score in &scored.seeds {
                let SeedOutcome::Failed(failure) = &score.outcome else {
                    continue;
                };
                let planner_fault = matches!(
                    failure.kind,
                    FailureKind::Planner(_)
                        | FailureKind::ActionOutOfBounds { .. }
                        | FailureKind::ActionWrongSize { .. }
                );
                let line = format!(
                    "{domain}-{observability} {task} seed {}: {failure} (max |x| {:.3e})",
                    score.seed, score.max_abs_state
                );
                println!("  {line}");
                if planner_fault {
                    planner_faults.push(line);
                }
            }
            assert!(
                scored.summary.failed.len() <= MAX_ESTIMATOR_FAILURES,
                "{domain}-{observability} {task}: {} failed seeds",
                scored.summary.failed.len()
            );
        }
    }
    assert!(planner_faults.is_empty(), "{}", planner_faults.join("\n"));
}
