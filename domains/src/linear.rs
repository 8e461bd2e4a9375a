//! A linear-Gaussian plant `x' = F_x x + F_θ θ + F_a a`, `g(x) = C x`: the joint transition is
//! linear, so the EKF must equal the exact Kalman filter and iLQR must reach the LQR solution.
//! Used by tests and benchmarks; it has no MIAC objective, so `success` is always false.

use nalgebra::DMatrix;

use crate::plant::{Plant, PlantSpec, ThirdDerivativesUnavailable, fill_zero};

/// The linear-Gaussian plant `x' = F_x x + F_θ θ + F_a a`, `g(x) = C x`.
#[derive(Debug, Clone)]
pub struct LinearPlant {
    spec: PlantSpec,
    fx: DMatrix<f64>,
    ftheta: DMatrix<f64>,
    fa: DMatrix<f64>,
    c: DMatrix<f64>,
}

impl LinearPlant {
    /// # Panics
    /// If a matrix does not match `spec.dims`: this is a programmer's constructor, not input.
    pub fn new(
        spec: PlantSpec,
        fx: DMatrix<f64>,
        ftheta: DMatrix<f64>,
        fa: DMatrix<f64>,
        c: DMatrix<f64>,
    ) -> Self {
        let d = spec.dims;
        assert_eq!(fx.shape(), (d.nx, d.nx), "F_x");
        assert_eq!(ftheta.shape(), (d.nx, d.ntheta), "F_θ");
        assert_eq!(fa.shape(), (d.nx, d.na), "F_a");
        assert_eq!(c.shape(), (d.ny, d.nx), "C");
        Self {
            spec,
            fx,
            ftheta,
            fa,
            c,
        }
    }
}

impl Plant for LinearPlant {
    fn spec(&self) -> &PlantSpec {
        &self.spec
    }

    fn spec_mut(&mut self) -> &mut PlantSpec {
        &mut self.spec
    }

    fn step(&self, x: &[f64], theta: &[f64], a: &[f64], next: &mut [f64]) {
        for (i, out) in next.iter_mut().enumerate() {
            let row = |m: &DMatrix<f64>, v: &[f64]| -> f64 {
                v.iter().enumerate().map(|(j, vj)| m[(i, j)] * vj).sum()
            };
            *out = row(&self.fx, x) + row(&self.ftheta, theta) + row(&self.fa, a);
        }
    }

    fn observe(&self, x: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = x
                .iter()
                .enumerate()
                .map(|(j, xj)| self.c[(i, j)] * xj)
                .sum();
        }
    }

    fn dynamics_jacobians(
        &self,
        _x: &[f64],
        _theta: &[f64],
        _a: &[f64],
        fx: &mut DMatrix<f64>,
        ftheta: &mut DMatrix<f64>,
        fa: &mut DMatrix<f64>,
    ) {
        fx.copy_from(&self.fx);
        ftheta.copy_from(&self.ftheta);
        fa.copy_from(&self.fa);
    }

    fn observation_jacobian(&self, _x: &[f64], gx: &mut DMatrix<f64>) {
        gx.copy_from(&self.c);
    }

    fn dynamics_hessians(&self, _x: &[f64], _theta: &[f64], _a: &[f64], out: &mut [DMatrix<f64>]) {
        fill_zero(out);
    }

    fn observation_hessians(&self, _x: &[f64], out: &mut [DMatrix<f64>]) {
        fill_zero(out);
    }

    /// Zero: `∂f/∂s` is constant.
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
