//! Solver names (docs/spec.md §4: a solver is a planner plus an estimator). Each name maps to two
//! constructors that build a fresh planner and estimator for every rollout; adding a solver is one
//! `with` line, and crates outside the workspace register their own the same way.

use std::sync::Arc;

use domains::{Plant, UnknownName};
use nalgebra::DVector;
use solvers::{
    Belief, Bilqr, BilqrSettings, Cost, Estimator, Mpc, MpcSettings, Planner, RandomPlanner,
    Regression, SquareRootEkf,
};
use thiserror::Error;

/// The experiment's settings of the iterative planners.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlannerSettings {
    pub bilqr: BilqrSettings,
    pub mpc: MpcSettings,
}

/// What a constructor may read: the plant after the experiment's overrides, the task's cost, the
/// planner settings, the prior belief every rollout starts from, and for an oracle the seed's
/// true parameters.
pub struct SolverContext<'a> {
    pub plant: &'a Arc<dyn Plant>,
    pub cost: &'a Cost,
    pub settings: &'a PlannerSettings,
    pub prior: &'a Belief,
    /// The seed's true θ, which stays constant over its episode, in a MIAC cell; `None` in a
    /// SysID cell or one whose θ jumps. Only an oracle reads it (docs/spec.md §4 "Oracle").
    pub true_theta: Option<&'a DVector<f64>>,
}

/// A solver that does not apply to a cell (e.g. regression under partial observation); tables
/// show "–" for it, and it is not a failure.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{0}")]
pub struct NotApplicable(pub String);

