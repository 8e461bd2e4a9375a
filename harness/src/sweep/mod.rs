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

use crate::batch::{Batch, BatchCell, BatchError, Part, Totals, run_batch};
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
    /// The sweep file at `path` is rejected before any work.
    #[error("{path}: {problem}")]
    Invalid {
        path: PathBuf,
        problem: SweepProblem,
    },
    #[error(transparent)]
    Batch(#[from] BatchError),
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(transparent)]
    Plot(#[from] crate::figures::PlotError),
}

/// What is wrong with a sweep file, naming the field, axis, value or point at fault.
#[derive(Debug, Error)]
pub enum SweepProblem {
    /// Malformed TOML or an unknown field, as toml reports it.
    #[error("{0}")]
    Syntax(String),
    #[error(transparent)]
    Name(ConfigError),
    #[error("base: the list of experiment files is empty")]
    NoBase,
    #[error(transparent)]
    Axes(#[from] AxisError),
    #[error("base {base}: {source}")]
    Base { base: String, source: PointError },
    #[error("axis {axis} = {value}: {source}")]
    Value {
        axis: String,
        value: toml::Value,
        source: PointError,
    },
    #[error("point {point} ({levels}): {source}")]
    Point {
        point: String,
        /// `axis = value` of every axis, joined by commas.
        levels: String,
        source: PointError,
    },
    #[error("two points are named {0}: give the axes values that differ in their names")]
    SameName(String),
    #[error(
        "point {first} is {first_task:?} and point {other} is {other_task:?}: a sweep scores one task"
    )]
    MixedTasks {
        first: String,
        first_task: Task,
        other: String,
        other_task: Task,
    },
}

/// Why the base with some axis values written in is not an experiment.
#[derive(Debug, Error)]
pub enum PointError {
    /// The base's TOML cannot take the value (a path through a value, a value TOML cannot hold).
    #[error("{0}")]
    Edit(String),
    /// The experiment's own check; a syntax error's line is one of the rewritten base, which the
    /// user never saw, so only its message is kept.
    #[error("{}", match .0 { ConfigError::Syntax { message, .. } => message.clone(), other => other.to_string() })]
    Config(ConfigError),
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
    plan_sweep(path, registry, seeds)?.points(&mut |_| {})
}

/// A sweep file with its bases and every axis value checked, its points not yet built: it knows
/// its size before the (possibly long) work of building and checking every point.
pub struct SweepPlan<'a> {
    path: PathBuf,
    file: SweepFile,
    bases: Vec<Base>,
    dimensions: Vec<Dimension>,
    configure: Configure<'a>,
}

/// A sweep's size: `12 points × 2 solvers × 150 seeds = 3600 rollouts`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SweepSize {
    pub points: usize,
    /// The solvers and seeds of every point, if all bases agree on them.
    pub solvers_and_seeds: Option<(usize, u32)>,
    pub rollouts: u64,
}

impl std::fmt::Display for SweepSize {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let Self {
            points, rollouts, ..
        } = self;
        match self.solvers_and_seeds {
            Some((solvers, seeds)) => write!(
                f,
                "{points} points × {solvers} solvers × {seeds} seeds = {rollouts} rollouts"
            ),
            None => write!(f, "{points} points, {rollouts} rollouts"),
        }
    }
}

/// A base experiment: its TOML, and the name it gives its points.
struct Base {
    document: DocumentMut,
    name: String,
    /// The solvers and seeds each of its points runs.
    solvers: usize,
    seeds: u32,
}

/// Reads a sweep file and checks everything but the combinations: the file, its name, its bases
/// and each axis value alone on each base, so that an error names the axis and value at fault.
pub fn plan_sweep<'a>(
    path: &Path,
    registry: &'a Registry,
    seeds: Option<u32>,
) -> Result<SweepPlan<'a>, SweepError> {
    let invalid = |problem: SweepProblem| SweepError::Invalid {
        path: path.to_owned(),
        problem,
    };
    let file: SweepFile = toml::from_str(&read(path)?)
        .map_err(|e| invalid(SweepProblem::Syntax(one_line(&e.to_string()))))?;
    check_name(&file.name).map_err(|e| invalid(SweepProblem::Name(e)))?;
    let texts = read_bases(&file.base, path)?;
    let dimensions =
        axes::dimensions(file.grid.as_ref(), file.zip.as_ref()).map_err(|e| invalid(e.into()))?;
    let configure = Configure {
        solvers: file.solvers.clone(),
        reference: file.reference.clone(),
        file_seeds: file.seeds,
        seeds,
        registry,
    };
    let bases = texts
        .into_iter()
        .map(|(label, text)| configure.base(&label, &text, &dimensions))
        .collect::<Result<_, _>>()
        .map_err(invalid)?;
    Ok(SweepPlan {
        path: path.to_owned(),
        file,
        bases,
        dimensions,
        configure,
    })
}

