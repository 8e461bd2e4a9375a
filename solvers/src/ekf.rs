//! The joint EKF over `s = [x, θ]` (docs/spec.md §4 "EKF"): predict with `A = ∂f̄/∂s` at the
//! current mean, update with `C = ∂g/∂s` at the predicted mean, Joseph-form covariance,
//! symmetrised.
//! `CovarianceStep` is shared with BiLQR's belief dynamics, which runs the same step with the
//! maximum-likelihood observation (paper eq. for `Σ_{t+1}`).

use std::sync::Arc;

use domains::Plant;
use nalgebra::{Cholesky, DMatrix, DVector, Dyn};
use thiserror::Error;

use crate::belief::{Belief, is_positive_definite, uncertain_components};
use crate::dense::{add_product, copy_block, set_identity, set_product, transpose_into, view};

/// What can go wrong in one filter step; the harness records it as the seed's typed failure.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum EstimatorError {
    /// The innovation covariance `S = C Σp Cᵀ + V` has no Cholesky factor.
    #[error("innovation covariance S is not positive definite")]
    InnovationNotPositiveDefinite,
    /// The mean or the covariance has an entry that is not finite.
    #[error("the belief became non-finite")]
    NonFinite,
    /// `Σp` or `Σ` lost positive definiteness and [`repair_positive_definite`] could not
    /// restore it.
    #[error("the covariance is no longer positive definite")]
    CovarianceNotPositiveDefinite,
}

/// An estimator keeps a belief and folds in each (action, observation) pair (docs/spec.md §1).
pub trait Estimator: Send {
    /// The current belief `b = N(μ, Σ)`.
    fn belief(&self) -> &Belief;

    /// `action` was applied to the plant, then `observation` was drawn from the next state.
    fn update(
        &mut self,
        action: &DVector<f64>,
        observation: &DVector<f64>,
    ) -> Result<(), EstimatorError>;

    /// How many updates had to repair a covariance that rounding left indefinite (see
    /// [`repair_positive_definite`]); reported beside the metrics, never hidden.
    fn covariance_repairs(&self) -> usize {
        0
    }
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
    /// `V`, the observation-noise covariance (ny×ny).
    pub v: DMatrix<f64>,
    /// `μp = f̄(μ, a)`, the predicted joint mean.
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
    /// Buffers sized for `plant`, holding its `W` and `V`; the θ block of `A` is the identity
    /// (`θ' = θ`).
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
        copy_block(&mut self.a, (0, 0), &self.fx);
        copy_block(&mut self.a, (0, nx), &self.ftheta);
        copy_block(&mut self.b, (0, 0), &self.fa);
    }

    /// `Σp = A Σ Aᵀ + W`, after `predict_mean`.
    pub fn predict_cov(&mut self, cov: &DMatrix<f64>) {
        set_product(&mut self.nn, 1.0, view(&self.a), view(cov));
        copy_block(&mut self.predicted_cov, (0, 0), &self.w);
        add_product(
            &mut self.predicted_cov,
            1.0,
            view(&self.nn),
            view(&self.a).transpose(),
        );
        domains::perturb::ulp_all(
            domains::perturb::Point::PredictedCovariance,
            self.predicted_cov.as_mut_slice(),
        );
    }

    /// `C = [∂g/∂x, 0]` at the predicted mean, after `predict_mean`.
    pub fn observation_jacobian(&mut self, plant: &dyn Plant) {
        plant.observation_jacobian(&self.predicted_mean.as_slice()[..self.nx], &mut self.gx);
        copy_block(&mut self.c, (0, 0), &self.gx);
    }

    /// Gain and Joseph-form posterior covariance with `C` at the predicted mean.
    pub fn update_cov(&mut self, plant: &dyn Plant) -> Result<(), EstimatorError> {
        self.observation_jacobian(plant);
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
        copy_block(&mut s, (0, 0), &self.v);
        add_product(&mut s, 1.0, view(&self.c), view(&self.n_ny));
        let Some(chol) = Cholesky::new(s) else {
            // The buffer went with the failed factorisation; failures may allocate.
            let ny = self.v.nrows();
            self.innovation_chol = Some(Cholesky::pack_dirty(DMatrix::zeros(ny, ny)));
            return Err(EstimatorError::InnovationNotPositiveDefinite);
        };
        transpose_into(&mut self.gain_t, &self.n_ny);
        chol.solve_mut(&mut self.gain_t);
        self.innovation_chol = Some(chol);
        transpose_into(&mut self.gain, &self.gain_t);
        // Σ' = (I − K C) Σp (I − K C)ᵀ + K V Kᵀ
        set_identity(&mut self.gain_complement);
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
        if self.cov.as_slice().iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(EstimatorError::NonFinite)
        }
    }
}

/// `M ← (M + Mᵀ)/2` in place.
pub(crate) fn symmetrise(m: &mut DMatrix<f64>) {
    let n = m.nrows();
    let m = m.as_mut_slice();
    for j in 0..n {
        for i in 0..j {
            let avg = 0.5 * (m[j * n + i] + m[i * n + j]);
            m[j * n + i] = avg;
            m[i * n + j] = avg;
        }
    }
}

/// The joint EKF estimator.
pub struct Ekf {
    plant: Arc<dyn Plant>,
    belief: Belief,
    step: CovarianceStep,
    predicted_obs: DVector<f64>,
    repairs: usize,
}

