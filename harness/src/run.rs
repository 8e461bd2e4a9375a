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
use nalgebra::DVector;
use rayon::prelude::*;
use solvers::{Belief, Plan};
use thiserror::Error;

use crate::experiment::Experiment;
use crate::fs::WriteError;
use crate::registry::{NotApplicable, Registry, SolverEntry};
use crate::rollout::{NoObserver, Rollout, RolloutObserver, StepRecord, rollout};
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

/// Two observers of every run, e.g. recordings and trajectories: a seed runs afresh if either
/// wants it, and each sees the seeds it is interested in.
pub struct BothObservers<'a>(pub &'a dyn ObserveRuns, pub &'a dyn ObserveRuns);

impl ObserveRuns for BothObservers<'_> {
    fn observing(&self, experiment: &Experiment, run: &mut dyn FnMut(Option<&dyn RunObserver>)) {
        self.0.observing(experiment, &mut |first| {
            self.1
                .observing(experiment, &mut |second| match (first, second) {
                    (Some(first), Some(second)) => run(Some(&PairObserver { first, second })),
                    (first, second) => run(first.or(second)),
                })
        })
    }
}

struct PairObserver<'a> {
    first: &'a dyn RunObserver,
    second: &'a dyn RunObserver,
}

impl RunObserver for PairObserver<'_> {
    fn interest(&self, seed: Seed) -> Interest {
        self.first.interest(seed).max(self.second.interest(seed))
    }

    fn open(&self, seed: Seed, warn: &Warn<'_>) -> Option<Box<dyn SeedObserver + '_>> {
        fn open<'o>(
            observer: &'o dyn RunObserver,
            seed: Seed,
            warn: &Warn<'_>,
        ) -> Option<Box<dyn SeedObserver + 'o>> {
            match observer.interest(seed) {
                Interest::None => None,
                Interest::Observed | Interest::Wanted => observer.open(seed, warn),
            }
        }
        match (open(self.first, seed, warn), open(self.second, seed, warn)) {
            (None, None) => None,
            (first, second) => Some(Box::new(PairSeed { first, second })),
        }
    }
}

struct PairSeed<'a> {
    first: Option<Box<dyn SeedObserver + 'a>>,
    second: Option<Box<dyn SeedObserver + 'a>>,
}

impl SeedObserver for PairSeed<'_> {
    fn solver(&self, name: &str) -> Box<dyn RolloutObserver + '_> {
        Box::new(PairRollout {
            first: self.first.as_ref().map(|o| o.solver(name)),
            second: self.second.as_ref().map(|o| o.solver(name)),
        })
    }

    fn close(self: Box<Self>, warn: &Warn<'_>) {
        for observer in [self.first, self.second].into_iter().flatten() {
            observer.close(warn);
        }
    }
}

struct PairRollout<'a> {
    first: Option<Box<dyn RolloutObserver + 'a>>,
    second: Option<Box<dyn RolloutObserver + 'a>>,
}

impl PairRollout<'_> {
    fn each(&mut self, mut tell: impl FnMut(&mut dyn RolloutObserver)) {
        for observer in [&mut self.first, &mut self.second].into_iter().flatten() {
            tell(observer.as_mut());
        }
    }
}

impl RolloutObserver for PairRollout<'_> {
    fn on_start(&mut self, state: &DVector<f64>, theta: &DVector<f64>, belief: &Belief) {
        self.each(|o| o.on_start(state, theta, belief));
    }

    fn on_step(&mut self, record: &StepRecord, belief: &Belief, plan: &Plan) {
        self.each(|o| o.on_step(record, belief, plan));
    }

    fn on_end(&mut self, outcome: &Result<Rollout, NotApplicable>) {
        self.each(|o| o.on_end(outcome));
    }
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

