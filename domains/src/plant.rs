//! The `Plant` trait: what a solver may ask of a plant (docs/spec.md §1, §2). Sizes are dynamic so that
//! one harness drives every plant; callers pass preallocated outputs so that planners can call
//! these in their inner loops without allocating.

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use rand_distr::StandardNormal;

/// Sizes of a plant: state `nx`, unknown parameters `nθ`, inputs `na`, observations `ny`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// `nx`, the size of the plant state `x`.
    pub nx: usize,
    /// `nθ`, the number of unknown parameters `θ`.
    pub ntheta: usize,
    /// `na`, the size of the input `a`.
    pub na: usize,
    /// `ny`, the size of the observation `o`.
    pub ny: usize,
}

impl Dims {
    /// Size of the joint state `s = [x, θ]`.
    pub fn n(&self) -> usize {
        self.nx + self.ntheta
    }

    /// Size of `z = [x, θ, a]`, the argument of the dynamics' Hessians.
    pub fn nz(&self) -> usize {
        self.n() + self.na
    }
}

/// A multivariate normal distribution.
#[derive(Debug, Clone, PartialEq)]
pub struct Gaussian {
    /// The mean `μ`.
    pub mean: DVector<f64>,
    /// The covariance `Σ`, symmetric positive semidefinite.
    pub cov: DMatrix<f64>,
}

/// Box bounds on the input, `lower ≤ a ≤ upper` element-wise.
#[derive(Debug, Clone, PartialEq)]
pub struct Bounds {
    /// `a_min`, the lower bound of each input.
    pub lower: DVector<f64>,
    /// `a_max`, the upper bound of each input.
    pub upper: DVector<f64>,
}

impl Bounds {
    /// The box `−limit ≤ a_i ≤ limit` on each of `na` inputs.
    pub fn symmetric(limit: f64, na: usize) -> Self {
        Self {
            lower: DVector::from_element(na, -limit),
            upper: DVector::from_element(na, limit),
        }
    }

    /// Whether every input of `a` lies within its bounds (the bounds included).
    pub fn contains(&self, a: &DVector<f64>) -> bool {
        a.iter()
            .zip(self.lower.iter().zip(self.upper.iter()))
            .all(|(v, (lo, hi))| *lo <= *v && *v <= *hi)
    }

    /// Projects `a` onto the box: each input is clamped to its bounds in place.
    pub fn clamp(&self, a: &mut DVector<f64>) {
        for ((v, lo), hi) in a.iter_mut().zip(self.lower.iter()).zip(self.upper.iter()) {
            *v = v.clamp(*lo, *hi);
        }
    }
}

/// The numbers of a plant that an experiment may override: prior, noise, bounds, episode length
/// and goal. The physics stay in the plant's code.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantSpec {
    /// The plant's name, e.g. `cartpole-full` or `aircraft-partial`.
    pub name: String,
    /// Sizes of the state, parameters, inputs and observations.
    pub dims: Dims,
    /// Prior over the joint state `[x, θ]`; the truth is drawn from it (docs/spec.md §1).
    pub prior: Gaussian,
    /// `W_x`, process noise on the state.
    pub process_noise: DMatrix<f64>,
    /// `W_θ`, random-walk noise on the parameters (zero unless an experiment says otherwise).
    pub parameter_noise: DMatrix<f64>,
    /// `V`, observation noise.
    pub observation_noise: DMatrix<f64>,
    /// `a_min ≤ a ≤ a_max`, the box every action must obey (docs/spec.md §1).
    pub bounds: Bounds,
    /// `T`, the number of steps of an episode.
    pub episode_length: usize,
    /// `δt`, the simulated time of one step, in seconds (for outputs: plots, recordings).
    pub time_step: f64,
    /// Goal state for MIAC costs; it never contains the parameters (docs/spec.md §6.2).
    pub goal: DVector<f64>,
}

impl PlantSpec {
    /// Joint process noise `diag(W_x, W_θ)` of the joint transition.
    pub fn joint_process_noise(&self) -> DMatrix<f64> {
        let (nx, n) = (self.dims.nx, self.dims.n());
        let mut w = DMatrix::zeros(n, n);
        w.view_mut((0, 0), (nx, nx)).copy_from(&self.process_noise);
        w.view_mut((nx, nx), (n - nx, n - nx))
            .copy_from(&self.parameter_noise);
        w
    }
}

