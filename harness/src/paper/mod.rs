//! `miac reproduce`: every cell of the paper's Tables I and II, the cart-pole upright block and the
//! time-varying run of docs/spec.md §5, each resumed from its per-seed files, then the two tables with
//! the paired comparisons, the plots and the time-varying summary in one results folder.

use std::io;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use thiserror::Error;

use std::sync::Arc;

use crate::experiment::{Experiment, LoadError};
use crate::fs::{WriteError, remove_stale_temporaries, write_atomic};
use crate::output;
use crate::registry::Registry;
use crate::run::{CellResults, ObserveRuns, RunError, RunOptions, SeedStore, run_observed};
use crate::seed_files::{Fingerprint, ProgramId, SeedFiles, StoreCounts};
use crate::shards::Shard;
use crate::streams::Seed;
use crate::writers::{Registration, Writer, WritersError};
mod cells;
pub mod plots;
pub mod tables;

pub use cells::{CELLS, ReproducedCell, Role, load_cells};

#[derive(Debug, Clone)]
pub struct ReproduceOptions {
    pub experiments: PathBuf,
    pub out: PathBuf,
    /// Seeds `0..N` for every cell instead of each file's count.
    pub seeds: Option<u32>,
    /// How every cell runs.
    pub run: RunOptions,
    pub part: Part,
}

/// What of a reproduction this process does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// Every unit, then the result files, tables and plots.
    Whole,
    /// Only this shard's (cell, seed) units, as per-seed files; nothing else is written.
    Shard(Shard),
    /// No unit: the result files, tables and plots from the per-seed files the shards wrote,
    /// once every one of them is there.
    Merge,
}

#[derive(Debug, Error)]
pub enum ReproduceError {
    #[error(transparent)]
    Load(#[from] LoadError),
    #[error("cannot fingerprint the running program: {0}")]
    Program(io::Error),
    #[error("{name}: {source}")]
    Run { name: String, source: RunError },
    #[error(transparent)]
    Write(#[from] WriteError),
    #[error(transparent)]
    Plot(#[from] plots::PlotError),
    #[error(transparent)]
    Writers(#[from] WritersError),
    #[error(
        "{} per-seed results are missing (listed above), {stale} of them present but written by \
         another build of miac or for other settings: the shards and the merge must all run one \
         build; run the shards that own them, then merge again",
        missing.len()
    )]
    Incomplete { missing: Vec<String>, stale: usize },
}

pub struct Reproduction {
    pub cells: Vec<ReproducedCell>,
    pub wall_time: Duration,
    /// `table1.md`, `table2.md` and `time_varying.md`, for the terminal.
    pub markdown: String,
}

impl Reproduction {
    pub fn rollouts(&self) -> usize {
        self.cells.iter().map(|c| c.cell.rollouts()).sum()
    }

    /// (cell, seed) pairs: each is one truth and noise that every solver of its cell ran on.
    pub fn seeds(&self) -> u64 {
        self.cells
            .iter()
            .map(|c| u64::from(c.cell.experiment.seeds))
            .sum()
    }

    /// What the cells found in their per-seed files, added up.
    pub fn store_counts(&self) -> StoreCounts {
        self.cells
            .iter()
            .fold(StoreCounts::default(), |total, c| StoreCounts {
                resumed: total.resumed + c.store.resumed,
                stale: total.stale + c.store.stale,
                corrupt: total.corrupt + c.store.corrupt,
            })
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
    let program = ProgramId::of_running_executable().map_err(ReproduceError::Program)?;
    let shard = match options.part {
        Part::Shard(shard) => Some(shard),
        Part::Whole | Part::Merge => None,
    };
    // Shards of one run agree on the program, the cells and their seeds.
    let run = format!(
        "{program:?} reproduce {} seeds {:?}",
        options.experiments.display(),
        options.seeds
    );
    let registration =
        Registration::acquire(&options.out, &Writer::this_process(run, shard), &|w| {
            eprintln!("warning: {w}")
        })?;
    let live = |tag: &str| registration.live_writers().contains(tag);
    remove_stale_temporaries(&options.out, &live)?;
    let loaded = load_cells(&options.experiments, registry, options.seeds)?;
    let shard_seeds = shard.map(|s| s.seeds_of(&loaded.iter().map(|(_, e)| e).collect::<Vec<_>>()));
    if options.part == Part::Merge {
        let (mut missing, mut stale) = (Vec::new(), 0);
        for (_, experiment) in &loaded {
            let dir = options.out.join(&experiment.name);
            let store = SeedFiles::open(&dir, Fingerprint::of(experiment, program), &live)?;
            missing.extend(missing_units(experiment, registry, &store));
            stale += store.counts().stale;
        }
        if !missing.is_empty() {
            return Err(ReproduceError::Incomplete { missing, stale });
        }
    }
    let mut cells = Vec::with_capacity(CELLS.len());
    for (i, (role, experiment)) in loaded.into_iter().enumerate() {
        let dir = options.out.join(&experiment.name);
        remove_stale_temporaries(&dir, &live)?;
        let store = SeedFiles::open(&dir, Fingerprint::of(&experiment, program), &live)?;
        let run_options = RunOptions {
            only: shard_seeds.as_ref().map(|s| Arc::new(s[i].clone())),
            ..options.run.clone()
        };
        let results = run_observed(&experiment, registry, &run_options, &store, observers)
            .map_err(|source| ReproduceError::Run {
                name: experiment.name.clone(),
                source,
            })?;
        if shard.is_none() {
            output::write_outputs(&dir, &experiment, &results)?;
        }
        let cell = ReproducedCell {
            role,
            cell: CellResults {
                experiment,
                results,
            },
            store: store.counts(),
        };
        eprintln!("{}", cell_line(&cell));
        cells.push(cell);
    }
    let markdown = match shard {
        Some(_) => String::new(),
        None => write_tables(&options.out, &cells)?,
    };
    Ok(Reproduction {
        cells,
        wall_time: started.elapsed(),
        markdown,
    })
}

/// `cell · solver · seed` of every unit of `experiment` that `store` lacks, for the solvers that
/// apply to the cell.
fn missing_units(experiment: &Experiment, registry: &Registry, store: &SeedFiles) -> Vec<String> {
    let mut missing = Vec::new();
    for name in &experiment.solvers {
        let Ok(entry) = registry.get(name) else {
            continue;
        };
        if experiment.cell.build_solver(entry).is_err() {
            continue;
        }
        for seed in 0..experiment.seeds {
            if store.load(name, Seed(seed)).is_none() {
                missing.push(format!("{} · {name} · seed {seed}", experiment.name));
            }
        }
    }
    missing
}

/// One line per cell on stderr: what ran, what was resumed, what was recomputed and why.
fn cell_line(reproduced: &ReproducedCell) -> String {
    let cell = &reproduced.cell;
    let StoreCounts {
        resumed,
        stale,
        corrupt,
    } = reproduced.store;
    let mut line = format!(
        "{}: {} rollouts ({resumed} resumed) in {:.1} s",
        cell.experiment.name,
        cell.rollouts(),
        cell.results.wall_time.as_secs_f64()
    );
    if stale + corrupt > 0 {
        line += &format!("; recomputed {stale} stale and {corrupt} corrupt per-seed files");
    }
    line
}

/// Writes the tables, plots and `time_varying.md`; returns the Markdown files, joined.
fn write_tables(out: &Path, cells: &[ReproducedCell]) -> Result<String, ReproduceError> {
    let of = |role| -> Vec<&CellResults> {
        cells
            .iter()
            .filter(|c| c.role == role)
            .map(|c| &c.cell)
            .collect()
    };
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
