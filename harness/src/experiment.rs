//! Experiment files (TOML): one cell — domain, observability, task and its costs (docs/spec.md §3) — and
//! the solvers and seeds to run on it (docs/spec.md §5). Everything is checked on load, and every error is
//! one line that names the field and what is allowed.

use std::collections::BTreeMap;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use domains::{Observability, Plant, UnknownName};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use solvers::{Belief, BilqrSettings, Cost, MpcSettings, SettingsError, UncertaintyMeasure};
use thiserror::Error;

use crate::registry::{
    NotApplicable, PlannerSettings, Registry, Solver, SolverContext, SolverEntry,
};
use crate::streams::{Seed, SeedStreams, StreamKey};

/// SysID scores the final belief; MIAC also scores the realised cost and success (docs/spec.md §5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Task {
    Sysid,
    Miac,
}

pub const MAX_SEEDS: u32 = 1_000_000;
pub const MAX_STEPS: usize = 100_000;

#[derive(Debug, Error, PartialEq)]
pub enum ConfigError {
    /// Malformed TOML, an unknown field or a value of the wrong type, as toml reports it.
    #[error("{at}: {message}")]
    Syntax { at: String, message: String },
    #[error("{field}: {problem}")]
    Invalid { field: String, problem: String },
    #[error(transparent)]
    UnknownName(#[from] UnknownName),
    #[error(transparent)]
    Settings(#[from] SettingsError),
    /// A solver's own settings table, `[planner."<solver>"]`, that it does not accept.
    #[error("{0}")]
    OwnSettings(String),
}

fn invalid(field: impl Into<String>, problem: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        field: field.into(),
        problem: problem.into(),
    }
}

/// Everything a cell (domain · observability · task) fixes for its solvers (docs/spec.md §5).
pub struct Cell {
    /// The plant with the experiment's overrides applied.
    pub plant: Arc<dyn Plant>,
    pub task: Task,
    pub cost: Cost,
    pub settings: PlannerSettings,
    pub steps: usize,
    pub parameter_jumps: Vec<ParameterJump>,
    pub streams: StreamKey,
}

impl Cell {
    /// The true initial state and parameters of `seed`, drawn from the plant's prior with the
    /// seed's truth stream (docs/spec.md §7): the same for every solver.
    pub fn truth(&self, seed: Seed) -> (DVector<f64>, DVector<f64>) {
        let mut streams = SeedStreams::new(&self.streams, seed);
        self.plant.sample_truth(&mut streams.truth)
    }

    /// `solver` as the rollout of seed 0 starts it; `Err` if it does not apply to the cell, which
    /// does not depend on the seed.
    pub fn build_solver(&self, solver: &SolverEntry) -> Result<Solver, NotApplicable> {
        self.build_solver_for(solver, Seed(0))
    }

    /// `solver` as the rollout of `seed` starts it, from the plant's prior; `Err` if it does not
    /// apply to the cell. An oracle also gets the seed's true θ when it is constant in a MIAC cell.
    pub fn build_solver_for(
        &self,
        solver: &SolverEntry,
        seed: Seed,
    ) -> Result<Solver, NotApplicable> {
        let spec = self.plant.spec();
        let prior = Belief::from_prior(&spec.prior, spec.dims.nx);
        let (_, theta) = self.truth(seed);
        let theta_constant = self.task == Task::Miac && self.parameter_jumps.is_empty();
        solver.build(&SolverContext {
            plant: &self.plant,
            cost: &self.cost,
            settings: &self.settings,
            prior: &prior,
            true_theta: theta_constant.then_some(&theta),
        })
    }
}

impl std::fmt::Debug for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cell")
            .field("plant", &self.plant.spec().name)
            .field("task", &self.task)
            .field("steps", &self.steps)
            .field("streams", &self.streams.name())
            .finish_non_exhaustive()
    }
}

/// A change of the true parameters: `θ_step = θ_{step−1} + delta`, so the transition out of time
/// `step` is the first to use the new value (docs/spec.md §5, time-varying run).
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterJump {
    pub step: usize,
    pub delta: DVector<f64>,
}

