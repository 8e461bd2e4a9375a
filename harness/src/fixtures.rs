//! Golden fixtures: the `seeds.json` of seeds `0..FIXTURE_SEEDS` of every cell of `miac
//! reproduce` (the paper's and `--suite`'s) and of the cells in [`FIXTURE_ONLY`], kept in `fixtures/<experiment>.json`, each row
//! with its rounding spread: how far its values moved when the fixtures were written and rerun
//! with one-ulp perturbations ([`domains::perturb`]). A recomputation must agree to within what
//! rounding can do ([`tolerance`]); a seed whose values jumped is `sensitive` and only its
//! [`Comparison::AlwaysExact`] fields are checked, and one whose status or failure changed under
//! a perturbation is `unstable` and not checked at all. A change is listed as (cell, solver, seed,
//! metric).

use std::collections::BTreeMap;
use std::fmt;
use std::io;
use std::path::{Path, PathBuf};

use serde_json::Value;
use thiserror::Error;

use crate::experiment::{Experiment, LoadError, load_experiment};
use crate::fs::{WriteError, write_atomic};
use crate::output::{Comparison, SeedField, seeds_json};
use crate::paper::{CellSet, load_cells};
use crate::registry::Registry;
use crate::run::{RunError, RunOptions, run};
use domains::perturb::{POINTS, Point};

pub const FIXTURE_SEEDS: u32 = 8;

/// Experiment files, relative to the experiments folder, that only the fixtures run: BiLQR under
/// the trace and logdet measures, and seeds that fail or need a covariance repair.
pub const FIXTURE_ONLY: [&str; 3] = [
    "fixtures/cartpole-full-trace.toml",
    "fixtures/cartpole-full-logdet.toml",
    "fixtures/failed-seeds.toml",
];

/// A metric may move by this many times its measured rounding spread.
pub const MARGIN: f64 = 16.0;

/// And by this many units of its own last place, so that a spread of 0 allows a last-bit change.
pub const FLOOR_ULPS: f64 = 4.0;

/// A seed is sensitive when a one-ulp perturbation moves one of its metrics by more than this
/// (relative to the metric, or absolute below 1), or changes a field that is not a metric.
pub const JUMP: f64 = 1e-6;

/// How a row's field is compared: as [`SeedField::comparison`] says, and a field no row of
/// `seeds.json` has (a fixture of another build) exactly.
fn comparison(field: &str) -> Comparison {
    SeedField::of_key(field).map_or(Comparison::Exact, SeedField::comparison)
}

