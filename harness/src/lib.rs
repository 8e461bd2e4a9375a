//! The harness of miac-bench (docs/spec.md §5): experiment files, deterministic random streams,
//! the solver registry, rollouts, scoring and result files, driven by the `miac` CLI. It reads
//! plants through `domains::Plant` and solvers through `solvers::{Planner, Estimator}` only.
//!
//! The modules form layers; each uses only those listed before it:
//!
//! | module | owns |
//! |---|---|
//! | [`fs`], [`serde_float`] | atomic file writes and temporary files; floats in JSON |
//! | [`figures`] | what every picture shares: the solvers' colours |
//! | [`streams`] | the random streams of (experiment, seed, purpose) |
//! | [`registry`] | solver and plant names and how each is built |
//! | [`experiment`] | the TOML schema, checked: [`Experiment`], [`Cell`], [`Task`] |
//! | [`rollout`](mod@rollout) | one episode of one solver on one seed, and its observers |
//! | [`score`], [`paired`] | the metrics of a seed, summaries over seeds, paired sign tests |
//! | [`run`](mod@run) | every (solver, seed) of an experiment in parallel; the seed store; run observers |
//! | [`shards`] | a fixed, cost-balanced split of (cell, seed) units among processes |
//! | [`writers`] | who writes a results folder: registrations, refusals, take-overs |
//! | [`seed_files`] | per-seed result files and their fingerprint, for resuming |
//! | [`trajectories`] | per-step trajectories of a run (`--trajectories`), kept per seed |
//! | [`output`] | the result files of a run: JSON, CSV, Markdown |
//! | [`batch`] | many cells as one command: resumed, sharded or merged |
//! | [`record`] | Rerun recordings (feature `record`) |
//! | [`paper`] | the cells of the paper's tables, `miac reproduce`, tables and plots |
//! | [`sweep`] | `miac sweep`: grids of experiments, their tidy table, summary and plots |
//! | [`fixtures`] | the golden fixtures |
//! | [`cli`] | the `miac` command, for any registry (feature `record`) |
//! | [`prelude`] | what a planner written elsewhere needs |

/// The crates a planner written elsewhere implements against, at the versions the harness uses.
pub use {domains, nalgebra, rand, rand_chacha, solvers};

/// What a planner or a plant written in another crate needs, at the harness's versions of every
/// crate: `use harness::prelude::*;`. A crate that depends on `harness` alone builds with it.
pub mod prelude {
    pub use crate::experiment::{Experiment, load_experiment};
    pub use crate::registry::{self, NotApplicable, Registry, SolverContext, SolverSettings};
    pub use domains::{
        Bounds, Description, Dims, DualNumber, Gaussian, Observability, Plant, PlantSpec, Quantity,
        Sketch, SmoothDynamics, SmoothPlant, sample_gaussian,
    };
    pub use nalgebra::{self, DMatrix, DVector};
    pub use rand::{self, Rng, RngCore};
    pub use solvers::{
        Belief, Estimator, Plan, PlanError, PlanReport, Planner, PredictedHorizon, SettingsError,
        Termination,
    };
}

pub mod batch;
#[cfg(feature = "record")]
pub mod cli;
pub mod costs;
pub mod experiment;
pub mod figures;
pub mod fixtures;
pub mod fs;
pub mod output;
pub mod paired;
pub mod paper;
#[cfg(feature = "record")]
pub mod record;
pub mod registry;
pub mod rollout;
pub mod run;
pub mod score;
pub mod seed_files;
pub mod serde_float;
pub mod shards;
pub mod streams;
pub mod sweep;
pub mod trajectories;
pub mod writers;

pub use experiment::{
    Cell, ConfigError, Experiment, LoadError, ParameterJump, Task, load_experiment,
};
#[cfg(feature = "record")]
pub use record::{RecordOptions, Recorder, RecordingReport, Recordings, SeedList};
pub use registry::{
    NotApplicable, PlannerSettings, Registry, Solver, SolverContext, SolverEntry, SolverSettings,
};
pub use rollout::{
    Episode, Failure, FailureKind, NoObserver, Rollout, RolloutObserver, StepRecord, rollout,
};
pub use run::{
    ExperimentResults, Interest, NoObservers, NoStore, ObserveRuns, RunError, RunObserver,
    RunOptions, ScoredSolver, SeedObserver, SeedStore, SolverResults, run, run_observed,
    run_resuming,
};
pub use score::{
    DIVERGENCE_THRESHOLD, FinalMetrics, MeanSe, Metric, SeedOutcome, SeedScore, SolverSummary,
    ThetaStep,
};
pub use streams::{Purpose, Seed, SeedStreams, StreamKey};