/// A plant: `x' = f(x, a, θ) + w`, `o = g(x) + v` (docs/spec.md §1).
///
/// Derivative outputs are written into caller-owned matrices of the documented sizes.
pub trait Plant: Send + Sync {
    /// The plant's numbers: sizes, prior, noise, bounds, episode length and goal.
    fn spec(&self) -> &PlantSpec;

    /// The same numbers, for an experiment file to override.
    fn spec_mut(&mut self) -> &mut PlantSpec;

    /// `next = f(x, a, θ)`.
    fn step(&self, x: &[f64], theta: &[f64], a: &[f64], next: &mut [f64]);

    /// `out = g(x)`.
    fn observe(&self, x: &[f64], out: &mut [f64]);

    /// `∂f/∂x` (nx×nx), `∂f/∂θ` (nx×nθ) and `∂f/∂a` (nx×na).
    fn dynamics_jacobians(
        &self,
        x: &[f64],
        theta: &[f64],
        a: &[f64],
        fx: &mut DMatrix<f64>,
        ftheta: &mut DMatrix<f64>,
        fa: &mut DMatrix<f64>,
    );

    /// `∂g/∂x` (ny×nx).
    fn observation_jacobian(&self, x: &[f64], gx: &mut DMatrix<f64>);

    /// Hessian of each component `f_i` with respect to `z = [x, θ, a]`: `nx` matrices of size
    /// nz×nz. Needed for the exact belief Jacobian, where `A(μ)` moves with the mean.
    fn dynamics_hessians(&self, x: &[f64], theta: &[f64], a: &[f64], out: &mut [DMatrix<f64>]);

    /// Hessian of each component `g_i` with respect to `x`: `ny` matrices of size nx×nx.
    fn observation_hessians(&self, x: &[f64], out: &mut [DMatrix<f64>]);

    /// Third derivatives of `f`, contracted with a weight matrix: for `W` (nx×n, `n = nx + nθ`)
    /// writes into `out` (nz×nz) the Hessian in `z = [x, θ, a]` of
    /// `⟨W, ∂f/∂s⟩ = Σ_ij W_ij ∂f_i/∂s_j`, `s = [x, θ]`: how the belief Jacobian `A(μ)`, seen
    /// through `W`, curves with the mean and the input.
    ///
    /// The default has none and leaves `out` untouched; the aircraft, the bilinear and the
    /// linear plants give it exactly (zero: their `∂f/∂s` is affine in `z`).
    fn weighted_jacobian_hessian(
        &self,
        x: &[f64],
        theta: &[f64],
        a: &[f64],
        weights: &DMatrix<f64>,
        out: &mut DMatrix<f64>,
    ) -> Result<(), ThirdDerivativesUnavailable> {
        let _ = (x, theta, a, weights, out);
        Err(ThirdDerivativesUnavailable)
    }

    /// Whether the true state `x` meets the MIAC objective at this step (docs/spec.md §2).
    fn success(&self, x: &[f64]) -> bool;

    /// Names and units of the states, parameters and inputs, for outputs; `x[i]`, `θ[i]` and
    /// `a[i]` without units by default.
    fn describe(&self) -> Description {
        Description::indexed(self.spec().dims)
    }

    /// A 2-D drawing of the plant in state `x` with parameters `θ`, for recordings; none by
    /// default.
    fn sketch(&self, x: &[f64], theta: &[f64]) -> Option<Sketch> {
        let _ = (x, theta);
        None
    }

    /// Draws the true initial state and parameters from the prior (docs/spec.md §1).
    fn sample_truth(&self, rng: &mut dyn rand::RngCore) -> (DVector<f64>, DVector<f64>) {
        let s = sample_gaussian(&self.spec().prior, rng);
        split_joint(&s, self.spec().dims.nx)
    }
}

/// One named quantity of a plant: a state, a parameter or an input.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Quantity {
    /// ASCII letters, digits and `_`, for entity paths and column names, e.g. `psi_dot`.
    pub key: String,
    /// The name as written in the docs, e.g. `ψ̇`.
    pub symbol: String,
    /// The unit, e.g. `rad/s`; empty for a pure number.
    pub unit: String,
}

