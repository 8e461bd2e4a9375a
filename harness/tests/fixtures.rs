//! Golden fixtures (issues 6, 25): every cell's seeds 0..8 agree with `fixtures/` to within what
//! rounding can do to each value (its stored spread under one-ulp perturbations, with a margin),
//! sensitive seeds on their status, failure and divergence only; and the comparison has teeth: a
//! looser BiLQR tolerance is reported, seed by seed. Built with `--features perturb`, both tests
//! run with every perturbation point moved one ulp up at once (since issue 33 one of the measured
//! perturbations: a real change must still show through it). Regenerate after an intended change:
//! `cargo run -p harness --features perturb --bin miac -- fixtures --write`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use harness::fixtures::{check_all, compare, compute, fixture_path, listing, read};
use harness::{Experiment, Registry};

fn experiments() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments")
}

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures")
}

/// With the feature `perturb`, the rest of the process runs one ulp off at every point.
fn perturb_if_enabled() {
    #[cfg(feature = "perturb")]
    domains::perturb::set(&domains::perturb::POINTS, true);
}

#[test]
fn every_cell_matches_its_golden_fixture() {
    perturb_if_enabled();
    let started = Instant::now();
    let differences = check_all(&experiments(), &fixtures(), &Registry::builtin())
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        differences.is_empty(),
        "{} fixture values moved (cell · solver · seed · metric); if intended, run \
         `cargo run -p harness --features perturb --bin miac -- fixtures --write`:\n{}",
        differences.len(),
        listing(&differences)
    );
    eprintln!(
        "fixtures recomputed in {:.1} s",
        started.elapsed().as_secs_f64()
    );
}

#[test]
fn a_looser_bilqr_tolerance_moves_the_fixtures() {
    perturb_if_enabled();
    let registry = Registry::builtin();
    let name = "table1-cartpole-full";
    let text = std::fs::read_to_string(experiments().join("table1/cartpole-full.toml")).unwrap()
        + "\n[bilqr]\ntolerance = 1e-2\n";
    let experiment = Experiment::from_toml(&text, &registry).unwrap();
    let got = serde_json::from_str(&compute(experiment, &registry).unwrap()).unwrap();
    let expected = read(&fixture_path(&fixtures(), name)).unwrap();
    let differences = compare(name, &expected, &got);
    assert!(
        differences.iter().any(|d| d.metric == "theta_trace"),
        "the looser tolerance moved no tr(Σθθ):\n{}",
        listing(&differences)
    );
    // Common random numbers: the other solvers see the same seeds and do not move.
    assert!(
        differences
            .iter()
            .all(|d| d.solver.as_deref() == Some("bilqr")),
        "{}",
        listing(&differences)
    );
}
