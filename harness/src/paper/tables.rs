//! The paper's Tables I and II from `miac reproduce`'s cells, in Markdown and LaTeX: rows are
//! solvers, column groups are plants, each entry mean ± standard error (docs/spec.md §5) with the failed,
//! diverged and repaired seeds, then BiLQR's paired comparison with each baseline and the failures.
//! A MIAC cell where the oracle itself fails is marked not winnable as posed (docs/spec.md §5), so
//! that nobody reads its cost and success columns as a ranking.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use crate::experiment::Task;
use crate::experiment::file_name_of;
use crate::output::{mean_se, significant, table_header, table_row};
use crate::paired::{PairedComparison, p_value};
use crate::registry::{BILQR, ORACLE};
use crate::run::{CellResults, ScoredSolver};
use crate::score::Metric;
use crate::score::{DIVERGENCE_THRESHOLD, MeanSe};

/// What a table shows and how its plants are grouped.
#[derive(Debug, Clone, Copy)]
pub struct TableSpec {
    pub title: &'static str,
    pub metrics: &'static [Metric],
    /// One block of columns per domain, as the paper's Table II; otherwise all plants side by
    /// side, as its Table I.
    pub block_per_domain: bool,
}

pub const TABLE_ONE: TableSpec = TableSpec {
    title: "Table I: informative input design (SysID)",
    metrics: Metric::of_task(Task::Sysid),
    block_per_domain: false,
};

pub const TABLE_TWO: TableSpec = TableSpec {
    title: "Table II: model identification adaptive control (MIAC)",
    metrics: Metric::of_task(Task::Miac),
    block_per_domain: true,
};

/// A MIAC cell is winnable as posed when the oracle, which knows θ, keeps the true state in the
/// success set on at least this fraction of the steps, averaged over the seeds (docs/spec.md §5):
/// below it the known-θ controller fails more steps than it passes, and the cell's cost and
/// success measure what the plant and task rule out, not what a controller makes of its belief.
pub const WINNABLE_SUCCESS: f64 = 0.5;

/// The mark of a cell that is not winnable as posed, after its plant's name.
pub const NOT_WINNABLE_MARK: &str = "†";

/// Whether the cell's oracle was run and its mean success is below [`WINNABLE_SUCCESS`].
pub fn not_winnable(cell: &CellResults) -> bool {
    scored(cell, ORACLE)
        .and_then(|oracle| oracle.summary.metric(Metric::Success))
        .is_some_and(|success| success.mean < WINNABLE_SUCCESS)
}

fn not_winnable_note() -> String {
    format!(
        "{NOT_WINNABLE_MARK} Not winnable as posed: the oracle ({ORACLE}, MPC on the true θ) keeps \
         the true state in the success set on fewer than {:.0}% of the steps, so the cost and \
         success columns do not rank the solvers.",
        100.0 * WINNABLE_SUCCESS
    )
}

/// `cartpole full`, `aircraft partial`, `cartpole-upright full`.
pub fn plant_label(cell: &CellResults) -> String {
    format!(
        "{} {}",
        file_name_of(&cell.experiment.domain),
        file_name_of(&cell.experiment.observability)
    )
}

/// [`plant_label`] with [`NOT_WINNABLE_MARK`] on a cell that is not winnable as posed.
fn marked_label(cell: &CellResults) -> String {
    let mark = if not_winnable(cell) {
        NOT_WINNABLE_MARK
    } else {
        ""
    };
    format!("{}{mark}", plant_label(cell))
}

fn blocks<'a>(spec: &TableSpec, cells: &[&'a CellResults]) -> Vec<Vec<&'a CellResults>> {
    let mut blocks: Vec<Vec<&CellResults>> = Vec::new();
    for &cell in cells {
        match blocks.last_mut() {
            Some(block)
                if !spec.block_per_domain
                    || block[0].experiment.domain == cell.experiment.domain =>
            {
                block.push(cell)
            }
            _ => blocks.push(vec![cell]),
        }
    }
    blocks
}

/// The solvers of a block, in the order they first appear.
fn solvers(block: &[&CellResults]) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for cell in block {
        for solver in &cell.results.solvers {
            if !names.contains(&solver.solver) {
                names.push(solver.solver.clone());
            }
        }
    }
    names
}

fn scored<'a>(cell: &'a CellResults, solver: &str) -> Option<&'a ScoredSolver> {
    cell.results
        .scored()
        .find(|(name, _)| *name == solver)
        .map(|(_, scored)| scored)
}

/// `failed/diverged/repaired`.
fn counts(scored: &ScoredSolver) -> String {
    let s = &scored.summary;
    format!("{}/{}/{}", s.failed.len(), s.diverged, s.repaired)
}

fn seeds_note(cells: &[&CellResults]) -> String {
    let mut seeds: Vec<u32> = cells.iter().map(|c| c.experiment.seeds).collect();
    seeds.dedup();
    match seeds.as_slice() {
        [one] => format!("{one} seeds per cell"),
        _ => {
            let each: Vec<String> = cells
                .iter()
                .map(|c| format!("{} {}", c.experiment.name, c.experiment.seeds))
                .collect();
            format!("seeds per cell: {}", each.join(", "))
        }
    }
}

