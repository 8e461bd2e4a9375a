//! Result files of a run (docs/spec.md §5): per-seed metrics as JSON and CSV and a Markdown summary, all
//! byte-identical across runs and thread counts, and the wall times apart in `timings.json`.
//! Every file is written to a temporary file in its folder and renamed over the old one.

use std::fmt::Write as _;
use std::fs;
use std::io;
use std::path::Path;

use domains::Observability;
use serde::Serialize;

use crate::experiment::{Experiment, Task, file_name_of};
use crate::fs::{WriteError, write_atomic};
use crate::paired::PairedComparison;
use crate::run::ExperimentResults;
use crate::score::{DIVERGENCE_THRESHOLD, MeanSe, Metric, SeedOutcome, SeedScore, median, values};

/// Writes `seeds.json`, `seeds.csv`, `summary.md` and `timings.json` into `dir`.
pub fn write_outputs(
    dir: &Path,
    experiment: &Experiment,
    results: &ExperimentResults,
) -> Result<(), WriteError> {
    let at = |name: &str| dir.join(name);
    fs::create_dir_all(dir).map_err(|source| WriteError {
        path: dir.to_owned(),
        source,
    })?;
    let files = [
        ("seeds.json", seeds_json(experiment, results)),
        ("seeds.csv", seeds_csv(results)),
        ("summary.md", Ok(summary_markdown(experiment, results))),
        ("timings.json", timings_json(experiment, results)),
    ];
    for (name, contents) in files {
        let path = at(name);
        contents
            .and_then(|text| write_atomic(&path, text.as_bytes()))
            .map_err(|source| WriteError { path, source })?;
    }
    Ok(())
}

/// Every field of a seed's row in `seeds.json` and `seeds.csv`, in the order they are written:
/// the one list of their keys, and of how the golden fixtures compare each.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeedField {
    Solver,
    Seed,
    Status,
    StepsCompleted,
    FailureStep,
    Failure,
    /// One column per [`Metric`], empty for a failed seed or a metric the task does not score.
    Metric(Metric),
    MaxAbsState,
    Diverged,
    CovarianceRepairs,
    MeanIterations,
    /// `name:count` pairs separated by spaces, e.g. `converged:28 max-iterations:2`.
    Terminations,
}

/// How a fixture compares a field with its recomputation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Comparison {
    /// A number that may move within the rounding spread the fixture measured for it.
    WithinSpread,
    /// Exactly, unless the seed is sensitive (a one-ulp perturbation made it jump).
    Exact,
    /// Exactly, even on a sensitive seed: whether and how it failed, not when (a failure step
    /// moves under rounding on the chaotic seeds).
    AlwaysExact,
}

impl SeedField {
    pub const ALL: [SeedField; 11 + Metric::ALL.len()] = [
        SeedField::Solver,
        SeedField::Seed,
        SeedField::Status,
        SeedField::StepsCompleted,
        SeedField::FailureStep,
        SeedField::Failure,
        SeedField::Metric(Metric::ALL[0]),
        SeedField::Metric(Metric::ALL[1]),
        SeedField::Metric(Metric::ALL[2]),
        SeedField::Metric(Metric::ALL[3]),
        SeedField::MaxAbsState,
        SeedField::Diverged,
        SeedField::CovarianceRepairs,
        SeedField::MeanIterations,
        SeedField::Terminations,
    ];

    /// Its key in `seeds.json`, its column in `seeds.csv`.
    pub fn key(self) -> &'static str {
        match self {
            SeedField::Solver => "solver",
            SeedField::Seed => "seed",
            SeedField::Status => "status",
            SeedField::StepsCompleted => "steps_completed",
            SeedField::FailureStep => "failure_step",
            SeedField::Failure => "failure",
            SeedField::Metric(metric) => metric.key(),
            SeedField::MaxAbsState => "max_abs_state",
            SeedField::Diverged => "diverged",
            SeedField::CovarianceRepairs => "covariance_repairs",
            SeedField::MeanIterations => "mean_iterations",
            SeedField::Terminations => "terminations",
        }
    }

    /// The field of `key`, if a row has one.
    pub fn of_key(key: &str) -> Option<SeedField> {
        Self::ALL.into_iter().find(|f| f.key() == key)
    }

    pub fn comparison(self) -> Comparison {
        match self {
            SeedField::Metric(Metric::Success)
            | SeedField::Solver
            | SeedField::Seed
            | SeedField::Status
            | SeedField::Failure
            | SeedField::Diverged => Comparison::AlwaysExact,
            SeedField::Metric(_) | SeedField::MaxAbsState | SeedField::MeanIterations => {
                Comparison::WithinSpread
            }
            SeedField::StepsCompleted
            | SeedField::FailureStep
            | SeedField::CovarianceRepairs
            | SeedField::Terminations => Comparison::Exact,
        }
    }
}

