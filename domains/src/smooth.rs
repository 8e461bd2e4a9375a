//! A plant written once: the step `x' = f(x, θ, a)` and the observation `g(x)` as functions
//! generic over num-dual's numbers (docs/spec.md §1), from which [`SmoothPlant`] derives the
//! whole [`Plant`]: Jacobians, Hessians and the contracted third derivatives, exact by
//! construction. The sizes are const generics, so every dual number lives on the stack and a
//! planner may call the derivatives in its inner loop without allocating.
//!
//! The derivatives come block by block of `z = [x, θ, a]`: one evaluation of `f` per block of
//! the Jacobians (`DualSVec`), one per pair of blocks of the Hessians (`HyperDualSVec`), and the
//! same pairs again with an inner dual `ε ∈ ℝ^nx` for the third derivatives, where component `i`
//! moves `s = [x, θ]` along row `i` of `W`, so that `∂f_i/∂ε_i = Σ_j W_ij ∂f_i/∂s_j`.

use std::marker::PhantomData;

use nalgebra::{Const, DMatrix, DVector, SVector};
use num_dual::{Derivative, DualNum, DualSVec64, HyperDualVec};

/// A hyper-dual number with static directions `ε₁ ∈ ℝ^M`, `ε₂ ∈ ℝ^N` over `T`.
type HyperDualSVec<T, const M: usize, const N: usize> = HyperDualVec<T, Const<M>, Const<N>>;

use crate::plant::{
    Description, Dims, Plant, PlantSpec, Sketch, ThirdDerivativesUnavailable, sample_gaussian,
    split_joint,
};

/// The numbers a [`SmoothDynamics`] is evaluated with: `f64` for the step itself, num-dual's
/// (nested) dual numbers over `f64` for its derivatives.
pub trait DualNumber: DualNum<Primitive = f64> + Copy {}

impl<D: DualNum<Primitive = f64> + Copy> DualNumber for D {}

/// A plant's equations, written once for every number type: `nx = NX` states, `nθ = NTHETA`
/// unknown parameters, `na = NA` inputs. Wrap it in [`SmoothPlant`] to get a [`Plant`].
pub trait SmoothDynamics<const NX: usize, const NTHETA: usize, const NA: usize>:
    Send + Sync
{
    /// `x' = f(x, θ, a)`, the deterministic part of one step (the process noise is added by the
    /// caller).
    fn step<D: DualNumber>(&self, x: &[D; NX], theta: &[D; NTHETA], a: &[D; NA]) -> [D; NX];

    /// `g_i(x)`, component `i < ny` of the observation; by default the `i`-th state, for plants
    /// that observe their leading `ny` states.
    fn observe<D: DualNumber>(&self, x: &[D; NX], i: usize) -> D {
        x[i]
    }

    /// Whether the true state `x` meets the MIAC objective of `spec` (its goal) at this step.
    fn success(&self, x: &[f64; NX], spec: &PlantSpec) -> bool;

    /// Draws the true initial state and parameters; by default from `spec.prior`.
    fn sample_truth(
        &self,
        spec: &PlantSpec,
        rng: &mut dyn rand::RngCore,
    ) -> (DVector<f64>, DVector<f64>) {
        split_joint(&sample_gaussian(&spec.prior, rng), NX)
    }

    /// Names and units of the states, parameters and inputs, for outputs; `x[i]`, `θ[i]` and
    /// `a[i]` without units by default.
    fn describe(&self) -> Description {
        Description::indexed(Dims {
            nx: NX,
            ntheta: NTHETA,
            na: NA,
            ny: 0,
        })
    }

    /// A 2-D drawing of the plant in state `x` with parameters `θ`, for recordings; none by
    /// default.
    fn sketch(&self, x: &[f64; NX], theta: &[f64; NTHETA]) -> Option<Sketch> {
        let _ = (x, theta);
        None
    }
}

/// The [`Plant`] of a [`SmoothDynamics`] and its numbers.
#[derive(Debug, Clone)]
pub struct SmoothPlant<P, const NX: usize, const NTHETA: usize, const NA: usize> {
    dynamics: P,
    spec: PlantSpec,
    sizes: PhantomData<([f64; NX], [f64; NTHETA], [f64; NA])>,
}

impl<P, const NX: usize, const NTHETA: usize, const NA: usize> SmoothPlant<P, NX, NTHETA, NA>
where
    P: SmoothDynamics<NX, NTHETA, NA>,
{
    /// The plant of `dynamics` with the numbers of `spec`.
    ///
    /// # Panics
    /// If `spec.dims` disagrees with the sizes `NX`, `NTHETA`, `NA`: a programmer's constructor.
    pub fn new(dynamics: P, spec: PlantSpec) -> Self {
        let dims = spec.dims;
        assert_eq!(
            (dims.nx, dims.ntheta, dims.na),
            (NX, NTHETA, NA),
            "{}: spec.dims disagree with the dynamics' sizes",
            spec.name
        );
        Self {
            dynamics,
            spec,
            sizes: PhantomData,
        }
    }

    /// The equations this plant evaluates.
    pub fn dynamics(&self) -> &P {
        &self.dynamics
    }
}

