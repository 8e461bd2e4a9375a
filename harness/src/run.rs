//! Runs an experiment: every (solver, seed) rollout of its cell, in parallel with rayon, collected
//! in (solver, seed) order so that the results never depend on the thread count (docs/spec.md §5).
//! A [`SeedStore`] may supply seeds an earlier run finished and keep each seed as it finishes; a
//! [`RunObserver`] (the Rerun recorder is one) may watch chosen seeds. The solvers of a seed run
//! side by side, so a seed's observation is open only while they run.

use std::collections::BTreeSet;
use std::fs;
use std::io;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use thiserror::Error;

use crate::experiment::Experiment;
use crate::fs::WriteError;
use crate::registry::{NotApplicable, Registry, SolverEntry};
use crate::rollout::{NoObserver, RolloutObserver, rollout};
use crate::score::{SeedScore, SolverSummary, score_rollout};
use crate::streams::{Seed, fnv1a64};

/// A hash of the running executable: results of another build of the code are recomputed,
/// never trusted, since the experiment file alone cannot tell a changed planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProgramId(pub(crate) u64);

impl ProgramId {
    pub fn of_running_executable() -> io::Result<Self> {
        Self::of_file(&std::env::current_exe()?)
    }

    /// A hash of the file the code runs from (the Python extension module, whose interpreter is
    /// the running executable).
    pub fn of_file(path: &Path) -> io::Result<Self> {
        Ok(Self(fnv1a64(&fs::read(path)?)))
    }

    /// This program running planners that it cannot hash (Python planners), each named by what
    /// identifies it, e.g. its qualified name and version: any change of a name is another
    /// program.
    pub fn with(self, identities: &[String]) -> Self {
        let mut description = format!("{:016x}", self.0);
        for identity in identities {
            description.push('\n');
            description.push_str(identity);
        }
        Self(fnv1a64(description.as_bytes()))
    }
}

#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Threads of a local rayon pool; `None` uses rayon's global pool.
    pub threads: Option<usize>,
    pub progress: bool,
    /// Runs only these seeds of `0..seeds` (a shard's); `None` runs them all.
    pub only: Option<Arc<BTreeSet<u32>>>,
    /// Once set, no further seed starts and the run ends with [`RunError::Cancelled`]; the seeds
    /// already saved stay saved (the Python bindings set it on Ctrl-C).
    pub cancel: Option<Arc<AtomicBool>>,
    /// What per-seed files are fingerprinted with; `None`: the running executable. A host
    /// whose executable is not the code (the Python interpreter) names the code itself.
    pub program: Option<ProgramId>,
}

impl RunOptions {
    fn cancelled(&self) -> bool {
        self.cancel
            .as_ref()
            .is_some_and(|cancel| cancel.load(Ordering::Relaxed))
    }
}