/// One seed of one solver, the same row in JSON and CSV, with the fields of [`SeedField::ALL`].
/// No wall times: see `timings.json`.
struct SeedRow<'a> {
    solver: &'a str,
    score: &'a SeedScore,
}

impl Serialize for SeedRow<'_> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct as _;
        let score = self.score;
        let (status, failure, metrics) = match &score.outcome {
            SeedOutcome::Completed(m) => ("completed", None, Some(m)),
            SeedOutcome::Failed(f) => ("failed", Some(f), None),
        };
        let mut row = serializer.serialize_struct("SeedRow", SeedField::ALL.len())?;
        for field in SeedField::ALL {
            let key = field.key();
            match field {
                SeedField::Solver => row.serialize_field(key, self.solver),
                SeedField::Seed => row.serialize_field(key, &score.seed),
                SeedField::Status => row.serialize_field(key, status),
                SeedField::StepsCompleted => row.serialize_field(key, &score.steps_completed),
                SeedField::FailureStep => row.serialize_field(key, &failure.map(|f| f.step)),
                SeedField::Failure => {
                    row.serialize_field(key, &failure.map(|f| f.kind.to_string()))
                }
                SeedField::Metric(metric) => {
                    row.serialize_field(key, &metrics.and_then(|m| metric.value(m)))
                }
                SeedField::MaxAbsState => row.serialize_field(key, &score.max_abs_state),
                SeedField::Diverged => row.serialize_field(key, &score.diverged),
                SeedField::CovarianceRepairs => row.serialize_field(key, &score.covariance_repairs),
                SeedField::MeanIterations => row.serialize_field(key, &score.mean_iterations),
                SeedField::Terminations => {
                    let terminations = score
                        .terminations
                        .iter()
                        .map(|(t, n)| format!("{}:{n}", file_name_of(t)))
                        .collect::<Vec<_>>()
                        .join(" ");
                    row.serialize_field(key, &terminations)
                }
            }?;
        }
        row.end()
    }
}

fn seed_rows(results: &ExperimentResults) -> impl Iterator<Item = SeedRow<'_>> {
    results.scored().flat_map(|(solver, scored)| {
        scored
            .seeds
            .iter()
            .map(move |score| SeedRow { solver, score })
    })
}

/// What every JSON file says about the cell.
#[derive(Serialize)]
struct Header<'a> {
    experiment: &'a str,
    domain: &'a str,
    observability: Observability,
    task: Task,
    steps: usize,
    seeds: u32,
    streams: &'a str,
}

impl<'a> Header<'a> {
    fn new(e: &'a Experiment) -> Self {
        Self {
            experiment: &e.name,
            domain: &e.domain,
            observability: e.observability,
            task: e.cell.task,
            steps: e.cell.steps,
            seeds: e.seeds,
            streams: e.cell.streams.name(),
        }
    }
}

#[derive(Serialize)]
struct NotApplicableRow<'a> {
    solver: &'a str,
    reason: String,
}

pub fn seeds_json(experiment: &Experiment, results: &ExperimentResults) -> io::Result<String> {
    #[derive(Serialize)]
    struct SeedsFile<'a> {
        #[serde(flatten)]
        header: Header<'a>,
        not_applicable: Vec<NotApplicableRow<'a>>,
        results: Vec<SeedRow<'a>>,
    }
    let not_applicable = results
        .solvers
        .iter()
        .filter_map(|s| {
            s.outcome.as_ref().err().map(|reason| NotApplicableRow {
                solver: &s.solver,
                reason: reason.to_string(),
            })
        })
        .collect();
    to_json(&SeedsFile {
        header: Header::new(experiment),
        not_applicable,
        results: seed_rows(results).collect(),
    })
}

/// serde_json writes non-finite numbers as `null`, so the files stay valid JSON.
fn to_json(value: &impl Serialize) -> io::Result<String> {
    serde_json::to_string_pretty(value)
        .map(|text| text + "\n")
        .map_err(io::Error::other)
}

pub(crate) fn seeds_csv(results: &ExperimentResults) -> io::Result<String> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    for row in seed_rows(results) {
        writer.serialize(row).map_err(io::Error::other)?;
    }
    let bytes = writer
        .into_inner()
        .map_err(|e| io::Error::other(e.to_string()))?;
    String::from_utf8(bytes).map_err(io::Error::other)
}