/// A block of `z = [x, θ, a]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Block {
    State,
    Parameters,
    Inputs,
}

/// `[x, θ, a]` in one number type.
struct Arguments<T, const NX: usize, const NTHETA: usize, const NA: usize> {
    x: [T; NX],
    theta: [T; NTHETA],
    a: [T; NA],
}

impl<T: Copy, const NX: usize, const NTHETA: usize, const NA: usize> Arguments<T, NX, NTHETA, NA> {
    fn map<U>(&self, mut lift: impl FnMut(T, Block, usize) -> U) -> Arguments<U, NX, NTHETA, NA> {
        Arguments {
            x: std::array::from_fn(|i| lift(self.x[i], Block::State, i)),
            theta: std::array::from_fn(|i| lift(self.theta[i], Block::Parameters, i)),
            a: std::array::from_fn(|i| lift(self.a[i], Block::Inputs, i)),
        }
    }
}

impl<const NX: usize, const NTHETA: usize, const NA: usize> Arguments<f64, NX, NTHETA, NA> {
    fn of(x: &[f64], theta: &[f64], a: &[f64]) -> Self {
        Self {
            x: std::array::from_fn(|i| x[i]),
            theta: std::array::from_fn(|i| theta[i]),
            a: std::array::from_fn(|i| a[i]),
        }
    }
}

impl<P, const NX: usize, const NTHETA: usize, const NA: usize> SmoothPlant<P, NX, NTHETA, NA>
where
    P: SmoothDynamics<NX, NTHETA, NA>,
{
    /// Where `block` starts in `z`.
    fn offset(block: Block) -> usize {
        match block {
            Block::State => 0,
            Block::Parameters => NX,
            Block::Inputs => NX + NTHETA,
        }
    }

    fn step_of<D: DualNumber>(&self, z: &Arguments<D, NX, NTHETA, NA>) -> [D; NX] {
        self.dynamics.step(&z.x, &z.theta, &z.a)
    }

    /// `∂f/∂(block)` (nx×N) at `z`: one evaluation with the block seeded.
    fn jacobian_block<const N: usize>(
        &self,
        z: &Arguments<f64, NX, NTHETA, NA>,
        block: Block,
        out: &mut DMatrix<f64>,
    ) {
        let seeded = z.map(|v, b, i| {
            let d = DualSVec64::<N>::from_re(v);
            if b == block { d.derivative(i) } else { d }
        });
        for (i, fi) in self.step_of(&seeded).iter().enumerate() {
            let row = fi.eps.unwrap_generic(Const::<N>, Const::<1>);
            for j in 0..N {
                out[(i, j)] = row[j];
            }
        }
    }

    /// `f` at `z` with block `p` seeded as the first direction and `q` as the second: the
    /// mixed second derivatives `∂²f_i/∂(p)∂(q)` (M×N) of each component, over the base numbers
    /// `T` of `z`.
    fn hessian_block<T: DualNumber, const M: usize, const N: usize>(
        &self,
        z: &Arguments<T, NX, NTHETA, NA>,
        p: Block,
        q: Block,
    ) -> [HyperDualSVec<T, M, N>; NX] {
        let seeded = z.map(|v, b, i| {
            let mut d = HyperDualSVec::<T, M, N>::from_re(v);
            if b == p {
                d = d.derivative1(i);
            }
            if b == q {
                d = d.derivative2(i);
            }
            d
        });
        self.step_of(&seeded)
    }

    /// Every pair of blocks `(p, q)`, `p ≤ q`, of `z`: `visit(p, q, second derivatives)` with
    /// `M×N` blocks read through `entry(component, row, column)`.
    fn for_each_hessian_block<T: DualNumber>(
        &self,
        z: &Arguments<T, NX, NTHETA, NA>,
        mut visit: impl FnMut(Block, Block, &dyn Fn(usize, usize, usize) -> T),
    ) {
        macro_rules! block {
            ($p:ident, $m:ident, $q:ident, $n:ident) => {{
                let f = self.hessian_block::<T, $m, $n>(z, $p, $q);
                let entry = |i: usize, r: usize, c: usize| {
                    f[i].eps1eps2
                        .0
                        .as_ref()
                        .map_or_else(|| T::zero(), |m| m[(r, c)])
                };
                visit($p, $q, &entry);
            }};
        }
        use Block::{Inputs, Parameters, State};
        block!(State, NX, State, NX);
        block!(State, NX, Parameters, NTHETA);
        block!(State, NX, Inputs, NA);
        block!(Parameters, NTHETA, Parameters, NTHETA);
        block!(Parameters, NTHETA, Inputs, NA);
        block!(Inputs, NA, Inputs, NA);
    }

    fn block_size(block: Block) -> usize {
        match block {
            Block::State => NX,
            Block::Parameters => NTHETA,
            Block::Inputs => NA,
        }
    }

    /// Writes `value(r, c)` of block `(p, q)` and its mirror into the symmetric `out`.
    fn write_symmetric(
        out: &mut DMatrix<f64>,
        p: Block,
        q: Block,
        value: impl Fn(usize, usize) -> f64,
    ) {
        let (rows, cols) = (Self::offset(p), Self::offset(q));
        for r in 0..Self::block_size(p) {
            for c in 0..Self::block_size(q) {
                let v = value(r, c);
                out[(rows + r, cols + c)] = v;
                out[(cols + c, rows + r)] = v;
            }
        }
    }

    fn state(x: &[f64]) -> [f64; NX] {
        std::array::from_fn(|i| x[i])
    }
}