fn read(path: &Path) -> Result<String, SweepError> {
    std::fs::read_to_string(path).map_err(|source| SweepError::Read {
        path: path.to_owned(),
        source,
    })
}

/// `(label, TOML)` of each base: files relative to the sweep file's folder, or the inline table.
fn read_bases(base: &BaseFile, sweep: &Path) -> Result<Vec<(String, String)>, SweepError> {
    let folder = sweep.parent().unwrap_or(Path::new("."));
    let invalid = |problem| SweepError::Invalid {
        path: sweep.to_owned(),
        problem,
    };
    match base {
        BaseFile::Path(base) => Ok(vec![(
            base.display().to_string(),
            read(&folder.join(base))?,
        )]),
        BaseFile::Paths(bases) if bases.is_empty() => Err(invalid(SweepProblem::NoBase)),
        BaseFile::Paths(bases) => bases
            .iter()
            .map(|b| Ok((b.display().to_string(), read(&folder.join(b))?)))
            .collect(),
        BaseFile::Inline(table) => Ok(vec![(
            "[base]".to_owned(),
            toml::to_string(table).map_err(|e| invalid(SweepProblem::Syntax(e.to_string())))?,
        )]),
    }
}

/// What the sweep file sets on every point besides the axes.
struct Configure<'a> {
    solvers: Option<Vec<String>>,
    reference: Option<String>,
    file_seeds: Option<u32>,
    /// `--seeds`, which replaces the file's count.
    seeds: Option<u32>,
    registry: &'a Registry,
}

impl Configure<'_> {
    /// A base, checked alone and with each value of each axis alone.
    fn base(
        &self,
        label: &str,
        text: &str,
        dimensions: &[Dimension],
    ) -> Result<Base, SweepProblem> {
        let problem = |source| SweepProblem::Base {
            base: label.to_owned(),
            source,
        };
        let document: DocumentMut = text.parse().map_err(|e: toml_edit::TomlError| {
            problem(PointError::Edit(one_line(&e.to_string())))
        })?;
        let alone = self.experiment(&document, &[], None).map_err(problem)?;
        for axis in dimensions.iter().flat_map(|d| &d.axes) {
            for value in &axis.values {
                self.experiment(&document, &[(axis, value)], None)
                    .map_err(|source| SweepProblem::Value {
                        axis: axis.path.clone(),
                        value: value.clone(),
                        source,
                    })?;
            }
        }
        Ok(Base {
            document,
            name: alone.name,
            solvers: alone.solvers.len(),
            seeds: alone.seeds,
        })
    }

    /// The base with `levels` written in, named `name` if given, checked like any experiment.
    fn experiment(
        &self,
        base: &DocumentMut,
        levels: &[(&Axis, &toml::Value)],
        name: Option<&str>,
    ) -> Result<Experiment, PointError> {
        let mut document = base.clone();
        for (axis, value) in levels {
            axes::set(&mut document, &axis.path, value).map_err(PointError::Edit)?;
        }
        if let Some(name) = name {
            document["name"] = toml_edit::value(name);
        }
        if let Some(solvers) = &self.solvers {
            document["solvers"] = toml_edit::value(toml_edit::Array::from_iter(solvers));
        }
        if let Some(reference) = &self.reference {
            document["reference"] = toml_edit::value(reference);
        }
        if let Some(seeds) = self.file_seeds {
            document["seeds"] = toml_edit::value(i64::from(seeds));
        }
        let mut experiment = Experiment::from_toml(&document.to_string(), self.registry)
            .map_err(PointError::Config)?;
        if let Some(seeds) = self.seeds {
            experiment.set_seeds(seeds).map_err(PointError::Config)?;
        }
        Ok(experiment)
    }
}

