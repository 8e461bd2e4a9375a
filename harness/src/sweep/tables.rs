//! A sweep's tables: `sweep.csv`, one tidy row per point × solver × seed with the axis values as
//! columns (the per-seed columns of each point's `seeds.csv` after them), and `summary.md`, per
//! metric a row per point with each solver's mean ± s.e. and median over its completed seeds and
//! the paired sign test of each solver against the sweep's reference (docs/spec.md §5).

use std::io;

use crate::batch::BatchCell;
use crate::experiment::Task;
use crate::output::seeds_csv;
use crate::paired::PairedComparison;
use crate::run::ScoredSolver;
use crate::score::{Metric, median, values};

use super::axes::{Axis, label};

/// What the tables and plots of a sweep read: the axes, and each point's levels and results.
pub struct SweepView<'a> {
    pub name: &'a str,
    pub axes: &'a [Axis],
    /// Per point, `(axis, value)` in the order of `axes`.
    pub levels: &'a [Vec<(String, toml::Value)>],
    /// Per point, in the same order.
    pub cells: &'a [BatchCell],
    pub reference: &'a str,
    pub task: Task,
}

impl SweepView<'_> {
    /// The solvers that applied to some point, in the experiments' order.
    pub fn solvers(&self) -> Vec<&str> {
        let mut solvers: Vec<&str> = Vec::new();
        for cell in self.cells {
            for (name, _) in cell.cell.results.scored() {
                if !solvers.contains(&name) {
                    solvers.push(name);
                }
            }
        }
        solvers
    }

    /// The results of `solver` at point `index`, if it applied there.
    pub fn scored(&self, index: usize, solver: &str) -> Option<&ScoredSolver> {
        self.cells[index]
            .cell
            .results
            .scored()
            .find(|(name, _)| *name == solver)
            .map(|(_, scored)| scored)
    }
}

/// `point,<axes…>,` then each point's `seeds.csv` columns; one header.
pub fn sweep_csv(view: &SweepView<'_>) -> io::Result<String> {
    let record = |fields: Vec<String>| -> io::Result<String> {
        let mut writer = csv::Writer::from_writer(Vec::new());
        writer.write_record(&fields).map_err(io::Error::other)?;
        let bytes = writer
            .into_inner()
            .map_err(|e| io::Error::other(e.to_string()))?;
        let line = String::from_utf8(bytes).map_err(io::Error::other)?;
        Ok(line.trim_end_matches('\n').to_owned())
    };
    let mut text = String::new();
    for (index, (cell, levels)) in view.cells.iter().zip(view.levels).enumerate() {
        let per_seed = seeds_csv(&cell.cell.results)?;
        let mut lines = per_seed.lines();
        let header = lines.next().unwrap_or("");
        if index == 0 {
            let mut columns = vec!["point".to_owned()];
            columns.extend(view.axes.iter().map(|a| a.path.clone()));
            text += &format!("{},{header}\n", record(columns)?);
        }
        let mut prefix = vec![cell.cell.experiment.name.clone()];
        prefix.extend(levels.iter().map(|(_, v)| label(v)));
        let prefix = record(prefix)?;
        for line in lines {
            text += &format!("{prefix},{line}\n");
        }
    }
    Ok(text)
}

fn number(value: f64) -> String {
    if value != 0.0 && (value.abs() >= 1e5 || value.abs() < 1e-3) {
        format!("{value:.3e}")
    } else {
        format!("{value:.4}")
    }
}

/// One cell of the summary: `mean ± se (median m)`, with the failed seeds if any.
fn solver_cell(scored: &ScoredSolver, metric: Metric) -> String {
    let Some(mean_se) = scored.summary.metric(metric) else {
        return "–".to_owned();
    };
    let mut text = number(mean_se.mean);
    if let Some(se) = mean_se.se {
        text += &format!(" ± {}", number(se));
    }
    if let Some(median) = median(&values(&scored.seeds, metric)) {
        text += &format!(" (median {})", number(median));
    }
    if !scored.summary.failed.is_empty() {
        text += &format!(", {} failed", scored.summary.failed.len());
    }
    text
}

/// Per metric a table: a row per point, the axis values, each solver's cell, then each other
/// solver against the reference.
pub fn summary_markdown(view: &SweepView<'_>) -> String {
    let solvers = view.solvers();
    let seeds: u32 = view
        .cells
        .iter()
        .map(|c| c.cell.experiment.seeds)
        .max()
        .unwrap_or(0);
    let mut text = format!(
        "# Sweep {}: {} points × {} solvers × {seeds} seeds\n\nMean ± standard error (median) over \
         the completed seeds; paired sign tests against {} on the seeds both completed \
         (better–worse of common, exact two-sided p). Every point's own summary is in its folder.\n",
        view.name,
        view.cells.len(),
        solvers.len(),
        view.reference,
    );
    let others: Vec<&str> = solvers
        .iter()
        .copied()
        .filter(|s| *s != view.reference)
        .collect();
    for metric in Metric::of_task(view.task) {
        let better = if metric.higher_is_better() {
            "higher"
        } else {
            "lower"
        };
        text += &format!("\n## {} ({better} is better)\n\n", metric.markdown());
        let mut header: Vec<String> = view.axes.iter().map(|a| a.path.clone()).collect();
        header.extend(solvers.iter().map(|s| s.to_string()));
        header.extend(others.iter().map(|s| format!("{s} vs {}", view.reference)));
        text += &format!(
            "| {} |\n|{}\n",
            header.join(" | "),
            "---|".repeat(header.len())
        );
        for (index, levels) in view.levels.iter().enumerate() {
            let mut row: Vec<String> = levels.iter().map(|(_, v)| label(v)).collect();
            for solver in &solvers {
                row.push(
                    view.scored(index, solver)
                        .map_or("–".to_owned(), |s| solver_cell(s, *metric)),
                );
            }
            for solver in &others {
                let paired = match (
                    view.scored(index, solver),
                    view.scored(index, view.reference),
                ) {
                    (Some(s), Some(r)) => {
                        PairedComparison::of(&s.seeds, &r.seeds, *metric).markdown()
                    }
                    _ => "–".to_owned(),
                };
                row.push(paired);
            }
            text += &format!("| {} |\n", row.join(" | "));
        }
    }
    text
}
