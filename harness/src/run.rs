//! Runs an experiment: every (solver, seed) rollout of its cell, in parallel with rayon, collected
//! in (solver, seed) order so that the results never depend on the thread count (SPEC §5). A
//! [`SeedStore`] may supply seeds an earlier run finished and keep each seed as it finishes.

use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use thiserror::Error;

use crate::config::Experiment;
use crate::registry::{NotApplicable, Registry};
use crate::report::WriteError;
use crate::rollout::{NoObserver, rollout};
use crate::score::{SeedScore, SolverSummary, score_rollout};
use crate::streams::Seed;

#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Threads of a local rayon pool; `None` uses rayon's global pool.
    pub threads: Option<usize>,
    pub progress: bool,
}

#[derive(Debug, Error)]
pub enum RunError {
    #[error(transparent)]
    UnknownSolver(#[from] domains::UnknownName),
    #[error("cannot start {threads} threads: {message}")]
    ThreadPool { threads: usize, message: String },
    #[error(transparent)]
    Store(#[from] WriteError),
}

/// Where a run finds the seeds an earlier run finished, and keeps those it finishes.
pub trait SeedStore: Sync {
    /// The stored score of `seed`, if there is one that can be trusted.
    fn load(&self, solver: &str, seed: Seed) -> Option<SeedScore>;
    fn save(&self, solver: &str, seed: Seed, score: &SeedScore) -> Result<(), WriteError>;
}

/// The store of runs that keep nothing.
pub struct NoStore;

impl SeedStore for NoStore {
    fn load(&self, _solver: &str, _seed: Seed) -> Option<SeedScore> {
        None
    }

    fn save(&self, _solver: &str, _seed: Seed, _score: &SeedScore) -> Result<(), WriteError> {
        Ok(())
    }
}

/// The seeds of a solver that applies to the cell.
#[derive(Debug, Clone)]
pub struct ScoredSolver {
    pub seeds: Vec<SeedScore>,
    pub summary: SolverSummary,
    /// Planning wall time of each seed, in seed order; reported apart from the results. `None`
    /// for a seed read back from a [`SeedStore`].
    pub planning_time: Vec<Option<Duration>>,
}

#[derive(Debug, Clone)]
pub struct SolverResults {
    pub solver: String,
    pub outcome: Result<ScoredSolver, NotApplicable>,
}

#[derive(Debug, Clone)]
pub struct ExperimentResults {
    /// In the experiment's order of solvers.
    pub solvers: Vec<SolverResults>,
    pub wall_time: Duration,
}

pub fn run(
    experiment: &Experiment,
    registry: &Registry,
    options: &RunOptions,
) -> Result<ExperimentResults, RunError> {
    run_resuming(experiment, registry, options, &NoStore)
}

/// [`run`], taking the seeds `store` has and saving each other seed as soon as it is scored.
pub fn run_resuming(
    experiment: &Experiment,
    registry: &Registry,
    options: &RunOptions,
    store: &dyn SeedStore,
) -> Result<ExperimentResults, RunError> {
    let entries = experiment
        .solvers
        .iter()
        .map(|name| registry.get(name))
        .collect::<Result<Vec<_>, _>>()?;
    let seeds = experiment.seeds;
    let jobs: Vec<(usize, Seed)> = (0..entries.len())
        .flat_map(|solver| (0..seeds).map(move |seed| (solver, Seed(seed))))
        .collect();
    let progress = if options.progress {
        ProgressBar::new(jobs.len() as u64).with_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} rollouts, {eta} left")
                .expect("the template is valid"),
        )
    } else {
        ProgressBar::hidden()
    };
    let started = Instant::now();
    let run_all = || -> Result<Vec<_>, WriteError> {
        jobs.par_iter()
            .map(|(solver, seed)| {
                let entry = entries[*solver];
                let done = match store.load(entry.name(), *seed) {
                    Some(score) => Ok((score, None)),
                    None => match rollout(&experiment.cell, entry, *seed, &mut NoObserver) {
                        Ok(r) => {
                            let score = score_rollout(&experiment.cell, &r);
                            store.save(entry.name(), *seed, &score)?;
                            Ok((score, Some(r.planning_time)))
                        }
                        Err(not_applicable) => Err(not_applicable),
                    },
                };
                progress.inc(1);
                Ok(done)
            })
            .collect()
    };
    let mut outcomes = match options.threads {
        None => run_all(),
        Some(threads) => rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| RunError::ThreadPool {
                threads,
                message: e.to_string(),
            })?
            .install(run_all),
    }?
    .into_iter();
    progress.finish_and_clear();
    let solvers = entries
        .iter()
        .map(|entry| {
            // Collect the whole chunk first: collecting into a `Result` stops at the first `Err`.
            let chunk: Vec<_> = outcomes.by_ref().take(seeds as usize).collect();
            let per_seed: Result<Vec<_>, NotApplicable> = chunk.into_iter().collect();
            SolverResults {
                solver: entry.name().to_owned(),
                outcome: per_seed.map(|per_seed| {
                    let (seeds, planning_time): (Vec<_>, Vec<_>) = per_seed.into_iter().unzip();
                    ScoredSolver {
                        summary: SolverSummary::of(&seeds),
                        seeds,
                        planning_time,
                    }
                }),
            }
        })
        .collect();
    Ok(ExperimentResults {
        solvers,
        wall_time: started.elapsed(),
    })
}
