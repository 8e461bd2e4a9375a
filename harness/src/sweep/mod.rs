//! `miac sweep SWEEP.toml`: a grid of experiments from one base (docs/design.md, Sweeps). The
//! sweep file names a base experiment (a file, several files, or one inline) and axes over its
//! fields by dotted path; every point is a cell of its own, with its name, fingerprint and
//! per-seed files under `<out>/<point>/`, run, resumed, sharded and merged like `miac reproduce`,
//! and then one tidy table over every point, solver and seed, a summary with paired sign tests
//! against the sweep's reference solver, and plots against each numeric axis.
//!
//! ```toml
//! name = "lambda-theta"
//! base = "../table2/cartpole-upright-full.toml"   # or ["a.toml", "b.toml"], or a [base] table
//! solvers = ["bilqr", "mpc+ekf"]                   # optional: the base's otherwise
//! reference = "mpc+ekf"                            # optional: the first solver otherwise
//! seeds = 150                                      # optional: the base's otherwise
//!
//! [grid]                                           # every combination
//! "cost.lambda_theta" = [0, 1, 100]
//! "cost.measure" = ["quadratic", "logdet"]
//!
//! [zip]                                            # one more axis: these move together
//! domain = ["cartpole", "aircraft"]
//! observability = ["full", "partial"]
//! ```

mod axes;
pub mod plots;
pub mod tables;

use std::io;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Deserialize;
use thiserror::Error;
use toml_edit::DocumentMut;

pub use axes::{Axis, AxisError, Dimension};

use crate::batch::{Batch, BatchCell, BatchError, Part, run_batch};
use crate::experiment::{ConfigError, Experiment, Task, allowed_in_name, check_name};
use crate::fs::{WriteError, write_atomic};
use crate::registry::Registry;
use crate::run::{ObserveRuns, RunOptions};

/// The column and axis name of a sweep over several base files: its values are their names.
pub const BASE_AXIS: &str = "base";

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    name: String,
    base: BaseFile,
    solvers: Option<Vec<String>>,
    reference: Option<String>,
    seeds: Option<u32>,
    grid: Option<toml::Table>,
    zip: Option<toml::Table>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum BaseFile {
    Path(PathBuf),
    Paths(Vec<PathBuf>),
    Inline(toml::Table),
}

/// One point of the grid: its experiment, and the value of every axis that made it.
#[derive(Debug)]
pub struct Point {
    pub experiment: Experiment,
    /// `(axis, value)` in the order of [`Sweep::axes`].
    pub levels: Vec<(String, toml::Value)>,
}

/// A checked sweep: every point's experiment loaded and checked before anything runs.
#[derive(Debug)]
pub struct Sweep {
    pub name: String,
    pub path: PathBuf,
    /// The axes in the order of the columns: `base` first if there are several base files.
    pub axes: Vec<Axis>,
    pub points: Vec<Point>,
    /// The solver the others are compared with in the summary's paired sign tests.
    pub reference: String,
    pub task: Task,
}

#[derive(Debug, Error)]
pub enum SweepError {
    #[error("cannot read {path}: {source}")]
    Read { path: PathBuf, source: io::Error },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error(transparent)]
    Batch(#[from] BatchError),
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(transparent)]
    Plot(#[from] crate::figures::PlotError),
}

impl Sweep {
    /// The cells of the grid: `(cell, seed)` pairs over every point.
    pub fn seeds(&self) -> u64 {
        self.points
            .iter()
            .map(|p| u64::from(p.experiment.seeds))
            .sum()
    }
}