/// The keys compared `as`, joined by commas, for the rule a fixture states.
fn keys_compared(how: Comparison) -> String {
    SeedField::ALL
        .into_iter()
        .filter(|f| f.comparison() == how)
        .map(SeedField::key)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The key, in a fixture's header and in each of its rows, of the rounding information.
const ROUNDING: &str = "rounding";

/// The key, in a row's rounding, of whether a perturbation changed one of its
/// [`Comparison::AlwaysExact`] fields: a status that flips under rounding is not pinned, and the row is not compared.
const UNSTABLE: &str = "unstable";

#[derive(Debug, Error)]
pub enum FixtureError {
    #[error(transparent)]
    Load(#[from] LoadError),
    #[error("{name}: {source}")]
    Run { name: String, source: RunError },
    #[error("cannot read {path}: {source}; regenerate with `miac fixtures --write`")]
    Read { path: PathBuf, source: io::Error },
    #[error("{path} is not valid JSON: {message}; regenerate with `miac fixtures --write`")]
    Parse { path: PathBuf, message: String },
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(
        "writing fixtures measures rounding spreads with one-ulp perturbations; build with them: \
         `cargo run -p harness --features perturb --bin miac -- fixtures --write`"
    )]
    NoPerturbation,
}

/// The fixture of one experiment: its `seeds.json`, whatever seed count the file names.
pub fn compute(mut experiment: Experiment, registry: &Registry) -> Result<String, FixtureError> {
    experiment.seeds = FIXTURE_SEEDS;
    let results =
        run(&experiment, registry, &RunOptions::default()).map_err(|source| FixtureError::Run {
            name: experiment.name.clone(),
            source,
        })?;
    seeds_json(&experiment, &results).map_err(|source| {
        FixtureError::Write(WriteError {
            path: PathBuf::from(format!("{}.json", experiment.name)),
            source,
        })
    })
}

/// `(experiment name, fixture)` of every cell, in the order of `paper::CELLS`, then of the
/// suite's cells, then of [`FIXTURE_ONLY`].
pub fn compute_all(
    experiments: &Path,
    registry: &Registry,
) -> Result<Vec<(String, String)>, FixtureError> {
    let mut cells = Vec::new();
    for set in [CellSet::Paper, CellSet::Suite] {
        cells.extend(
            load_cells(experiments, set, registry, None)?
                .into_iter()
                .map(|(_, e)| e),
        );
    }
    for file in FIXTURE_ONLY {
        cells.push(load_experiment(&experiments.join(file), registry, None)?);
    }
    cells
        .into_iter()
        .map(|e| Ok((e.name.clone(), compute(e, registry)?)))
        .collect()
}

pub fn fixture_path(fixtures: &Path, name: &str) -> PathBuf {
    fixtures.join(format!("{name}.json"))
}

/// Recomputes every fixture, unperturbed and under each perturbation of [`perturbations`], then
/// writes each with its rounding spreads atomically: a failure leaves the old set.
pub fn write_all(
    experiments: &Path,
    fixtures: &Path,
    registry: &Registry,
) -> Result<usize, FixtureError> {
    let computed = compute_with_spreads(experiments, registry)?;
    std::fs::create_dir_all(fixtures).map_err(|source| WriteError {
        path: fixtures.to_owned(),
        source,
    })?;
    for (name, text) in &computed {
        let path = fixture_path(fixtures, name);
        write_atomic(&path, text.as_bytes()).map_err(|source| WriteError { path, source })?;
    }
    Ok(computed.len())
}

/// The one-ulp perturbations whose spreads a fixture stores: each point, up and down, and every
/// point at once, up and down (another machine rounds differently in many places at once, and on
/// chaotic seeds the moves of a combination are not the largest of its parts').
pub fn perturbations() -> Vec<(Vec<Point>, bool)> {
    POINTS
        .iter()
        .map(|&p| vec![p])
        .chain([POINTS.to_vec()])
        .flat_map(|points| [(points.clone(), true), (points, false)])
        .collect()
}

#[cfg(feature = "perturb")]
fn compute_with_spreads(
    experiments: &Path,
    registry: &Registry,
) -> Result<Vec<(String, String)>, FixtureError> {
    domains::perturb::set(&[], true);
    let baseline = compute_all(experiments, registry)?;
    let mut perturbed = Vec::new();
    for (points, up) in perturbations() {
        domains::perturb::set(&points, up);
        let run = compute_all(experiments, registry);
        domains::perturb::set(&[], true);
        perturbed.push(run?);
    }
    baseline
        .into_iter()
        .enumerate()
        .map(|(i, (name, text))| {
            let path = PathBuf::from(format!("{name}.json"));
            let mut fixture = parse(&text, &path)?;
            let runs = perturbed
                .iter()
                .map(|run| parse(&run[i].1, &path))
                .collect::<Result<Vec<_>, _>>()?;
            annotate(&mut fixture, &runs);
            let mut out = String::new();
            pretty(&fixture, &key_order(&text), 0, &mut out);
            Ok((name, out + "\n"))
        })
        .collect()
}

#[cfg(not(feature = "perturb"))]
fn compute_with_spreads(
    _experiments: &Path,
    _registry: &Registry,
) -> Result<Vec<(String, String)>, FixtureError> {
    Err(FixtureError::NoPerturbation)
}

/// Adds to each row of `fixture` its `rounding`: the largest move of each metric over the
/// perturbed `runs`, and whether the seed is sensitive; and a header saying how it was measured.
pub fn annotate(fixture: &mut Value, runs: &[Value]) {
    let runs: Vec<BTreeMap<RowKey, serde_json::Map<String, Value>>> = runs
        .iter()
        .map(|run| rows(run).into_iter().map(|(k, r)| (k, r.clone())).collect())
        .collect();
    let Some(Value::Array(results)) = fixture.get_mut("results") else {
        return;
    };
    for row in results.iter_mut().filter_map(Value::as_object_mut) {
        let key = (
            row["solver"].as_str().unwrap_or_default().to_owned(),
            row["seed"].as_u64().unwrap_or_default(),
        );
        let mut spread = serde_json::Map::new();
        let (mut sensitive, mut unstable) = (false, false);
        for run in &runs {
            let Some(other) = run.get(&key) else {
                (sensitive, unstable) = (true, true);
                continue;
            };
            unstable |= SeedField::ALL
                .into_iter()
                .filter(|f| f.comparison() == Comparison::AlwaysExact)
                .any(|f| other.get(f.key()) != row.get(f.key()));
            for (field, value) in row.iter().filter(|(f, _)| *f != ROUNDING) {
                let moved = other.get(field);
                match (value.as_f64(), moved.and_then(Value::as_f64)) {
                    (Some(a), Some(b)) if comparison(field) == Comparison::WithinSpread => {
                        let change = (a - b).abs();
                        sensitive |= change > JUMP * a.abs().max(1.0);
                        let widest = spread.get(field).and_then(Value::as_f64).unwrap_or(0.0);
                        spread.insert(field.clone(), Value::from(widest.max(change)));
                    }
                    _ => sensitive |= moved != Some(value),
                }
            }
        }
        let mut rounding = serde_json::Map::new();
        rounding.insert("sensitive".into(), Value::from(sensitive));
        rounding.insert(UNSTABLE.into(), Value::from(unstable));
        rounding.insert("spread".into(), Value::Object(spread));
        row.insert(ROUNDING.into(), Value::Object(rounding));
    }
    let counted = |sensitive: bool| {
        results
            .iter()
            .filter(|r| r[ROUNDING]["sensitive"] == Value::from(sensitive))
            .count()
    };
    let unstable_rows = results
        .iter()
        .filter(|r| r[ROUNDING][UNSTABLE] == Value::Bool(true))
        .count();
    let header = serde_json::json!({
        "perturbations": perturbations()
            .iter()
            .map(|(points, up)| {
                let names: Vec<&str> = points
                    .iter()
                    .map(|p| solvers::perturbation_name(*p))
                    .collect();
                format!("{} {}", names.join(" and "), if *up { "+1 ulp" } else { "-1 ulp" })
            })
            .collect::<Vec<_>>(),
        "sensitive_rows": counted(true),
        "exact_rows": counted(false),
        "unstable_rows": unstable_rows,
        "rule": format!(
            "a metric ({}) may move by {MARGIN} x its spread + {FLOOR_ULPS} ulp; other fields \
             exactly; a sensitive row (a metric moved by more than {JUMP:e} or another field \
             changed under a perturbation) is checked only on {}; an unstable row (one of those \
             changed under a perturbation) is not checked",
            keys_compared(Comparison::WithinSpread),
            keys_compared(Comparison::AlwaysExact)
        ),
    });
    fixture
        .as_object_mut()
        .expect("a fixture is an object")
        .insert(ROUNDING.into(), header);
}

/// Keys in the order they first appear in `text`: the order of `seeds.json`, which `Value`
/// forgets. Only writing fixtures needs it, and writing needs the `perturb` feature.
#[cfg(any(feature = "perturb", test))]
fn key_order(text: &str) -> Vec<String> {
    let mut order: Vec<String> = Vec::new();
    for line in text.lines() {
        let line = line.trim_start();
        if let Some(key) = line.strip_prefix('"').and_then(|l| l.split_once("\": ")) {
            if !order.iter().any(|k| k == key.0) {
                order.push(key.0.to_owned());
            }
        }
    }
    order.push(ROUNDING.to_owned());
    order
}

/// `value` as `serde_json::to_string_pretty` writes it, object keys in `order` (others last).
#[cfg(any(feature = "perturb", test))]
fn pretty(value: &Value, order: &[String], indent: usize, out: &mut String) {
    let pad = |n: usize| "  ".repeat(n);
    match value {
        Value::Array(items) if !items.is_empty() => {
            out.push_str("[\n");
            for (i, item) in items.iter().enumerate() {
                out.push_str(&pad(indent + 1));
                pretty(item, order, indent + 1, out);
                out.push_str(if i + 1 < items.len() { ",\n" } else { "\n" });
            }
            out.push_str(&pad(indent));
            out.push(']');
        }
        Value::Object(map) if !map.is_empty() => {
            let mut keys: Vec<&String> = map.keys().collect();
            keys.sort_by_key(|k| order.iter().position(|o| o == *k).unwrap_or(order.len()));
            out.push_str("{\n");
            for (i, key) in keys.iter().enumerate() {
                out.push_str(&format!(
                    "{}{}: ",
                    pad(indent + 1),
                    Value::from(key.as_str())
                ));
                pretty(&map[*key], order, indent + 1, out);
                out.push_str(if i + 1 < keys.len() { ",\n" } else { "\n" });
            }
            out.push_str(&pad(indent));
            out.push('}');
        }
        other => out.push_str(&other.to_string()),
    }
}

/// What a field of a row may do: `None` when it is not compared (a metric of a sensitive seed),
/// `Some(0.0)` when it must be equal, else the absolute amount a metric may move.
pub fn tolerance(row: &serde_json::Map<String, Value>, field: &str) -> Option<f64> {
    let rounding = row.get(ROUNDING);
    if rounding.is_some_and(|r| r[UNSTABLE] == Value::Bool(true)) {
        return None;
    }
    let sensitive = rounding.is_some_and(|r| r["sensitive"] == Value::Bool(true));
    let how = comparison(field);
    if sensitive && how != Comparison::AlwaysExact {
        return None;
    }
    let value = row.get(field).and_then(Value::as_f64);
    match (how == Comparison::WithinSpread, value) {
        (true, Some(v)) => {
            let spread = rounding
                .and_then(|r| r["spread"].get(field))
                .and_then(Value::as_f64)
                .unwrap_or(0.0);
            Some(MARGIN * spread + FLOOR_ULPS * f64::EPSILON * v.abs())
        }
        _ => Some(0.0),
    }
}

/// Every difference between the stored fixtures and a recomputation.
pub fn check_all(
    experiments: &Path,
    fixtures: &Path,
    registry: &Registry,
) -> Result<Vec<Difference>, FixtureError> {
    let mut differences = Vec::new();
    for (name, got) in compute_all(experiments, registry)? {
        let expected = read(&fixture_path(fixtures, &name))?;
        differences.extend(compare(&name, &expected, &parse(&got, Path::new(&name))?));
    }
    Ok(differences)
}

pub fn read(path: &Path) -> Result<Value, FixtureError> {
    let text = std::fs::read_to_string(path).map_err(|source| FixtureError::Read {
        path: path.to_owned(),
        source,
    })?;
    parse(&text, path)
}

fn parse(text: &str, path: &Path) -> Result<Value, FixtureError> {
    serde_json::from_str(text).map_err(|e| FixtureError::Parse {
        path: path.to_owned(),
        message: e.to_string(),
    })
}

/// One value that moved. `solver` and `seed` are `None` for the cell's header fields.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    pub cell: String,
    pub solver: Option<String>,
    pub seed: Option<u64>,
    pub metric: String,
    pub expected: String,
    pub got: String,
    /// What the comparison allowed: `Some(0.0)` exact, `Some(t)` a move up to `t`; `None` for a
    /// row or header field.
    pub allowed: Option<f64>,
    /// The seed is sensitive: only its [`Comparison::AlwaysExact`] fields are compared.
    pub sensitive: bool,
}

