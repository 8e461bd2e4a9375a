//! Runs an experiment: every (solver, seed) rollout of its cell, in parallel with rayon, collected
//! in (solver, seed) order so that the results never depend on the thread count (SPEC §5). A
//! [`SeedStore`] may supply seeds an earlier run finished and keep each seed as it finishes. The
//! solvers of a seed run side by side, so a seed's recording is open only while they run.

use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use thiserror::Error;

use crate::config::Experiment;
use crate::record::{RecordOptions, Recorder, RecordingReport, SeedRecording};
use crate::registry::{NotApplicable, Registry, SolverEntry};
use crate::report::WriteError;
use crate::rollout::{NoObserver, RolloutObserver, rollout};
use crate::score::{SeedScore, SolverSummary, score_rollout};
use crate::streams::Seed;

#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Threads of a local rayon pool; `None` uses rayon's global pool.
    pub threads: Option<usize>,
    pub progress: bool,
    /// Streams the rollouts of the chosen seeds to Rerun recordings; `None` records nothing.
    pub record: Option<RecordOptions>,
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
    /// `None` when the run recorded nothing.
    pub recording: Option<RecordingReport>,
}

impl ExperimentResults {
    /// The solvers that apply to the cell, by name, in the experiment's order.
    pub fn scored(&self) -> impl Iterator<Item = (&str, &ScoredSolver)> {
        self.solvers
            .iter()
            .filter_map(|s| s.outcome.as_ref().ok().map(|o| (s.solver.as_str(), o)))
    }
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
    let progress = if options.progress {
        ProgressBar::new(u64::from(seeds) * entries.len() as u64).with_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} rollouts, {eta} left")
                .expect("the template is valid"),
        )
    } else {
        ProgressBar::hidden()
    };
    let recorder = options.record.as_ref().map(|record| {
        let progress = progress.clone();
        Recorder::new(experiment, record, move |warning| {
            progress.suspend(|| eprintln!("warning: {warning}"))
        })
    });
    let started = Instant::now();
    let run_all = || -> Result<Vec<Vec<_>>, WriteError> {
        (0..seeds)
            .into_par_iter()
            .map(|seed| {
                let seed = Seed(seed);
                // A seed to record whose recording is missing, or whose stored scores are not all
                // there, runs every solver, so that its recording is complete.
                let wanted = recorder.as_ref().filter(|r| r.selects(seed));
                let unrecorded = wanted.is_some_and(|r| !r.path_of(seed).exists());
                let mut stored: Vec<Option<SeedScore>> = entries
                    .iter()
                    .map(|entry| {
                        (!unrecorded)
                            .then(|| store.load(entry.name(), seed))
                            .flatten()
                    })
                    .collect();
                let recording = wanted
                    .filter(|_| stored.iter().any(Option::is_none))
                    .and_then(|r| r.open(seed));
                if recording.is_some() {
                    stored.fill(None);
                }
                let per_solver = entries
                    .par_iter()
                    .zip(stored)
                    .map(|(entry, stored)| {
                        let done = match stored {
                            Some(score) => Ok((score, None)),
                            None => run_seed(experiment, entry, seed, store, recording.as_ref())?,
                        };
                        progress.inc(1);
                        Ok(done)
                    })
                    .collect::<Result<Vec<_>, WriteError>>();
                if let Some(recording) = recording {
                    recording.close();
                }
                per_solver
            })
            .collect()
    };
    let outcomes = match options.threads {
        None => run_all(),
        Some(threads) => rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| RunError::ThreadPool {
                threads,
                message: e.to_string(),
            })?
            .install(run_all),
    }?;
    progress.finish_and_clear();
    // Seed-major rows to one column per solver, in seed order.
    let mut by_solver: Vec<Vec<_>> = entries.iter().map(|_| Vec::new()).collect();
    for per_solver in outcomes {
        for (column, outcome) in by_solver.iter_mut().zip(per_solver) {
            column.push(outcome);
        }
    }
    let solvers = entries
        .iter()
        .zip(by_solver)
        .map(|(entry, column)| {
            let per_seed: Result<Vec<_>, NotApplicable> = column.into_iter().collect();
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
        recording: recorder.map(Recorder::report),
    })
}

/// Runs and scores one seed of `entry`, streaming it to `recording` if there is one, and saves
/// the score to `store`.
fn run_seed(
    experiment: &Experiment,
    entry: &SolverEntry,
    seed: Seed,
    store: &dyn SeedStore,
    recording: Option<&SeedRecording<'_>>,
) -> Result<Result<(SeedScore, Option<Duration>), NotApplicable>, WriteError> {
    let mut solver_recorder = recording.map(|r| r.solver(entry.name()));
    let observer: &mut dyn RolloutObserver = match &mut solver_recorder {
        Some(solver_recorder) => solver_recorder,
        None => &mut NoObserver,
    };
    let done = rollout(&experiment.cell, entry, seed, observer);
    if let Some(solver_recorder) = solver_recorder {
        solver_recorder.finish(&done);
    }
    Ok(match done {
        Ok(r) => {
            let score = score_rollout(&experiment.cell, &r);
            store.save(entry.name(), seed, &score)?;
            Ok((score, Some(r.planning_time)))
        }
        Err(not_applicable) => Err(not_applicable),
    })
}
