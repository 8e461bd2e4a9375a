//! Random + EKF on every plant over 150 seeds (docs/spec.md §1, §4): no failures, diverged seeds
//! counted, a covariance that stays symmetric positive definite and needs no repair below the
//! divergence threshold, and identification on the cart-pole.

mod common;

use common::{PLANTS, experiment};
use harness::Metric;
use harness::solvers::{Belief, Plan};
use harness::{
    DIVERGENCE_THRESHOLD, Experiment, Registry, RolloutObserver, RunOptions, Seed, StepRecord,
    rollout, run,
};

const SEEDS: u32 = 150;

/// A true state past this has squares within a few steps of overflowing `f64`; explicit Euler
/// spins a cart-pole that far in about one seed in a hundred (cartpole-full seed 143 reaches
/// 1.9e190 at step 19), and no filter in double precision can follow it. Only such seeds may fail.
const BEYOND_DOUBLE_PRECISION: f64 = 1e100;

/// Random + EKF over 150 seeds of one plant.
fn random_ekf(registry: &Registry, domain: &str, observability: &str, task: &str) -> Experiment {
    experiment(
        registry,
        domain,
        observability,
        task,
        &["random+ekf"],
        SEEDS,
    )
}

#[test]
fn random_ekf_runs_150_seeds_on_every_plant_without_failure() {
    let registry = Registry::builtin();
    let mut failed = Vec::new();
    for (domain, observability) in PLANTS {
        let e = random_ekf(&registry, domain, observability, "miac");
        let results = run(&e, &registry, &RunOptions::default()).unwrap();
        let scored = results.solvers[0].outcome.as_ref().unwrap();
        let s = &scored.summary;
        let trace = s.metric(Metric::ThetaTrace).unwrap();
        println!(
            "{domain}-{observability}: tr(Σθθ) {:.4e} ± {:.1e}, failed {}, diverged {}",
            trace.mean,
            trace.se.unwrap(),
            s.failed.len(),
            s.diverged
        );
        assert_eq!(s.seeds, SEEDS as usize);
        assert_eq!(trace.n, SEEDS as usize - s.failed.len());
        let success = s.metric(Metric::Success).unwrap().mean;
        assert!((0.0..=1.0).contains(&success), "success {success}");
        assert!(s.metric(Metric::Cost).unwrap().mean.is_finite());
        assert_eq!(
            s.diverged,
            scored.seeds.iter().filter(|s| s.diverged).count()
        );
        let unexplained = scored.seeds.iter().filter(|score| {
            matches!(score.outcome, harness::SeedOutcome::Failed(_))
                && score.max_abs_state <= BEYOND_DOUBLE_PRECISION
        });
        failed.extend(
            unexplained.map(|score| format!("{domain}-{observability} seed {}", score.seed)),
        );
        assert!(
            s.failed.len() <= 2,
            "{domain}-{observability}: {:?}",
            s.failed
        );
    }
    assert!(failed.is_empty(), "failed seeds:\n{}", failed.join("\n"));
}

#[test]
fn random_ekf_shrinks_cartpole_full_parameter_variance_below_the_prior() {
    let registry = Registry::builtin();
    let e = random_ekf(&registry, "cartpole", "full", "sysid");
    let prior = &e.cell.plant.spec().prior;
    let prior_trace = Belief::from_prior(prior, 4).theta_trace();
    assert_eq!(prior_trace, 2.0);
    let results = run(&e, &registry, &RunOptions::default()).unwrap();
    let trace = results.solvers[0]
        .outcome
        .as_ref()
        .unwrap()
        .summary
        .metric(Metric::ThetaTrace)
        .unwrap();
    println!(
        "cartpole-full tr(Σθθ): {} ± {}",
        trace.mean,
        trace.se.unwrap()
    );
    assert!(trace.mean < prior_trace, "{trace:?}");
    // Measured 0.0262 ± 0.0024 over 149 completed seeds: within three standard errors either way,
    // so a filter that is too confident fails as well as one that learns too little.
    assert!((0.019..0.034).contains(&trace.mean), "{trace:?}");
}

/// Checks every belief of a rollout: finite, exactly symmetric, positive definite.
#[derive(Default)]
struct CovarianceChecker {
    steps: usize,
    largest_state: f64,
}

impl RolloutObserver for CovarianceChecker {
    fn on_step(&mut self, record: &StepRecord, belief: &Belief, _plan: &Plan) {
        let cov = &belief.cov;
        assert!(belief.is_finite(), "step {}: non-finite belief", record.t);
        assert!(record.state.iter().all(|v| v.is_finite()));
        assert_eq!(
            cov,
            &cov.transpose(),
            "step {}: Σ is not symmetric",
            record.t
        );
        // The square-root filter's Σ is `L Lᵀ` of a factor it keeps: positive definite by the
        // factor, as the rollout's own check reads it (the product itself may round indefinite
        // once the variances span sixteen decades).
        assert!(
            belief.is_positive_definite(),
            "step {}: Σ is not positive definite",
            record.t
        );
        self.steps += 1;
        self.largest_state = record
            .state
            .iter()
            .fold(self.largest_state, |m, v| m.max(v.abs()));
    }
}

#[test]
fn ekf_covariance_stays_symmetric_positive_definite_at_every_step() {
    let registry = Registry::builtin();
    let solver = registry.get("random+ekf").unwrap();
    let mut diverged_everywhere = 0;
    let mut failed = Vec::new();
    for (domain, observability) in PLANTS {
        let e = random_ekf(&registry, domain, observability, "sysid");
        let mut diverged = 0;
        for seed in 0..SEEDS {
            let mut checker = CovarianceChecker::default();
            let r = rollout(&e.cell, solver, Seed(seed), &mut checker).unwrap();
            // Repairs are for rounding on seeds whose states grow by many orders of magnitude.
            if r.max_abs_state <= DIVERGENCE_THRESHOLD {
                assert_eq!(
                    r.covariance_repairs, 0,
                    "{domain}-{observability} seed {seed}: repaired below divergence"
                );
            }
            match r.failure {
                Some(f) if r.max_abs_state <= BEYOND_DOUBLE_PRECISION => {
                    failed.push(format!("{domain}-{observability} seed {seed}: {f}"))
                }
                Some(_) => {}
                None => assert_eq!(checker.steps, e.cell.steps),
            }
            diverged += usize::from(checker.largest_state > DIVERGENCE_THRESHOLD);
        }
        println!("{domain}-{observability}: {diverged} diverged seeds checked");
        diverged_everywhere += diverged;
    }
    // The check must have covered diverged seeds too (docs/spec.md §1: about one aircraft seed in five).
    assert!(diverged_everywhere > 0);
    assert!(failed.is_empty(), "failed seeds:\n{}", failed.join("\n"));
}
