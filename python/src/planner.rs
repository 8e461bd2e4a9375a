//! Python planners as harness planners: each is built once per rollout by its factory, called
//! with the step's belief and a numpy Generator seeded from the harness's planner stream of the
//! seed and the solver's name, and whatever goes wrong in it (an exception, an answer that is no
//! action) is that seed's typed failure. Built-in planners are exposed the other way round, so
//! that a Python planner can forward to one.

use std::sync::{Arc, Mutex};

use harness::rand::{RngCore, SeedableRng};
use harness::rand_chacha::ChaCha20Rng;
use harness::registry::{self, NotApplicable, Registry, SolverContext};
use harness::solvers::Planner;
use harness::solvers::{Belief as RustBelief, Estimator, Plan as RustPlan, PlanError, PlanReport};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::NotApplicableError;
use crate::convert::vector_from_py;
use crate::objects::{Belief, Context, Cost, Plan, Plant};

/// The estimators a Python planner may be paired with, by the name after its `+`.
const ESTIMATORS: &str = "ekf, regression, oracle";

type BuildEstimator = fn(&SolverContext<'_>) -> Result<Box<dyn Estimator>, NotApplicable>;

fn estimator_named(name: &str) -> Option<BuildEstimator> {
    match name {
        "ekf" => Some(registry::ekf),
        "regression" => Some(registry::regression),
        "oracle" => Some(registry::ekf_knowing_theta),
        _ => None,
    }
}

/// The built-in registry with every planner of `planners` (solver name → factory) added.
pub fn registry_with(planners: Option<&Bound<'_, PyDict>>) -> PyResult<Registry> {
    let mut registry = Registry::builtin();
    let Some(planners) = planners else {
        return Ok(registry);
    };
    for (name, factory) in planners.iter() {
        let name: String = name.extract().map_err(|_| {
            PyValueError::new_err("planners: the keys are solver names, e.g. \"mine+ekf\"")
        })?;
        let estimator = name
            .rsplit_once('+')
            .and_then(|(planner, estimator)| (!planner.is_empty()).then_some(estimator))
            .and_then(estimator_named)
            .ok_or_else(|| {
                PyValueError::new_err(format!(
                    "planners: {name:?} must be PLANNER+ESTIMATOR, the estimator one of {ESTIMATORS}"
                ))
            })?;
        if !factory.is_callable() {
            return Err(PyValueError::new_err(format!(
                "planners: {name:?} must map to a factory called with a miac.Context (a class \
                 or a function), not {}",
                factory.get_type().name()?
            )));
        }
        let factory = factory.unbind();
        let solver = name.clone();
        registry = registry.with(
            &name,
            move |context| Python::attach(|py| build(py, &factory, &solver, context)),
            estimator,
        );
    }
    Ok(registry)
}

fn build(
    py: Python<'_>,
    factory: &Py<PyAny>,
    solver: &str,
    context: &SolverContext<'_>,
) -> Result<Box<dyn Planner>, NotApplicable> {
    let built = context_to_py(py, context, solver).and_then(|c| factory.call1(py, (c,)));
    let object = match built {
        Ok(object) => Ok(object),
        Err(e) if e.is_instance_of::<NotApplicableError>(py) => {
            return Err(NotApplicable(e.value(py).to_string()));
        }
        Err(e) => Err(format!("building the planner: {e}")),
    };
    Ok(Box::new(PythonPlanner {
        object,
        solver: solver.to_owned(),
        generator: None,
    }))
}

fn context_to_py(py: Python<'_>, context: &SolverContext<'_>, solver: &str) -> PyResult<Context> {
    Ok(Context {
        plant: Py::new(
            py,
            Plant {
                plant: Arc::clone(context.plant),
            },
        )?,
        cost: Py::new(
            py,
            Cost {
                cost: context.cost.clone(),
                nx: context.plant.spec().dims.nx,
            },
        )?,
        prior: Py::new(
            py,
            Belief {
                belief: context.prior.clone(),
            },
        )?,
        solver: solver.to_owned(),
        true_theta: context.true_theta.cloned(),
        settings: context.settings.clone(),
    })
}

/// A planner object of Python; `Err` holds why its factory failed, the failure of every step.
struct PythonPlanner {
    object: Result<Py<PyAny>, String>,
    solver: String,
    /// Made at the first step from the planner stream.
    generator: Option<Py<PyAny>>,
}

impl Planner for PythonPlanner {
    fn plan(
        &mut self,
        belief: &RustBelief,
        step: usize,
        rng: &mut dyn RngCore,
    ) -> Result<RustPlan, PlanError> {
        Python::attach(|py| self.plan_attached(py, belief, step, rng)).map_err(PlanError::Failed)
    }
}

impl PythonPlanner {
    fn plan_attached(
        &mut self,
        py: Python<'_>,
        belief: &RustBelief,
        step: usize,
        rng: &mut dyn RngCore,
    ) -> Result<RustPlan, String> {
        let object = self.object.as_ref().map_err(Clone::clone)?;
        let generator = match &self.generator {
            Some(generator) => generator.clone_ref(py),
            None => {
                let generator =
                    numpy_generator(py, rng, &self.solver).map_err(|e| e.to_string())?;
                self.generator = Some(generator.clone_ref(py));
                generator
            }
        };
        let belief = Belief {
            belief: belief.clone(),
        };
        let answer = object
            .bind(py)
            .call_method1("plan", (belief, step, generator))
            .map_err(|e| e.to_string())?;
        plan_from(&answer)
    }
}

/// `numpy.random.Generator(PCG64(SeedSequence(entropy)))`, the entropy four words of the seed's
/// planner stream and the bytes of the solver's name: it depends on (experiment, seed, solver)
/// alone.
fn numpy_generator(py: Python<'_>, rng: &mut dyn RngCore, solver: &str) -> PyResult<Py<PyAny>> {
    let mut entropy: Vec<u64> = (0..4).map(|_| rng.next_u64()).collect();
    entropy.extend(solver.bytes().map(u64::from));
    let random = py.import("numpy.random")?;
    let sequence = random.getattr("SeedSequence")?.call1((entropy,))?;
    let bits = random.getattr("PCG64")?.call1((sequence,))?;
    Ok(random.getattr("Generator")?.call1((bits,))?.unbind())
}

fn plan_from(answer: &Bound<'_, PyAny>) -> Result<RustPlan, String> {
    if answer.is_none() {
        return Err("plan returned None: it returns the action (na numbers) or a miac.Plan".into());
    }
    if let Ok(plan) = answer.extract::<PyRef<'_, Plan>>() {
        return Ok(RustPlan {
            action: plan.action.clone(),
            report: PlanReport {
                termination: plan.termination,
                iterations: plan.iterations,
                predicted: None,
            },
        });
    }
    vector_from_py(answer, "the action plan returned")
        .map(RustPlan::not_iterative)
        .map_err(|e| e.value(answer.py()).to_string())
}