impl fmt::Display for Difference {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} · {} · seed {} · {}: expected {}, got {}",
            self.cell,
            self.solver.as_deref().unwrap_or("-"),
            self.seed.map_or("-".to_owned(), |s| s.to_string()),
            self.metric,
            self.expected,
            self.got
        )?;
        let seed = if self.sensitive {
            "sensitive seed"
        } else {
            "seed"
        };
        match self.allowed {
            Some(t) if t > 0.0 => write!(f, " (allowed ±{t:.1e}, rounding spread)"),
            Some(_) => write!(f, " (exact, {seed})"),
            None => Ok(()),
        }
    }
}

/// One line per difference.
pub fn listing(differences: &[Difference]) -> String {
    differences.iter().map(|d| format!("{d}\n")).collect()
}

/// Numbers agree to within `tolerance`; everything else, `null` (a non-finite number in
/// `seeds.json`) included, must be equal.
fn agree(expected: &Value, got: &Value, tolerance: f64) -> bool {
    match (expected.as_f64(), got.as_f64()) {
        (Some(a), Some(b)) => a == b || (a - b).abs() <= tolerance,
        _ => expected == got,
    }
}

fn text(value: Option<&Value>) -> String {
    value.map_or("(missing)".to_owned(), Value::to_string)
}

