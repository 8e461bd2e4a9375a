//! Bayesian regression of θ from consecutive observed states (docs/spec.md §4 "Regression",
//! §6.6), for full observation `g(x) = x`. The state part of the belief is the latest
//! observation with covariance `V`; the θ part is the regression posterior with the EKF's prior
//! on θ.
//!
//! **Model.** Each step gives the residual `eₜ = oₜ₊₁ − f(x̂ₜ, aₜ, θ)` of the exact Euler
//! dynamics, where `x̂ₜ` is the previous observation (the prior mean `μx₀` at the first step).
//! With `oₜ = xₜ + vₜ` and `x̂₀ = x₀ + v₀`, `v₀ ~ N(0, Σ₀ₓₓ)`, to first order in the observation
//! noise `eₜ = wₜ + vₜ₊₁ − Jₜ vₜ` with `Jₜ = ∂f/∂x`. So the residuals are Gaussian with
//! `Cov eₜ = W_x + V + Jₜ Pₜ Jₜᵀ` (`P₀ = Σ₀ₓₓ`, `Pₜ = V` after) and, because `vₜ` is shared by
//! consecutive residuals, `Cov(eₜ₋₁, eₜ) = −V Jₜᵀ`: the stacked covariance is block tridiagonal.
//! We whiten it exactly in innovations form, a Kalman filter on the observation error: with
//! `v̂ₜ = E[vₜ | ε<ₜ]` and `Πₜ = Cov(vₜ | ε<ₜ)` (`v̂₀ = 0`, `Π₀ = P₀`), the innovation
//! `εₜ = eₜ + Jₜ v̂ₜ` has `Sₜ = W_x + V + Jₜ Πₜ Jₜᵀ`, and `v̂ₜ₊₁ = V Sₜ⁻¹ εₜ`,
//! `Πₜ₊₁ = V − V Sₜ⁻¹ V`. This equals the block Cholesky whitening in exact arithmetic, but `Sₜ`
//! is a sum of positive terms, so it stays positive definite when the states grow large.
//!
//! **Linear in θ.** Write `f(x, a, θ) ≈ f(x, a, θ̂) + F_θ (θ − θ̂)` at the current posterior mean
//! `θ̂`, so `yₜ = oₜ₊₁ − f(x̂ₜ, aₜ, θ̂) + F_θ θ̂ = F_θ θ + eₜ`, and update the information form
//! `Λ ← Λ + ε_Φᵀ Sₜ⁻¹ ε_Φ`, `η ← η + ε_Φᵀ Sₜ⁻¹ ε_y`, where `εₜ = ε_y − ε_Φ θ` (docs/spec.md §4:
//! `Σθθ = Λ⁻¹ = (Σ₀⁻¹ + Σ Φᵀ R⁻¹ Φ)⁻¹`). For plants affine in θ (the aircraft's `θ_A x₀ + θ_B a₀`, the
//! linear plant) this is exact, and on a linear-Gaussian plant the posterior equals the Kalman
//! filter's marginal on θ. `Jₜ` is evaluated at `θ̂`, the one plug-in of the aircraft.
//!
//! **The cart-pole.** Multiplying the velocity rows by `h = m_c + m_p sin²ψ` makes Euler exactly
//! linear in `m_p`: with `Δṗ = ṗ' − ṗ`, `Δψ̇ = ψ̇' − ψ̇`, `s = sin ψ`, `c = cos ψ`,
//! `m_c Δṗ − δt a = m_p (δt s (L ψ̇² + g c) − s² Δṗ)` and
//! `−(m_c L Δψ̇ + δt (m_c g s + a c)) = m_p (s² L Δψ̇ + δt s (g + L ψ̇² c))`, with residuals
//! `h w₂` and `−h L w₃`. But that regressor contains the observed increments, which carry the
//! process noise: `E[Φ e] = −s² h W₂₂ ≠ 0`, an errors-in-variables bias towards small `m_p` that
//! `W₂₂ = 0.5` makes larger than the signal (`(δt a / h)²` is about 0.04). Dividing the exact
//! relation by `h(θ)` gives back `ṗ' − f₂(x, a, θ)`, so the likelihood above is the exact
//! relation's, and its Gauss–Newton regressor `F_θ = δt ∂p̈/∂m_p` is noise-free. We therefore
//! linearise the exact Euler dynamics in `m_p` at `θ̂`, one Gauss–Newton step per datum; no
//! approximate model is involved.
//!
//! Regression assumes constant θ: `W_θ` is not used.

use std::sync::Arc;

use domains::Plant;
use nalgebra::{Cholesky, DMatrix, DVector, Dyn};
use thiserror::Error;

use crate::ekf::symmetrise;
use crate::{Belief, Estimator, EstimatorError};

