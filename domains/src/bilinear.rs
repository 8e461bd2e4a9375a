//! A synthetic bilinear plant for scaling studies: `x' = A x + B a + Σ_k θ_k M_k z` with
//! `z = [x, a]` and fixed sparse `M_k`. Like the aircraft, each parameter enters through the state
//! or an input, so inputs buy information about it; any number of parameters fits.

use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::plant::{
    Bounds, Dims, Gaussian, Plant, PlantSpec, ThirdDerivativesUnavailable, fill_zero,
    leading_states_jacobian, observe_leading_states,
};

const DT: f64 = 0.1;

/// The synthetic bilinear plant `x' = A x + B a + Σ_k θ_k M_k z` of any size.
#[derive(Debug, Clone)]
pub struct BilinearPlant {
    spec: PlantSpec,
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    /// `M_k` (nx × (nx + na)), one per parameter.
    modes: Vec<DMatrix<f64>>,
}

impl BilinearPlant {
    /// A plant with `nx` states, `na` inputs and `ntheta` parameters, all observed, its
    /// matrices drawn once from `seed`: a lightly damped `A`, and each `M_k` with one entry.
    pub fn synthetic(nx: usize, na: usize, ntheta: usize, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let a = DMatrix::from_fn(nx, nx, |i, j| {
            let coupling = DT * rng.random_range(-0.5..0.5);
            if i == j {
                1.0 - DT * 0.1 + coupling
            } else {
                coupling
            }
        });
        let b = DMatrix::from_fn(nx, na, |_, _| DT * rng.random_range(-1.0..1.0));
        let modes = (0..ntheta)
            .map(|k| {
                let mut m = DMatrix::zeros(nx, nx + na);
                m[(k % nx, nx + k % na)] = DT;
                m[((k / nx) % nx, k % nx)] = DT * 0.1;
                m
            })
            .collect();
        let n = nx + ntheta;
        let mut prior_var = vec![1e-2; nx];
        prior_var.extend(std::iter::repeat_n(1.0, ntheta));
        let spec = PlantSpec {
            name: format!("bilinear-{nx}x{ntheta}"),
            dims: Dims {
                nx,
                ntheta,
                na,
                ny: nx,
            },
            prior: Gaussian {
                mean: DVector::from_fn(n, |i, _| if i < nx { 1.0 } else { 0.5 }),
                cov: DMatrix::from_diagonal(&DVector::from_vec(prior_var)),
            },
            process_noise: DMatrix::identity(nx, nx) * 0.01,
            parameter_noise: DMatrix::zeros(ntheta, ntheta),
            observation_noise: DMatrix::identity(nx, nx) * 0.01,
            bounds: Bounds::symmetric(1.0, na),
            episode_length: 30,
            time_step: DT,
            goal: DVector::zeros(nx),
        };
        Self { spec, a, b, modes }
    }

    /// `Σ_j m_ij z_j` with `z = [x, a]`, row `i` of `m z`.
    fn row_times_z(m: &DMatrix<f64>, i: usize, x: &[f64], a: &[f64]) -> f64 {
        x.iter()
            .chain(a)
            .enumerate()
            .map(|(j, z)| m[(i, j)] * z)
            .sum()
    }
}

impl Plant for BilinearPlant {
    fn spec(&self) -> &PlantSpec {
        &self.spec
    }

    fn spec_mut(&mut self) -> &mut PlantSpec {
        &mut self.spec
    }

    // On slices: the planner steps the plant in its inner loop, which must not allocate.
    fn step(&self, x: &[f64], theta: &[f64], a: &[f64], next: &mut [f64]) {
        for (i, out) in next.iter_mut().enumerate() {
            let linear: f64 = x.iter().enumerate().map(|(j, v)| self.a[(i, j)] * v).sum();
            let input: f64 = a.iter().enumerate().map(|(j, v)| self.b[(i, j)] * v).sum();
            let modes: f64 = self
                .modes
                .iter()
                .zip(theta)
                .map(|(m, t)| Self::row_times_z(m, i, x, a) * t)
                .sum();
            *out = linear + input + modes;
        }
    }

    fn observe(&self, x: &[f64], out: &mut [f64]) {
        observe_leading_states(x, out);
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
        let nx = x.len();
        fx.copy_from(&self.a);
        fa.copy_from(&self.b);
        for (k, (m, t)) in self.modes.iter().zip(theta).enumerate() {
            fx.zip_apply(&m.columns(0, nx), |f, v| *f += v * t);
            fa.zip_apply(&m.columns(nx, a.len()), |f, v| *f += v * t);
            for i in 0..nx {
                ftheta[(i, k)] = Self::row_times_z(m, i, x, a);
            }
        }
    }

    fn observation_jacobian(&self, _x: &[f64], gx: &mut DMatrix<f64>) {
        leading_states_jacobian(gx);
    }

    fn dynamics_hessians(&self, x: &[f64], _theta: &[f64], _a: &[f64], out: &mut [DMatrix<f64>]) {
        fill_zero(out);
        let nx = x.len();
        let n = self.spec.dims.n();
        for (k, m) in self.modes.iter().enumerate() {
            for (i, h) in out.iter_mut().enumerate() {
                for j in 0..m.ncols() {
                    // z index j maps to x_j, or to input j − nx after the parameters.
                    let zj = if j < nx { j } else { n + j - nx };
                    h[(nx + k, zj)] = m[(i, j)];
                    h[(zj, nx + k)] = m[(i, j)];
                }
            }
        }
    }

    fn observation_hessians(&self, _x: &[f64], out: &mut [DMatrix<f64>]) {
        fill_zero(out);
    }

    /// Zero: `∂f/∂s` is affine in `z = [x, θ, a]`.
    fn weighted_jacobian_hessian(
        &self,
        _x: &[f64],
        _theta: &[f64],
        _a: &[f64],
        _weights: &DMatrix<f64>,
        out: &mut DMatrix<f64>,
    ) -> Result<(), ThirdDerivativesUnavailable> {
        out.fill(0.0);
        Ok(())
    }

    fn success(&self, _x: &[f64]) -> bool {
        false
    }
}
