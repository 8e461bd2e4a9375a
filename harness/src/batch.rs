//! Many cells run as one command (`miac reproduce`, `miac sweep`): each cell resumed from its
//! per-seed files in `<out>/<name>/`, the (cell, seed) units of all of them split among shards
//! that run at once (docs/design.md, Shards), or none run and every unit checked present before
//! the result files are written (a merge). The callers write what spans cells: tables, plots.

use std::io;
use std::path::Path;
use std::sync::Arc;

use thiserror::Error;

use crate::experiment::Experiment;
use crate::fs::{WriteError, remove_stale_temporaries};
use crate::output;
use crate::registry::Registry;
use crate::run::{CellResults, ObserveRuns, RunError, RunOptions, SeedStore, run_observed};
use crate::seed_files::{Fingerprint, ProgramId, SeedFiles, StoreCounts};
use crate::shards::Shard;
use crate::streams::Seed;
use crate::writers::{Registration, Writer, WritersError};

/// What of a batch this process does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// Every unit, then each cell's result files.
    Whole,
    /// Only this shard's (cell, seed) units, as per-seed files; nothing else is written.
    Shard(Shard),
    /// No unit: each cell's result files from the per-seed files the shards wrote, once every one
    /// of them is there.
    Merge,
}

impl Part {
    /// The shard of `--shard`, else of the Slurm array this process runs in, else the whole.
    pub fn of(shard: Option<Shard>) -> Result<Self, crate::shards::ShardError> {
        let shard = match shard {
            Some(shard) => Some(shard),
            None => Shard::from_slurm(|key| std::env::var(key).ok())?,
        };
        Ok(shard.map_or(Part::Whole, Part::Shard))
    }

    /// ` (shard I/N)` for a shard, for the closing line.
    pub fn suffix(self) -> String {
        match self {
            Part::Shard(shard) => format!(" (shard {shard})"),
            Part::Whole | Part::Merge => String::new(),
        }
    }
}

#[derive(Debug, Error)]
pub enum BatchError {
    #[error("cannot fingerprint the running program: {0}")]
    Program(io::Error),
    #[error("{name}: {source}")]
    Run { name: String, source: RunError },
    #[error(transparent)]
    Write(#[from] WriteError),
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

/// One cell of a batch: its results and what its per-seed files held.
pub struct BatchCell {
    pub cell: CellResults,
    pub store: StoreCounts,
}

/// The cells of a batch and what it is, for the writers' registry.
pub struct Batch<'a> {
    pub experiments: Vec<Experiment>,
    /// What this batch is, e.g. `reproduce harness/experiments seeds Some(20)`: shards of one
    /// batch agree on it (with the program), and a writer of another is refused.
    pub description: String,
    pub out: &'a Path,
}

/// Runs `part` of `batch` with `registry`'s solvers, each cell under `out/<name>/` watched by
/// `observers`, and writes each cell's result files unless `part` is a shard.
pub fn run_batch(
    batch: Batch<'_>,
    part: Part,
    run: &RunOptions,
    registry: &Registry,
    observers: &dyn ObserveRuns,
) -> Result<Vec<BatchCell>, BatchError> {
    let program = match run.program {
        Some(program) => program,
        None => ProgramId::of_running_executable().map_err(BatchError::Program)?,
    };
    let shard = match part {
        Part::Shard(shard) => Some(shard),
        Part::Whole | Part::Merge => None,
    };
    let description = format!("{program:?} {}", batch.description);
    let registration =
        Registration::acquire(batch.out, &Writer::this_process(description, shard), &|w| {
            eprintln!("warning: {w}")
        })?;
    let live = |tag: &str| registration.live_writers().contains(tag);
    remove_stale_temporaries(batch.out, &live)?;
    let open = |experiment: &Experiment| {
        let dir = batch.out.join(&experiment.name);
        remove_stale_temporaries(&dir, &live)?;
        SeedFiles::open(&dir, Fingerprint::of(experiment, program), &live)
    };
    if part == Part::Merge {
        let (mut missing, mut stale) = (Vec::new(), 0);
        for experiment in &batch.experiments {
            let store = open(experiment)?;
            missing.extend(missing_units(experiment, registry, &store));
            stale += store.counts().stale;
        }
        if !missing.is_empty() {
            return Err(BatchError::Incomplete { missing, stale });
        }
    }
    let shard_seeds = shard.map(|s| s.seeds_of(&batch.experiments.iter().collect::<Vec<_>>()));
    let mut cells = Vec::with_capacity(batch.experiments.len());
    for (i, experiment) in batch.experiments.into_iter().enumerate() {
        let store = open(&experiment)?;
        let run_options = RunOptions {
            only: shard_seeds.as_ref().map(|s| Arc::new(s[i].clone())),
            ..run.clone()
        };
        let results = run_observed(&experiment, registry, &run_options, &store, observers)
            .map_err(|source| BatchError::Run {
                name: experiment.name.clone(),
                source,
            })?;
        if shard.is_none() {
            output::write_outputs(&batch.out.join(&experiment.name), &experiment, &results)?;
        }
        let cell = BatchCell {
            cell: CellResults {
                experiment,
                results,
            },
            store: store.counts(),
        };
        eprintln!("{}", cell_line(&cell));
        cells.push(cell);
    }
    Ok(cells)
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
fn cell_line(batch_cell: &BatchCell) -> String {
    let cell = &batch_cell.cell;
    let StoreCounts {
        resumed,
        stale,
        corrupt,
    } = batch_cell.store;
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