/// A checked experiment.
#[derive(Debug)]
pub struct Experiment {
    /// Names the output folder `results/<name>/`.
    pub name: String,
    /// The plant's name in the registry, e.g. `cartpole`.
    pub domain: String,
    pub observability: Observability,
    /// The solvers to run, in the order of the result files; change with [`Self::set_solvers`].
    pub solvers: Vec<String>,
    /// The solver the others are compared with in paired sign tests: the file's `reference`, or
    /// its first solver.
    pub reference: String,
    pub seeds: u32,
    pub cell: Cell,
    /// The file as written, for the record (recordings store it), with the solvers and the
    /// reference that [`Self::set_solvers`] and [`Self::set_reference`] chose; `seeds` may
    /// override its count.
    pub source: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ExperimentFile {
    name: String,
    domain: String,
    observability: Observability,
    task: Task,
    solvers: Vec<String>,
    reference: Option<String>,
    seeds: u32,
    steps: Option<usize>,
    streams: Option<String>,
    cost: CostFile,
    #[serde(default)]
    plant: PlantOverrides,
    #[serde(default)]
    bilqr: BilqrSettings,
    #[serde(default)]
    mpc: MpcSettings,
    /// The tables of solvers registered with settings of their own, `[planner."<solver>"]`.
    #[serde(default)]
    planner: BTreeMap<String, toml::Table>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CostFile {
    q: Vec<f64>,
    r: Vec<f64>,
    q_terminal: Vec<f64>,
    lambda_theta: f64,
    lambda_rest: f64,
    #[serde(default)]
    measure: UncertaintyMeasure,
    goal: Option<Vec<f64>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct PlantOverrides {
    w_x: Option<Vec<f64>>,
    v: Option<Vec<f64>>,
    w_theta: Option<Vec<f64>>,
    #[serde(default)]
    parameter_jumps: Vec<JumpFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JumpFile {
    step: usize,
    delta: Vec<f64>,
}

impl Experiment {
    /// Parses and checks an experiment file; its solver and plant names must be in `registry`.
    pub fn from_toml(text: &str, registry: &Registry) -> Result<Self, ConfigError> {
        let file: ExperimentFile = toml::from_str(text).map_err(|e| syntax_error(text, &e))?;
        check_name(&file.name)?;
        check_solvers(&file.solvers, registry)?;
        let mut plant = registry.plants().build(&file.domain, file.observability)?;
        apply_overrides(plant.as_mut(), &file.plant)?;
        let steps = file.steps.unwrap_or(plant.spec().episode_length);
        if !(1..=MAX_STEPS).contains(&steps) {
            return Err(invalid(
                "steps",
                format!("{steps} is out of range: a whole number from 1 to {MAX_STEPS}"),
            ));
        }
        plant.spec_mut().episode_length = steps;
        let cost = build_cost(file.cost, plant.as_mut())?;
        file.bilqr.validate()?;
        let na = plant.spec().dims.na;
        if let Some(first) = file.bilqr.first_inputs.as_ref().filter(|f| f.len() != na) {
            return Err(invalid(
                "bilqr.first_inputs",
                format!("{} values given; the plant has {na} inputs", first.len()),
            ));
        }
        file.mpc.validate()?;
        check_own_settings(&file.planner, &file.bilqr, &file.mpc, registry)?;
        let parameter_jumps = build_jumps(&file.plant.parameter_jumps, plant.as_ref(), steps)?;
        let streams = file.streams.unwrap_or_else(|| {
            format!(
                "{}-{}",
                file_name_of(&file.domain),
                file_name_of(&file.observability)
            )
        });
        if streams.is_empty() {
            return Err(invalid("streams", "must not be empty"));
        }
        let mut experiment = Self {
            name: file.name,
            domain: file.domain,
            observability: file.observability,
            reference: file.solvers[0].clone(),
            solvers: file.solvers,
            seeds: 0,
            source: text.to_owned(),
            cell: Cell {
                plant: Arc::from(plant),
                task: file.task,
                cost,
                settings: PlannerSettings {
                    bilqr: file.bilqr,
                    mpc: file.mpc,
                    own: file.planner,
                },
                steps,
                parameter_jumps,
                streams: StreamKey::new(&streams),
            },
        };
        experiment.set_seeds(file.seeds)?;
        if let Some(reference) = file.reference {
            experiment.set_reference(reference)?;
        }
        Ok(experiment)
    }

    /// Runs `solvers` instead of the file's list (the CLI's `--solvers`), checked as the file's
    /// list is; the reference stays if it is among them, else it becomes the first of them.
    pub fn set_solvers(
        &mut self,
        solvers: Vec<String>,
        registry: &Registry,
    ) -> Result<(), ConfigError> {
        check_solvers(&solvers, registry)?;
        if !solvers.contains(&self.reference) {
            self.reference = solvers[0].clone();
        }
        self.solvers = solvers;
        self.source = self.rewritten_source();
        Ok(())
    }

    /// Compares every other solver with `reference` (the CLI's `--reference`); it must be one of
    /// the solvers.
    pub fn set_reference(&mut self, reference: String) -> Result<(), ConfigError> {
        if !self.solvers.contains(&reference) {
            return Err(invalid(
                "reference",
                format!(
                    "{reference:?} is not among the solvers; choose one of: {}",
                    self.solvers.join(", ")
                ),
            ));
        }
        self.reference = reference;
        self.source = self.rewritten_source();
        Ok(())
    }

    /// `source` with its `solvers` and `reference` as they are now, comments and layout kept.
    fn rewritten_source(&self) -> String {
        let Ok(mut document) = self.source.parse::<toml_edit::DocumentMut>() else {
            return self.source.clone();
        };
        document["solvers"] = toml_edit::value(toml_edit::Array::from_iter(&self.solvers));
        let default_reference = self.solvers.first() == Some(&self.reference);
        if document.contains_key("reference") || !default_reference {
            document["reference"] = toml_edit::value(&self.reference);
        }
        document.to_string()
    }

    /// Runs seeds `0..seeds`; also the CLI's `--seeds`.
    pub fn set_seeds(&mut self, seeds: u32) -> Result<(), ConfigError> {
        if !(1..=MAX_SEEDS).contains(&seeds) {
            return Err(invalid(
                "seeds",
                format!("{seeds} is out of range: a whole number from 1 to {MAX_SEEDS}"),
            ));
        }
        self.seeds = seeds;
        Ok(())
    }
}

#[derive(Debug, Error)]
pub enum LoadError {
    #[error("cannot read {path}: {source}")]
    Read { path: PathBuf, source: io::Error },
    #[error("{path}: {source}")]
    Config { path: PathBuf, source: ConfigError },
}

/// Reads and checks an experiment file; `seeds` replaces the file's seed count.
pub fn load_experiment(
    path: &Path,
    registry: &Registry,
    seeds: Option<u32>,
) -> Result<Experiment, LoadError> {
    let text = std::fs::read_to_string(path).map_err(|source| LoadError::Read {
        path: path.to_owned(),
        source,
    })?;
    let config = |source| LoadError::Config {
        path: path.to_owned(),
        source,
    };
    let mut experiment = Experiment::from_toml(&text, registry).map_err(config)?;
    if let Some(seeds) = seeds {
        experiment.set_seeds(seeds).map_err(config)?;
    }
    Ok(experiment)
}

/// The name a value serialised as a string has in experiment and result files: a unit enum's
/// (observability, task, termination) read from its serde derive, so that the two never disagree,
/// and a string (a domain's registered name) as it is.
pub fn file_name_of(value: &impl Serialize) -> String {
    match serde_json::to_value(value) {
        Ok(serde_json::Value::String(name)) => name,
        _ => String::from("?"),
    }
}

/// One line: where (the line number and its text, or the top level for a missing top-level
/// field, which toml places at the empty span `0..0`) and toml's message.
fn syntax_error(text: &str, error: &toml::de::Error) -> ConfigError {
    let at = match error.span() {
        Some(span) if span.end > 0 => {
            let start = span.start.min(text.len());
            let line = text[..start].matches('\n').count() + 1;
            let source = text.lines().nth(line - 1).unwrap_or("").trim();
            format!("line {line} (`{source}`)")
        }
        _ => "top level".to_owned(),
    };
    ConfigError::Syntax {
        at,
        message: error.message().trim().replace('\n', "; "),
    }
}

/// Whether `c` may stand in a name that names a folder.
pub(crate) fn allowed_in_name(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')
}

/// A name of a results folder: letters, digits, '-', '_' and '.', not first.
pub(crate) fn check_name(name: &str) -> Result<(), ConfigError> {
    if name.is_empty() || name.starts_with('.') || !name.chars().all(allowed_in_name) {
        return Err(invalid(
            "name",
            format!(
                "{name:?} is not allowed: it names a folder, so use letters, digits, '-', '_' \
                 and '.', not first"
            ),
        ));
    }
    Ok(())
}

/// Each `[planner."<solver>"]` table names a solver registered with settings of its own, and
/// holds settings it accepts.
fn check_own_settings(
    own: &BTreeMap<String, toml::Table>,
    bilqr: &BilqrSettings,
    mpc: &MpcSettings,
    registry: &Registry,
) -> Result<(), ConfigError> {
    let settings = PlannerSettings {
        bilqr: bilqr.clone(),
        mpc: mpc.clone(),
        own: own.clone(),
    };
    for solver in own.keys() {
        let takes_settings = registry.get(solver).is_ok_and(|e| e.has_settings());
        if !takes_settings {
            let with_settings: Vec<&str> = registry
                .entries()
                .filter(|e| e.has_settings())
                .map(|e| e.name())
                .collect();
            return Err(invalid(
                format!("planner.{solver:?}"),
                format!(
                    "no solver of that name reads settings of its own here (bilqr and mpc read \
                     [bilqr] and [mpc]); those that do: {}",
                    match with_settings.is_empty() {
                        true => "none".to_owned(),
                        false => with_settings.join(", "),
                    }
                ),
            ));
        }
    }
    for entry in registry.entries() {
        entry
            .check_settings(&settings)
            .map_err(|e| ConfigError::OwnSettings(e.0))?;
    }
    Ok(())
}

fn check_solvers(solvers: &[String], registry: &Registry) -> Result<(), ConfigError> {
    if solvers.is_empty() {
        let known = registry.names().collect::<Vec<_>>().join(", ");
        return Err(invalid(
            "solvers",
            format!("name at least one; known: {known}"),
        ));
    }
    for (i, name) in solvers.iter().enumerate() {
        registry.get(name)?;
        if solvers[..i].contains(name) {
            return Err(invalid("solvers", format!("{name:?} is listed twice")));
        }
    }
    Ok(())
}

/// A diagonal noise override: the plant's length, entries finite and ≥ 0 (> 0 when `strict`).
fn diagonal(
    field: &str,
    values: &[f64],
    plant: &dyn Plant,
    len: usize,
    strict: bool,
) -> Result<DMatrix<f64>, ConfigError> {
    check_length(field, values, plant, len)?;
    if let Some(v) = values
        .iter()
        .find(|v| !v.is_finite() || **v < 0.0 || (strict && **v == 0.0))
    {
        let allowed = if strict { "> 0" } else { "≥ 0" };
        return Err(invalid(
            field,
            format!("{v} is not allowed; noise variances must be finite and {allowed}"),
        ));
    }
    Ok(DMatrix::from_diagonal(&DVector::from_column_slice(values)))
}

fn check_length(
    field: &str,
    values: &[f64],
    plant: &dyn Plant,
    len: usize,
) -> Result<(), ConfigError> {
    if values.len() == len {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!(
                "has {} entries, {} needs {len}",
                values.len(),
                plant.spec().name
            ),
        ))
    }
}

fn apply_overrides(plant: &mut dyn Plant, overrides: &PlantOverrides) -> Result<(), ConfigError> {
    let dims = plant.spec().dims;
    if let Some(w_x) = &overrides.w_x {
        plant.spec_mut().process_noise = diagonal("plant.w_x", w_x, plant, dims.nx, false)?;
    }
    if let Some(v) = &overrides.v {
        // A zero observation variance collapses the EKF's covariance to singular.
        plant.spec_mut().observation_noise = diagonal("plant.v", v, plant, dims.ny, true)?;
    }
    if let Some(w_theta) = &overrides.w_theta {
        plant.spec_mut().parameter_noise =
            diagonal("plant.w_theta", w_theta, plant, dims.ntheta, false)?;
    }
    Ok(())
}

/// The task's cost; a `goal` also moves the plant's goal, so that the success test follows it.
fn build_cost(file: CostFile, plant: &mut dyn Plant) -> Result<Cost, ConfigError> {
    if let Some(goal) = &file.goal {
        check_length("cost.goal", goal, plant, plant.spec().dims.nx)?;
        if let Some(g) = goal.iter().find(|g| !g.is_finite()) {
            return Err(invalid("cost.goal", format!("{g} is not finite")));
        }
        plant.spec_mut().goal = DVector::from_column_slice(goal);
    }
    let cost = Cost {
        goal: plant.spec().goal.clone(),
        state_weight: DVector::from_vec(file.q),
        input_weight: DVector::from_vec(file.r),
        terminal_weight: DVector::from_vec(file.q_terminal),
        measure: file.measure,
        lambda_theta: file.lambda_theta,
        lambda_rest: file.lambda_rest,
    };
    let dims = plant.spec().dims;
    cost.validate(dims.nx, dims.na)
        .map_err(|e| invalid(format!("cost.{}", e.field), e.problem))?;
    Ok(cost)
}

fn build_jumps(
    jumps: &[JumpFile],
    plant: &dyn Plant,
    steps: usize,
) -> Result<Vec<ParameterJump>, ConfigError> {
    jumps
        .iter()
        .map(|jump| {
            let field = "plant.parameter_jumps";
            if !(1..=steps).contains(&jump.step) {
                return Err(invalid(
                    format!("{field}.step"),
                    format!("{} is out of range: from 1 to steps = {steps}", jump.step),
                ));
            }
            let delta = format!("{field}.delta");
            check_length(&delta, &jump.delta, plant, plant.spec().dims.ntheta)?;
            if let Some(d) = jump.delta.iter().find(|d| !d.is_finite()) {
                return Err(invalid(delta, format!("{d} is not finite")));
            }
            Ok(ParameterJump {
                step: jump.step,
                delta: DVector::from_column_slice(&jump.delta),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const QUICKSTART: &str = include_str!("../experiments/quickstart.toml");

    #[test]
    fn quickstart_loads_with_the_plant_defaults() {
        let e = Experiment::from_toml(QUICKSTART, &Registry::builtin()).unwrap();
        assert_eq!(e.cell.steps, 30);
        assert_eq!(e.cell.streams.name(), "cartpole-full");
        assert_eq!(e.cell.plant.spec().name, "cartpole-full");
    }

    #[test]
    fn overrides_reach_the_plant_and_goal_moves_the_success_test() {
        let text = QUICKSTART.replace("[cost]", "steps = 7\n[cost]\ngoal = [0.0, 3.0, 0.0, 0.0]")
            + "\n[plant]\nw_x = [1.0, 2.0, 3.0, 4.0]\nw_theta = [1e-3]\n\
             [[plant.parameter_jumps]]\nstep = 5\ndelta = [1.0]\n";
        let e = Experiment::from_toml(&text, &Registry::builtin()).unwrap();
        let spec = e.cell.plant.spec();
        assert_eq!(spec.process_noise[(2, 2)], 3.0);
        assert_eq!(spec.parameter_noise[(0, 0)], 1e-3);
        assert_eq!(spec.episode_length, 7);
        assert_eq!(e.cell.cost.goal[1], 3.0);
        assert!(e.cell.plant.success(&[0.0, 3.1, 0.0, 0.0]));
        assert!(!e.cell.plant.success(&[0.0, 1.5, 0.0, 0.0]));
        assert_eq!(e.cell.parameter_jumps[0].step, 5);
    }

    #[test]
    fn chosen_solvers_and_reference_are_written_into_the_stored_file() {
        let registry = Registry::builtin();
        let text = QUICKSTART.replace("seeds =", "# a comment that stays\nseeds =");
        let mut e = Experiment::from_toml(&text, &registry).unwrap();
        assert_eq!(e.reference, e.solvers[0]);
        e.set_solvers(vec!["bilqr".into(), "random+ekf".into()], &registry)
            .unwrap();
        e.set_reference("random+ekf".into()).unwrap();
        let stored = Experiment::from_toml(&e.source, &registry).unwrap();
        assert_eq!(stored.solvers, ["bilqr", "random+ekf"]);
        assert_eq!(stored.reference, "random+ekf");
        assert!(e.source.contains("# a comment that stays"), "{}", e.source);
        let err = e.set_reference("mpc+ekf".into()).unwrap_err();
        assert!(
            err.to_string().starts_with("reference: \"mpc+ekf\""),
            "{err}"
        );
    }

    #[test]
    fn jump_outside_the_episode_is_rejected() {
        let text =
            QUICKSTART.to_owned() + "\n[[plant.parameter_jumps]]\nstep = 31\ndelta = [1.0]\n";
        let err = Experiment::from_toml(&text, &Registry::builtin()).unwrap_err();
        assert!(
            err.to_string()
                .starts_with("plant.parameter_jumps.step: 31"),
            "{err}"
        );
    }
}