fn legend(cells: &[&CellResults]) -> String {
    format!(
        "{}. Mean ± standard error over the seeds that did not fail, at the final step. \
         f/d/r: failed seeds (left out of the means), diverged seeds (|x| > {DIVERGENCE_THRESHOLD:e}, \
         scored) and seeds whose estimator repaired a covariance left indefinite by rounding \
         (none with the square-root EKF of every shipped solver).",
        seeds_note(cells)
    )
}

const PAIRED_LEGEND: &str = "Per metric: seeds where BiLQR was better–worse than the baseline, \
    of the seeds both completed (the rest tie), and the p-value of an exact two-sided sign test \
    over the untied seeds (Binomial(n, 1/2), n = better + worse). Better: lower tr(Σθθ), higher \
    log p(θ̂), lower cost, higher success.";

/// Each baseline of each cell against BiLQR, one entry per metric; empty without BiLQR.
fn comparisons<'a>(
    spec: &TableSpec,
    cells: &[&'a CellResults],
) -> Vec<(&'a CellResults, String, Vec<PairedComparison>)> {
    let mut rows = Vec::new();
    for &cell in cells {
        let Some(bilqr) = scored(cell, BILQR) else {
            continue;
        };
        for solver in &cell.results.solvers {
            let Some(baseline) = solver.outcome.as_ref().ok() else {
                continue;
            };
            if solver.solver == BILQR {
                continue;
            }
            let per_metric = spec
                .metrics
                .iter()
                .map(|m| PairedComparison::of(&bilqr.seeds, &baseline.seeds, *m))
                .collect();
            rows.push((cell, solver.solver.clone(), per_metric));
        }
    }
    rows
}

/// The failures of the table's cells, grouped by cell, solver and reason.
fn failures(cells: &[&CellResults]) -> Vec<String> {
    let mut lines = Vec::new();
    for cell in cells {
        for solver in &cell.results.solvers {
            let Ok(scored) = &solver.outcome else {
                continue;
            };
            let mut by_reason: BTreeMap<String, Vec<String>> = BTreeMap::new();
            for (seed, failure) in &scored.summary.failed {
                by_reason
                    .entry(failure.kind.to_string())
                    .or_default()
                    .push(format!("{seed} (step {})", failure.step));
            }
            for (reason, seeds) in by_reason {
                let count = match seeds.len() {
                    1 => "1 seed".to_owned(),
                    n => format!("{n} seeds"),
                };
                lines.push(format!(
                    "- {} · {} · {reason}: {count}: {}",
                    cell.experiment.name,
                    solver.solver,
                    seeds.join(", ")
                ));
            }
        }
    }
    lines
}

pub fn markdown(spec: TableSpec, cells: &[&CellResults]) -> String {
    let mut out = format!("# {}\n\n{}\n", spec.title, legend(cells));
    if cells.iter().any(|c| not_winnable(c)) {
        let _ = writeln!(out, "\n{}", not_winnable_note());
    }
    for block in blocks(&spec, cells) {
        if spec.block_per_domain {
            let _ = write!(out, "\n## {}\n", file_name_of(&block[0].experiment.domain));
        }
        out.push('\n');
        let mut columns = vec!["solver".to_owned()];
        for cell in &block {
            let plant = marked_label(cell);
            columns.extend(
                spec.metrics
                    .iter()
                    .map(|m| format!("{plant} {}", m.markdown())),
            );
            columns.push(format!("{plant} f/d/r"));
        }
        table_header(
            &mut out,
            &columns.iter().map(String::as_str).collect::<Vec<_>>(),
        );
        for solver in solvers(&block) {
            let mut row = vec![solver.clone()];
            for cell in &block {
                match scored(cell, &solver) {
                    Some(s) => {
                        row.extend(spec.metrics.iter().map(|m| mean_se(s.summary.metric(*m))));
                        row.push(counts(s));
                    }
                    None => row.extend(std::iter::repeat_n("–".to_owned(), spec.metrics.len() + 1)),
                }
            }
            table_row(&mut out, &row);
        }
    }
    let _ = write!(
        out,
        "\n## BiLQR against each baseline\n\n{PAIRED_LEGEND}\n\n"
    );
    let mut columns = vec!["plant", "baseline"];
    columns.extend(spec.metrics.iter().map(|m| m.markdown()));
    table_header(&mut out, &columns);
    for (cell, baseline, per_metric) in comparisons(&spec, cells) {
        let mut row = vec![plant_label(cell), baseline];
        row.extend(per_metric.iter().map(PairedComparison::markdown));
        table_row(&mut out, &row);
    }
    let failed = failures(cells);
    let _ = write!(out, "\n## Failed seeds\n\n");
    if failed.is_empty() {
        out.push_str("None.\n");
    } else {
        let _ = writeln!(out, "{}", failed.join("\n"));
    }
    out
}