fn timings_json(experiment: &Experiment, results: &ExperimentResults) -> io::Result<String> {
    #[derive(Serialize)]
    struct SolverTimes<'a> {
        solver: &'a str,
        /// Over the seeds run this time; seeds read back from per-seed files have no time.
        planning_seconds: f64,
        planning_seconds_per_step: Option<f64>,
        planning_seconds_per_seed: Vec<Option<f64>>,
    }
    #[derive(Serialize)]
    struct TimingsFile<'a> {
        #[serde(flatten)]
        header: Header<'a>,
        wall_seconds: f64,
        solvers: Vec<SolverTimes<'a>>,
    }
    let solvers = results
        .scored()
        .map(|(solver, scored)| {
            let timed = || {
                scored
                    .seeds
                    .iter()
                    .zip(&scored.planning_time)
                    .filter_map(|(s, t)| t.map(|t| (s.steps_completed, t.as_secs_f64())))
            };
            // From +0.0: `sum` starts at −0.0, which a merge (no seed timed) would write.
            let total: f64 = timed().fold(0.0, |sum, (_, t)| sum + t);
            let steps: usize = timed().map(|(steps, _)| steps).sum();
            SolverTimes {
                solver,
                planning_seconds: total,
                planning_seconds_per_step: (steps > 0).then(|| total / steps as f64),
                planning_seconds_per_seed: scored
                    .planning_time
                    .iter()
                    .map(|t| t.map(|t| t.as_secs_f64()))
                    .collect(),
            }
        })
        .collect();
    to_json(&TimingsFile {
        header: Header::new(experiment),
        wall_seconds: results.wall_time.as_secs_f64(),
        solvers,
    })
}

/// The Markdown summary: one row per solver, then the failed seeds, solvers that do not apply,
/// and the planners' termination counts.
pub fn summary_markdown(experiment: &Experiment, results: &ExperimentResults) -> String {
    let cell = &experiment.cell;
    let mut out = format!(
        "# {}\n\n{} · {} observation · {} · {} seeds · {} steps · streams \"{}\"\n\n",
        experiment.name,
        file_name_of(&experiment.domain),
        file_name_of(&experiment.observability),
        file_name_of(&cell.task),
        experiment.seeds,
        cell.steps,
        cell.streams.name(),
    );
    let metrics = Metric::of_task(cell.task);
    let mut columns = vec!["solver"];
    columns.extend(metrics.iter().map(|m| m.markdown()));
    columns.extend(["failed", "diverged", "repaired"]);
    table_header(&mut out, &columns);
    for solver in &results.solvers {
        let mut cells = vec![solver.solver.clone()];
        match &solver.outcome {
            Ok(scored) => {
                let s = &scored.summary;
                cells.extend(metrics.iter().map(|m| {
                    let median = median(&values(&scored.seeds, *m));
                    match median {
                        Some(median) => {
                            format!("{} ({})", mean_se(s.metric(*m)), significant(median))
                        }
                        None => mean_se(s.metric(*m)),
                    }
                }));
                cells.extend([
                    s.failed.len().to_string(),
                    s.diverged.to_string(),
                    s.repaired.to_string(),
                ]);
            }
            Err(_) => cells.resize(columns.len(), "–".to_owned()),
        }
        table_row(&mut out, &cells);
    }
    let _ = writeln!(
        out,
        "\nMean ± standard error (median) over the seeds that did not fail, at the final step. \
         Diverged: seeds whose true state passed |x| > {DIVERGENCE_THRESHOLD:e}, counted but not \
         failed."
    );
    out += &paired_markdown(experiment, results);
    let failed: Vec<String> = results
        .scored()
        .flat_map(|(solver, scored)| {
            scored
                .summary
                .failed
                .iter()
                .map(move |(seed, failure)| format!("- {solver}, seed {seed}: {failure}"))
        })
        .collect();
    if !failed.is_empty() {
        let _ = writeln!(out, "\n## Failed seeds\n\n{}", failed.join("\n"));
    }
    let not_applicable: Vec<String> = results
        .solvers
        .iter()
        .filter_map(|s| {
            let reason = s.outcome.as_ref().err()?;
            Some(format!("- {}: {reason}", s.solver))
        })
        .collect();
    if !not_applicable.is_empty() {
        let _ = writeln!(out, "\n## Not applicable\n\n{}", not_applicable.join("\n"));
    }
    let _ = writeln!(out, "\n## Planner terminations\n");
    table_header(&mut out, &["solver", "iterations per plan", "terminations"]);
    for (solver, scored) in results.scored() {
        let s = &scored.summary;
        let terminations = s
            .terminations
            .iter()
            .map(|(t, n)| format!("{} {n}", file_name_of(t)))
            .collect::<Vec<_>>()
            .join(", ");
        table_row(
            &mut out,
            &[solver.to_owned(), mean_se(s.mean_iterations), terminations],
        );
    }
    out
}

