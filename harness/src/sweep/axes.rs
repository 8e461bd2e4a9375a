//! A sweep's axes: fields of an experiment named by their dotted path (`cost.lambda_theta`,
//! `plant.v`, `bilqr.horizon`, `domain`), each with a list of values; the `[grid]` axes combine in
//! every way, the `[zip]` axes move together as one more axis of the grid. A point is one value
//! of every axis, written into the base experiment's TOML before it is checked like any file.

use thiserror::Error;
use toml_edit::{DocumentMut, Item, Table};

/// The fields a sweep sets itself: its points are named after their values, and every point runs
/// the sweep's solvers and seeds.
const SET_BY_THE_SWEEP: [&str; 4] = ["name", "solvers", "reference", "seeds"];

/// One field and the values it takes.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// The dotted path, e.g. `cost.lambda_theta`.
    pub path: String,
    pub values: Vec<toml::Value>,
}

impl Axis {
    /// The last part of the path, which names the axis in point names: `lambda_theta`.
    pub fn short_name(&self) -> &str {
        self.path.rsplit('.').next().unwrap_or(&self.path)
    }

    /// Whether every value is a number: then the sweep plots each metric against it.
    pub fn is_numeric(&self) -> bool {
        self.values.iter().all(|v| number(v).is_some())
    }
}

/// One dimension of the grid: a single axis, or zipped axes of equal length.
#[derive(Debug, Clone, PartialEq)]
pub struct Dimension {
    pub axes: Vec<Axis>,
}

impl Dimension {
    /// How many values each of its axes takes.
    pub fn len(&self) -> usize {
        self.axes.first().map_or(0, |a| a.values.len())
    }
}

#[derive(Debug, Error, PartialEq)]
pub enum AxisError {
    #[error("{field}.{path:?}: {problem}")]
    Axis {
        field: &'static str,
        path: String,
        problem: String,
    },
    #[error("zip: its axes must have as many values each; {lengths}")]
    ZipLengths { lengths: String },
}

/// The dimensions of `grid` (each key one axis) and `zip` (all keys one dimension), checked:
/// every value list is a non-empty array, no path is set twice or is one the sweep sets itself.
pub fn dimensions(
    grid: Option<&toml::Table>,
    zip: Option<&toml::Table>,
) -> Result<Vec<Dimension>, AxisError> {
    let mut dimensions = Vec::new();
    let mut seen: Vec<String> = Vec::new();
    let mut axes_of = |field: &'static str, table: &toml::Table| -> Result<Vec<Axis>, AxisError> {
        let mut axes = Vec::new();
        for (path, values) in table {
            let problem = |problem: &str| AxisError::Axis {
                field,
                path: path.clone(),
                problem: problem.to_owned(),
            };
            if path.split('.').any(str::is_empty) {
                return Err(problem("not a dotted path of an experiment field"));
            }
            if SET_BY_THE_SWEEP.contains(&path.as_str()) {
                return Err(problem(
                    "the sweep sets name, solvers, reference and seeds of every point itself",
                ));
            }
            if seen.contains(path) {
                return Err(problem("set by more than one axis"));
            }
            let toml::Value::Array(values) = values else {
                return Err(problem("must be an array of the values the field takes"));
            };
            if values.is_empty() {
                return Err(problem("must have at least one value"));
            }
            seen.push(path.clone());
            axes.push(Axis {
                path: path.clone(),
                values: values.clone(),
            });
        }
        Ok(axes)
    };
    for axis in axes_of("grid", grid.unwrap_or(&toml::Table::new()))? {
        dimensions.push(Dimension { axes: vec![axis] });
    }
    let zipped = axes_of("zip", zip.unwrap_or(&toml::Table::new()))?;
    if !zipped.is_empty() {
        let zip = Dimension { axes: zipped };
        if zip.axes.iter().any(|a| a.values.len() != zip.len()) {
            let lengths = zip
                .axes
                .iter()
                .map(|a| format!("{} has {}", a.path, a.values.len()))
                .collect::<Vec<_>>()
                .join(", ");
            return Err(AxisError::ZipLengths { lengths });
        }
        dimensions.push(zip);
    }
    Ok(dimensions)
}

