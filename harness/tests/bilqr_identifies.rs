//! BiLQR buys information: on aircraft full observation (SysID, 150 seeds, common random numbers)
//! its final tr(Σθθ) is below Random + EKF's on every seed as measured (150 of 150; means 8.62
//! against 14.74), asserted with margins: lower on at least 145 seeds, a mean below 0.65 of
//! Random's (measured 0.585).

mod common;

use common::experiment;
use harness::paired::sign_test;
use harness::{Registry, RunOptions, SeedOutcome, run};

#[test]
fn bilqr_identifies_aircraft_better_than_random_inputs() {
    let registry = Registry::builtin();
    let e = experiment(
        &registry,
        "aircraft",
        "full",
        "sysid",
        &["bilqr", "random+ekf"],
        150,
    );
    let results = run(&e, &registry, &RunOptions::default()).unwrap();
    let final_trace = |solver: usize| -> Vec<Option<f64>> {
        let scored = results.solvers[solver].outcome.as_ref().unwrap();
        scored
            .seeds
            .iter()
            .map(|s| match &s.outcome {
                SeedOutcome::Completed(m) => m.theta_trace,
                SeedOutcome::Failed(_) => None,
            })
            .collect()
    };
    let (bilqr, random) = (final_trace(0), final_trace(1));
    let pairs: Vec<(f64, f64)> = bilqr
        .iter()
        .zip(&random)
        .filter_map(|(b, r)| Some(((*b)?, (*r)?)))
        .collect();
    let wins = pairs.iter().filter(|(b, r)| b < r).count();
    let losses = pairs.iter().filter(|(b, r)| b > r).count();
    let mean = |f: fn(&(f64, f64)) -> f64| pairs.iter().map(f).sum::<f64>() / pairs.len() as f64;
    let p = sign_test(wins, losses).unwrap();
    println!(
        "aircraft-full SysID: tr(Σθθ) BiLQR {:.3} vs Random {:.3}; BiLQR lower on {wins} of {} seeds, p = {p:.2e}",
        mean(|p| p.0),
        mean(|p| p.1),
        pairs.len()
    );
    assert!(
        pairs.len() >= 145,
        "only {} seeds completed in both",
        pairs.len()
    );
    // B̃ without ∂Σ'/∂a, the inputs' main channel to information here, gives 0.705.
    assert!(mean(|p| p.0) < 0.65 * mean(|p| p.1));
    assert!(
        wins >= 145 && p < 1e-30,
        "{wins} of {}: p = {p}",
        pairs.len()
    );
}