/// Every other solver against the experiment's reference, per metric: the seeds where it was
/// better and worse, with an exact sign test; empty if the reference does not apply to the cell.
fn paired_markdown(experiment: &Experiment, results: &ExperimentResults) -> String {
    let reference = &experiment.reference;
    let Some((_, reference_scores)) = results.scored().find(|(name, _)| *name == reference) else {
        return String::new();
    };
    let others: Vec<_> = results
        .scored()
        .filter(|(name, _)| *name != reference)
        .collect();
    if others.is_empty() {
        return String::new();
    }
    let metrics = Metric::of_task(experiment.cell.task);
    let mut out = format!(
        "\n## Paired against {reference}\n\nFor each solver, the seeds where it did better and worse \
         than {reference}, of the seeds both completed (the rest tie), and the p-value of an exact \
         two-sided sign test over the untied seeds. Better: lower tr(Σθθ), higher log p(θ̂), lower \
         cost, higher success.\n\n"
    );
    let mut columns = vec!["solver"];
    columns.extend(metrics.iter().map(|m| m.markdown()));
    table_header(&mut out, &columns);
    for (solver, scored) in others {
        let mut row = vec![solver.to_owned()];
        row.extend(
            metrics.iter().map(|m| {
                PairedComparison::of(&scored.seeds, &reference_scores.seeds, *m).markdown()
            }),
        );
        table_row(&mut out, &row);
    }
    out
}

/// Planning wall time per step, for the terminal only: it differs from run to run.
pub fn timing_markdown(results: &ExperimentResults) -> String {
    let mut out = String::new();
    table_header(&mut out, &["solver", "planning time per step (ms)"]);
    for (solver, scored) in results.scored() {
        let ms = MeanSe::of(
            scored
                .seeds
                .iter()
                .zip(&scored.planning_time)
                .filter(|(seed, _)| seed.steps_completed > 0)
                .filter_map(|(seed, time)| {
                    time.map(|t| 1e3 * t.as_secs_f64() / seed.steps_completed as f64)
                }),
        );
        table_row(&mut out, &[solver.to_owned(), mean_se(ms)]);
    }
    out
}

pub(crate) fn table_header(out: &mut String, columns: &[&str]) {
    let _ = writeln!(out, "| {} |", columns.join(" | "));
    let _ = writeln!(out, "|{}", "---|".repeat(columns.len()));
}

pub(crate) fn table_row(out: &mut String, cells: &[String]) {
    let _ = writeln!(out, "| {} |", cells.join(" | "));
}

pub(crate) fn mean_se(value: Option<MeanSe>) -> String {
    match value {
        None => "–".to_owned(),
        Some(MeanSe { mean, se: None, .. }) => significant(mean),
        Some(MeanSe {
            mean, se: Some(se), ..
        }) => format!("{} ± {}", significant(mean), significant(se)),
    }
}

/// Four significant digits: fixed notation between 1e-3 and 1e5, scientific outside.
pub(crate) fn significant(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return x.to_string();
    }
    let magnitude = x.abs().log10().floor() as i32;
    if (-3..5).contains(&magnitude) {
        let decimals = (3 - magnitude).max(0) as usize;
        format!("{x:.decimals$}")
    } else {
        format!("{x:.3e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn significant_keeps_four_digits_and_switches_to_scientific() {
        assert_eq!(significant(1.23456), "1.235");
        assert_eq!(significant(-0.0123456), "-0.01235");
        assert_eq!(significant(12345.6), "12346");
        assert_eq!(significant(1.5e-5), "1.500e-5");
        assert_eq!(significant(-2.5e7), "-2.500e7");
        assert_eq!(significant(0.0), "0");
    }

    #[test]
    fn non_finite_numbers_are_written_as_json_null() {
        let json = to_json(&[f64::NAN, f64::NEG_INFINITY, 1.5]).unwrap();
        let back: Vec<Option<f64>> = serde_json::from_str(&json).unwrap();
        assert_eq!(back, [None, None, Some(1.5)]);
    }
}