/// Every combination of one position per dimension, the last dimension fastest.
pub fn grid(dimensions: &[Dimension]) -> Vec<Vec<usize>> {
    dimensions.iter().fold(vec![Vec::new()], |combinations, d| {
        combinations
            .iter()
            .flat_map(|c| {
                (0..d.len()).map(move |i| {
                    let mut next = c.clone();
                    next.push(i);
                    next
                })
            })
            .collect()
    })
}

/// Sets the field at `path` of `document` to `value`, making the tables on the way if the base
/// leaves them out (`bilqr.horizon` in a file without `[bilqr]`).
pub fn set(document: &mut DocumentMut, path: &str, value: &toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = path.split('.').collect();
    let (last, tables) = parts.split_last().ok_or("an empty path")?;
    let mut table: &mut Table = document.as_table_mut();
    for (depth, part) in tables.iter().enumerate() {
        let entry = table
            .entry(part)
            .or_insert_with(|| Item::Table(Table::new()));
        table = entry.as_table_mut().ok_or_else(|| {
            format!(
                "{} is a value in the base experiment, not a table",
                parts[..=depth].join(".")
            )
        })?;
    }
    let value: toml_edit::Value = value
        .to_string()
        .parse()
        .map_err(|e| format!("cannot write {value} into TOML: {e}"))?;
    table.insert(last, Item::Value(value));
    Ok(())
}

/// A value as point names and table columns show it: strings without quotes, numbers as written
/// by Rust (`1000000`, `0.1`), arrays joined by commas.
pub fn label(value: &toml::Value) -> String {
    match value {
        toml::Value::String(s) => s.clone(),
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(f) => f.to_string(),
        toml::Value::Boolean(b) => b.to_string(),
        toml::Value::Array(values) => values.iter().map(label).collect::<Vec<_>>().join(","),
        other => other.to_string(),
    }
}

/// The value as a number, if it is one.
pub fn number(value: &toml::Value) -> Option<f64> {
    match value {
        toml::Value::Integer(i) => Some(*i as f64),
        toml::Value::Float(f) => Some(*f),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str) -> toml::Table {
        text.parse().unwrap()
    }

    #[test]
    fn a_grid_runs_every_combination_and_a_zip_moves_together() {
        let grid = table("a = [1, 2, 3]\nb = [\"x\", \"y\"]");
        let zip = table("c = [10, 20]\nd = [true, false]");
        let dimensions = dimensions(Some(&grid), Some(&zip)).unwrap();
        assert_eq!(dimensions.len(), 3);
        let points = super::grid(&dimensions);
        assert_eq!(points.len(), 3 * 2 * 2);
        assert_eq!(points[0], vec![0, 0, 0]);
        assert_eq!(points[1], vec![0, 0, 1]);
        assert_eq!(points[11], vec![2, 1, 1]);
    }

    #[test]
    fn zipped_axes_of_unequal_length_are_refused() {
        let zip = table("c = [10, 20]\nd = [true]");
        let error = dimensions(None, Some(&zip)).unwrap_err();
        assert_eq!(
            error.to_string(),
            "zip: its axes must have as many values each; c has 2, d has 1"
        );
    }

    #[test]
    fn an_axis_over_a_field_the_sweep_sets_or_without_values_is_refused() {
        for (text, problem) in [
            ("seeds = [1, 2]", "the sweep sets"),
            ("\"cost.q\" = []", "at least one value"),
            ("\"cost.lambda_theta\" = 3", "must be an array"),
            ("\"cost..q\" = [1]", "dotted path"),
        ] {
            let error = dimensions(Some(&table(text)), None)
                .unwrap_err()
                .to_string();
            assert!(error.contains(problem), "{text}: {error}");
        }
    }

    #[test]
    fn set_writes_nested_fields_and_makes_missing_tables() {
        let mut document: DocumentMut = "name = \"x\"\n[cost]\nq = [1.0]\n".parse().unwrap();
        set(&mut document, "cost.lambda_theta", &toml::Value::Float(0.5)).unwrap();
        set(&mut document, "bilqr.horizon", &toml::Value::Integer(7)).unwrap();
        let text = document.to_string();
        let back: toml::Table = text.parse().unwrap();
        assert_eq!(back["cost"]["lambda_theta"].as_float(), Some(0.5));
        assert_eq!(back["bilqr"]["horizon"].as_integer(), Some(7));
        let error = set(&mut document, "name.first", &toml::Value::Integer(1)).unwrap_err();
        assert!(error.contains("name is a value"), "{error}");
    }
}
