//! Prints the numbers of the baselines (docs/spec.md §4 MPC and Regression) over 150 seeds: time
//! and QP solves per MPC plan on every MIAC cell, MIAC success and cost against random inputs, and
//! the regression's final `tr(Σθθ)` and `log p`. Run with `cargo run --release --example
//! baselines`.

#[path = "../tests/common/mod.rs"]
mod common;

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::{Outcome, rollout};
use domains::{Domain, Observability, Plant, build_plant};
use rand::RngCore;
use solvers::{
    Belief, Cost, Ekf, Estimator, Mpc, MpcSettings, Plan, PlanError, Planner, RandomPlanner,
    Regression, Termination,
};

const SEEDS: u64 = 150;

/// Records the wall time, termination and QP failure of every plan of the MPC it wraps.
struct Timed {
    inner: Mpc,
    times: Vec<Duration>,
    terminations: BTreeMap<Termination, usize>,
    errors: BTreeMap<String, usize>,
}

impl Planner for Timed {
    fn plan(
        &mut self,
        belief: &Belief,
        step: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Plan, PlanError> {
        let start = Instant::now();
        let plan = self.inner.plan(belief, step, rng)?;
        self.times.push(start.elapsed());
        *self
            .terminations
            .entry(plan.report.termination)
            .or_default() += 1;
        if let Some(e) = self.inner.last_error() {
            *self.errors.entry(e.to_string()).or_default() += 1;
        }
        Ok(plan)
    }
}

fn plant(domain: Domain, observability: Observability) -> Arc<dyn Plant> {
    Arc::from(build_plant(domain, observability).unwrap())
}

fn mean_and_error(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

fn ekf(plant: &Arc<dyn Plant>) -> Box<dyn Estimator> {
    let spec = plant.spec();
    Box::new(Ekf::new(
        plant.clone(),
        Belief::from_prior(&spec.prior, spec.dims.nx),
    ))
}

fn regression(plant: &Arc<dyn Plant>) -> Box<dyn Estimator> {
    let spec = plant.spec();
    Box::new(Regression::new(plant.clone(), Belief::from_prior(&spec.prior, spec.dims.nx)).unwrap())
}

fn run(
    (domain, plant): (Domain, &Arc<dyn Plant>),
    planner: &mut dyn Planner,
    estimator: fn(&Arc<dyn Plant>) -> Box<dyn Estimator>,
    seed: u64,
) -> Outcome {
    let cost = Cost::miac(domain, plant.spec().goal.clone());
    let mut estimator = estimator(plant);
    let steps = plant.spec().episode_length;
    rollout(
        plant.as_ref(),
        planner,
        estimator.as_mut(),
        &cost,
        seed,
        steps,
    )
}

fn describe(label: &str, outcomes: &[Outcome]) {
    let ok: Vec<&Outcome> = outcomes.iter().filter(|o| o.failure.is_none()).collect();
    let success: Vec<f64> = ok.iter().map(|o| o.success).collect();
    let cost: Vec<f64> = ok.iter().map(|o| o.cost).collect();
    let diverged = outcomes.iter().filter(|o| o.max_abs_state > 1e6).count();
    let (s, se_s) = mean_and_error(&success);
    let (c, se_c) = mean_and_error(&cost);
    let mut sorted = cost.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    println!(
        "  {label:<14} success {s:.3} ± {se_s:.3}  cost {c:.4e} ± {se_c:.2e} (median {median:.4e})  \
         failed {}  diverged {diverged}",
        outcomes.len() - ok.len()
    );
}

fn main() {
    let cells = [
        (Domain::Cartpole, Observability::Full),
        (Domain::Cartpole, Observability::Partial),
        (Domain::CartpoleUpright, Observability::Full),
        (Domain::Aircraft, Observability::Full),
        (Domain::Aircraft, Observability::Partial),
    ];
    println!("MPC + EKF, {SEEDS} seeds per MIAC cell:");
    for (domain, observability) in cells {
        let plant = plant(domain, observability);
        let mut times = Vec::new();
        let mut terminations = BTreeMap::new();
        let mut errors = BTreeMap::new();
        let (mut solves, mut plans) = (0, 0);
        let mut outcomes = Vec::new();
        for seed in 0..SEEDS {
            let mpc = Mpc::new(
                plant.clone(),
                Cost::miac(domain, plant.spec().goal.clone()),
                MpcSettings::default(),
            );
            let mut timed = Timed {
                inner: mpc,
                times: Vec::new(),
                terminations: BTreeMap::new(),
                errors: BTreeMap::new(),
            };
            let outcome = run((domain, &plant), &mut timed, ekf, seed);
            solves += outcome.planner_iterations;
            plans += timed.times.len();
            times.extend(timed.times);
            for (k, v) in timed.terminations {
                *terminations.entry(k).or_insert(0) += v;
            }
            for (k, v) in timed.errors {
                *errors.entry(k).or_insert(0) += v;
            }
            outcomes.push(outcome);
        }
        times.sort();
        println!(
            "{}: median {:.0} µs per plan, {:.2} QP solves per step, terminations {terminations:?}",
            plant.spec().name,
            times[times.len() / 2].as_secs_f64() * 1e6,
            solves as f64 / plans as f64,
        );
        if !errors.is_empty() {
            println!("  QP failures: {errors:?}");
        }
        describe("MPC + EKF", &outcomes);
        let random: Vec<Outcome> = (0..SEEDS)
            .map(|seed| {
                let mut planner = RandomPlanner::new(plant.spec().bounds.clone());
                run((domain, &plant), &mut planner, ekf, seed)
            })
            .collect();
        describe("Random + EKF", &random);
    }
    println!("Random inputs, final θ estimate, {SEEDS} seeds (mean ± s.e. over finite seeds):");
    for domain in [Domain::Cartpole, Domain::Aircraft] {
        let plant = plant(domain, Observability::Full);
        for (label, estimator) in [
            (
                "regression",
                regression as fn(&Arc<dyn Plant>) -> Box<dyn Estimator>,
            ),
            ("EKF", ekf),
        ] {
            let outcomes: Vec<Outcome> = (0..SEEDS)
                .map(|seed| {
                    let mut planner = RandomPlanner::new(plant.spec().bounds.clone());
                    run((domain, &plant), &mut planner, estimator, seed)
                })
                .collect();
            let scored: Vec<(f64, f64)> = outcomes
                .iter()
                .filter(|o| o.failure.is_none())
                .filter_map(|o| {
                    let log_p = o.belief.theta_log_density(o.theta_true.as_slice()).ok()?;
                    Some((o.belief.theta_trace(), log_p))
                })
                .filter(|(t, l)| t.is_finite() && l.is_finite())
                .collect();
            let (trace, se_trace) = mean_and_error(&scored.iter().map(|s| s.0).collect::<Vec<_>>());
            let (log_p, se_log_p) = mean_and_error(&scored.iter().map(|s| s.1).collect::<Vec<_>>());
            let diverged = outcomes.iter().filter(|o| o.max_abs_state > 1e6).count();
            println!(
                "  {:<16} {label:<10} tr Σθθ {trace:.4e} ± {se_trace:.1e}  log p {log_p:.2} ± \
                 {se_log_p:.2}  failed {}  diverged {diverged}",
                plant.spec().name,
                SEEDS as usize - scored.len(),
            );
        }
    }
}