impl SweepPlan<'_> {
    pub fn name(&self) -> &str {
        &self.file.name
    }

    /// How many points, solvers, seeds and rollouts the sweep has, known before its points are
    /// built: `miac sweep` says it before it starts.
    pub fn size(&self) -> SweepSize {
        let combinations: usize = self.dimensions.iter().map(Dimension::len).product();
        let first = &self.bases[0];
        let uniform = self
            .bases
            .iter()
            .all(|b| (b.solvers, b.seeds) == (first.solvers, first.seeds));
        SweepSize {
            points: self.bases.len() * combinations,
            solvers_and_seeds: uniform.then_some((first.solvers, first.seeds)),
            rollouts: self
                .bases
                .iter()
                .map(|b| combinations as u64 * b.solvers as u64 * u64::from(b.seeds))
                .sum(),
        }
    }

    /// Builds and checks every point, telling `built` how many are done after each; a point the
    /// experiment rejects, two points of one name or points of different tasks are one error.
    pub fn points(self, built: &mut dyn FnMut(usize)) -> Result<Sweep, SweepError> {
        let invalid = |problem| SweepError::Invalid {
            path: self.path.clone(),
            problem,
        };
        let points = self.grid_points(built).map_err(invalid)?;
        let (reference, task) = one_task(&points).map_err(invalid)?;
        Ok(Sweep {
            axes: self.columns(),
            name: self.file.name,
            path: self.path,
            points,
            reference,
            task,
        })
    }

    /// The axes in the order of the columns: `base` (the bases' names) first if there are
    /// several base files, then the dimensions' axes.
    fn columns(&self) -> Vec<Axis> {
        let mut columns: Vec<Axis> = Vec::new();
        if self.bases.len() > 1 {
            let mut values: Vec<toml::Value> = Vec::new();
            for base in &self.bases {
                let value = toml::Value::String(base.name.clone());
                if !values.contains(&value) {
                    values.push(value);
                }
            }
            columns.push(Axis {
                path: BASE_AXIS.to_owned(),
                values,
            });
        }
        columns.extend(self.dimensions.iter().flat_map(|d| d.axes.iter().cloned()));
        columns
    }

    /// Every base at every combination of the dimensions, named after its values.
    fn grid_points(&self, built: &mut dyn FnMut(usize)) -> Result<Vec<Point>, SweepProblem> {
        let mut points: Vec<Point> = Vec::with_capacity(self.size().points);
        let mut names = std::collections::HashSet::new();
        for base in &self.bases {
            for combination in axes::grid(&self.dimensions) {
                let levels: Vec<(&Axis, &toml::Value)> = self
                    .dimensions
                    .iter()
                    .zip(&combination)
                    .flat_map(|(d, &i)| d.axes.iter().map(move |a| (a, &a.values[i])))
                    .collect();
                let point = self.point(base, &levels)?;
                if !names.insert(point.experiment.name.clone()) {
                    return Err(SweepProblem::SameName(point.experiment.name));
                }
                points.push(point);
                built(points.len());
            }
        }
        Ok(points)
    }

    fn point(&self, base: &Base, levels: &[(&Axis, &toml::Value)]) -> Result<Point, SweepProblem> {
        let mut name = base.name.clone();
        for (axis, value) in levels {
            name += &format!(".{}-{}", axis.short_name(), name_part(&axes::label(value)));
        }
        let experiment = self
            .configure
            .experiment(&base.document, levels, Some(&name))
            .map_err(|source| SweepProblem::Point {
                levels: levels
                    .iter()
                    .map(|(a, v)| format!("{} = {v}", a.path))
                    .collect::<Vec<_>>()
                    .join(", "),
                point: name.clone(),
                source,
            })?;
        let mut point_levels = Vec::new();
        if self.bases.len() > 1 {
            point_levels.push((BASE_AXIS.to_owned(), toml::Value::String(base.name.clone())));
        }
        point_levels.extend(levels.iter().map(|(a, v)| (a.path.clone(), (*v).clone())));
        Ok(Point {
            experiment,
            levels: point_levels,
        })
    }
}

/// The reference and the task of the points, which must all score one task.
fn one_task(points: &[Point]) -> Result<(String, Task), SweepProblem> {
    let first = &points[0].experiment;
    let task = first.cell.task;
    match points.iter().find(|p| p.experiment.cell.task != task) {
        Some(point) => Err(SweepProblem::MixedTasks {
            first: first.name.clone(),
            first_task: task,
            other: point.experiment.name.clone(),
            other_task: point.experiment.cell.task,
        }),
        None => Ok((first.reference.clone(), task)),
    }
}

/// The axes that have no figures against them, and why, for the summary; empty if every axis
/// has its figures.
fn unplotted_note(axes: &[Axis]) -> String {
    let unplotted: Vec<String> = axes
        .iter()
        .filter_map(|axis| plots::not_plotted(axis).map(|why| format!("- {}: {why}", axis.path)))
        .collect();
    match unplotted.is_empty() {
        true => String::new(),
        false => format!("\n## Not plotted\n\n{}\n", unplotted.join("\n")),
    }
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

impl SweepRun {
    pub fn totals(&self) -> Totals {
        Totals::of(self.cells.iter().map(|c| (&c.cell, c.store)))
    }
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
            let summary = tables::summary_markdown(&view) + &unplotted_note(&axes);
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
