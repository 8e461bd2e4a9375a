//! The episode a Gymnasium environment steps (`miac.env.MiacEnv`): the harness's own
//! [`harness::Episode`] with its EKF, so that episode `k` draws seed `k`'s true θ, initial state
//! and noise from the streams every solver's seed `k` uses, and the last step's metrics are the
//! harness's score of the actions taken.

use std::sync::{Arc, Mutex};

use harness::experiment::{Cell, Experiment, Task, file_name_of};
use harness::nalgebra::DVector;
use harness::paper::{CELL_TEXTS, SUITE_CELL_TEXTS};
use harness::registry::Registry;
use harness::score::{Metric, SeedOutcome, score_rollout};
use harness::solvers::Plan as RustPlan;
use harness::{Episode, Seed};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use crate::convert::{matrix_to_py, vector_to_py};
use crate::objects::{Cost, Plant};
use crate::{load, miac_error};

/// The harness's EKF, as `random+ekf` builds it.
const ESTIMATOR_OF: &str = "random+ekf";

/// One cell's episodes, stepped one action at a time; see ``miac.env.MiacEnv``.
#[pyclass(module = "miac", name = "EpisodeCore")]
pub struct EpisodeCore {
    cell: Arc<Cell>,
    name: String,
    registry: Registry,
    episode: Mutex<Option<Episode<Arc<Cell>>>>,
}

#[pymethods]
impl EpisodeCore {
    /// An experiment as ``miac.run`` takes it, as ``(kind, value)``; only its cell is used.
    #[new]
    fn new(kind: &str, value: &str) -> PyResult<Self> {
        let registry = Registry::builtin();
        let Experiment { name, cell, .. } = load(kind, value, &registry, None)?;
        Ok(Self {
            cell: Arc::new(cell),
            name,
            registry,
            episode: Mutex::new(None),
        })
    }

    /// The experiment's name.
    #[getter]
    fn name(&self) -> &str {
        &self.name
    }
    /// ``sysid`` or ``miac``.
    #[getter]
    fn task(&self) -> String {
        file_name_of(&self.cell.task)
    }
    /// Steps of an episode.
    #[getter]
    fn steps(&self) -> usize {
        self.cell.steps
    }
    /// The plant, with the experiment's overrides.
    #[getter]
    fn plant(&self) -> Plant {
        Plant {
            plant: Arc::clone(&self.cell.plant),
        }
    }
    /// The task's cost.
    #[getter]
    fn cost(&self) -> Cost {
        Cost {
            cost: self.cell.cost.clone(),
            nx: self.cell.plant.spec().dims.nx,
        }
    }

