//! Golden fixtures: the `seeds.json` of seeds `0..FIXTURE_SEEDS` of every cell of `miac
//! reproduce` and of the cells in [`FIXTURE_ONLY`], kept in `fixtures/<experiment>.json`.
//! Recomputing them must agree to 1e-9 relative, so a change that moves any number is listed as
//! (cell, solver, seed, metric).

use std::collections::BTreeMap;
use std::fmt;
use std::io;
use std::path::{Path, PathBuf};

use serde_json::Value;
use thiserror::Error;

use crate::experiment::{Experiment, LoadError, load_experiment};
use crate::fs::{WriteError, write_atomic};
use crate::output::seeds_json;
use crate::paper::load_cells;
use crate::registry::Registry;
use crate::run::{RunError, RunOptions, run};

pub const FIXTURE_SEEDS: u32 = 8;

/// Experiment files, relative to the experiments folder, that only the fixtures run: seeds that
/// fail or need a covariance repair.
pub const FIXTURE_ONLY: [&str; 1] = ["fixtures/failed-and-repaired.toml"];

/// Two numbers agree when `|a − b| ≤ RELATIVE_TOLERANCE · max(|a|, |b|)`.
pub const RELATIVE_TOLERANCE: f64 = 1e-9;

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

/// `(experiment name, fixture)` of every cell, in the order of `paper::CELLS`, then of
/// [`FIXTURE_ONLY`].
pub fn compute_all(
    experiments: &Path,
    registry: &Registry,
) -> Result<Vec<(String, String)>, FixtureError> {
    let mut cells: Vec<Experiment> = load_cells(experiments, registry, None)?
        .into_iter()
        .map(|(_, e)| e)
        .collect();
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

/// Recomputes every fixture first, then writes each atomically: a failure leaves the old set.
pub fn write_all(
    experiments: &Path,
    fixtures: &Path,
    registry: &Registry,
) -> Result<usize, FixtureError> {
    let computed = compute_all(experiments, registry)?;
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
        )
    }
}

/// One line per difference.
pub fn listing(differences: &[Difference]) -> String {
    differences.iter().map(|d| format!("{d}\n")).collect()
}

/// Numbers agree to [`RELATIVE_TOLERANCE`]; everything else, `null` (a non-finite number in
/// `seeds.json`) included, must be equal.
fn agree(expected: &Value, got: &Value) -> bool {
    match (expected, got) {
        (Value::Number(a), Value::Number(b)) => match (a.as_f64(), b.as_f64()) {
            (Some(a), Some(b)) => {
                a == b || (a - b).abs() <= RELATIVE_TOLERANCE * a.abs().max(b.abs())
            }
            _ => a == b,
        },
        (Value::Array(a), Value::Array(b)) => {
            a.len() == b.len() && a.iter().zip(b).all(|(a, b)| agree(a, b))
        }
        (Value::Object(a), Value::Object(b)) => {
            a.len() == b.len() && a.iter().all(|(k, v)| b.get(k).is_some_and(|w| agree(v, w)))
        }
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
    let mut differ =
        |solver: Option<&str>, seed, metric: &str, e: Option<&Value>, g: Option<&Value>| {
            differences.push(Difference {
                cell: cell.to_owned(),
                solver: solver.map(str::to_owned),
                seed,
                metric: metric.to_owned(),
                expected: text(e),
                got: text(g),
            })
        };
    let empty = serde_json::Map::new();
    let (header_e, header_g) = (
        expected.as_object().unwrap_or(&empty),
        got.as_object().unwrap_or(&empty),
    );
    let keys: std::collections::BTreeSet<&String> =
        header_e.keys().chain(header_g.keys()).collect();
    for key in keys.into_iter().filter(|k| *k != "results") {
        let (e, g) = (header_e.get(key), header_g.get(key));
        if !matches!((e, g), (Some(e), Some(g)) if agree(e, g)) {
            differ(None, None, key, e, g);
        }
    }
    let got_rows: BTreeMap<RowKey, _> = rows(got).into_iter().collect();
    let expected_rows = rows(expected);
    for ((solver, seed), row) in &expected_rows {
        let Some(other) = got_rows.get(&(solver.clone(), *seed)) else {
            differ(Some(solver), Some(*seed), "(row)", Some(&present), None);
            continue;
        };
        let fields: std::collections::BTreeSet<&String> = row.keys().chain(other.keys()).collect();
        for field in fields {
            let (e, g) = (row.get(field), other.get(field));
            if !matches!((e, g), (Some(e), Some(g)) if agree(e, g)) {
                differ(Some(solver), Some(*seed), field, e, g);
            }
        }
    }
    let expected_keys: std::collections::BTreeSet<&RowKey> =
        expected_rows.iter().map(|(k, _)| k).collect();
    for (solver, seed) in got_rows.keys().filter(|k| !expected_keys.contains(k)) {
        differ(Some(solver), Some(*seed), "(row)", None, Some(&present));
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

    #[test]
    fn comparison_allows_1e_9_relative_and_names_what_moved() {
        let expected = file(json!(0.5), 2);
        assert!(compare("cell", &expected, &file(json!(0.5 * (1.0 + 1e-12)), 2)).is_empty());
        let moved = compare("cell", &expected, &file(json!(0.5 * (1.0 + 1e-8)), 2));
        assert_eq!(moved.len(), 2);
        assert_eq!(moved[0].metric, "theta_trace");
        assert_eq!(moved[1].seed, Some(1));
        assert!(
            moved[0]
                .to_string()
                .starts_with("cell · bilqr · seed 0 · theta_trace: expected 0.5, got")
        );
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
