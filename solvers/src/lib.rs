//! Estimators and planners of miac-bench (docs/spec.md §4). A solver is a `Planner` plus an
//! `Estimator`; both read a plant only through `domains::Plant`. Nothing here knows the harness,
//! files or recordings.

#![warn(missing_docs)]

mod belief;
mod bilqr;
mod box_qp;
mod cost;
mod dense;
mod ekf;
mod mpc;
mod perturbation;
mod planner;
mod random;
mod regression;
mod settings;
mod square_root_ekf;

pub use belief::{Belief, BeliefError, is_positive_definite};
pub use bilqr::{BeliefDynamics, BeliefStep, Bilqr, VechLayout};
pub use box_qp::{BoxQp, NotPositiveDefinite};
pub use cost::{Cost, CostError, UncertaintyMeasure};
pub use ekf::{CovarianceStep, Ekf, Estimator, EstimatorError, repair_positive_definite};
pub use mpc::{Mpc, MpcError};
pub use perturbation::perturbation_name;
pub use planner::{Plan, PlanError, PlanReport, Planner, PredictedHorizon, Termination};
pub use random::RandomPlanner;
pub use regression::{NotApplicable, Regression};
pub use settings::{BilqrModel, BilqrSettings, MpcSettings, SettingsError};
pub use square_root_ekf::SquareRootEkf;