type RowKey = (String, u64);

/// Rows of `results` by (solver, seed), in file order.
fn rows(file: &Value) -> Vec<(RowKey, &serde_json::Map<String, Value>)> {
    let Some(Value::Array(rows)) = file.get("results") else {
        return Vec::new();
    };
    rows.iter()
        .filter_map(|row| {
            let row = row.as_object()?;
            let solver = row.get("solver")?.as_str()?.to_owned();
            let seed = row.get("seed")?.as_u64()?;
            Some(((solver, seed), row))
        })
        .collect()
}

/// Every field of `expected` and `got` that disagrees: the header fields, then each row matched
/// by (solver, seed), then rows only one side has.
pub fn compare(cell: &str, expected: &Value, got: &Value) -> Vec<Difference> {
    let mut differences = Vec::new();
    let present = Value::from("present");
    let mut differ = |solver: Option<&str>,
                      seed,
                      metric: &str,
                      e: Option<&Value>,
                      g: Option<&Value>,
                      allowed: Option<f64>,
                      sensitive: bool| {
        differences.push(Difference {
            cell: cell.to_owned(),
            solver: solver.map(str::to_owned),
            seed,
            metric: metric.to_owned(),
            expected: text(e),
            got: text(g),
            allowed,
            sensitive,
        })
    };
    let empty = serde_json::Map::new();
    let (header_e, header_g) = (
        expected.as_object().unwrap_or(&empty),
        got.as_object().unwrap_or(&empty),
    );
    let keys: std::collections::BTreeSet<&String> =
        header_e.keys().chain(header_g.keys()).collect();
    for key in keys
        .into_iter()
        .filter(|k| *k != "results" && *k != ROUNDING)
    {
        let (e, g) = (header_e.get(key), header_g.get(key));
        if !matches!((e, g), (Some(e), Some(g)) if e == g) {
            differ(None, None, key, e, g, None, false);
        }
    }
    let got_rows: BTreeMap<RowKey, _> = rows(got).into_iter().collect();
    let expected_rows = rows(expected);
    for ((solver, seed), row) in &expected_rows {
        let Some(other) = got_rows.get(&(solver.clone(), *seed)) else {
            differ(
                Some(solver),
                Some(*seed),
                "(row)",
                Some(&present),
                None,
                None,
                false,
            );
            continue;
        };
        let sensitive = row
            .get(ROUNDING)
            .is_some_and(|r| r["sensitive"] == Value::Bool(true));
        let fields: std::collections::BTreeSet<&String> = row.keys().chain(other.keys()).collect();
        for field in fields.into_iter().filter(|f| *f != ROUNDING) {
            let (e, g) = (row.get(field), other.get(field));
            let allowed = tolerance(row, field);
            let Some(t) = allowed else { continue };
            if !matches!((e, g), (Some(e), Some(g)) if agree(e, g, t)) {
                differ(Some(solver), Some(*seed), field, e, g, allowed, sensitive);
            }
        }
    }
    let expected_keys: std::collections::BTreeSet<&RowKey> =
        expected_rows.iter().map(|(k, _)| k).collect();
    for (solver, seed) in got_rows.keys().filter(|k| !expected_keys.contains(k)) {
        differ(
            Some(solver),
            Some(*seed),
            "(row)",
            None,
            Some(&present),
            None,
            false,
        );
    }
    differences
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn file(theta_trace: Value, seeds: u64) -> Value {
        json!({
            "experiment": "cell",
            "results": (0..seeds)
                .map(|s| json!({"solver": "bilqr", "seed": s, "theta_trace": theta_trace, "status": "completed"}))
                .collect::<Vec<_>>(),
        })
    }

    fn with_rounding(mut file: Value, sensitive: bool, spread: f64) -> Value {
        for row in file["results"].as_array_mut().unwrap() {
            row[ROUNDING] = json!({"sensitive": sensitive, "spread": {"theta_trace": spread}});
        }
        file
    }

    #[test]
    fn comparison_allows_the_margin_times_the_spread_and_names_what_moved() {
        let expected = with_rounding(file(json!(0.5), 2), false, 1e-10);
        let allowed = MARGIN * 1e-10 + FLOOR_ULPS * f64::EPSILON * 0.5;
        assert!(compare("cell", &expected, &file(json!(0.5 + 0.9 * allowed), 2)).is_empty());
        let moved = compare("cell", &expected, &file(json!(0.5 + 1.1 * allowed), 2));
        assert_eq!(moved.len(), 2);
        assert_eq!(moved[0].metric, "theta_trace");
        assert_eq!(moved[1].seed, Some(1));
        assert!(
            moved[0]
                .to_string()
                .starts_with("cell · bilqr · seed 0 · theta_trace: expected 0.5, got")
        );
        assert!(
            moved[0]
                .to_string()
                .ends_with("(allowed ±1.6e-9, rounding spread)")
        );
    }

    #[test]
    fn a_value_without_spread_may_only_change_its_last_bits() {
        let expected = file(json!(0.5), 1);
        assert!(compare("cell", &expected, &file(json!(0.5f64.next_up()), 1)).is_empty());
        assert_eq!(
            compare("cell", &expected, &file(json!(0.5 + 1e-12), 1)).len(),
            1
        );
    }

    #[test]
    fn a_sensitive_seed_checks_its_status_exactly_and_not_its_metrics() {
        let expected = with_rounding(file(json!(0.5), 1), true, 1e-10);
        assert!(compare("cell", &expected, &file(json!(0.7), 1)).is_empty());
        let mut failed = file(json!(0.5), 1);
        failed["results"][0]["status"] = json!("failed");
        let moved = compare("cell", &expected, &failed);
        assert_eq!(moved.len(), 1);
        assert!(moved[0].to_string().ends_with("(exact, sensitive seed)"));
    }

    #[test]
    fn annotating_marks_a_jump_sensitive_and_keeps_the_widest_move_as_spread() {
        let mut fixture = file(json!(0.5), 1);
        annotate(
            &mut fixture,
            &[file(json!(0.5 + 1e-15), 1), file(json!(0.5 - 3e-15), 1)],
        );
        let rounding = &fixture["results"][0][ROUNDING];
        assert_eq!(rounding["sensitive"], json!(false));
        let spread = rounding["spread"]["theta_trace"].as_f64().unwrap();
        assert!((spread - 3e-15).abs() < 1e-16, "{spread}");
        let mut jumped = file(json!(0.5), 1);
        annotate(&mut jumped, &[file(json!(0.6), 1)]);
        assert_eq!(jumped["results"][0][ROUNDING]["sensitive"], json!(true));
        let mut branched = file(json!(0.5), 1);
        let mut failed = file(json!(0.5), 1);
        failed["results"][0]["status"] = json!("failed");
        annotate(&mut branched, &[failed]);
        assert_eq!(branched["results"][0][ROUNDING]["sensitive"], json!(true));
        assert_eq!(branched["results"][0][ROUNDING][UNSTABLE], json!(true));
        assert_eq!(branched[ROUNDING]["sensitive_rows"], json!(1));
        assert_eq!(branched[ROUNDING]["unstable_rows"], json!(1));
        assert_eq!(jumped["results"][0][ROUNDING][UNSTABLE], json!(false));
    }

    #[test]
    fn an_unstable_row_is_not_compared_and_a_sensitive_one_is_on_its_status() {
        let mut unstable = file(json!(0.5), 1);
        let mut failed = file(json!(0.5), 1);
        failed["results"][0]["status"] = json!("failed");
        annotate(&mut unstable, &[failed.clone()]);
        assert!(compare("cell", &unstable, &failed).is_empty());
        let mut sensitive = file(json!(0.5), 1);
        annotate(&mut sensitive, &[file(json!(0.6), 1)]);
        assert_eq!(compare("cell", &sensitive, &failed).len(), 1);
    }

    #[test]
    fn written_fixtures_keep_the_key_order_of_seeds_json() {
        let text = "{\n  \"b\": 1,\n  \"a\": [\n    {\n      \"z\": null,\n      \"y\": 0.25\n    }\n  ]\n}";
        let mut out = String::new();
        pretty(
            &serde_json::from_str(text).unwrap(),
            &key_order(text),
            0,
            &mut out,
        );
        assert_eq!(out, text);
    }

    #[test]
    fn null_only_matches_null_and_missing_rows_are_listed() {
        let expected = file(Value::Null, 1);
        assert!(compare("cell", &expected, &file(Value::Null, 1)).is_empty());
        assert_eq!(compare("cell", &expected, &file(json!(1.0), 1)).len(), 1);
        let extra = compare("cell", &expected, &file(Value::Null, 2));
        assert_eq!(extra.len(), 1);
        assert_eq!(
            (extra[0].metric.as_str(), extra[0].seed),
            ("(row)", Some(1))
        );
        assert_eq!(
            compare("cell", &file(Value::Null, 2), &expected)[0].got,
            "(missing)"
        );
    }
}
