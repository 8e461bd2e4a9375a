//! Result files of a run (SPEC §5): per-seed metrics as JSON and CSV and a Markdown summary, all
//! byte-identical across runs and thread counts, and the wall times apart in `timings.json`.
//! Every file is written to a temporary file in its folder and renamed over the old one.

use std::fmt::Write as _;
use std::fs;
use std::io::{self, Write as _};
use std::path::{Path, PathBuf};

use domains::{Domain, Observability};
use serde::Serialize;
use thiserror::Error;

use crate::config::{Experiment, Task, file_name_of};
use crate::run::ExperimentResults;
use crate::score::{DIVERGENCE_THRESHOLD, MeanSe, SeedOutcome, SeedScore};
use crate::streams::Seed;

#[derive(Debug, Error)]
#[error("cannot write {path}: {source}")]
pub struct WriteError {
    pub path: PathBuf,
    pub source: io::Error,
}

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

pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("out");
    let temporary = path.with_file_name(format!(".{name}.{}{TEMPORARY}", std::process::id()));
    let written = fs::File::create(&temporary).and_then(|mut file| {
        file.write_all(bytes)?;
        file.sync_all()
    });
    match written.and_then(|()| fs::rename(&temporary, path)) {
        Ok(()) => Ok(()),
        Err(e) => {
            // Best effort: the error that matters is the write's.
            let _ = fs::remove_file(&temporary);
            Err(e)
        }
    }
}

const TEMPORARY: &str = ".tmp";

/// Deletes the temporary files of [`write_atomic`] that a killed run left in `dir` (not below it);
/// a missing `dir` has none. Only one run may write a folder at a time.
pub(crate) fn remove_stale_temporaries(dir: &Path) -> Result<(), WriteError> {
    let Ok(entries) = fs::read_dir(dir) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.starts_with('.') && name.ends_with(TEMPORARY) {
            let path = entry.path();
            fs::remove_file(&path).map_err(|source| WriteError { path, source })?;
        }
    }
    Ok(())
}

/// One seed of one solver, the same row in JSON and CSV. No wall times: see `timings.json`.
#[derive(Serialize)]
struct SeedRow<'a> {
    solver: &'a str,
    seed: Seed,
    status: &'static str,
    steps_completed: usize,
    failure_step: Option<usize>,
    failure: Option<String>,
    theta_trace: Option<f64>,
    log_density: Option<f64>,
    cost: Option<f64>,
    success: Option<f64>,
    max_abs_state: f64,
    diverged: bool,
    covariance_repairs: usize,
    mean_iterations: Option<f64>,
    /// `name:count` pairs separated by spaces, e.g. `converged:28 max-iterations:2`.
    terminations: String,
}

impl<'a> SeedRow<'a> {
    fn new(solver: &'a str, score: &SeedScore) -> Self {
        let (status, failure, metrics) = match &score.outcome {
            SeedOutcome::Completed(m) => ("completed", None, Some(m)),
            SeedOutcome::Failed(f) => ("failed", Some(f), None),
        };
        Self {
            solver,
            seed: score.seed,
            status,
            steps_completed: score.steps_completed,
            failure_step: failure.map(|f| f.step),
            failure: failure.map(|f| f.kind.to_string()),
            theta_trace: metrics.map(|m| m.theta_trace),
            log_density: metrics.map(|m| m.log_density),
            cost: metrics.and_then(|m| m.cost),
            success: metrics.and_then(|m| m.success),
            max_abs_state: score.max_abs_state,
            diverged: score.diverged,
            covariance_repairs: score.covariance_repairs,
            mean_iterations: score.mean_iterations,
            terminations: score
                .terminations
                .iter()
                .map(|(t, n)| format!("{}:{n}", file_name_of(t)))
                .collect::<Vec<_>>()
                .join(" "),
        }
    }
}

fn seed_rows(results: &ExperimentResults) -> impl Iterator<Item = SeedRow<'_>> {
    results
        .scored()
        .flat_map(|(solver, scored)| scored.seeds.iter().map(move |s| SeedRow::new(solver, s)))
}

/// What every JSON file says about the cell.
#[derive(Serialize)]
struct Header<'a> {
    experiment: &'a str,
    domain: Domain,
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
            domain: e.domain,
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

pub(crate) fn seeds_json(
    experiment: &Experiment,
    results: &ExperimentResults,
) -> io::Result<String> {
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

fn seeds_csv(results: &ExperimentResults) -> io::Result<String> {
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
            let total: f64 = timed().map(|(_, t)| t).sum();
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
    let miac = cell.task == Task::Miac;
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
    let mut columns = vec!["solver", "tr(Σθθ)", "log p(θ̂)"];
    if miac {
        columns.extend(["cost", "success"]);
    }
    columns.extend(["failed", "diverged", "repaired"]);
    table_header(&mut out, &columns);
    for solver in &results.solvers {
        let mut cells = vec![solver.solver.clone()];
        match &solver.outcome {
            Ok(scored) => {
                let s = &scored.summary;
                cells.extend([mean_se(s.theta_trace), mean_se(s.log_density)]);
                if miac {
                    cells.extend([mean_se(s.cost), mean_se(s.success)]);
                }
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
        "\nMean ± standard error over the seeds that did not fail, at the final step. Diverged: \
         seeds whose true state passed |x| > {DIVERGENCE_THRESHOLD:e}, counted but not failed."
    );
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
