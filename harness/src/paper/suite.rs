//! The benchmark suite (docs/spec.md §2.4–§2.7, §5 "Suite"): a SysID and a MIAC cell, full and
//! partial observation, of each of the four suite plants, run by `miac reproduce --suite` into
//! `suite.md` and `suite.tex`. The tables are the paper's (rows solvers, one block of columns per
//! plant, mean ± s.e., BiLQR's paired sign test against every baseline); below them each MIAC
//! cell's oracle and Random + EKF success beside the suite's winnable rule.

use std::fmt::Write as _;

use crate::experiment::Task;
use crate::output::{table_header, table_row};
use crate::registry::ORACLE;
use crate::run::CellResults;
use crate::score::Metric;

use super::tables::{self, TableSpec, plant_label};

pub const SUITE_SYSID: TableSpec = TableSpec {
    title: "Suite, SysID: informative input design",
    metrics: Metric::of_task(Task::Sysid),
    block_per_domain: true,
};

pub const SUITE_MIAC: TableSpec = TableSpec {
    title: "Suite, MIAC: model identification adaptive control",
    metrics: &[Metric::Success, Metric::Cost],
    block_per_domain: true,
};

/// The solver whose success must stay low for a MIAC cell to be winnable.
pub const RANDOM: &str = "random+ekf";

/// The suite's rule: a MIAC cell is winnable when the oracle succeeds on at least this fraction
/// of the steps (a controller that knows θ wins it) ...
pub const ORACLE_AT_LEAST: f64 = 0.9;
/// ... and Random + EKF on at most this fraction (the task is not won without control).
pub const RANDOM_AT_MOST: f64 = 0.2;

/// A MIAC cell's oracle and Random + EKF mean success, where they ran.
pub fn rule_successes(cell: &CellResults) -> (Option<f64>, Option<f64>) {
    let success = |solver: &str| {
        cell.results
            .scored()
            .find(|(name, _)| *name == solver)
            .and_then(|(_, s)| s.summary.metric(Metric::Success))
            .map(|m| m.mean)
    };
    (success(ORACLE), success(RANDOM))
}

/// Whether the cell meets the rule; `None` if either solver's success is missing.
pub fn winnable(cell: &CellResults) -> Option<bool> {
    match rule_successes(cell) {
        (Some(oracle), Some(random)) => Some(oracle >= ORACLE_AT_LEAST && random <= RANDOM_AT_MOST),
        _ => None,
    }
}

fn rule_text() -> String {
    format!(
        "A MIAC cell is winnable when the oracle ({ORACLE}, MPC on the true θ) keeps the true \
         state in the success set on at least {:.0}% of the steps and {RANDOM} on at most {:.0}% \
         (means over the seeds).",
        100.0 * ORACLE_AT_LEAST,
        100.0 * RANDOM_AT_MOST
    )
}

fn percent(value: Option<f64>) -> String {
    value.map_or_else(|| "–".to_owned(), |v| format!("{:.1}%", 100.0 * v))
}

fn verdict(cell: &CellResults) -> &'static str {
    match winnable(cell) {
        Some(true) => "winnable",
        Some(false) => "not winnable",
        None => "–",
    }
}

/// `suite.md`: the SysID and MIAC tables and the winnable rule per MIAC cell.
pub fn markdown(sysid: &[&CellResults], miac: &[&CellResults]) -> String {
    let mut out = format!(
        "{}\n{}\n# Suite, MIAC: winnable cells\n\n{}\n\n",
        tables::markdown(SUITE_SYSID, sysid),
        tables::markdown(SUITE_MIAC, miac),
        rule_text()
    );
    table_header(
        &mut out,
        &["plant", "oracle success", "random+ekf success", "rule"],
    );
    for cell in miac {
        let (oracle, random) = rule_successes(cell);
        table_row(
            &mut out,
            &[
                plant_label(cell),
                percent(oracle),
                percent(random),
                verdict(cell).to_owned(),
            ],
        );
    }
    out
}

/// `suite.tex`: the same tables in LaTeX.
pub fn latex(sysid: &[&CellResults], miac: &[&CellResults]) -> String {
    let mut out = format!(
        "{}\n{}\n% Winnable cells. {}\n\\begin{{tabular}}{{@{{}}lrrl@{{}}}}\n\\toprule\n\
         Plant & Oracle success & Random + EKF success & Rule \\\\\n\\midrule\n",
        tables::latex(SUITE_SYSID, sysid),
        tables::latex(SUITE_MIAC, miac),
        rule_text()
    );
    for cell in miac {
        let (oracle, random) = rule_successes(cell);
        let _ = writeln!(
            out,
            "{} & {} & {} & {} \\\\",
            plant_label(cell),
            percent(oracle).replace('%', r"\%"),
            percent(random).replace('%', r"\%"),
            verdict(cell)
        );
    }
    out.push_str("\\bottomrule\n\\end{tabular}\n");
    out
}
