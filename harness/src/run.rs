//! Runs an experiment: every (solver, seed) rollout of its cell, in parallel with rayon, collected
//! in (solver, seed) order so that the results never depend on the thread count (SPEC §5). The
//! solvers of a seed run side by side, so a seed's recording is open only while they run.

use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use thiserror::Error;

use crate::config::Experiment;
use crate::record::{RecordOptions, Recorder, RecordingReport};
use crate::registry::{NotApplicable, Registry};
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
}

/// The seeds of a solver that applies to the cell.
#[derive(Debug, Clone)]
pub struct ScoredSolver {
    pub seeds: Vec<SeedScore>,
    pub summary: SolverSummary,
    /// Planning wall time of each seed, in seed order; reported apart from the results.
    pub planning_time: Vec<Duration>,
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

pub fn run(
    experiment: &Experiment,
    registry: &Registry,
    options: &RunOptions,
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
    let run_all = || -> Vec<Vec<_>> {
        (0..seeds)
            .into_par_iter()
            .map(|seed| {
                let seed = Seed(seed);
                let recording = recorder.as_ref().and_then(|r| r.open(seed));
                let per_solver = entries
                    .par_iter()
                    .map(|entry| {
                        let mut solver_recorder =
                            recording.as_ref().map(|r| r.solver(entry.name()));
                        let observer: &mut dyn RolloutObserver = match &mut solver_recorder {
                            Some(solver_recorder) => solver_recorder,
                            None => &mut NoObserver,
                        };
                        let done = rollout(&experiment.cell, entry, seed, observer);
                        if let Some(solver_recorder) = solver_recorder {
                            solver_recorder.finish(&done);
                        }
                        progress.inc(1);
                        done.map(|r| (score_rollout(&experiment.cell, &r), r.planning_time))
                    })
                    .collect::<Vec<_>>();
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
    };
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
