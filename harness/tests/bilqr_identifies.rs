//! BiLQR buys information: on aircraft full observation (SysID, 150 seeds, common random numbers)
//! its final tr(Σθθ) is below Random + EKF's, with a paired sign test at p < 0.01.

mod common;

use common::experiment;
use harness::{Registry, RunOptions, SeedOutcome, run};

/// Two-sided exact sign test: the probability of a split at least as uneven as `wins` of `n`
/// under a fair coin.
fn sign_test_p(wins: usize, n: usize) -> f64 {
    let k = wins.max(n - wins);
    let ln_choose = |i: usize| -> f64 {
        (1..=i)
            .map(|j| ((n - i + j) as f64).ln() - (j as f64).ln())
            .sum()
    };
    let tail: f64 = (k..=n)
        .map(|i| (ln_choose(i) - n as f64 * 2f64.ln()).exp())
        .sum();
    (2.0 * tail).min(1.0)
}

#[test]
fn sign_test_matches_hand_computed_values() {
    // 10 of 10: 2 / 1024; 5 of 10: certain.
    assert!((sign_test_p(10, 10) - 2.0 / 1024.0).abs() < 1e-15);
    assert!((sign_test_p(0, 10) - 2.0 / 1024.0).abs() < 1e-15);
    assert_eq!(sign_test_p(5, 10), 1.0);
    // 8 of 10: 2 (45 + 10 + 1) / 1024.
    assert!((sign_test_p(8, 10) - 112.0 / 1024.0).abs() < 1e-14);
}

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
                SeedOutcome::Completed(m) => Some(m.theta_trace),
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
    let mean = |f: fn(&(f64, f64)) -> f64| pairs.iter().map(f).sum::<f64>() / pairs.len() as f64;
    let p = sign_test_p(wins, pairs.len());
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
    assert!(mean(|p| p.0) < mean(|p| p.1));
    assert!(
        wins * 2 > pairs.len() && p < 0.01,
        "{wins} of {}: p = {p}",
        pairs.len()
    );
}
