//! The harness of miac-bench (SPEC §5): experiment files, deterministic random streams, the
//! solver registry, rollouts, scoring and result files, driven by the `miac` CLI. It reads plants
//! through `domains::Plant` and solvers through `solvers::{Planner, Estimator}` only.

/// The crates a planner written elsewhere implements against, at the versions the harness uses.
pub use {domains, solvers};

pub mod config;
pub mod fixtures;
pub mod paired;
pub mod persist;
pub mod plots;
pub mod record;
pub mod registry;
pub mod report;
pub mod reproduce;
pub mod rollout;
pub mod run;
pub mod score;
pub mod streams;
pub mod tables;

pub use config::{ConfigError, Experiment, Task};
pub use record::{RecordOptions, Recorder, RecordingReport, SeedList};
pub use registry::{NotApplicable, PlannerSettings, Registry, Solver, SolverContext, SolverEntry};
pub use rollout::{
    Cell, Failure, FailureKind, NoObserver, ParameterJump, Rollout, RolloutObserver, StepRecord,
    rollout,
};
pub use run::{
    ExperimentResults, NoStore, RunError, RunOptions, ScoredSolver, SeedStore, SolverResults, run,
    run_resuming,
};
pub use score::{
    DIVERGENCE_THRESHOLD, FinalMetrics, MeanSe, SeedOutcome, SeedScore, SolverSummary, ThetaStep,
};
pub use streams::{Purpose, Seed, SeedStreams, StreamKey};