/// What a [`RunObserver`] wants of a seed, from least to most.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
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
    let progress = progress_bar(options.progress, seeds.len() * entries.len());
    let run = SeedRun {
        experiment,
        entries: &entries,
        store,
        observer,
        progress: &progress,
    };
    let started = Instant::now();
    let outcomes = in_pool(options.threads, || {
        seeds
            .par_iter()
            .map(|&seed| match options.cancelled() {
                true => Err(RunError::Cancelled),
                false => Ok(run.every_solver(Seed(seed))?),
            })
            .collect::<Result<Vec<_>, RunError>>()
    })??;
    progress.finish_and_clear();
    Ok(ExperimentResults {
        solvers: by_solver(&entries, outcomes),
        wall_time: started.elapsed(),
    })
}

/// A bar over the rollouts on stderr if `shown`.
fn progress_bar(shown: bool, rollouts: usize) -> ProgressBar {
    match shown {
        true => ProgressBar::new(rollouts as u64).with_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} rollouts, {eta} left")
                .expect("the template is valid"),
        ),
        false => ProgressBar::hidden(),
    }
}

/// Runs `work` in a local pool of `threads`, or in rayon's global pool.
fn in_pool<T: Send>(
    threads: Option<usize>,
    work: impl FnOnce() -> T + Send,
) -> Result<T, RunError> {
    match threads {
        None => Ok(work()),
        Some(threads) => Ok(rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| RunError::ThreadPool {
                threads,
                message: e.to_string(),
            })?
            .install(work)),
    }
}

/// A solver's outcome on one seed: its score and planning time (`None` if stored), or that it
/// does not apply to the cell.
type SolverOnSeed = Result<(SeedScore, Option<Duration>), NotApplicable>;

/// What every seed of a run shares.
struct SeedRun<'a> {
    experiment: &'a Experiment,
    entries: &'a [&'a SolverEntry],
    store: &'a dyn SeedStore,
    observer: Option<&'a dyn RunObserver>,
    progress: &'a ProgressBar,
}

impl SeedRun<'_> {
    /// Every solver on `seed`, side by side, in the experiment's order: stored scores where the
    /// store has them, unless the seed is to be observed and some score is missing; then every
    /// solver runs afresh, so that its observation is complete.
    fn every_solver(&self, seed: Seed) -> Result<Vec<SolverOnSeed>, WriteError> {
        let warn = |warning: &str| self.progress.suspend(|| eprintln!("warning: {warning}"));
        let interest = self.observer.map_or(Interest::None, |o| o.interest(seed));
        let mut stored: Vec<Option<SeedScore>> = self
            .entries
            .iter()
            .map(|entry| {
                (interest != Interest::Wanted)
                    .then(|| self.store.load(entry.name(), seed))
                    .flatten()
            })
            .collect();
        let seed_observer = self
            .observer
            .filter(|_| interest != Interest::None)
            .filter(|_| stored.iter().any(Option::is_none))
            .and_then(|o| o.open(seed, &warn));
        if seed_observer.is_some() {
            stored.fill(None);
        }
        let per_solver = self
            .entries
            .par_iter()
            .zip(stored)
            .map(|(entry, stored)| {
                let done = match stored {
                    Some(score) => Ok((score, None)),
                    None => run_seed(
                        self.experiment,
                        entry,
                        seed,
                        self.store,
                        seed_observer.as_deref(),
                    )?,
                };
                self.progress.inc(1);
                Ok(done)
            })
            .collect::<Result<Vec<_>, WriteError>>();
        if let Some(seed_observer) = seed_observer {
            seed_observer.close(&warn);
        }
        per_solver
    }
}

/// Seed-major outcomes to one column per solver, in seed order, each scored and summarised.
fn by_solver(entries: &[&SolverEntry], outcomes: Vec<Vec<SolverOnSeed>>) -> Vec<SolverResults> {
    let mut columns: Vec<Vec<SolverOnSeed>> = entries.iter().map(|_| Vec::new()).collect();
    for per_solver in outcomes {
        for (column, outcome) in columns.iter_mut().zip(per_solver) {
            column.push(outcome);
        }
    }
    entries
        .iter()
        .zip(columns)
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
        .collect()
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
) -> Result<SolverOnSeed, WriteError> {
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