impl Quantity {
    /// A quantity from its key, symbol and unit.
    pub fn new(key: &str, symbol: &str, unit: &str) -> Self {
        Self {
            key: key.to_owned(),
            symbol: symbol.to_owned(),
            unit: unit.to_owned(),
        }
    }

    /// `symbol (unit)`, or the symbol alone without a unit.
    pub fn label(&self) -> String {
        if self.unit.is_empty() {
            self.symbol.clone()
        } else {
            format!("{} ({})", self.symbol, self.unit)
        }
    }
}

/// What a plant's numbers are, for outputs (plots, recordings); the time step is
/// [`PlantSpec::time_step`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Description {
    /// One per state `x_i`.
    pub states: Vec<Quantity>,
    /// One per unknown parameter `θ_i`.
    pub parameters: Vec<Quantity>,
    /// One per input `a_i`.
    pub inputs: Vec<Quantity>,
}

impl Description {
    /// `x[i]`, `θ[i]` and `a[i]` (keys `x0`, `theta0`, `a0`, …) without units.
    pub fn indexed(dims: Dims) -> Self {
        let indexed = |key: &str, symbol: &str, n: usize| {
            (0..n)
                .map(|i| Quantity::new(&format!("{key}{i}"), &format!("{symbol}[{i}]"), ""))
                .collect()
        };
        Self {
            states: indexed("x", "x", dims.nx),
            parameters: indexed("theta", "θ", dims.ntheta),
            inputs: indexed("a", "a", dims.na),
        }
    }
}

/// A 2-D drawing of a plant in one state, in metres with `y` up: boxes, polylines, the window
/// that frames it and optionally a track with a tick every metre.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sketch {
    /// Rectangles as `(centre, half size)`.
    pub boxes: Vec<([f64; 2], [f64; 2])>,
    /// Polylines, each a list of points.
    pub lines: Vec<Vec<[f64; 2]>>,
    /// The region the drawing should be seen in, `[lower left, upper right]`; a recording
    /// frames the union of the true and the believed plant's windows.
    pub window: [[f64; 2]; 2],
    /// The height of a horizontal track across the window with a tick every metre, which shows
    /// the plant move while the window follows it.
    pub track: Option<f64>,
}

/// The plant does not provide the third derivatives of [`Plant::weighted_jacobian_hessian`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the plant does not provide third derivatives of its dynamics")]
pub struct ThirdDerivativesUnavailable;

/// A draw `mean + L z` with `L Lᵀ = cov` and `z` standard normal.
pub fn sample_gaussian(g: &Gaussian, rng: &mut dyn rand::RngCore) -> DVector<f64> {
    let n = g.mean.len();
    let z = DVector::from_iterator(n, (0..n).map(|_| rng.sample::<f64, _>(StandardNormal)));
    g.mean.clone() + covariance_root(&g.cov) * z
}

/// A square root `L` with `L Lᵀ = cov`, for positive semidefinite `cov` (zero variances allowed).
pub(crate) fn covariance_root(cov: &DMatrix<f64>) -> DMatrix<f64> {
    if let Some(chol) = cov.clone().cholesky() {
        return chol.l();
    }
    let eig = cov.clone().symmetric_eigen();
    let roots = eig.eigenvalues.map(|v| v.max(0.0).sqrt());
    &eig.eigenvectors * DMatrix::from_diagonal(&roots)
}

pub(crate) fn split_joint(s: &DVector<f64>, nx: usize) -> (DVector<f64>, DVector<f64>) {
    (
        s.rows(0, nx).into_owned(),
        s.rows(nx, s.len() - nx).into_owned(),
    )
}

/// `g(x)` for plants that observe their first `ny` states directly.
pub(crate) fn observe_leading_states(x: &[f64], out: &mut [f64]) {
    let ny = out.len();
    out.copy_from_slice(&x[..ny]);
}

/// `∂g/∂x` for plants that observe their first `ny` states directly.
pub(crate) fn leading_states_jacobian(gx: &mut DMatrix<f64>) {
    gx.fill(0.0);
    gx.fill_diagonal(1.0);
}

pub(crate) fn fill_zero(matrices: &mut [DMatrix<f64>]) {
    for m in matrices.iter_mut() {
        m.as_mut_slice().fill(0.0);
    }
}
