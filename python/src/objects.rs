//! What a Python planner is given: the plant (its numbers and its model, as numpy), the task's
//! cost, the belief, and the plan it may answer with.

use std::sync::Arc;

use harness::domains::{Plant as RustPlant, Quantity};
use harness::experiment::file_name_of;
use harness::nalgebra::{DMatrix, DVector};
use harness::solvers::{Belief as RustBelief, Cost as RustCost, Termination};
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::convert::{matrix_to_py, sized_vector, vector_to_py};

/// The plant of a cell, with the experiment's overrides: its sizes, bounds, noise and prior, and
/// its model `x' = f(x, a, θ)`, `o = g(x)` with their Jacobians, so that a planner written in
/// Python can predict with the dynamics every solver plans with.
#[pyclass(module = "miac", frozen)]
pub struct Plant {
    pub plant: Arc<dyn RustPlant>,
}

fn keys(quantities: &[Quantity]) -> Vec<String> {
    quantities.iter().map(|q| q.key.clone()).collect()
}

#[pymethods]
impl Plant {
    /// The plant's name, e.g. ``cartpole-full``.
    #[getter]
    fn name(&self) -> String {
        self.plant.spec().name.clone()
    }
    /// Size of the state x.
    #[getter]
    fn nx(&self) -> usize {
        self.plant.spec().dims.nx
    }
    /// Number of unknown parameters θ.
    #[getter]
    fn ntheta(&self) -> usize {
        self.plant.spec().dims.ntheta
    }
    /// Size of the input a.
    #[getter]
    fn na(&self) -> usize {
        self.plant.spec().dims.na
    }
    /// Size of the observation o.
    #[getter]
    fn ny(&self) -> usize {
        self.plant.spec().dims.ny
    }
    /// Lower bounds of the input, shape (na,).
    #[getter]
    fn lower<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_to_py(py, self.plant.spec().bounds.lower.as_slice())
    }
    /// Upper bounds of the input, shape (na,).
    #[getter]
    fn upper<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_to_py(py, self.plant.spec().bounds.upper.as_slice())
    }
    /// Seconds of simulated time per step.
    #[getter]
    fn time_step(&self) -> f64 {
        self.plant.spec().time_step
    }
    /// Steps of an episode.
    #[getter]
    fn episode_length(&self) -> usize {
        self.plant.spec().episode_length
    }
    /// The goal state of MIAC costs, shape (nx,).
    #[getter]
    fn goal<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_to_py(py, self.plant.spec().goal.as_slice())
    }
    /// Covariance of the process noise on the state, (nx, nx).
    #[getter]
    fn process_noise<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        matrix_to_py(py, &self.plant.spec().process_noise)
    }
    /// Covariance of the observation noise, (ny, ny).
    #[getter]
    fn observation_noise<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        matrix_to_py(py, &self.plant.spec().observation_noise)
    }
    /// The prior over [x, θ] the truth is drawn from and every estimator starts at.
    #[getter]
    fn prior(&self) -> Belief {
        let spec = self.plant.spec();
        Belief {
            belief: RustBelief::from_prior(&spec.prior, spec.dims.nx),
        }
    }
    /// Names of the states (ASCII keys, e.g. ``theta_dot``).
    #[getter]
    fn state_names(&self) -> Vec<String> {
        keys(&self.plant.describe().states)
    }
    /// Names of the unknown parameters.
    #[getter]
    fn parameter_names(&self) -> Vec<String> {
        keys(&self.plant.describe().parameters)
    }
    /// Names of the inputs.
    #[getter]
    fn input_names(&self) -> Vec<String> {
        keys(&self.plant.describe().inputs)
    }

    /// ``f(x, a, θ)``, the next state without noise, shape (nx,).
    fn step<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        theta: &Bound<'py, PyAny>,
        a: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (x, theta, a) = self.arguments(x, theta, a)?;
        let mut next = vec![0.0; x.len()];
        self.plant
            .step(x.as_slice(), theta.as_slice(), a.as_slice(), &mut next);
        Ok(vector_to_py(py, &next))
    }

    /// ``g(x)``, the observation without noise, shape (ny,).
    fn observe<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = sized_vector(x, "x", self.nx())?;
        let mut out = vec![0.0; self.ny()];
        self.plant.observe(x.as_slice(), &mut out);
        Ok(vector_to_py(py, &out))
    }

    /// ``(∂f/∂x, ∂f/∂θ, ∂f/∂a)``, of shapes (nx, nx), (nx, nθ) and (nx, na).
    fn dynamics_jacobians<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        theta: &Bound<'py, PyAny>,
        a: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let (x, theta, a) = self.arguments(x, theta, a)?;
        let dims = self.plant.spec().dims;
        let mut fx = DMatrix::zeros(dims.nx, dims.nx);
        let mut ftheta = DMatrix::zeros(dims.nx, dims.ntheta);
        let mut fa = DMatrix::zeros(dims.nx, dims.na);
        self.plant.dynamics_jacobians(
            x.as_slice(),
            theta.as_slice(),
            a.as_slice(),
            &mut fx,
            &mut ftheta,
            &mut fa,
        );
        PyTuple::new(
            py,
            [
                matrix_to_py(py, &fx),
                matrix_to_py(py, &ftheta),
                matrix_to_py(py, &fa),
            ],
        )
    }

    /// ``∂g/∂x``, shape (ny, nx).
    fn observation_jacobian<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let x = sized_vector(x, "x", self.nx())?;
        let mut gx = DMatrix::zeros(self.ny(), self.nx());
        self.plant.observation_jacobian(x.as_slice(), &mut gx);
        Ok(matrix_to_py(py, &gx))
    }

    /// Whether state x passes the plant's success test (MIAC's success metric).
    fn success(&self, x: &Bound<'_, PyAny>) -> PyResult<bool> {
        let x = sized_vector(x, "x", self.nx())?;
        Ok(self.plant.success(x.as_slice()))
    }

    fn __repr__(&self) -> String {
        let d = self.plant.spec().dims;
        format!(
            "Plant({:?}, nx={}, ntheta={}, na={}, ny={})",
            self.name(),
            d.nx,
            d.ntheta,
            d.na,
            d.ny
        )
    }
}

