//! The joint EKF over `s = [x, θ]` (SPEC §4 "EKF"): predict with `A = ∂f̄/∂s` at the current
//! mean, update with `C = ∂g/∂s` at the predicted mean, Joseph-form covariance, symmetrised.
//! `CovarianceStep` is shared with BiLQR's belief dynamics, which runs the same step with the
//! maximum-likelihood observation (paper eq. for `Σ_{t+1}`).

use std::sync::Arc;

use domains::Plant;
use nalgebra::{Cholesky, DMatrix, DVector, Dyn};
use thiserror::Error;

use crate::belief::Belief;
use crate::dense::{add_product, set_product, view};

/// What can go wrong in one filter step; the harness records it as the seed's typed failure.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum EstimatorError {
    #[error("innovation covariance S is not positive definite")]
    InnovationNotPositiveDefinite,
    #[error("the belief became non-finite")]
    NonFinite,
    #[error("the covariance is no longer positive definite")]
    CovarianceNotPositiveDefinite,
}

/// An estimator keeps a belief and folds in each (action, observation) pair (SPEC §1).
pub trait Estimator: Send {
    fn belief(&self) -> &Belief;

    /// `action` was applied to the plant, then `observation` was drawn from the next state.
    fn update(
        &mut self,
        action: &DVector<f64>,
        observation: &DVector<f64>,
    ) -> Result<(), EstimatorError>;
}

/// Preallocated buffers for one EKF step on a plant's joint state; no method allocates.
#[derive(Debug, Clone)]
pub struct CovarianceStep {
    nx: usize,
    fx: DMatrix<f64>,
    ftheta: DMatrix<f64>,
    fa: DMatrix<f64>,
    gx: DMatrix<f64>,
    /// Joint dynamics Jacobian `A = ∂f̄/∂s` (n×n).
    pub a: DMatrix<f64>,
    /// Joint input Jacobian `B = ∂f̄/∂a` (n×na).
    pub b: DMatrix<f64>,
    /// Joint observation Jacobian `C = [∂g/∂x, 0]` (ny×n) at the predicted mean.
    pub c: DMatrix<f64>,
    /// `diag(W_x, W_θ)`.
    pub w: DMatrix<f64>,
    pub v: DMatrix<f64>,
    pub predicted_mean: DVector<f64>,
    /// `Σp = A Σ Aᵀ + W`.
    pub predicted_cov: DMatrix<f64>,
    /// Kalman gain `K` (n×ny).
    pub gain: DMatrix<f64>,
    /// `I − K C` (n×n).
    pub gain_complement: DMatrix<f64>,
    /// Posterior covariance.
    pub cov: DMatrix<f64>,
    innovation_chol: Option<Cholesky<f64, Dyn>>,
    gain_t: DMatrix<f64>,
    nn: DMatrix<f64>,
    n_ny: DMatrix<f64>,
}

impl CovarianceStep {
    pub fn new(plant: &dyn Plant) -> Self {
        let spec = plant.spec();
        let d = spec.dims;
        let n = d.n();
        let mut a = DMatrix::zeros(n, n);
        a.view_mut((d.nx, d.nx), (d.ntheta, d.ntheta))
            .fill_with_identity();
        Self {
            nx: d.nx,
            fx: DMatrix::zeros(d.nx, d.nx),
            ftheta: DMatrix::zeros(d.nx, d.ntheta),
            fa: DMatrix::zeros(d.nx, d.na),
            gx: DMatrix::zeros(d.ny, d.nx),
            a,
            b: DMatrix::zeros(n, d.na),
            c: DMatrix::zeros(d.ny, n),
            w: spec.joint_process_noise(),
            v: spec.observation_noise.clone(),
            predicted_mean: DVector::zeros(n),
            predicted_cov: DMatrix::zeros(n, n),
            gain: DMatrix::zeros(n, d.ny),
            gain_complement: DMatrix::zeros(n, n),
            cov: DMatrix::zeros(n, n),
            innovation_chol: Some(Cholesky::pack_dirty(DMatrix::zeros(d.ny, d.ny))),
            gain_t: DMatrix::zeros(d.ny, n),
            nn: DMatrix::zeros(n, n),
            n_ny: DMatrix::zeros(n, d.ny),
        }
    }

    /// Mean prediction `f̄(μ, a)` and the Jacobians `A`, `B` at `(μ, a)`.
    pub fn predict_mean(&mut self, plant: &dyn Plant, mean: &[f64], action: &[f64]) {
        let nx = self.nx;
        let (x, theta) = mean.split_at(nx);
        plant.step(
            x,
            theta,
            action,
            &mut self.predicted_mean.as_mut_slice()[..nx],
        );
        self.predicted_mean.as_mut_slice()[nx..].copy_from_slice(theta);
        plant.dynamics_jacobians(
            x,
            theta,
            action,
            &mut self.fx,
            &mut self.ftheta,
            &mut self.fa,
        );
        self.a.view_mut((0, 0), (nx, nx)).copy_from(&self.fx);
        self.a
            .view_mut((0, nx), (nx, self.ftheta.ncols()))
            .copy_from(&self.ftheta);
        self.b
            .view_mut((0, 0), (nx, self.fa.ncols()))
            .copy_from(&self.fa);
    }

