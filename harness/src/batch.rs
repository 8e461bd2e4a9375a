//! Many cells run as one command (`miac reproduce`, `miac sweep`): each cell resumed from its
//! per-seed files in `<out>/<name>/`, the (cell, seed) units of all of them split among shards
//! that run at once (docs/design.md, Shards), or none run and every unit checked present before
//! the result files are written (a merge). The callers write what spans cells: tables, plots.

use std::io;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use thiserror::Error;

use crate::costs::CostTable;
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

impl BatchError {
    /// `cell · solver · seed` of each unit a merge found missing; empty for any other error.
    pub fn missing_units(&self) -> &[String] {
        match self {
            BatchError::Incomplete { missing, .. } => missing,
            _ => &[],
        }
    }
}

/// One cell of a batch: its results and what its per-seed files held.
pub struct BatchCell {
    pub cell: CellResults,
    pub store: StoreCounts,
}

/// What a batch ran, added up over its cells: the closing line of `reproduce`, `merge` and
/// `sweep`.
#[derive(Debug, Clone, Copy, Default)]
pub struct Totals {
    pub cells: usize,
    /// (cell, seed) pairs: each is one truth and noise that every solver of its cell ran on.
    pub seeds: u64,
    /// Rollouts of the solvers that apply to their cells.
    pub rollouts: usize,
    /// What the cells found in their per-seed files.
    pub store: StoreCounts,
}

impl Totals {
    pub fn of<'a>(cells: impl IntoIterator<Item = (&'a CellResults, StoreCounts)>) -> Self {
        cells
            .into_iter()
            .fold(Totals::default(), |total, (cell, store)| Totals {
                cells: total.cells + 1,
                seeds: total.seeds + u64::from(cell.experiment.seeds),
                rollouts: total.rollouts + cell.rollouts(),
                store: total.store.add(store),
            })
    }

    /// E.g. `20 seeds of 11 cells (shard 1/2), 800 rollouts (0 resumed from per-seed files), in
    /// 29.0 s: 7.6 seeds/s, 27.6 rollouts/s. Results in results/`, with `cells` named `unit`.
    pub fn closing_line(&self, unit: &str, part: Part, wall_time: Duration, out: &Path) -> String {
        let seconds = wall_time.as_secs_f64();
        format!(
            "{} seeds of {} {unit}{}, {} rollouts ({} resumed from per-seed files), in \
             {seconds:.1} s: {:.1} seeds/s, {:.1} rollouts/s. Results in {}/",
            self.seeds,
            self.cells,
            part.suffix(),
            self.rollouts,
            self.store.resumed,
            self.seeds as f64 / seconds,
            self.rollouts as f64 / seconds,
            out.display()
        )
    }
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
    let me = Writer::this_process(description, shard);
    let me = if part == Part::Merge {
        me.merging()
    } else {
        me
    };
    let registration = Registration::acquire(batch.out, &me, &|w| eprintln!("warning: {w}"))?;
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
    if shard.is_some() {
        note_estimated_costs(&batch.experiments);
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

/// One `note:` line on stderr if the shards' split estimates the cost of some cells' seeds, which
/// the shipped table (harness/experiments/costs.toml) has not measured.
fn note_estimated_costs(experiments: &[Experiment]) {
    let estimated: Vec<&str> = experiments
        .iter()
        .filter(|e| !CostTable::shipped().cell_cost(e).estimated.is_empty())
        .map(|e| e.name.as_str())
        .collect();
    if !estimated.is_empty() {
        eprintln!(
            "note: harness/experiments/costs.toml has not measured {} of the {} cells ({}); the \
             shards' split estimates their cost from their size (`miac costs` refreshes the table)",
            estimated.len(),
            experiments.len(),
            estimated.join(", ")
        );
    }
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