impl Plant {
    fn arguments(
        &self,
        x: &Bound<'_, PyAny>,
        theta: &Bound<'_, PyAny>,
        a: &Bound<'_, PyAny>,
    ) -> PyResult<(DVector<f64>, DVector<f64>, DVector<f64>)> {
        let dims = self.plant.spec().dims;
        Ok((
            sized_vector(x, "x", dims.nx)?,
            sized_vector(theta, "theta", dims.ntheta)?,
            sized_vector(a, "a", dims.na)?,
        ))
    }
}

/// The task's cost (docs/spec.md §3): stage weights on the state's distance to the goal and on
/// the input, terminal weights, and the uncertainty measure of Σθθ.
#[pyclass(module = "miac", frozen)]
pub struct Cost {
    pub cost: RustCost,
    pub nx: usize,
}

#[pymethods]
impl Cost {
    /// The goal state, (nx,).
    #[getter]
    fn goal<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_to_py(py, self.cost.goal.as_slice())
    }
    /// Diagonal of Q, the stage weight on x − goal, (nx,).
    #[getter]
    fn q<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_to_py(py, self.cost.state_weight.as_slice())
    }
    /// Diagonal of R, the stage weight on the input, (na,).
    #[getter]
    fn r<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_to_py(py, self.cost.input_weight.as_slice())
    }
    /// Diagonal of Q_N, the terminal weight on x − goal, (nx,).
    #[getter]
    fn q_terminal<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_to_py(py, self.cost.terminal_weight.as_slice())
    }
    /// λθ, the weight on the uncertainty measure of Σθθ.
    #[getter]
    fn lambda_theta(&self) -> f64 {
        self.cost.lambda_theta
    }
    /// λrest, the weight on the entries of Σ outside Σθθ.
    #[getter]
    fn lambda_rest(&self) -> f64 {
        self.cost.lambda_rest
    }
    /// The uncertainty measure, as experiment files name it (``quadratic``, ``trace``, …).
    #[getter]
    fn measure(&self) -> String {
        file_name_of(&self.cost.measure)
    }

    /// ``(x − goal)ᵀ Q (x − goal) + aᵀ R a``.
    fn stage(&self, x: &Bound<'_, PyAny>, a: &Bound<'_, PyAny>) -> PyResult<f64> {
        let x = sized_vector(x, "x", self.nx)?;
        let a = sized_vector(a, "a", self.cost.input_weight.len())?;
        Ok(self.cost.stage(x.as_slice(), a.as_slice()))
    }

    /// ``(x − goal)ᵀ Q_N (x − goal)``.
    fn terminal_state(&self, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        let x = sized_vector(x, "x", self.nx)?;
        Ok(self.cost.terminal_state(x.as_slice()))
    }

    /// The uncertainty measure of the Σθθ block of a joint covariance ``cov`` (n, n); ``None``
    /// where it is undefined (a log-determinant of a singular block).
    fn uncertainty(&self, cov: &Bound<'_, PyAny>) -> PyResult<Option<f64>> {
        let numpy = cov.py().import("numpy")?;
        let array = numpy.call_method1("asarray", (cov, "float64"))?;
        let rows: Vec<Vec<f64>> = array.call_method0("tolist")?.extract()?;
        let n = rows.len();
        if rows.iter().any(|r| r.len() != n) || n < self.nx {
            return Err(PyValueError::new_err(format!(
                "cov: a square (n, n) matrix with n ≥ nx = {} is needed",
                self.nx
            )));
        }
        let m = DMatrix::from_fn(n, n, |i, j| rows[i][j]);
        Ok(self.cost.uncertainty(&m, self.nx))
    }
}

