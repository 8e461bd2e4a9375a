//! Checks a plant's derivatives against central finite differences of the next lower order, at
//! random points: the Jacobians of `f` and `g` against their values, the Hessians against the
//! Jacobians and the contracted third derivatives against the Hessians. Every plant a registry
//! names passes it (harness/tests/plant_derivatives.rs); a plant of your own calls it in its
//! tests.

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

use crate::Plant;

/// Points per plant.
const POINTS: usize = 8;
/// The central differences' step, relative to `1 + |z_k|`.
const STEP: f64 = 1e-5;
/// The largest disagreement allowed, relative to `1 + |derivative|`.
const TOLERANCE: f64 = 1e-5;
/// How far the states of a point lie from a draw of the prior, at most, in each coordinate.
const STATE_SPREAD: f64 = 1.0;

/// A derivative that disagrees with the central difference of the order below it.
#[derive(Debug, Clone, PartialEq, Error)]
#[error(
    "{plant}: {derivative} = {exact} but its central difference is {difference} at \
     z = [x, θ, a] = {point:?}"
)]
pub struct DerivativeMismatch {
    /// The plant's name.
    pub plant: String,
    /// Which derivative, e.g. `∂²f_2/∂z_1∂z_4`.
    pub derivative: String,
    /// What the plant returned.
    pub exact: f64,
    /// The central finite difference.
    pub difference: f64,
    /// Where.
    pub point: Vec<f64>,
}

/// Every derivative of `plant` at random points drawn from `seed`: the states around a draw of
/// its truth, the parameters drawn from it, the inputs uniform within the bounds. The third
/// derivatives are checked if the plant has them.
pub fn check_derivatives(plant: &dyn Plant, seed: u64) -> Result<(), DerivativeMismatch> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let spec = plant.spec();
    for _ in 0..POINTS {
        let (mut x, theta) = plant.sample_truth(&mut rng);
        for v in x.iter_mut() {
            *v += rng.random_range(-STATE_SPREAD..=STATE_SPREAD);
        }
        let (lower, upper) = (&spec.bounds.lower, &spec.bounds.upper);
        let a = (0..spec.dims.na).map(|i| rng.random_range(lower[i]..=upper[i]));
        let z: Vec<f64> = x.iter().chain(theta.iter()).copied().chain(a).collect();
        let weights = DMatrix::from_fn(spec.dims.nx, spec.dims.n(), |_, _| {
            rng.random_range(-1.0..=1.0)
        });
        Checker { plant, z }.check(&weights)?;
    }
    Ok(())
}

struct Checker<'p> {
    plant: &'p dyn Plant,
    z: Vec<f64>,
}