    /// Starts seed ``seed``'s episode; the observation is ``g`` of the prior's mean state (the
    /// harness observes nothing before the first action) and the info holds the prior belief.
    fn reset<'py>(&self, py: Python<'py>, seed: u32) -> PyResult<Bound<'py, PyTuple>> {
        let entry = self.registry.get(ESTIMATOR_OF).map_err(miac_error)?;
        let solver = self
            .cell
            .build_solver_for(entry, Seed(seed))
            .map_err(miac_error)?;
        let episode = Episode::start(Arc::clone(&self.cell), Seed(seed), solver.estimator);
        let plant = &self.cell.plant;
        let mut observation = vec![0.0; plant.spec().dims.ny];
        let nx = plant.spec().dims.nx;
        plant.observe(&episode.belief().mean.as_slice()[..nx], &mut observation);
        let info = belief_info(py, &episode, 0)?;
        *self.episode.lock().expect("not poisoned") = Some(episode);
        PyTuple::new(
            py,
            [vector_to_py(py, &observation).into_any(), info.into_any()],
        )
    }

    /// Applies ``action``: ``(observation, reward, terminated, truncated, info)`` as Gymnasium's
    /// ``step`` returns them. A failure (an action outside the bounds, of the wrong length or
    /// not finite, a filter that breaks) terminates the episode with ``info["failure"]``; the
    /// last step of the cell truncates it, with ``info["metrics"]`` the harness's final metrics.
    fn step<'py>(
        &self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let action = crate::convert::vector_from_py(action, "action")?;
        let mut guard = self.episode.lock().expect("not poisoned");
        let Some(episode) = guard.as_mut() else {
            return Err(PyRuntimeError::new_err("call reset() before step()"));
        };
        if episode.is_over() {
            return Err(PyRuntimeError::new_err("the episode is over; call reset()"));
        }
        let cell = &self.cell;
        let nx = cell.plant.spec().dims.nx;
        let state_before: DVector<f64> = episode.truth().0.clone();
        let uncertainty_before = cell.cost.uncertainty(&episode.belief().cov, nx);
        let applied = episode.apply(&RustPlan::not_iterative(action.clone()));
        let info = belief_info(py, episode, episode.steps().len())?;
        let (observation, reward, terminated) = match applied {
            Ok(()) => {
                let record = episode.steps().last().expect("the step just done");
                let reward = match cell.task {
                    Task::Miac => -cell.cost.stage(state_before.as_slice(), action.as_slice()),
                    Task::Sysid => {
                        let after = cell.cost.uncertainty(&episode.belief().cov, nx);
                        match (uncertainty_before, after) {
                            (Some(before), Some(after)) => before - after,
                            _ => 0.0,
                        }
                    }
                };
                (record.observation.as_slice().to_vec(), reward, false)
            }
            Err(failure) => {
                info.set_item("failure", failure.to_string())?;
                (vec![0.0; cell.plant.spec().dims.ny], 0.0, true)
            }
        };
        let truncated = !terminated && episode.is_over();
        if episode.is_over() {
            let score = score_rollout(cell, &episode.rollout_so_far());
            let metrics = PyDict::new(py);
            match &score.outcome {
                SeedOutcome::Completed(m) => {
                    for metric in Metric::of_task(cell.task) {
                        metrics.set_item(metric.key(), metric.value(m))?;
                    }
                }
                SeedOutcome::Failed(f) => {
                    info.set_item("failure", f.to_string())?;
                }
            }
            info.set_item("metrics", metrics)?;
            info.set_item("steps_completed", score.steps_completed)?;
            info.set_item("diverged", score.diverged)?;
        }
        PyTuple::new(
            py,
            [
                vector_to_py(py, &observation).into_any(),
                reward.into_pyobject(py)?.into_any(),
                terminated.into_pyobject(py)?.to_owned().into_any(),
                truncated.into_pyobject(py)?.to_owned().into_any(),
                info.into_any(),
            ],
        )
    }

    /// The actions applied so far, one list per step.
    fn actions(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let guard = self.episode.lock().expect("not poisoned");
        let Some(episode) = guard.as_ref() else {
            return Err(PyRuntimeError::new_err("call reset() first"));
        };
        let rows: Vec<Vec<f64>> = episode
            .steps()
            .iter()
            .map(|s| s.action.as_slice().to_vec())
            .collect();
        Ok(rows.into_pyobject(py)?.into_any().unbind())
    }
}

fn belief_info<'py>(
    py: Python<'py>,
    episode: &Episode<Arc<Cell>>,
    t: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let info = PyDict::new(py);
    let belief = episode.belief();
    info.set_item("t", t)?;
    info.set_item("belief_mean", vector_to_py(py, belief.mean.as_slice()))?;
    info.set_item("belief_cov", matrix_to_py(py, &belief.cov))?;
    Ok(info)
}

/// Every registered plant with every observability it defines and each task, as
/// `(environment id, TOML)`: the shipped experiment of that cell where there is one, else the
/// cell with Table I's SysID cost (no state or terminal weight, `r = 1e-4` on every input,
/// `λθ = 1`, `λrest = 1e-4`, quadratic measure).
#[pyfunction]
fn environments() -> PyResult<Vec<(String, String)>> {
    let registry = Registry::builtin();
    let mut out = Vec::new();
    for (domain, plant) in registry.plants().every_plant() {
        let spec = plant.spec();
        let observability = spec
            .name
            .strip_prefix(&format!("{domain}-"))
            .unwrap_or("full");
        for task in ["sysid", "miac"] {
            let id = format!("miac/{domain}-{observability}-{task}-v0");
            let shipped = CELL_TEXTS.iter().chain(SUITE_CELL_TEXTS).find(|text| {
                let Ok(table) = text.parse::<toml::Table>() else {
                    return false;
                };
                let field = |key: &str| table.get(key).and_then(|v| v.as_str()).unwrap_or("");
                field("domain") == domain
                    && field("observability") == observability
                    && field("task") == task
            });
            let text = match (shipped, task) {
                (Some(text), _) => (*text).to_owned(),
                (None, "sysid") => {
                    let zeros = vec!["0.0"; spec.dims.nx].join(", ");
                    let r = vec!["0.0001"; spec.dims.na].join(", ");
                    format!(
                        "name = \"{domain}-{observability}-sysid\"\ndomain = \"{domain}\"\n\
                         observability = \"{observability}\"\ntask = \"sysid\"\n\
                         solvers = [\"random+ekf\"]\nseeds = 1\n\n[cost]\nq = [{zeros}]\n\
                         r = [{r}]\nq_terminal = [{zeros}]\nlambda_theta = 1.0\n\
                         lambda_rest = 0.0001\nmeasure = \"quadratic\"\n"
                    )
                }
                (None, _) => continue,
            };
            out.push((id, text));
        }
    }
    Ok(out)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<EpisodeCore>()?;
    m.add_function(wrap_pyfunction!(environments, m)?)?;
    Ok(())
}
