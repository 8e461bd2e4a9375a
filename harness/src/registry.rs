//! Solver names (docs/spec.md §4: a solver is a planner plus an estimator). Each name maps to two
//! constructors that build a fresh planner and estimator for every rollout; adding a solver is one
//! `with` line, and crates outside the workspace register their own the same way.

use std::collections::BTreeMap;
use std::sync::Arc;

use domains::{Plant, UnknownName};
use nalgebra::DVector;
use serde::de::DeserializeOwned;
use solvers::{
    Belief, Bilqr, BilqrSettings, Cost, Estimator, Mpc, MpcSettings, Planner, RandomPlanner,
    Regression, SettingsError, SquareRootEkf,
};
use thiserror::Error;

/// The experiment's settings of the iterative planners, and the tables of the solvers registered
/// with settings of their own ([`Registry::with_settings`]), checked when the file was loaded.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlannerSettings {
    pub bilqr: BilqrSettings,
    pub mpc: MpcSettings,
    /// `[planner."<solver>"]` of the experiment file, by solver name.
    pub own: BTreeMap<String, toml::Table>,
}

/// Settings that a solver registered with [`Registry::with_settings`] reads from its own table
/// of an experiment file, `[planner."<solver>"]`: a serde type whose `Default` is what a file
/// without the table (or without a field, with `#[serde(default)]`) runs. Sweeps set its fields
/// by path like any other (`planner.chirp+ekf.end_hz`).
pub trait SolverSettings: DeserializeOwned + Default + Send + Sync + 'static {
    /// Checks what serde's types cannot (ranges, one field against another): the error names the
    /// field, without its table, which the harness adds. Accepts every value by default.
    fn validate(&self) -> Result<(), SettingsError> {
        Ok(())
    }
}

/// A solver's own settings, read from its table of `settings` (the defaults if it has none) and
/// checked: the error names the field, e.g. `planner."chirp+ekf".end_hz = -1 is out of range: …`.
fn own_settings<S: SolverSettings>(
    solver: &str,
    settings: &PlannerSettings,
) -> Result<S, SettingsProblem> {
    let table = format!("planner.{solver:?}");
    let read: S = match settings.own.get(solver) {
        Some(own) => toml::Value::Table(own.clone())
            .try_into()
            .map_err(|e: toml::de::Error| SettingsProblem(format!("{table}: {}", e.message())))?,
        None => S::default(),
    };
    read.validate().map_err(|e| {
        SettingsProblem(
            SettingsError {
                field: format!("{table}.{}", e.field),
                ..e
            }
            .to_string(),
        )
    })?;
    Ok(read)
}

/// A solver's own settings table that it does not accept: the one-line message.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{0}")]
pub struct SettingsProblem(pub String);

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

/// The names of the built-in solvers (docs/spec.md §4), which experiment files, result files and
/// the tables use: BiLQR, the baselines, and the oracle, MPC with the EKF that knows the true θ
/// (docs/spec.md §4 "Oracle").
pub const BILQR: &str = "bilqr";
pub const RANDOM_EKF: &str = "random+ekf";
pub const REGRESSION: &str = "regression";
pub const MPC_EKF: &str = "mpc+ekf";
pub const MPC_REGRESSION: &str = "mpc+regression";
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
    /// Checks the solver's own settings, if it was registered with a type for them.
    check_settings: Option<Arc<CheckSettings>>,
}

type CheckSettings = dyn Fn(&PlannerSettings) -> Result<(), SettingsProblem> + Send + Sync;

impl SolverEntry {
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Whether it reads a table of its own, `[planner."<name>"]`.
    pub fn has_settings(&self) -> bool {
        self.check_settings.is_some()
    }

    /// Checks its own settings in `settings`, as an experiment file is loaded.
    pub fn check_settings(&self, settings: &PlannerSettings) -> Result<(), SettingsProblem> {
        self.check_settings
            .as_ref()
            .map_or(Ok(()), |check| check(settings))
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
            .with(BILQR, bilqr, ekf)
            .with(RANDOM_EKF, random, ekf)
            .with(REGRESSION, random, regression)
            .with(MPC_EKF, mpc, ekf)
            .with(MPC_REGRESSION, mpc, regression)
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
            check_settings: None,
        });
        self
    }

    /// Adds `name` as [`Self::with`] does, with a planner that reads settings of type `S` from
    /// the experiment file's `[planner."<name>"]` table: checked when the file is loaded, so that
    /// a bad value is one `error:` line naming the field before anything runs.
    pub fn with_settings<S: SolverSettings>(
        self,
        name: &str,
        planner: impl Fn(&SolverContext<'_>, &S) -> Result<Box<dyn Planner>, NotApplicable>
        + Send
        + Sync
        + 'static,
        estimator: impl Fn(&SolverContext<'_>) -> Result<Box<dyn Estimator>, NotApplicable>
        + Send
        + Sync
        + 'static,
    ) -> Self {
        let solver = name.to_owned();
        let mut registry = self.with(
            name,
            move |context| {
                // Checked on load; a table that fails here was not.
                let settings =
                    own_settings::<S>(&solver, context.settings).map_err(|e| NotApplicable(e.0))?;
                planner(context, &settings)
            },
            estimator,
        );
        let solver = name.to_owned();
        let entry = registry
            .entries
            .last_mut()
            .expect("`with` has just added it");
        entry.check_settings = Some(Arc::new(move |settings: &PlannerSettings| {
            own_settings::<S>(&solver, settings).map(|_| ())
        }));
        registry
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

    /// The solvers, in registration order.
    pub fn entries(&self) -> impl Iterator<Item = &SolverEntry> {
        self.entries.iter()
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
