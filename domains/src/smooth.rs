//! A plant written once: the step `x' = f(x, θ, a)` and the observation `g(x)` as functions
//! generic over num-dual's numbers (docs/spec.md §1), from which [`SmoothPlant`] derives the
//! whole [`Plant`]: Jacobians, Hessians and the contracted third derivatives, exact by
//! construction. The sizes are const generics, so every dual number lives on the stack and a
//! planner may call the derivatives in its inner loop without allocating.
//!
//! Each derivative is one evaluation of `f` in dual numbers over `z = [x, θ, a]` (`NZ` of them,
//! which a plant states because Rust cannot yet add const generics): `DualSVec` for the
//! Jacobians, `Dual2SVec` for the Hessians, and `Dual2SVec` over an inner dual `ε ∈ ℝ^nx` for the
//! third derivatives, where component `i` moves `s = [x, θ]` along row `i` of `W`, so that
//! `∂f_i/∂ε_i = Σ_j W_ij ∂f_i/∂s_j`.

use std::marker::PhantomData;

use nalgebra::{Const, DMatrix, DVector, SVector};
use num_dual::{Derivative, Dual2SVec64, Dual2Vec, DualNum, DualSVec64};

/// The sizes a [`SmoothPlant`] carries in its type.
type Sizes<const NX: usize, const NTHETA: usize, const NA: usize, const NZ: usize> =
    ([f64; NX], [f64; NTHETA], [f64; NA], [f64; NZ]);

/// A second-order dual number over `T` in `N` static directions.
type Dual2SVec<T, const N: usize> = Dual2Vec<T, Const<N>>;

use crate::plant::{
    Description, Dims, Plant, PlantSpec, Sketch, ThirdDerivativesUnavailable, sample_gaussian,
    split_joint,
};

/// The numbers a [`SmoothDynamics`] is evaluated with: `f64` for the step itself, num-dual's
/// (nested) dual numbers over `f64` for its derivatives.
pub trait DualNumber: DualNum<Primitive = f64> + Copy {}

impl<D: DualNum<Primitive = f64> + Copy> DualNumber for D {}

/// A plant's equations, written once for every number type: `nx = NX` states, `nθ = NTHETA`
/// unknown parameters, `na = NA` inputs, and `NZ = NX + NTHETA + NA` (checked when the plant is
/// built). Wrap it in [`SmoothPlant`] to get a [`Plant`].
pub trait SmoothDynamics<const NX: usize, const NTHETA: usize, const NA: usize, const NZ: usize>:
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

    /// Which entries of `z = [x, θ, a]` `f` is nonlinear in: those whose column of `∂f/∂z` is
    /// not constant. The Hessians and third derivatives of `f` are zero outside these rows and
    /// columns, so they are taken along these entries only. By default every entry; a plant that
    /// lists fewer must list each entry some column of `∂f/∂z` depends on (the derivative check,
    /// `check_derivatives`, finds a missing one at its random points).
    fn nonlinear_arguments(&self) -> [bool; NZ] {
        [true; NZ]
    }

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
pub struct SmoothPlant<P, const NX: usize, const NTHETA: usize, const NA: usize, const NZ: usize> {
    dynamics: P,
    spec: PlantSpec,
    sizes: PhantomData<Sizes<NX, NTHETA, NA, NZ>>,
}

impl<P, const NX: usize, const NTHETA: usize, const NA: usize, const NZ: usize>
    SmoothPlant<P, NX, NTHETA, NA, NZ>