/// One of the built-in planners (``bilqr``, ``mpc``, ``random``), built from a planner's
/// context with the experiment's settings, for a Python planner to forward to or compare with.
/// It plans with the GIL released. ``random`` draws from a ChaCha stream seeded by one raw draw
/// of the first ``rng`` it is given.
#[pyclass(module = "miac", name = "BuiltinPlanner")]
pub struct BuiltinPlanner {
    planner: Mutex<Box<dyn Planner>>,
    rng: Mutex<Option<ChaCha20Rng>>,
}

#[pymethods]
impl BuiltinPlanner {
    #[new]
    fn new(py: Python<'_>, name: &str, context: PyRef<'_, Context>) -> PyResult<Self> {
        let build = match name {
            "bilqr" => registry::bilqr,
            "mpc" => registry::mpc,
            "random" => registry::random,
            _ => {
                return Err(PyValueError::new_err(format!(
                    "name: {name:?} is not one of bilqr, mpc, random"
                )));
            }
        };
        let plant = Arc::clone(&context.plant.borrow(py).plant);
        let cost = context.cost.borrow(py).cost.clone();
        let prior = context.prior.borrow(py).belief.clone();
        let planner = build(&SolverContext {
            plant: &plant,
            cost: &cost,
            settings: &context.settings,
            prior: &prior,
            true_theta: context.true_theta.as_ref(),
        })
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(Self {
            planner: Mutex::new(planner),
            rng: Mutex::new(None),
        })
    }

    /// The built-in planner's plan for ``belief`` at ``step``, as a :class:`Plan`.
    fn plan(
        &self,
        py: Python<'_>,
        belief: PyRef<'_, Belief>,
        step: usize,
        rng: &Bound<'_, PyAny>,
    ) -> PyResult<Plan> {
        {
            let mut stream = self.rng.lock().expect("not poisoned");
            if stream.is_none() {
                let seed: u64 = rng
                    .getattr("bit_generator")?
                    .call_method0("random_raw")?
                    .extract()?;
                *stream = Some(ChaCha20Rng::seed_from_u64(seed));
            }
        }
        let belief = belief.belief.clone();
        let planned = py.detach(|| {
            let mut stream = self.rng.lock().expect("not poisoned");
            self.planner.lock().expect("not poisoned").plan(
                &belief,
                step,
                stream.as_mut().expect("seeded above"),
            )
        });
        let plan = planned.map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(Plan {
            action: plan.action,
            iterations: plan.report.iterations,
            termination: plan.report.termination,
        })
    }
}