impl Checker<'_> {
    fn check(&self, weights: &DMatrix<f64>) -> Result<(), DerivativeMismatch> {
        let dims = self.plant.spec().dims;
        let (nx, n, nz) = (dims.nx, dims.n(), dims.nz());
        self.compare(
            &|i, j| format!("∂f_{i}/∂z_{j}"),
            nz,
            |z| column(self.step(z)),
            self.dynamics_jacobian(&self.z),
        )?;
        for (i, hessian) in self.dynamics_hessians(&self.z).into_iter().enumerate() {
            self.compare(
                &|j, k| format!("∂²f_{i}/∂z_{j}∂z_{k}"),
                nz,
                |z| self.dynamics_jacobian(z).row(i).transpose(),
                hessian,
            )?;
        }
        self.compare(
            &|i, j| format!("∂g_{i}/∂x_{j}"),
            nx,
            |z| column(self.observe(z)),
            self.observation_jacobian(&self.z),
        )?;
        for (i, hessian) in self.observation_hessians(&self.z).into_iter().enumerate() {
            self.compare(
                &|j, k| format!("∂²g_{i}/∂x_{j}∂x_{k}"),
                nx,
                |z| self.observation_jacobian(z).row(i).transpose(),
                hessian,
            )?;
        }
        let Some(third) = self.third(weights) else {
            return Ok(());
        };
        // The gradient in z of ⟨W, ∂f/∂s⟩ is Σ_ij W_ij (column j of the Hessian of f_i).
        let gradient = |z: &[f64]| {
            let mut gradient = DVector::zeros(nz);
            for (i, hessian) in self.dynamics_hessians(z).iter().enumerate() {
                for j in 0..n {
                    gradient += hessian.column(j) * weights[(i, j)];
                }
            }
            gradient
        };
        self.compare(
            &|j, k| format!("∂²⟨W, ∂f/∂s⟩/∂z_{j}∂z_{k}"),
            nz,
            gradient,
            third,
        )
    }

    /// Column `k < cols` of `exact` against the central difference of `lower` in `z_k`.
    fn compare(
        &self,
        name: &dyn Fn(usize, usize) -> String,
        cols: usize,
        lower: impl Fn(&[f64]) -> DVector<f64>,
        exact: DMatrix<f64>,
    ) -> Result<(), DerivativeMismatch> {
        for k in 0..cols {
            let h = STEP * (1.0 + self.z[k].abs());
            let moved = |sign: f64| {
                let mut z = self.z.clone();
                z[k] += sign * h;
                lower(&z)
            };
            let difference = (moved(1.0) - moved(-1.0)) / (2.0 * h);
            for r in 0..exact.nrows() {
                let (e, d) = (exact[(r, k)], difference[r]);
                // A NaN on either side fails too.
                let agrees = (e - d).abs() <= TOLERANCE * (1.0 + e.abs());
                if !agrees {
                    return Err(DerivativeMismatch {
                        plant: self.plant.spec().name.clone(),
                        derivative: name(r, k),
                        exact: e,
                        difference: d,
                        point: self.z.clone(),
                    });
                }
            }
        }
        Ok(())
    }

    fn split<'z>(&self, z: &'z [f64]) -> (&'z [f64], &'z [f64], &'z [f64]) {
        let dims = self.plant.spec().dims;
        let (x, rest) = z.split_at(dims.nx);
        let (theta, a) = rest.split_at(dims.ntheta);
        (x, theta, a)
    }

    fn step(&self, z: &[f64]) -> Vec<f64> {
        let (x, theta, a) = self.split(z);
        let mut next = vec![0.0; x.len()];
        self.plant.step(x, theta, a, &mut next);
        next
    }

    fn observe(&self, z: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.plant.spec().dims.ny];
        self.plant.observe(self.split(z).0, &mut out);
        out
    }

    /// `[∂f/∂x, ∂f/∂θ, ∂f/∂a]` (nx×nz).
    fn dynamics_jacobian(&self, z: &[f64]) -> DMatrix<f64> {
        let dims = self.plant.spec().dims;
        let (x, theta, a) = self.split(z);
        let mut fx = DMatrix::zeros(dims.nx, dims.nx);
        let mut ftheta = DMatrix::zeros(dims.nx, dims.ntheta);
        let mut fa = DMatrix::zeros(dims.nx, dims.na);
        self.plant
            .dynamics_jacobians(x, theta, a, &mut fx, &mut ftheta, &mut fa);
        let mut jacobian = DMatrix::zeros(dims.nx, dims.nz());
        jacobian.columns_mut(0, dims.nx).copy_from(&fx);
        jacobian
            .columns_mut(dims.nx, dims.ntheta)
            .copy_from(&ftheta);
        jacobian.columns_mut(dims.n(), dims.na).copy_from(&fa);
        jacobian
    }

    fn dynamics_hessians(&self, z: &[f64]) -> Vec<DMatrix<f64>> {
        let dims = self.plant.spec().dims;
        let (x, theta, a) = self.split(z);
        let mut out = vec![DMatrix::zeros(dims.nz(), dims.nz()); dims.nx];
        self.plant.dynamics_hessians(x, theta, a, &mut out);
        out
    }

    /// `∂g/∂x` (ny×nx).
    fn observation_jacobian(&self, z: &[f64]) -> DMatrix<f64> {
        let dims = self.plant.spec().dims;
        let mut gx = DMatrix::zeros(dims.ny, dims.nx);
        self.plant.observation_jacobian(self.split(z).0, &mut gx);
        gx
    }

    fn observation_hessians(&self, z: &[f64]) -> Vec<DMatrix<f64>> {
        let dims = self.plant.spec().dims;
        let mut out = vec![DMatrix::zeros(dims.nx, dims.nx); dims.ny];
        self.plant.observation_hessians(self.split(z).0, &mut out);
        out
    }

    fn third(&self, weights: &DMatrix<f64>) -> Option<DMatrix<f64>> {
        let nz = self.plant.spec().dims.nz();
        let (x, theta, a) = self.split(&self.z);
        let mut out = DMatrix::zeros(nz, nz);
        self.plant
            .weighted_jacobian_hessian(x, theta, a, weights, &mut out)
            .ok()
            .map(|()| out)
    }
}

fn column(values: Vec<f64>) -> DVector<f64> {
    DVector::from_vec(values)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Aircraft, BilinearPlant, CartPole, CartPoleVariant};

    #[test]
    fn the_built_in_plants_pass() {
        let plants: [Box<dyn Plant>; 4] = [
            Box::new(CartPole::plant(CartPoleVariant::Paper {
                full_observation: false,
            })),
            Box::new(CartPole::plant(CartPoleVariant::Upright)),
            Box::new(Aircraft::new(true)),
            Box::new(BilinearPlant::synthetic(3, 2, 4, 1)),
        ];
        for plant in &plants {
            check_derivatives(plant.as_ref(), 7).unwrap_or_else(|e| panic!("{e}"));
        }
    }
}