/// Why regression cannot run on a plant; the tables print "–".
#[derive(Debug, Error, Clone, PartialEq)]
pub enum NotApplicable {
    /// The plant does not observe its whole state.
    #[error("{plant}: regression needs full observation g(x) = x")]
    PartialObservation {
        /// The plant's name.
        plant: String,
    },
    /// The prior `Σθθ` has no Cholesky factor, so the prior information `Σθθ⁻¹` does not exist.
    #[error("{plant}: the prior Σθθ is not positive definite")]
    SingularPrior {
        /// The plant's name.
        plant: String,
    },
}

/// The Regression estimator: the regression posterior on θ, and the latest observation with
/// covariance `V` for x (docs/spec.md §4).
pub struct Regression {
    plant: Arc<dyn Plant>,
    belief: Belief,
    /// `x̂ₜ`: the previous observation, or the prior mean before the first.
    previous: DVector<f64>,
    /// `Λ = Σθθ⁻¹` and `η = Λ μθ`.
    information: DMatrix<f64>,
    information_mean: DVector<f64>,
    work: Whitening,
}

/// The innovations recursion over the residuals, with preallocated buffers.
struct Whitening {
    fx: DMatrix<f64>,
    fx_t: DMatrix<f64>,
    ftheta: DMatrix<f64>,
    fa: DMatrix<f64>,
    predicted: DVector<f64>,
    /// `Πₜ = Cov(vₜ | ε₀ … εₜ₋₁)`, the error of `x̂ₜ` given the past residuals.
    error_cov: DMatrix<f64>,
    /// `v̂ₜ = E[vₜ | ε₀ … εₜ₋₁]`, split like `ε` into its target and regressor parts.
    error_target: DVector<f64>,
    error_regressor: DMatrix<f64>,
    /// `εₜ = ε_y − ε_Φ θ`.
    innovation_target: DVector<f64>,
    innovation_regressor: DMatrix<f64>,
    /// `Sₜ⁻¹ ε_y`, `Sₜ⁻¹ ε_Φ`, `Sₜ⁻¹ V`.
    solved_target: DVector<f64>,
    solved_regressor: DMatrix<f64>,
    solved_noise: DMatrix<f64>,
    innovation_chol: Option<Cholesky<f64, Dyn>>,
    nx_nx: DMatrix<f64>,
}

impl Regression {
    /// The prior is the EKF's: its θ block is the regression prior and its state block the
    /// error covariance of `x̂₀ = μx₀`; cross-covariances are taken to be zero.
    pub fn new(plant: Arc<dyn Plant>, prior: Belief) -> Result<Self, NotApplicable> {
        let spec = plant.spec();
        let d = spec.dims;
        let name = spec.name.clone();
        if !observes_state(plant.as_ref(), prior.state_mean().as_slice()) {
            return Err(NotApplicable::PartialObservation { plant: name });
        }
        let chol = prior
            .theta_cov()
            .into_owned()
            .cholesky()
            .ok_or(NotApplicable::SingularPrior { plant: name })?;
        let information = chol.inverse();
        let information_mean = &information * prior.theta_mean();
        let nx = d.nx;
        let mut belief = prior;
        let (state_cov, theta_cov) = (
            belief.cov.view((0, 0), (nx, nx)).into_owned(),
            belief.theta_cov().into_owned(),
        );
        belief.cov.fill(0.0);
        belief.cov.view_mut((0, 0), (nx, nx)).copy_from(&state_cov);
        belief
            .cov
            .view_mut((nx, nx), (d.ntheta, d.ntheta))
            .copy_from(&theta_cov);
        Ok(Self {
            previous: belief.state_mean().into_owned(),
            information,
            information_mean,
            work: Whitening {
                fx: DMatrix::zeros(nx, nx),
                fx_t: DMatrix::zeros(nx, nx),
                ftheta: DMatrix::zeros(nx, d.ntheta),
                fa: DMatrix::zeros(nx, d.na),
                predicted: DVector::zeros(nx),
                error_cov: state_cov,
                error_target: DVector::zeros(nx),
                error_regressor: DMatrix::zeros(nx, d.ntheta),
                innovation_target: DVector::zeros(nx),
                innovation_regressor: DMatrix::zeros(nx, d.ntheta),
                solved_target: DVector::zeros(nx),
                solved_regressor: DMatrix::zeros(nx, d.ntheta),
                solved_noise: DMatrix::zeros(nx, nx),
                innovation_chol: Some(Cholesky::new_unchecked(DMatrix::zeros(nx, nx))),
                nx_nx: DMatrix::zeros(nx, nx),
            },
            belief,
            plant,
        })
    }
}