/// A number as `significant` writes it, with `1.500e-5` as `1.500\times10^{-5}`.
fn latex_number(text: &str) -> String {
    match text.split_once('e') {
        Some((mantissa, exponent)) => format!(r"{mantissa}\times10^{{{exponent}}}"),
        None => text.to_owned(),
    }
}

fn latex_mean_se(value: Option<MeanSe>) -> String {
    match value {
        None => "--".to_owned(),
        Some(MeanSe { mean, se: None, .. }) => format!("${}$", latex_number(&significant(mean))),
        Some(MeanSe {
            mean, se: Some(se), ..
        }) => format!(
            r"${} {{\scriptstyle\pm {}}}$",
            latex_number(&significant(mean)),
            latex_number(&significant(se))
        ),
    }
}

fn latex_text(text: &str) -> String {
    text.chars()
        .map(|c| match c {
            '_' | '&' | '%' | '#' | '$' => format!(r"\{c}"),
            c => c.to_string(),
        })
        .collect()
}

fn latex_row(out: &mut String, cells: &[String]) {
    let _ = writeln!(out, "{} \\\\", cells.join(" & "));
}

pub fn latex(spec: TableSpec, cells: &[&CellResults]) -> String {
    let mut out = format!(
        "% {} (miac reproduce; needs \\usepackage{{booktabs}}).\n% {}\n",
        spec.title,
        legend(cells)
    );
    let group = spec.metrics.len() + 1;
    for block in blocks(&spec, cells) {
        let _ = writeln!(
            out,
            "\\begin{{tabular}}{{@{{}}l {}@{{}}}}\n\\toprule",
            format!("{} ", "r".repeat(group)).repeat(block.len())
        );
        let mut header = vec![String::new()];
        let mut rules = Vec::new();
        for (i, cell) in block.iter().enumerate() {
            let mark = if not_winnable(cell) {
                "$^\\dagger$"
            } else {
                ""
            };
            header.push(format!(
                "\\multicolumn{{{group}}}{{c}}{{{}{mark}}}",
                latex_text(&plant_label(cell))
            ));
            let first = 2 + i * group;
            rules.push(format!("\\cmidrule(lr){{{first}-{}}}", first + group - 1));
        }
        latex_row(&mut out, &header);
        let _ = writeln!(out, "{}", rules.join(" "));
        let mut columns = vec!["Solver".to_owned()];
        for _ in &block {
            columns.extend(spec.metrics.iter().map(|m| m.latex().to_owned()));
            columns.push("f/d/r".to_owned());
        }
        latex_row(&mut out, &columns);
        out.push_str("\\midrule\n");
        for solver in solvers(&block) {
            let mut row = vec![format!("\\texttt{{{}}}", latex_text(&solver))];
            for cell in &block {
                match scored(cell, &solver) {
                    Some(s) => {
                        row.extend(
                            spec.metrics
                                .iter()
                                .map(|m| latex_mean_se(s.summary.metric(*m))),
                        );
                        row.push(counts(s));
                    }
                    None => row.extend(std::iter::repeat_n("--".to_owned(), group)),
                }
            }
            latex_row(&mut out, &row);
        }
        out.push_str("\\bottomrule\n\\end{tabular}\n");
        if block.iter().any(|c| not_winnable(c)) {
            let note = latex_text(&not_winnable_note())
                .replacen(NOT_WINNABLE_MARK, "$^\\dagger$", 1)
                .replace('θ', "$\\theta$");
            let _ = writeln!(out, "\\par{{\\footnotesize {note}}}");
        }
        out.push('\n');
    }
    let _ = writeln!(out, "% BiLQR against each baseline. {PAIRED_LEGEND}");
    let _ = writeln!(
        out,
        "\\begin{{tabular}}{{@{{}}ll {}@{{}}}}\n\\toprule",
        "r".repeat(spec.metrics.len())
    );
    let mut columns = vec!["Plant".to_owned(), "Baseline".to_owned()];
    columns.extend(spec.metrics.iter().map(|m| m.latex().to_owned()));
    latex_row(&mut out, &columns);
    out.push_str("\\midrule\n");
    for (cell, baseline, per_metric) in comparisons(&spec, cells) {
        let mut row = vec![
            latex_text(&plant_label(cell)),
            format!("\\texttt{{{}}}", latex_text(&baseline)),
        ];
        row.extend(per_metric.iter().map(|c| {
            format!(
                "{}--{}/{} (${}$)",
                c.better,
                c.worse,
                c.common,
                match c.p_value {
                    None => "p = --".to_owned(),
                    Some(_) => format!("p = {}", latex_number(&p_value(c.p_value))),
                }
            )
        }));
        latex_row(&mut out, &row);
    }
    out.push_str("\\bottomrule\n\\end{tabular}\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latex_numbers_use_powers_of_ten() {
        assert_eq!(latex_number("1.500e-5"), r"1.500\times10^{-5}");
        assert_eq!(latex_number("0.01235"), "0.01235");
        assert_eq!(p_value(Some(1.234e-9)), "1.2e-9");
        assert_eq!(p_value(Some(0.04567)), "0.046");
    }
}