pub type BuildPlanner =
    dyn Fn(&SolverContext<'_>) -> Result<Box<dyn Planner>, NotApplicable> + Send + Sync;
pub type BuildEstimator =
    dyn Fn(&SolverContext<'_>) -> Result<Box<dyn Estimator>, NotApplicable> + Send + Sync;

/// The oracle: MPC with the EKF that knows the true θ (docs/spec.md §4 "Oracle").
pub const ORACLE: &str = "mpc+oracle";

/// A planner and an estimator, fresh for one rollout.
pub struct Solver {
    pub planner: Box<dyn Planner>,
    pub estimator: Box<dyn Estimator>,
}

/// One named solver.
#[derive(Clone)]
pub struct SolverEntry {
    name: String,
    planner: Arc<BuildPlanner>,
    estimator: Arc<BuildEstimator>,
}

impl SolverEntry {
    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn build(&self, context: &SolverContext<'_>) -> Result<Solver, NotApplicable> {
        Ok(Solver {
            planner: (self.planner)(context)?,
            estimator: (self.estimator)(context)?,
        })
    }
}

pub mod plants;

/// The solvers an experiment file may name, in registration order, and the plants its `domain`
/// may name: every built-in domain, and those added with [`Registry::with_plant`].
#[derive(Clone, Default)]
pub struct Registry {
    entries: Vec<SolverEntry>,
    plants: plants::Plants,
}

impl Registry {
    /// The solvers of miac-bench.
    pub fn builtin() -> Self {
        Self::default()
            .with("bilqr", bilqr, ekf)
            .with("random+ekf", random, ekf)
            .with("regression", random, regression)
            .with("mpc+ekf", mpc, ekf)
            .with("mpc+regression", mpc, regression)
            .with(ORACLE, mpc, ekf_knowing_theta)
    }

    /// Adds `name`, replacing an earlier solver of that name.
    pub fn with(
        mut self,
        name: &str,
        planner: impl Fn(&SolverContext<'_>) -> Result<Box<dyn Planner>, NotApplicable>
        + Send
        + Sync
        + 'static,
        estimator: impl Fn(&SolverContext<'_>) -> Result<Box<dyn Estimator>, NotApplicable>
        + Send
        + Sync
        + 'static,
    ) -> Self {
        self.entries.retain(|e| e.name != name);
        self.entries.push(SolverEntry {
            name: name.to_owned(),
            planner: Arc::new(planner),
            estimator: Arc::new(estimator),
        });
        self
    }

    pub fn get(&self, name: &str) -> Result<&SolverEntry, UnknownName> {
        self.entries
            .iter()
            .find(|e| e.name == name)
            .ok_or_else(|| UnknownName {
                field: "solvers",
                given: name.to_owned(),
                known: self.names().collect::<Vec<_>>().join(", "),
            })
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.entries.iter().map(|e| e.name.as_str())
    }

    /// Adds the plant `name` for an experiment file's `domain`, replacing an earlier plant of
    /// that name: `build` makes it with its default numbers for an observability, or returns
    /// `None` for one it does not define.
    pub fn with_plant(
        mut self,
        name: &str,
        build: impl Fn(domains::Observability) -> Option<Box<dyn Plant>> + Send + Sync + 'static,
    ) -> Self {
        self.plants = self.plants.with(name, build);
        self
    }

    /// The plants an experiment file may name.
    pub fn plants(&self) -> &plants::Plants {
        &self.plants
    }
}

/// Uniform inputs inside the plant's bounds (docs/spec.md §4 "Random").
pub fn random(context: &SolverContext<'_>) -> Result<Box<dyn Planner>, NotApplicable> {
    Ok(Box::new(RandomPlanner::new(
        context.plant.spec().bounds.clone(),
    )))
}

/// The joint EKF in square-root form (docs/spec.md §4 "EKF"), starting at the prior.
pub fn ekf(context: &SolverContext<'_>) -> Result<Box<dyn Estimator>, NotApplicable> {
    Ok(Box::new(SquareRootEkf::new(
        Arc::clone(context.plant),
        context.prior.clone(),
    )))
}

/// The joint EKF started from the prior with θ known: `μθ` the true θ, `Σθθ` and its cross terms
/// zero (docs/spec.md §4 "Oracle"). It estimates the state from the same observations as every
/// other EKF, and θ stays exact. Only for a MIAC cell whose true θ is constant and whose filter
/// assumes it constant (`W_θ = 0`).
pub fn ekf_knowing_theta(context: &SolverContext<'_>) -> Result<Box<dyn Estimator>, NotApplicable> {
    let Some(theta) = context.true_theta else {
        return Err(NotApplicable(
            "the oracle needs a MIAC cell whose true θ stays constant".into(),
        ));
    };
    if context
        .plant
        .spec()
        .parameter_noise
        .iter()
        .any(|w| *w != 0.0)
    {
        return Err(NotApplicable(
            "the oracle knows θ, which W_θ ≠ 0 would let drift".into(),
        ));
    }
    Ok(Box::new(SquareRootEkf::new(
        Arc::clone(context.plant),
        context.prior.clone().knowing_theta(theta.as_slice()),
    )))
}

/// Belief-space iLQR on the task's cost (docs/spec.md §4 "BiLQR").
pub fn bilqr(context: &SolverContext<'_>) -> Result<Box<dyn Planner>, NotApplicable> {
    Ok(Box::new(Bilqr::new(
        Arc::clone(context.plant),
        context.cost.clone(),
        context.settings.bilqr.clone(),
    )))
}

/// Certainty-equivalent MPC on the mean (docs/spec.md §4 "MPC").
pub fn mpc(context: &SolverContext<'_>) -> Result<Box<dyn Planner>, NotApplicable> {
    Ok(Box::new(Mpc::new(
        Arc::clone(context.plant),
        context.cost.clone(),
        context.settings.mpc.clone(),
    )))
}

/// Bayesian regression of θ from observed transitions (docs/spec.md §4 "Regression"); full observation
/// only.
pub fn regression(context: &SolverContext<'_>) -> Result<Box<dyn Estimator>, NotApplicable> {
    Regression::new(Arc::clone(context.plant), context.prior.clone())
        .map(|r| Box::new(r) as Box<dyn Estimator>)
        .map_err(|e| NotApplicable(e.to_string()))
}