/// Reads and checks a sweep file and every point of it; `seeds` replaces the file's count. A bad
/// axis, a bad value or a point the experiment rejects is one error naming it, before any work.
pub fn load_sweep(
    path: &Path,
    registry: &Registry,
    seeds: Option<u32>,
) -> Result<Sweep, SweepError> {
    let read = |path: &Path| {
        std::fs::read_to_string(path).map_err(|source| SweepError::Read {
            path: path.to_owned(),
            source,
        })
    };
    let invalid = |message: String| SweepError::Invalid {
        path: path.to_owned(),
        message,
    };
    let text = read(path)?;
    let file: SweepFile = toml::from_str(&text).map_err(|e| invalid(one_line(&e.to_string())))?;
    check_name(&file.name).map_err(|e| invalid(e.to_string()))?;
    let folder = path.parent().unwrap_or(Path::new("."));
    let bases: Vec<(String, String)> = match &file.base {
        BaseFile::Path(base) => vec![(base.display().to_string(), read(&folder.join(base))?)],
        BaseFile::Paths(bases) if bases.is_empty() => {
            return Err(invalid(
                "base: the list of experiment files is empty".into(),
            ));
        }
        BaseFile::Paths(bases) => bases
            .iter()
            .map(|b| Ok((b.display().to_string(), read(&folder.join(b))?)))
            .collect::<Result<_, SweepError>>()?,
        BaseFile::Inline(table) => vec![(
            "[base]".to_owned(),
            toml::to_string(table).map_err(|e| invalid(e.to_string()))?,
        )],
    };
    let dimensions = axes::dimensions(file.grid.as_ref(), file.zip.as_ref())
        .map_err(|e| invalid(e.to_string()))?;
    let configure = |base: &str, levels: &[(&Axis, &toml::Value)], name: Option<&str>| {
        let mut document: DocumentMut = base
            .parse()
            .map_err(|e: toml_edit::TomlError| one_line(&e.to_string()))?;
        for (axis, value) in levels {
            axes::set(&mut document, &axis.path, value)?;
        }
        let mut set = |key: &str, value: toml_edit::Item| {
            document[key] = value;
        };
        if let Some(name) = name {
            set("name", toml_edit::value(name));
        }
        if let Some(solvers) = &file.solvers {
            set(
                "solvers",
                toml_edit::value(toml_edit::Array::from_iter(solvers)),
            );
        }
        if let Some(reference) = &file.reference {
            set("reference", toml_edit::value(reference));
        }
        if let Some(seeds) = file.seeds {
            set("seeds", toml_edit::value(i64::from(seeds)));
        }
        // A syntax error's line is one of the rewritten base, which the user never saw.
        let mut experiment =
            Experiment::from_toml(&document.to_string(), registry).map_err(|e| match e {
                ConfigError::Syntax { message, .. } => message,
                other => other.to_string(),
            })?;
        if let Some(seeds) = seeds {
            experiment.set_seeds(seeds).map_err(|e| e.to_string())?;
        }
        Ok::<_, String>(experiment)
    };
    // Each base and each value alone first, so that an error names the axis and the value at
    // fault; the bases' own names name the points.
    let mut base_names = Vec::with_capacity(bases.len());
    for (base_name, base) in &bases {
        let base_experiment =
            configure(base, &[], None).map_err(|e| invalid(format!("base {base_name}: {e}")))?;
        base_names.push(base_experiment.name);
        for axis in dimensions.iter().flat_map(|d| &d.axes) {
            for value in &axis.values {
                configure(base, &[(axis, value)], None)
                    .map_err(|e| invalid(format!("axis {} = {value}: {e}", axis.path)))?;
            }
        }
    }
    let mut axes_list: Vec<Axis> = Vec::new();
    if bases.len() > 1 {
        let mut values: Vec<toml::Value> = Vec::new();
        for name in &base_names {
            let value = toml::Value::String(name.clone());
            if !values.contains(&value) {
                values.push(value);
            }
        }
        axes_list.push(Axis {
            path: BASE_AXIS.to_owned(),
            values,
        });
    }
    axes_list.extend(dimensions.iter().flat_map(|d| d.axes.iter().cloned()));
    let mut points = Vec::new();
    for ((_, base), base_name) in bases.iter().zip(&base_names) {
        for combination in axes::grid(&dimensions) {
            let levels: Vec<(&Axis, &toml::Value)> = dimensions
                .iter()
                .zip(&combination)
                .flat_map(|(d, &i)| d.axes.iter().map(move |a| (a, &a.values[i])))
                .collect();
            let mut name = base_name.clone();
            for (axis, value) in &levels {
                name += &format!(".{}-{}", axis.short_name(), name_part(&axes::label(value)));
            }
            let describe = || {
                levels
                    .iter()
                    .map(|(a, v)| format!("{} = {v}", a.path))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            let experiment = configure(base, &levels, Some(&name))
                .map_err(|e| invalid(format!("point {} ({}): {e}", name, describe())))?;
            let mut point_levels = Vec::new();
            if bases.len() > 1 {
                point_levels.push((BASE_AXIS.to_owned(), toml::Value::String(base_name.clone())));
            }
            point_levels.extend(levels.iter().map(|(a, v)| (a.path.clone(), (*v).clone())));
            if points
                .iter()
                .any(|p: &Point| p.experiment.name == experiment.name)
            {
                return Err(invalid(format!(
                    "two points are named {name}: give the axes values that differ in their names"
                )));
            }
            points.push(Point {
                experiment,
                levels: point_levels,
            });
        }
    }
    let first = &points[0].experiment;
    let (reference, task) = (first.reference.clone(), first.cell.task);
    if let Some(point) = points.iter().find(|p| p.experiment.cell.task != task) {
        return Err(invalid(format!(
            "point {} is {:?} and point {} is {:?}: a sweep scores one task",
            first.name, task, point.experiment.name, point.experiment.cell.task
        )));
    }
    Ok(Sweep {
        name: file.name,
        path: path.to_owned(),
        axes: axes_list,
        points,
        reference,
        task,
    })
}

/// toml's messages span lines (the line, a caret); the error is one line.
fn one_line(message: &str) -> String {
    message.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// A value's label as part of a folder name: other characters become `_`.
fn name_part(label: &str) -> String {
    label
        .chars()
        .map(|c| if allowed_in_name(c) { c } else { '_' })
        .collect()
}

pub struct SweepOptions {
    pub out: PathBuf,
    pub run: RunOptions,
    pub part: Part,
}

/// What a sweep ran, with the Markdown summary for the terminal (empty for a shard).
pub struct SweepRun {
    pub cells: Vec<BatchCell>,
    pub wall_time: Duration,
    pub markdown: String,
}

/// Runs `part` of `sweep` into `options.out` and, unless it is a shard, writes `sweep.csv`,
/// `summary.md` and the plots there.
pub fn run_sweep(
    sweep: Sweep,
    options: &SweepOptions,
    registry: &Registry,
    observers: &dyn ObserveRuns,
) -> Result<SweepRun, SweepError> {
    let started = Instant::now();
    let Sweep {
        name,
        path,
        axes,
        points,
        reference,
        task,
    } = sweep;
    let (experiments, levels): (Vec<Experiment>, Vec<_>) =
        points.into_iter().map(|p| (p.experiment, p.levels)).unzip();
    let seeds = experiments.first().map(|e| e.seeds);
    let batch = Batch {
        experiments,
        description: format!("sweep {} seeds {seeds:?}", path.display()),
        out: &options.out,
    };
    let cells = run_batch(batch, options.part, &options.run, registry, observers)?;
    let markdown = match options.part {
        Part::Shard(_) => String::new(),
        Part::Whole | Part::Merge => {
            let view = tables::SweepView {
                name: &name,
                axes: &axes,
                levels: &levels,
                cells: &cells,
                reference: &reference,
                task,
            };
            let summary = tables::summary_markdown(&view);
            let mut files = vec![
                (
                    "sweep.csv".to_owned(),
                    tables::sweep_csv(&view).map_err(|source| WriteError {
                        path: options.out.join("sweep.csv"),
                        source,
                    })?,
                ),
                ("summary.md".to_owned(), summary.clone()),
            ];
            files.extend(plots::all(&view)?);
            for (file, text) in files {
                let path = options.out.join(file);
                write_atomic(&path, text.as_bytes())
                    .map_err(|source| WriteError { path, source })?;
            }
            summary
        }
    };
    Ok(SweepRun {
        cells,
        wall_time: started.elapsed(),
        markdown,
    })
}