where
    P: SmoothDynamics<NX, NTHETA, NA, NZ>,
{
    /// The plant of `dynamics` with the numbers of `spec`.
    ///
    /// # Panics
    /// If `spec.dims` disagrees with the sizes `NX`, `NTHETA`, `NA`: a programmer's constructor.
    pub fn new(dynamics: P, spec: PlantSpec) -> Self {
        const { assert!(NZ == NX + NTHETA + NA, "NZ must be NX + NTHETA + NA") };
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

impl<P, const NX: usize, const NTHETA: usize, const NA: usize, const NZ: usize>
    SmoothPlant<P, NX, NTHETA, NA, NZ>
where
    P: SmoothDynamics<NX, NTHETA, NA, NZ>,
{
    /// `f` at `z = [x, θ, a]`, each `z_k` lifted by `lift(z_k, k)` into the number type `D`.
    fn step_at<D: DualNumber>(
        &self,
        x: &[f64],
        theta: &[f64],
        a: &[f64],
        lift: impl Fn(f64, usize) -> D,
    ) -> [D; NX] {
        let x = std::array::from_fn(|i| lift(x[i], i));
        let theta = std::array::from_fn(|i| lift(theta[i], NX + i));
        let a = std::array::from_fn(|i| lift(a[i], NX + NTHETA + i));
        self.dynamics.step(&x, &theta, &a)
    }

    fn state(x: &[f64]) -> [f64; NX] {
        std::array::from_fn(|i| x[i])
    }

    /// The entries of `z` that `f` is nonlinear in, first, and how many they are.
    fn nonlinear_directions(&self) -> ([usize; NZ], usize) {
        let nonlinear = self.dynamics.nonlinear_arguments();
        let mut directions = [0; NZ];
        let mut count = 0;
        for k in (0..NZ).filter(|&k| nonlinear[k]) {
            directions[count] = k;
            count += 1;
        }
        (directions, count)
    }

    /// `f` at `z` in second-order duals along the `M` entries `directions` of `z`, the other
    /// entries constants; each `z_j` is first lifted to `T` by `lift(z_j, j)`.
    fn step_along<T: DualNumber, const M: usize>(
        &self,
        (x, theta, a): (&[f64], &[f64], &[f64]),
        directions: &[usize; M],
        lift: impl Fn(f64, usize) -> T,
    ) -> [Dual2SVec<T, M>; NX] {
        self.step_at(x, theta, a, |v, j| {
            let lifted = Dual2SVec::<T, M>::from_re(lift(v, j));
            match directions.iter().position(|&k| k == j) {
                Some(p) => lifted.derivative(p),
                None => lifted,
            }
        })
    }

    /// `out[i] += ∂²f_i/∂z²` in the rows and columns `directions`.
    fn dynamics_hessians_along<const M: usize>(
        &self,
        directions: &[usize; M],
        x: &[f64],
        theta: &[f64],
        a: &[f64],
        out: &mut [DMatrix<f64>],
    ) {
        let f = self.step_along((x, theta, a), directions, |v, _| v);
        for (h, fi) in out.iter_mut().zip(f.iter()) {
            let second = fi.v2.unwrap_generic(Const::<M>, Const::<M>);
            for (q, &l) in directions.iter().enumerate() {
                for (p, &k) in directions.iter().enumerate() {
                    h[(k, l)] += second[(p, q)];
                }
            }
        }
    }

    /// `out += ` the Hessian of `⟨W, ∂f/∂s⟩` in the rows and columns `directions`.
    fn weighted_jacobian_hessian_along<const M: usize>(
        &self,
        directions: &[usize; M],
        x: &[f64],
        theta: &[f64],
        a: &[f64],
        weights: &DMatrix<f64>,
        out: &mut DMatrix<f64>,
    ) {
        // s_j moves by ε_k W_kj: component k's inner derivative is its row of W times ∂f_k/∂s.
        let f = self.step_along((x, theta, a), directions, |v, j| {
            let eps =
                (j < NX + NTHETA).then(|| SVector::<f64, NX>::from_fn(|k, _| weights[(k, j)]));
            DualSVec64::new(v, Derivative::new(eps))
        });
        for (i, fi) in f.iter().enumerate() {
            if let Some(second) = &fi.v2.0 {
                for (q, &l) in directions.iter().enumerate() {
                    for (p, &k) in directions.iter().enumerate() {
                        out[(k, l)] += second[(p, q)].eps.0.as_ref().map_or(0.0, |eps| eps[i]);
                    }
                }
            }
        }
    }
}

/// `$self.$method::<M>(&directions, args…)` with `directions` the `M` entries of `z` that `f` is
/// nonlinear in: nothing if there are none (the outputs stay zero), monomorphised for the counts
/// from 1 to 8 below `NZ`, and along every entry of `z` for any other count.
macro_rules! along_nonlinear_arguments {
    ($self:ident . $method:ident ($($arg:expr),*)) => {{
        let (directions, count) = $self.nonlinear_directions();
        let first = |p| directions[p];
        match count {
            0 => {}
            1 if 1 < NZ => $self.$method::<1>(&std::array::from_fn(first), $($arg),*),
            2 if 2 < NZ => $self.$method::<2>(&std::array::from_fn(first), $($arg),*),
            3 if 3 < NZ => $self.$method::<3>(&std::array::from_fn(first), $($arg),*),
            4 if 4 < NZ => $self.$method::<4>(&std::array::from_fn(first), $($arg),*),
            5 if 5 < NZ => $self.$method::<5>(&std::array::from_fn(first), $($arg),*),
            6 if 6 < NZ => $self.$method::<6>(&std::array::from_fn(first), $($arg),*),
            7 if 7 < NZ => $self.$method::<7>(&std::array::from_fn(first), $($arg),*),
            8 if 8 < NZ => $self.$method::<8>(&std::array::from_fn(first), $($arg),*),
            _ => $self.$method::<NZ>(&std::array::from_fn(|k| k), $($arg),*),
        }
    }};
}

impl<P, const NX: usize, const NTHETA: usize, const NA: usize, const NZ: usize> Plant
    for SmoothPlant<P, NX, NTHETA, NA, NZ>
where
    P: SmoothDynamics<NX, NTHETA, NA, NZ>,
{
    fn spec(&self) -> &PlantSpec {
        &self.spec
    }

    fn spec_mut(&mut self) -> &mut PlantSpec {
        &mut self.spec
    }

    fn step(&self, x: &[f64], theta: &[f64], a: &[f64], next: &mut [f64]) {
        next.copy_from_slice(&self.step_at(x, theta, a, |v, _| v));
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
        let f = self.step_at(x, theta, a, |v, k| {
            DualSVec64::<NZ>::from_re(v).derivative(k)
        });
        for (i, fi) in f.iter().enumerate() {
            let row = fi.eps.unwrap_generic(Const::<NZ>, Const::<1>);
            for j in 0..NX {
                fx[(i, j)] = row[j];
            }
            for j in 0..NTHETA {
                ftheta[(i, j)] = row[NX + j];
            }
            for j in 0..NA {
                fa[(i, j)] = row[NX + NTHETA + j];
            }
        }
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
        for h in out.iter_mut() {
            h.fill(0.0);
        }
        along_nonlinear_arguments!(self.dynamics_hessians_along(x, theta, a, out));
    }

    fn observation_hessians(&self, x: &[f64], out: &mut [DMatrix<f64>]) {
        let x: [Dual2SVec64<NX>; NX] =
            std::array::from_fn(|i| Dual2SVec64::from_re(x[i]).derivative(i));
        for (i, h) in out.iter_mut().enumerate() {
            let second = self
                .dynamics
                .observe(&x, i)
                .v2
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
        out.fill(0.0);
        along_nonlinear_arguments!(self.weighted_jacobian_hessian_along(x, theta, a, weights, out));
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

#[cfg(test)]
mod tests {
    use nalgebra::DMatrix;

    use super::*;
    use crate::{CartPole, CartPoleVariant};

    /// The cart-pole's equations without its list of nonlinear arguments: every derivative is
    /// taken along all six entries of `z`.
    struct AlongEveryEntry(CartPole);

    impl SmoothDynamics<4, 1, 1, 6> for AlongEveryEntry {
        fn step<D: DualNumber>(&self, x: &[D; 4], theta: &[D; 1], a: &[D; 1]) -> [D; 4] {
            self.0.step(x, theta, a)
        }

        fn success(&self, x: &[f64; 4], spec: &PlantSpec) -> bool {
            self.0.success(x, spec)
        }
    }

    /// Along the four entries the cart-pole lists, its Hessians and third derivatives are those
    /// along all six, entry for entry, at points off the prior and at the hanging rest state,
    /// where `ψ̇`'s column of the Hessians is zero but not its third derivatives.
    #[test]
    fn derivatives_along_the_nonlinear_arguments_equal_those_along_every_entry() {
        let listed = CartPole::plant(CartPoleVariant::Paper {
            full_observation: true,
        });
        let every = SmoothPlant::new(AlongEveryEntry(CartPole), listed.spec().clone());
        let points = [
            [0.3, 1.2, -0.4, 0.9, 1.7, 2.5],
            [-1.1, 2.9, 0.6, -1.3, 0.4, -7.0],
            [0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        ];
        let weights = DMatrix::from_fn(4, 5, |i, j| ((3 * i + 5 * j) % 7) as f64 - 3.0);
        for z in points {
            let (x, rest) = z.split_at(4);
            let (theta, a) = rest.split_at(1);
            let hessians = |plant: &dyn Plant| {
                let mut out = vec![DMatrix::from_element(6, 6, f64::NAN); 4];
                plant.dynamics_hessians(x, theta, a, &mut out);
                out
            };
            let third = |plant: &dyn Plant| {
                let mut out = DMatrix::from_element(6, 6, f64::NAN);
                plant
                    .weighted_jacobian_hessian(x, theta, a, &weights, &mut out)
                    .unwrap();
                out
            };
            assert_eq!(hessians(&listed), hessians(&every), "Hessians at {z:?}");
            assert_eq!(third(&listed), third(&every), "third derivatives at {z:?}");
        }
        let rest = (&[0.0; 4], &[1.0], &[0.0]);
        let mut third = DMatrix::zeros(6, 6);
        listed
            .weighted_jacobian_hessian(rest.0, rest.1, rest.2, &weights, &mut third)
            .unwrap();
        assert_ne!(third[(3, 3)], 0.0, "∂³f/∂ψ̇²∂s at rest");
    }
}
