//! The scores of docs/spec.md §5 recomputed from a rollout's states and actions by formulas of
//! their own, with the goal and success tests written out here and the weights of docs/spec.md
//! §3's table (`Cost::miac`, which the shipped cells are checked against) rather than read from
//! the harness: `log p(θ̂)` by an LU decomposition (the harness uses Cholesky), the MIAC cost over the
//! true state each action was applied in, and success over the state each step ends in.

use std::f64::consts::PI;

use harness::domains::Domain;
use harness::paper::{CellSet, load_cells};
use harness::score::score_rollout;
use harness::solvers::Cost;
use harness::{Experiment, NoObserver, Registry, Rollout, Seed, SeedOutcome, Task, rollout};
use nalgebra::{DMatrix, DVector};

/// Relative agreement asked of every recomputed score.
const AGREEMENT: f64 = 1e-12;

struct MiacCell {
    file: &'static str,
    domain: Domain,
    goal: &'static [f64],
    success: fn(&[f64]) -> bool,
}

const UPRIGHT: MiacCell = MiacCell {
    file: "table2/cartpole-upright-full.toml",
    domain: Domain::CartpoleUpright,
    goal: &[0.0, PI, 0.0, 0.0],
    success: |x| {
        let error = (x[1] - PI).rem_euclid(2.0 * PI);
        let wrapped = if error > PI { error - 2.0 * PI } else { error };
        wrapped.abs() <= 12f64.to_radians()
    },
};

const AIRCRAFT: MiacCell = MiacCell {
    file: "table2/aircraft-full.toml",
    domain: Domain::Aircraft,
    goal: &[100.0, 0.0, 0.0, 0.0],
    success: |x| x[2] >= 0.0 && x[2] <= 30f64.to_radians() && x[1] >= 0.0,
};

fn rollouts(cell: &MiacCell, steps: usize) -> (Experiment, Vec<Rollout>) {
    let registry = Registry::builtin();
    let path = format!("{}/experiments/{}", env!("CARGO_MANIFEST_DIR"), cell.file);
    let text = std::fs::read_to_string(path).unwrap().replacen(
        "[cost]",
        &format!("steps = {steps}\n\n[cost]"),
        1,
    );
    let experiment = Experiment::from_toml(&text, &registry).unwrap();
    let done = experiment
        .solvers
        .iter()
        .flat_map(|name| {
            let entry = registry.get(name).unwrap();
            (0..3).filter_map(|seed| {
                rollout(&experiment.cell, entry, Seed(seed), &mut NoObserver).ok()
            })
        })
        .collect();
    (experiment, done)
}

fn quadratic(weights: &[f64], x: &[f64], centre: &[f64]) -> f64 {
    weights
        .iter()
        .zip(x.iter().zip(centre))
        .map(|(w, (x, c))| w * (x - c) * (x - c))
        .sum()
}

/// `log N(θ; μ, Σ) = −½ (θ − μ)ᵀ Σ⁻¹ (θ − μ) − ½ log det(2π Σ)`.
fn log_density(theta: &DVector<f64>, mean: &DVector<f64>, cov: &DMatrix<f64>) -> f64 {
    let error = theta - mean;
    let lu = cov.clone().lu();
    let solved = lu.solve(&error).unwrap();
    let det_2pi_cov = (2.0 * PI).powi(theta.len() as i32) * lu.determinant();
    -0.5 * error.dot(&solved) - 0.5 * det_2pi_cov.ln()
}

fn assert_agrees(what: &str, got: f64, expected: f64) {
    let scale = got.abs().max(expected.abs()).max(f64::MIN_POSITIVE);
    assert!(
        (got - expected).abs() <= AGREEMENT * scale,
        "{what}: harness {got:e}, recomputed {expected:e}"
    );
}