#[derive(Debug, Error)]
pub enum RunError {
    #[error(transparent)]
    UnknownSolver(#[from] domains::UnknownName),
    #[error("cannot start {threads} threads: {message}")]
    ThreadPool { threads: usize, message: String },
    #[error(transparent)]
    Store(#[from] WriteError),
    #[error("interrupted")]
    Cancelled,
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

/// What a [`RunObserver`] wants of a seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interest {
    /// The seed is not observed.
    None,
    /// An earlier run observed the seed completely: stored scores may be taken as they are.
    Observed,
    /// The seed is to be observed: every solver runs it afresh, even one with a stored score.
    Wanted,
}

/// Watches chosen seeds of a run, every solver of a seed side by side (argmin's observers, one
/// seed at a time). Shared by the rayon workers. `warn` receives one-line warnings, printed
/// without breaking the progress bar.
pub trait RunObserver: Sync {
    fn interest(&self, seed: Seed) -> Interest;
    /// Starts observing `seed`; `None` if the observer can no longer (the seed then runs
    /// unobserved).
    fn open(&self, seed: Seed, warn: &Warn<'_>) -> Option<Box<dyn SeedObserver + '_>>;
}

/// One observed seed; its solvers report to it from their own threads.
pub trait SeedObserver: Sync {
    /// The observer of solver `name`'s rollout on this seed.
    fn solver(&self, name: &str) -> Box<dyn RolloutObserver + '_>;
    /// Called once every solver of the seed has ended.
    fn close(self: Box<Self>, warn: &Warn<'_>);
}

/// Where an observer's warnings go.
pub type Warn<'a> = dyn Fn(&str) + Sync + 'a;

/// The observers of commands that run several experiments (`miac reproduce`): one per run.
pub trait ObserveRuns: Sync {
    /// Calls `run` once, with the observer of `experiment`'s run (`None` observes nothing).
    fn observing(&self, experiment: &Experiment, run: &mut dyn FnMut(Option<&dyn RunObserver>));
}

/// Observes no run.
pub struct NoObservers;

impl ObserveRuns for NoObservers {
    fn observing(&self, _experiment: &Experiment, run: &mut dyn FnMut(Option<&dyn RunObserver>)) {
        run(None);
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

/// An experiment with its results: what the paper's tables and plots read, and what a crate of
/// its own can build from any run.
pub struct CellResults {
    pub experiment: Experiment,
    pub results: ExperimentResults,
}

impl CellResults {
    /// Rollouts of the solvers that apply to the cell.
    pub fn rollouts(&self) -> usize {
        self.results.scored().map(|(_, s)| s.seeds.len()).sum()
    }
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
    run_resuming(experiment, registry, options, &NoStore, None)
}

/// [`run`], taking the seeds `store` has and saving each other seed as soon as it is scored, and
/// showing the seeds `observer` wants to it.
pub fn run_resuming(
    experiment: &Experiment,
    registry: &Registry,
    options: &RunOptions,
    store: &dyn SeedStore,
    observer: Option<&dyn RunObserver>,
) -> Result<ExperimentResults, RunError> {
    let entries = experiment
        .solvers
        .iter()
        .map(|name| registry.get(name))
        .collect::<Result<Vec<_>, _>>()?;
    let seeds: Vec<u32> = match &options.only {
        Some(only) => only.range(..experiment.seeds).copied().collect(),
        None => (0..experiment.seeds).collect(),
    };
    let progress = if options.progress {
        ProgressBar::new(seeds.len() as u64 * entries.len() as u64).with_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} rollouts, {eta} left")
                .expect("the template is valid"),
        )
    } else {
        ProgressBar::hidden()
    };
    let warn = |warning: &str| progress.suspend(|| eprintln!("warning: {warning}"));
    let started = Instant::now();
    let run_all = || -> Result<Vec<Vec<_>>, RunError> {
        seeds
            .par_iter()
            .map(|&seed| {
                if options.cancelled() {
                    return Err(RunError::Cancelled);
                }
                let seed = Seed(seed);
                let interest = observer.map_or(Interest::None, |o| o.interest(seed));
                // A seed to observe whose stored scores are not all there runs every solver, so
                // that its observation is complete.
                let mut stored: Vec<Option<SeedScore>> = entries
                    .iter()
                    .map(|entry| {
                        (interest != Interest::Wanted)
                            .then(|| store.load(entry.name(), seed))
                            .flatten()
                    })
                    .collect();
                let seed_observer = observer
                    .filter(|_| interest != Interest::None)
                    .filter(|_| stored.iter().any(Option::is_none))
                    .and_then(|o| o.open(seed, &warn));
                if seed_observer.is_some() {
                    stored.fill(None);
                }
                let per_solver = entries
                    .par_iter()
                    .zip(stored)
                    .map(|(entry, stored)| {
                        let done = match stored {
                            Some(score) => Ok((score, None)),
                            None => {
                                run_seed(experiment, entry, seed, store, seed_observer.as_deref())?
                            }
                        };
                        progress.inc(1);
                        Ok(done)
                    })
                    .collect::<Result<Vec<_>, WriteError>>();
                if let Some(seed_observer) = seed_observer {
                    seed_observer.close(&warn);
                }
                Ok(per_solver?)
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
    })
}

/// [`run_resuming`] with the observer that `observers` give `experiment`'s run.
pub fn run_observed(
    experiment: &Experiment,
    registry: &Registry,
    options: &RunOptions,
    store: &dyn SeedStore,
    observers: &dyn ObserveRuns,
) -> Result<ExperimentResults, RunError> {
    let mut ran = None;
    observers.observing(experiment, &mut |observer| {
        ran = Some(run_resuming(experiment, registry, options, store, observer));
    });
    // An implementation that never called back still runs the experiment, unobserved.
    ran.unwrap_or_else(|| run_resuming(experiment, registry, options, store, None))
}

/// Runs and scores one seed of `entry`, showing it to `observer` if there is one, and saves the
/// score to `store`.
fn run_seed(
    experiment: &Experiment,
    entry: &SolverEntry,
    seed: Seed,
    store: &dyn SeedStore,
    observer: Option<&dyn SeedObserver>,
) -> Result<Result<(SeedScore, Option<Duration>), NotApplicable>, WriteError> {
    let mut solver_observer = observer.map(|o| o.solver(entry.name()));
    let rollout_observer: &mut dyn RolloutObserver = match &mut solver_observer {
        Some(o) => o.as_mut(),
        None => &mut NoObserver,
    };
    Ok(
        match rollout(&experiment.cell, entry, seed, rollout_observer) {
            Ok(r) => {
                let score = score_rollout(&experiment.cell, &r);
                store.save(entry.name(), seed, &score)?;
                Ok((score, Some(r.planning_time)))
            }
            Err(not_applicable) => Err(not_applicable),
        },
    )
}
