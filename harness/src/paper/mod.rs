//! `miac reproduce`: every cell of the paper's Tables I and II, the cart-pole upright and aircraft
//! trim blocks and the time-varying run of docs/spec.md §5, each resumed from its per-seed files,
//! then the two tables with the paired comparisons, the plots and the time-varying summary in one
//! results folder; with `--suite`, the benchmark suite's cells and `suite.md`/`suite.tex`
//! ([`suite`]).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use thiserror::Error;

use crate::batch::{Batch, BatchCell, BatchError, Part, Totals, run_batch};
use crate::experiment::LoadError;
use crate::fs::{WriteError, write_atomic};
use crate::registry::Registry;
use crate::run::{CellResults, ObserveRuns, RunOptions};
mod cells;
pub mod plots;
pub mod suite;
pub mod tables;

pub use cells::{
    CELL_TEXTS, CELLS, CellSet, ReproducedCell, Role, SUITE_CELL_TEXTS, SUITE_CELLS, cell_set,
    load_cells,
};

#[derive(Debug, Clone)]
pub struct ReproduceOptions {
    pub experiments: PathBuf,
    /// The paper's cells or the benchmark suite's (`--suite`).
    pub cells: CellSet,
    pub out: PathBuf,
    /// Seeds `0..N` for every cell instead of each file's count.
    pub seeds: Option<u32>,
    /// How every cell runs.
    pub run: RunOptions,
    /// The whole reproduction, a shard of its units, or the merge of the shards' files.
    pub part: Part,
}

#[derive(Debug, Error)]
pub enum ReproduceError {
    #[error(transparent)]
    Load(#[from] LoadError),
    #[error(transparent)]
    Batch(#[from] BatchError),
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(transparent)]
    Plot(#[from] plots::PlotError),
}

pub struct Reproduction {
    pub cells: Vec<ReproducedCell>,
    pub wall_time: Duration,
    /// `table1.md`, `table2.md` and `time_varying.md`, for the terminal.
    pub markdown: String,
}

impl Reproduction {
    pub fn totals(&self) -> Totals {
        Totals::of(self.cells.iter().map(|c| (&c.cell, c.store)))
    }
}

/// Runs every cell and writes `out/<name>/` for each, then the tables and plots into `out/`;
/// `observers` watch each cell's run (`miac reproduce --record`). A shard runs only its units and
/// writes only their per-seed files; a merge runs nothing and writes everything else.
pub fn reproduce(
    options: &ReproduceOptions,
    registry: &Registry,
    observers: &dyn ObserveRuns,
) -> Result<Reproduction, ReproduceError> {
    let started = Instant::now();
    let (roles, experiments): (Vec<Role>, Vec<_>) =
        load_cells(&options.experiments, options.cells, registry, options.seeds)?
            .into_iter()
            .unzip();
    let batch = Batch {
        experiments,
        // Shards of one reproduction agree on the cells and their seeds.
        description: format!(
            "reproduce{} {} seeds {:?}",
            match options.cells {
                CellSet::Paper => "",
                CellSet::Suite => " --suite",
            },
            options.experiments.display(),
            options.seeds
        ),
        out: &options.out,
    };
    let cells: Vec<ReproducedCell> =
        run_batch(batch, options.part, &options.run, registry, observers)?
            .into_iter()
            .zip(roles)
            .map(|(BatchCell { cell, store }, role)| ReproducedCell { role, cell, store })
            .collect();
    let markdown = match options.part {
        Part::Shard(_) => String::new(),
        Part::Whole | Part::Merge => match options.cells {
            CellSet::Paper => write_tables(&options.out, &cells)?,
            CellSet::Suite => write_suite(&options.out, &cells)?,
        },
    };
    Ok(Reproduction {
        cells,
        wall_time: started.elapsed(),
        markdown,
    })
}

/// The results of the cells of `role`, in order.
fn of_role(cells: &[ReproducedCell], role: Role) -> Vec<&CellResults> {
    cells
        .iter()
        .filter(|c| c.role == role)
        .map(|c| &c.cell)
        .collect()
}

/// Writes `suite.md` and `suite.tex`; returns the Markdown.
fn write_suite(out: &Path, cells: &[ReproducedCell]) -> Result<String, ReproduceError> {
    let (sysid, miac) = (
        of_role(cells, Role::TableOne),
        of_role(cells, Role::TableTwo),
    );
    let markdown = suite::markdown(&sysid, &miac);
    write_files(
        out,
        vec![
            ("suite.md".to_owned(), markdown.clone()),
            ("suite.tex".to_owned(), suite::latex(&sysid, &miac)),
        ],
    )?;
    Ok(markdown)
}

/// Writes the tables, plots and `time_varying.md`; returns the Markdown files, joined.
fn write_tables(out: &Path, cells: &[ReproducedCell]) -> Result<String, ReproduceError> {
    let of = |role| of_role(cells, role);
    let (one, two, varying) = (
        of(Role::TableOne),
        of(Role::TableTwo),
        of(Role::TimeVarying),
    );
    let mut files = vec![
        (
            "table1.md".to_owned(),
            tables::markdown(tables::TABLE_ONE, &one),
        ),
        (
            "table1.tex".to_owned(),
            tables::latex(tables::TABLE_ONE, &one),
        ),
        (
            "table2.md".to_owned(),
            tables::markdown(tables::TABLE_TWO, &two),
        ),
        (
            "table2.tex".to_owned(),
            tables::latex(tables::TABLE_TWO, &two),
        ),
    ];
    for cell in &one {
        files.push((
            format!("log_p_over_time_{}.svg", cell.experiment.name),
            plots::log_density_over_time(cell)?,
        ));
    }
    for cell in &varying {
        files.push(("time_varying.md".to_owned(), plots::tracking_markdown(cell)));
        files.push(("time_varying.svg".to_owned(), plots::time_varying(cell)?));
    }
    write_files(out, files)
}

/// Writes each `(name, text)` into `out` atomically; returns the Markdown ones, joined.
fn write_files(out: &Path, files: Vec<(String, String)>) -> Result<String, ReproduceError> {
    let mut markdown = String::new();
    for (name, text) in files {
        if name.ends_with(".md") {
            markdown += &text;
            markdown.push('\n');
        }
        let path = out.join(name);
        write_atomic(&path, text.as_bytes()).map_err(|source| WriteError { path, source })?;
    }
    Ok(markdown)
}
