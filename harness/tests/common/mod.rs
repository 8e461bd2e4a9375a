//! Experiment files for the integration tests: the five plants of docs/spec.md §2 with the costs of
//! docs/spec.md §3, written as TOML so that every test also goes through the loader.
#![allow(dead_code)] // each test file uses a different part

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use harness::domains::Domain;
use harness::solvers::{Cost, Plan, PlanReport, Termination};
use harness::{Experiment, NoObserver, Registry, Rollout, Seed, rollout};
use nalgebra::DVector;

/// `(domain, observability)` of every plant.
pub const PLANTS: [(&str, &str); 5] = [
    ("cartpole", "full"),
    ("cartpole", "partial"),
    ("cartpole-upright", "full"),
    ("aircraft", "full"),
    ("aircraft", "partial"),
];

/// The `[cost]` table of docs/spec.md §3 for a domain and task, from `Cost::sysid` and
/// `Cost::miac` (goal and measure left to the plant's and the default).
pub fn cost_table(domain: &str, task: &str) -> String {
    let domain = Domain::all()
        .find(|d| d.name() == domain)
        .unwrap_or_else(|| panic!("{domain} is not a domain"));
    let goal = DVector::zeros(4);
    let cost = match task {
        "sysid" => Cost::sysid(domain, goal),
        _ => Cost::miac(domain, goal),
    };
    format!(
        "q = {:?}\nr = {:?}\nq_terminal = {:?}\nlambda_theta = {:?}\nlambda_rest = {:?}\n",
        cost.state_weight.as_slice(),
        cost.input_weight.as_slice(),
        cost.terminal_weight.as_slice(),
        cost.lambda_theta,
        cost.lambda_rest,
    )
}

pub fn experiment_toml(
    domain: &str,
    observability: &str,
    task: &str,
    solvers: &[&str],
    seeds: u32,
) -> String {
    let solvers: Vec<String> = solvers.iter().map(|s| format!("{s:?}")).collect();
    format!(
        "name = \"{domain}-{observability}-{task}\"\ndomain = \"{domain}\"\n\
         observability = \"{observability}\"\ntask = \"{task}\"\nsolvers = [{}]\nseeds = {seeds}\n\
         \n[cost]\n{}",
        solvers.join(", "),
        cost_table(domain, task)
    )
}

pub fn experiment(
    registry: &Registry,
    domain: &str,
    observability: &str,
    task: &str,
    solvers: &[&str],
    seeds: u32,
) -> Experiment {
    let text = experiment_toml(domain, observability, task, solvers, seeds);
    Experiment::from_toml(&text, registry).unwrap_or_else(|e| panic!("{e}\n{text}"))
}

/// An empty folder of this test binary's own.
pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A plan without a predicted horizon, as the test planners make them.
pub fn plan(action: DVector<f64>, termination: Termination, iterations: usize) -> Plan {
    Plan {
        action,
        report: PlanReport {
            termination,
            iterations,
            predicted: None,
        },
    }
}

/// One rollout of `solver` on `seed`, recording nothing.
pub fn rollout_of(e: &Experiment, registry: &Registry, solver: &str, seed: u32) -> Rollout {
    rollout(
        &e.cell,
        registry.get(solver).unwrap(),
        Seed(seed),
        &mut NoObserver,
    )
    .unwrap()
}

/// Every file below `dir` but the timing files (wall times), by path relative to `dir`.
pub fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, files: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for entry in fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(root, &path, files);
            } else if path.file_name().unwrap() != "timings.json" {
                let relative = path.strip_prefix(root).unwrap().to_owned();
                files.insert(relative, fs::read(&path).unwrap());
            }
        }
    }
    let mut files = BTreeMap::new();
    walk(dir, dir, &mut files);
    files
}

pub fn assert_same_results(expected: &Path, got: &Path) {
    let (expected, got) = (tree(expected), tree(got));
    let differing: Vec<String> = expected
        .keys()
        .chain(got.keys())
        .filter(|path| expected.get(*path) != got.get(*path))
        .map(|path| path.display().to_string())
        .collect();
    assert!(differing.is_empty(), "files that differ: {differing:?}");
}