    /// `Σp = A Σ Aᵀ + W`, after `predict_mean`.
    pub fn predict_cov(&mut self, cov: &DMatrix<f64>) {
        set_product(&mut self.nn, 1.0, view(&self.a), view(cov));
        self.predicted_cov.copy_from(&self.w);
        add_product(
            &mut self.predicted_cov,
            1.0,
            view(&self.nn),
            view(&self.a).transpose(),
        );
    }

    /// Gain and Joseph-form posterior covariance with `C` at the predicted mean.
    pub fn update_cov(&mut self, plant: &dyn Plant) -> Result<(), EstimatorError> {
        let nx = self.nx;
        plant.observation_jacobian(&self.predicted_mean.as_slice()[..nx], &mut self.gx);
        self.c
            .view_mut((0, 0), (self.gx.nrows(), nx))
            .copy_from(&self.gx);
        // S = C Σp Cᵀ + V, and Kᵀ = S⁻¹ C Σp solved in place.
        set_product(
            &mut self.n_ny,
            1.0,
            view(&self.predicted_cov),
            view(&self.c).transpose(),
        );
        let mut s = self
            .innovation_chol
            .take()
            .expect("restored after every use")
            .unpack_dirty();
        s.copy_from(&self.v);
        add_product(&mut s, 1.0, view(&self.c), view(&self.n_ny));
        let Some(chol) = Cholesky::new(s) else {
            // The buffer went with the failed factorisation; failures may allocate.
            let ny = self.v.nrows();
            self.innovation_chol = Some(Cholesky::pack_dirty(DMatrix::zeros(ny, ny)));
            return Err(EstimatorError::InnovationNotPositiveDefinite);
        };
        self.gain_t.tr_copy_from(&self.n_ny);
        chol.solve_mut(&mut self.gain_t);
        self.innovation_chol = Some(chol);
        self.gain.tr_copy_from(&self.gain_t);
        // Σ' = (I − K C) Σp (I − K C)ᵀ + K V Kᵀ
        self.gain_complement.fill_with_identity();
        add_product(
            &mut self.gain_complement,
            -1.0,
            view(&self.gain),
            view(&self.c),
        );
        let l = view(&self.gain_complement);
        set_product(&mut self.nn, 1.0, l, view(&self.predicted_cov));
        set_product(&mut self.cov, 1.0, view(&self.nn), l.transpose());
        set_product(&mut self.n_ny, 1.0, view(&self.gain), view(&self.v));
        add_product(&mut self.cov, 1.0, view(&self.n_ny), view(&self.gain_t));
        symmetrise(&mut self.cov);
        if self.cov.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(EstimatorError::NonFinite)
        }
    }
}

/// `M ← (M + Mᵀ)/2` in place.
pub(crate) fn symmetrise(m: &mut DMatrix<f64>) {
    let n = m.nrows();
    for j in 0..n {
        for i in 0..j {
            let avg = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = avg;
            m[(j, i)] = avg;
        }
    }
}

/// The joint EKF estimator.
pub struct Ekf {
    plant: Arc<dyn Plant>,
    belief: Belief,
    step: CovarianceStep,
    predicted_obs: DVector<f64>,
}

impl Ekf {
    pub fn new(plant: Arc<dyn Plant>, prior: Belief) -> Self {
        let step = CovarianceStep::new(plant.as_ref());
        let ny = plant.spec().dims.ny;
        Self {
            plant,
            belief: prior,
            step,
            predicted_obs: DVector::zeros(ny),
        }
    }
}

impl Estimator for Ekf {
    fn belief(&self) -> &Belief {
        &self.belief
    }

    fn update(
        &mut self,
        action: &DVector<f64>,
        observation: &DVector<f64>,
    ) -> Result<(), EstimatorError> {
        let plant = self.plant.as_ref();
        let nx = self.belief.nx();
        self.step
            .predict_mean(plant, self.belief.mean.as_slice(), action.as_slice());
        self.step.predict_cov(&self.belief.cov);
        self.step.update_cov(plant)?;
        plant.observe(
            &self.step.predicted_mean.as_slice()[..nx],
            self.predicted_obs.as_mut_slice(),
        );
        let innovation = observation - &self.predicted_obs;
        self.belief.mean.copy_from(&self.step.predicted_mean);
        self.belief
            .mean
            .gemv(1.0, &self.step.gain, &innovation, 1.0);
        self.belief.cov.copy_from(&self.step.cov);
        if !self.belief.is_finite() {
            return Err(EstimatorError::NonFinite);
        }
        if self.belief.cov.clone().cholesky().is_none() {
            return Err(EstimatorError::CovarianceNotPositiveDefinite);
        }
        Ok(())
    }
}