/// Whether `g(x) = x` at the prior mean, in value and Jacobian.
fn observes_state(plant: &dyn Plant, x: &[f64]) -> bool {
    let d = plant.spec().dims;
    if d.ny != d.nx {
        return false;
    }
    let mut out = vec![0.0; d.ny];
    plant.observe(x, &mut out);
    let mut gx = DMatrix::zeros(d.ny, d.nx);
    plant.observation_jacobian(x, &mut gx);
    out == x && gx == DMatrix::identity(d.nx, d.nx)
}

impl Estimator for Regression {
    fn belief(&self) -> &Belief {
        &self.belief
    }

    fn update(
        &mut self,
        action: &DVector<f64>,
        observation: &DVector<f64>,
    ) -> Result<(), EstimatorError> {
        let spec = self.plant.spec();
        let (nx, nt) = (spec.dims.nx, spec.dims.ntheta);
        let (w, v) = (&mut self.work, &spec.observation_noise);
        let theta = self.belief.theta_mean();
        let (x, a) = (self.previous.as_slice(), action.as_slice());
        self.plant
            .step(x, theta.as_slice(), a, w.predicted.as_mut_slice());
        self.plant
            .dynamics_jacobians(x, theta.as_slice(), a, &mut w.fx, &mut w.ftheta, &mut w.fa);
        w.fx_t.tr_copy_from(&w.fx);
        // ε_y = y + J v̂_y with y = o − f(x̂, a, θ̂) + F_θ θ̂; ε_Φ = F_θ + J v̂_Φ.
        w.innovation_target.copy_from(observation);
        w.innovation_target -= &w.predicted;
        w.innovation_target.gemv(1.0, &w.ftheta, &theta, 1.0);
        w.innovation_target.gemv(1.0, &w.fx, &w.error_target, 1.0);
        w.innovation_regressor.copy_from(&w.ftheta);
        w.innovation_regressor
            .gemm(1.0, &w.fx, &w.error_regressor, 1.0);
        // S = W + V + J Π Jᵀ
        let mut s = w
            .innovation_chol
            .take()
            .expect("restored after every use")
            .unpack_dirty();
        s.copy_from(&spec.process_noise);
        s += v;
        w.nx_nx.gemm(1.0, &w.fx, &w.error_cov, 0.0);
        s.gemm(1.0, &w.nx_nx, &w.fx_t, 1.0);
        symmetrise(&mut s);
        let Some(chol) = Cholesky::new(s) else {
            // The buffer went with the failed factorisation; failures may allocate.
            w.innovation_chol = Some(Cholesky::new_unchecked(DMatrix::zeros(nx, nx)));
            return Err(EstimatorError::InnovationNotPositiveDefinite);
        };
        w.solved_target.copy_from(&w.innovation_target);
        chol.solve_mut(&mut w.solved_target);
        w.solved_regressor.copy_from(&w.innovation_regressor);
        chol.solve_mut(&mut w.solved_regressor);
        w.solved_noise.copy_from(v);
        chol.solve_mut(&mut w.solved_noise);
        w.innovation_chol = Some(chol);
        self.information
            .gemm_tr(1.0, &w.innovation_regressor, &w.solved_regressor, 1.0);
        symmetrise(&mut self.information);
        domains::perturb::ulp_all(
            domains::perturb::Point::RegressionInformation,
            self.information.as_mut_slice(),
        );
        self.information_mean
            .gemv_tr(1.0, &w.innovation_regressor, &w.solved_target, 1.0);
        // The new observation's error given the residuals so far, for the next step:
        // v̂ = V S⁻¹ ε, Π = V − V S⁻¹ V.
        w.error_target
            .gemv_tr(1.0, &w.solved_noise, &w.innovation_target, 0.0);
        w.error_regressor
            .gemm_tr(1.0, &w.solved_noise, &w.innovation_regressor, 0.0);
        w.error_cov.copy_from(v);
        w.error_cov.gemm(-1.0, v, &w.solved_noise, 1.0);
        symmetrise(&mut w.error_cov);
        let posterior = self
            .information
            .clone()
            .cholesky()
            .ok_or(EstimatorError::CovarianceNotPositiveDefinite)?;
        self.belief
            .mean
            .rows_mut(nx, nt)
            .copy_from(&posterior.solve(&self.information_mean));
        self.belief
            .cov
            .view_mut((nx, nx), (nt, nt))
            .copy_from(&posterior.inverse());
        self.belief.mean.rows_mut(0, nx).copy_from(observation);
        self.belief.cov.view_mut((0, 0), (nx, nx)).copy_from(v);
        self.previous.copy_from(observation);
        if self.belief.is_finite() {
            Ok(())
        } else {
            Err(EstimatorError::NonFinite)
        }
    }
}