/// A Gaussian belief over the joint state [x, θ]: ``mean`` (n,) and ``cov`` (n, n), with
/// n = nx + nθ; the blocks of the state and of the parameters are read with the other getters.
#[pyclass(module = "miac", frozen)]
pub struct Belief {
    pub belief: RustBelief,
}

#[pymethods]
impl Belief {
    /// μ = [μx, μθ], shape (n,).
    #[getter]
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_to_py(py, self.belief.mean.as_slice())
    }
    /// Σ, shape (n, n).
    #[getter]
    fn cov<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        matrix_to_py(py, &self.belief.cov)
    }
    /// Size of the state block.
    #[getter]
    fn nx(&self) -> usize {
        self.belief.nx()
    }
    /// Size of the parameter block.
    #[getter]
    fn ntheta(&self) -> usize {
        self.belief.ntheta()
    }
    /// μx, shape (nx,).
    #[getter]
    fn state_mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_to_py(py, self.belief.state_mean().as_slice())
    }
    /// μθ, shape (nθ,).
    #[getter]
    fn theta_mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_to_py(py, self.belief.theta_mean().as_slice())
    }
    /// Σθθ, shape (nθ, nθ).
    #[getter]
    fn theta_cov<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        matrix_to_py(py, &self.belief.theta_cov().clone_owned())
    }
    /// tr(Σθθ).
    #[getter]
    fn theta_trace(&self) -> f64 {
        self.belief.theta_trace()
    }

    fn __repr__(&self) -> String {
        format!(
            "Belief(mean={:?}, nx={})",
            self.belief.mean.as_slice(),
            self.belief.nx()
        )
    }
}

/// A planner's answer with how it was found: the action, the iterations it took and why it
/// stopped (``converged``, ``max-iterations``, ``line-search-failed``,
/// ``regularisation-exhausted``, ``qp-failed``, ``non-finite-nominal``, ``not-iterative``). A
/// planner may also return the action alone.
#[pyclass(module = "miac", frozen)]
pub struct Plan {
    pub action: DVector<f64>,
    #[pyo3(get)]
    pub iterations: usize,
    pub termination: Termination,
}

#[pymethods]
impl Plan {
    #[new]
    #[pyo3(signature = (action, iterations = 0, termination = None))]
    fn new(
        action: &Bound<'_, PyAny>,
        iterations: usize,
        termination: Option<&str>,
    ) -> PyResult<Self> {
        let termination = match termination {
            None if iterations == 0 => Termination::NotIterative,
            None => Termination::Converged,
            Some(name) => serde_json::from_value(serde_json::Value::String(name.to_owned()))
                .map_err(|_| {
                    PyValueError::new_err(format!(
                        "termination: {name:?} is not one of converged, max-iterations, \
                         line-search-failed, regularisation-exhausted, qp-failed, \
                         non-finite-nominal, not-iterative"
                    ))
                })?,
        };
        Ok(Self {
            action: crate::convert::vector_from_py(action, "action")?,
            iterations,
            termination,
        })
    }

    /// The action, shape (na,).
    #[getter]
    fn action<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vector_to_py(py, self.action.as_slice())
    }

    /// Why the planner stopped iterating.
    #[getter]
    fn termination(&self) -> String {
        file_name_of(&self.termination)
    }

    fn __repr__(&self) -> String {
        format!(
            "Plan(action={:?}, iterations={}, termination={:?})",
            self.action.as_slice(),
            self.iterations,
            self.termination()
        )
    }
}

/// What a planner's factory is called with, once per rollout: the plant (its
/// ``episode_length`` is the experiment's steps), the cost and the prior belief; ``true_theta``
/// only where an oracle may read it (a MIAC cell whose θ stays constant), else ``None``.
#[pyclass(module = "miac", frozen)]
pub struct Context {
    #[pyo3(get)]
    pub plant: Py<Plant>,
    #[pyo3(get)]
    pub cost: Py<Cost>,
    #[pyo3(get)]
    pub prior: Py<Belief>,
    /// The solver's name, e.g. ``mine+ekf``.
    #[pyo3(get)]
    pub solver: String,
    pub true_theta: Option<DVector<f64>>,
    /// What the built-in planners of [`crate::planner::BuiltinPlanner`] are built from.
    pub settings: harness::PlannerSettings,
}

#[pymethods]
impl Context {
    /// The seed's true θ for an oracle, else ``None``.
    #[getter]
    fn true_theta<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.true_theta
            .as_ref()
            .map(|t| vector_to_py(py, t.as_slice()))
    }
}