impl Ekf {
    /// An EKF on `plant` that starts from the belief `prior`.
    pub fn new(plant: Arc<dyn Plant>, prior: Belief) -> Self {
        let step = CovarianceStep::new(plant.as_ref());
        let ny = plant.spec().dims.ny;
        Self {
            plant,
            belief: prior,
            step,
            predicted_obs: DVector::zeros(ny),
            repairs: 0,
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
        if !is_positive_definite(&self.step.predicted_cov) {
            if !repair_positive_definite(&mut self.step.predicted_cov) {
                return Err(EstimatorError::CovarianceNotPositiveDefinite);
            }
            self.repairs += 1;
        }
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
        if !is_positive_definite(&self.belief.cov) {
            if !repair_positive_definite(&mut self.belief.cov) {
                return Err(EstimatorError::CovarianceNotPositiveDefinite);
            }
            self.repairs += 1;
        }
        Ok(())
    }

    fn covariance_repairs(&self) -> usize {
        self.repairs
    }
}

/// Smallest eigenvalue a repaired correlation matrix keeps, relative to its unit diagonal.
const REPAIR_FLOOR: f64 = 1e-10;

/// Makes a symmetric matrix positive definite again on the components it is uncertain about
/// (see [`is_positive_definite`]) by raising the eigenvalues of their correlation matrix
/// `D^-½ Σ D^-½` to at least 1e-10; returns false if their diagonal rules that out.
///
/// Only seeds whose states have grown by many orders of magnitude need it (docs/spec.md §1 keeps
/// those in the benchmark): there the posterior correlations come within rounding of ±1 and the
/// Joseph update, exact in real arithmetic, leaves Σ indefinite in the last bits. Healthy seeds
/// never reach this code, so their numbers are untouched.
pub fn repair_positive_definite(cov: &mut DMatrix<f64>) -> bool {
    let uncertain = uncertain_components(cov);
    if uncertain.len() == cov.nrows() {
        return repair_correlation(cov);
    }
    let mut block = cov.select_rows(&uncertain).select_columns(&uncertain);
    if !repair_correlation(&mut block) {
        return false;
    }
    for (bj, &j) in uncertain.iter().enumerate() {
        for (bi, &i) in uncertain.iter().enumerate() {
            cov[(i, j)] = block[(bi, bj)];
        }
    }
    true
}

/// [`repair_positive_definite`] on a matrix that is uncertain about every component.
fn repair_correlation(cov: &mut DMatrix<f64>) -> bool {
    let scale = cov.diagonal().map(f64::sqrt);
    if !scale.iter().all(|s| s.is_finite() && *s > 0.0) {
        return false;
    }
    let n = cov.nrows();
    let correlation = DMatrix::from_fn(n, n, |i, j| cov[(i, j)] / (scale[i] * scale[j]));
    let eigen = correlation.symmetric_eigen();
    let floored = eigen.eigenvalues.map(|v| v.max(REPAIR_FLOOR));
    let repaired =
        &eigen.eigenvectors * DMatrix::from_diagonal(&floored) * eigen.eigenvectors.transpose();
    for j in 0..n {
        for i in 0..n {
            cov[(i, j)] = repaired[(i, j)] * scale[i] * scale[j];
        }
    }
    symmetrise(cov);
    cov.iter().all(|v| v.is_finite()) && cov.clone().cholesky().is_some()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repair_makes_a_rounding_indefinite_covariance_positive_definite_and_keeps_its_scale() {
        // Two states correlated to within rounding of 1, scaled far apart, with the last bits
        // pushed negative: the shape an exploding state leaves in the Joseph update.
        let (big, small) = (1e8_f64, 1e-6_f64);
        let mut cov =
            DMatrix::from_row_slice(2, 2, &[big * big, big * small, big * small, small * small]);
        cov[(1, 1)] *= 1.0 - 1e-15;
        assert!(cov.clone().cholesky().is_none());
        let before = cov.clone();
        assert!(repair_positive_definite(&mut cov));
        assert!(cov.clone().cholesky().is_some());
        for (r, b) in cov.iter().zip(before.iter()) {
            assert!((r - b).abs() <= 1e-9 * b.abs(), "{r} vs {b}");
        }
    }

    #[test]
    fn a_component_known_exactly_is_left_out_of_the_definiteness_test_and_the_repair() {
        // State 0 uncertain, state 1 known exactly (row and column zero), as the oracle's θ.
        let mut cov = DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 0.0]);
        assert!(cov.clone().cholesky().is_none());
        assert!(is_positive_definite(&cov));
        cov[(0, 0)] = -1e-300;
        assert!(!is_positive_definite(&cov));
        // A zero diagonal entry with a non-zero row is not a known component.
        let coupled = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.5, 0.0]);
        assert!(!is_positive_definite(&coupled));
        let (big, small) = (1e8_f64, 1e-6_f64);
        let mut three = DMatrix::zeros(3, 3);
        three[(0, 0)] = big * big;
        three[(0, 2)] = big * small;
        three[(2, 0)] = big * small;
        three[(2, 2)] = small * small * (1.0 - 1e-15);
        assert!(!is_positive_definite(&three));
        assert!(repair_positive_definite(&mut three));
        assert!(is_positive_definite(&three));
        assert_eq!(
            three
                .row(1)
                .iter()
                .chain(three.column(1).iter())
                .filter(|v| **v != 0.0)
                .count(),
            0
        );
    }

    #[test]
    fn repair_refuses_a_covariance_without_a_positive_diagonal() {
        let mut cov = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        assert!(!repair_positive_definite(&mut cov));
    }
}