/// Checks every completed rollout of the cell's solvers on seeds 0..3; returns how many steps
/// of each succeeded.
fn check(cell: &MiacCell) -> Vec<usize> {
    let (experiment, done) = rollouts(cell, 12);
    let nx = cell.goal.len();
    let weights = Cost::miac(cell.domain, DVector::from_column_slice(cell.goal));
    let (q, input_weight) = (
        weights.state_weight.as_slice(),
        weights.input_weight.as_slice(),
    );
    let mut checked = 0;
    let mut successes_seen = Vec::new();
    for r in &done {
        let at = format!("{} seed {}", cell.file, r.seed);
        let score = score_rollout(&experiment.cell, r);
        let SeedOutcome::Completed(metrics) = &score.outcome else {
            continue;
        };
        assert_eq!(r.steps.len(), 12, "{at}");
        let n = nx + r.initial_theta.len();
        let belief = &r.final_belief;
        let theta = &r.steps.last().unwrap().theta;
        let theta_cov = belief.cov.view((nx, nx), (n - nx, n - nx)).into_owned();
        if theta_cov.iter().all(|v| *v == 0.0) {
            // The oracle knows θ: no density to score, no trace to report.
            assert_eq!(
                (metrics.log_density, metrics.theta_trace),
                (None, None),
                "{at}"
            );
        } else {
            let mean = belief.mean.rows(nx, n - nx).into_owned();
            let expected = log_density(theta, &mean, &theta_cov);
            assert_agrees(
                &format!("{at} log p"),
                metrics.log_density.unwrap(),
                expected,
            );
            let trace: f64 = (nx..n).map(|i| belief.cov[(i, i)]).sum();
            assert_agrees(
                &format!("{at} tr(Σθθ)"),
                metrics.theta_trace.unwrap(),
                trace,
            );
        }

        // The state each action was applied in: x_0, then the state after each earlier step.
        let applied_in =
            std::iter::once(&r.initial_state).chain(r.steps.iter().map(|step| &step.state));
        let stage_costs: Vec<f64> = r
            .steps
            .iter()
            .zip(applied_in)
            .map(|(step, x)| {
                let zero = vec![0.0; input_weight.len()];
                quadratic(q, x.as_slice(), cell.goal)
                    + quadratic(input_weight, step.action.as_slice(), &zero)
            })
            .collect();
        let cost = stage_costs.iter().sum::<f64>() / stage_costs.len() as f64;
        assert_agrees(&format!("{at} cost"), metrics.cost.unwrap(), cost);

        let successes = r
            .steps
            .iter()
            .filter(|step| (cell.success)(step.state.as_slice()))
            .count();
        let success = successes as f64 / r.steps.len() as f64;
        assert_eq!(metrics.success, Some(success), "{at} success");
        successes_seen.push(successes);
        checked += 1;
    }
    assert!(
        checked >= 9,
        "only {checked} completed rollouts of {}",
        cell.file
    );
    successes_seen
}

#[test]
fn upright_cartpole_scores_match_an_independent_recomputation() {
    let successes = check(&UPRIGHT);
    // The success test must have been exercised both ways.
    assert!(successes.iter().any(|&s| s > 0) && successes.iter().any(|&s| s < 12));
}

#[test]
fn aircraft_scores_match_an_independent_recomputation() {
    check(&AIRCRAFT);
}

/// The shipped files of the paper's cells and the suite's write out docs/spec.md §3's table, which
/// the tests and benchmarks take from `Cost::sysid` and `Cost::miac`: the two must agree.
#[test]
fn shipped_cells_write_the_costs_of_the_spec_table() {
    let registry = Registry::builtin();
    let experiments = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments");
    let cells = [CellSet::Paper, CellSet::Suite]
        .into_iter()
        .flat_map(|set| load_cells(&experiments, set, &registry, None).unwrap());
    for (_, experiment) in cells {
        let domain = Domain::all()
            .find(|d| d.name() == experiment.domain)
            .unwrap();
        let cell = &experiment.cell;
        let goal = cell.plant.spec().goal.clone();
        let table = match cell.task {
            Task::Sysid => Cost::sysid(domain, goal),
            Task::Miac => Cost::miac(domain, goal),
        };
        let measure = cell.cost.measure;
        assert_eq!(cell.cost, Cost { measure, ..table }, "{}", experiment.name);
    }
}