impl<P, const NX: usize, const NTHETA: usize, const NA: usize> Plant
    for SmoothPlant<P, NX, NTHETA, NA>
where
    P: SmoothDynamics<NX, NTHETA, NA>,
{
    fn spec(&self) -> &PlantSpec {
        &self.spec
    }

    fn spec_mut(&mut self) -> &mut PlantSpec {
        &mut self.spec
    }

    fn step(&self, x: &[f64], theta: &[f64], a: &[f64], next: &mut [f64]) {
        next.copy_from_slice(&self.step_of(&Arguments::of(x, theta, a)));
        crate::perturb::ulp_all(crate::perturb::Point::PlantStep, next);
    }

    fn observe(&self, x: &[f64], out: &mut [f64]) {
        let x = Self::state(x);
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.dynamics.observe(&x, i);
        }
    }

    fn dynamics_jacobians(
        &self,
        x: &[f64],
        theta: &[f64],
        a: &[f64],
        fx: &mut DMatrix<f64>,
        ftheta: &mut DMatrix<f64>,
        fa: &mut DMatrix<f64>,
    ) {
        let z = Arguments::of(x, theta, a);
        self.jacobian_block::<NX>(&z, Block::State, fx);
        self.jacobian_block::<NTHETA>(&z, Block::Parameters, ftheta);
        self.jacobian_block::<NA>(&z, Block::Inputs, fa);
    }

    fn observation_jacobian(&self, x: &[f64], gx: &mut DMatrix<f64>) {
        let x: [DualSVec64<NX>; NX] =
            std::array::from_fn(|i| DualSVec64::from_re(x[i]).derivative(i));
        for i in 0..gx.nrows() {
            let row = self
                .dynamics
                .observe(&x, i)
                .eps
                .unwrap_generic(Const::<NX>, Const::<1>);
            for j in 0..NX {
                gx[(i, j)] = row[j];
            }
        }
    }

    fn dynamics_hessians(&self, x: &[f64], theta: &[f64], a: &[f64], out: &mut [DMatrix<f64>]) {
        let z = Arguments::of(x, theta, a);
        self.for_each_hessian_block(&z, |p, q, entry| {
            for (i, h) in out.iter_mut().enumerate() {
                Self::write_symmetric(h, p, q, |r, c| entry(i, r, c));
            }
        });
    }

    fn observation_hessians(&self, x: &[f64], out: &mut [DMatrix<f64>]) {
        let x: [HyperDualSVec<f64, NX, NX>; NX] =
            std::array::from_fn(|i| HyperDualSVec::from_re(x[i]).derivative1(i).derivative2(i));
        for (i, h) in out.iter_mut().enumerate() {
            let second = self
                .dynamics
                .observe(&x, i)
                .eps1eps2
                .unwrap_generic(Const::<NX>, Const::<NX>);
            for (entry, v) in h.iter_mut().zip(second.iter()) {
                *entry = *v;
            }
        }
    }

    fn weighted_jacobian_hessian(
        &self,
        x: &[f64],
        theta: &[f64],
        a: &[f64],
        weights: &DMatrix<f64>,
        out: &mut DMatrix<f64>,
    ) -> Result<(), ThirdDerivativesUnavailable> {
        // s_j moves by ε_k W_kj: component k's inner derivative is its row of W times ∂f_k/∂s.
        let z = Arguments::of(x, theta, a).map(|v, block, i| {
            let column = match block {
                Block::State => Some(i),
                Block::Parameters => Some(NX + i),
                Block::Inputs => None,
            };
            let eps = column.map(|j| SVector::<f64, NX>::from_fn(|k, _| weights[(k, j)]));
            DualSVec64::<NX>::new(v, Derivative::new(eps))
        });
        self.for_each_hessian_block(&z, |p, q, entry| {
            Self::write_symmetric(out, p, q, |r, c| {
                (0..NX)
                    .map(|i| entry(i, r, c).eps.0.as_ref().map_or(0.0, |eps| eps[i]))
                    .sum()
            });
        });
        Ok(())
    }

    fn success(&self, x: &[f64]) -> bool {
        self.dynamics.success(&Self::state(x), &self.spec)
    }

    fn sample_truth(&self, rng: &mut dyn rand::RngCore) -> (DVector<f64>, DVector<f64>) {
        self.dynamics.sample_truth(&self.spec, rng)
    }

    fn describe(&self) -> Description {
        self.dynamics.describe()
    }

    fn sketch(&self, x: &[f64], theta: &[f64]) -> Option<Sketch> {
        self.dynamics
            .sketch(&Self::state(x), &std::array::from_fn(|i| theta[i]))
    }
}
