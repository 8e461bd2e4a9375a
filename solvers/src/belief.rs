//! The Gaussian belief `b = N(μ, Σ)` over the joint state `s = [x, θ]` (paper eq. for `b(s)`),
//! and the scores read off it (docs/spec.md §5).

use domains::Gaussian;
use nalgebra::{DMatrix, DMatrixView, DVector, DVectorView};
use std::f64::consts::PI;
use thiserror::Error;

/// A belief `b = N(μ, Σ)` over `s = [x, θ]`; the first `nx` entries are the plant state.
#[derive(Debug, Clone, PartialEq)]
pub struct Belief {
    /// `μ = [μx, μθ]`, the joint mean (length `n = nx + nθ`).
    pub mean: DVector<f64>,
    /// `Σ`, the joint covariance (n×n).
    pub cov: DMatrix<f64>,
    nx: usize,
    /// `L` with `Σ = L Lᵀ`, lower triangular, when the estimator keeps one (the square-root
    /// EKF); definiteness and the density are then read off `L`, which rounding cannot make
    /// indefinite, rather than off the rounded product `Σ`.
    pub(crate) factor: Option<DMatrix<f64>>,
}

/// Why a score cannot be read off a belief.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum BeliefError {
    /// `Σθθ` has no Cholesky factor, so `N(θ; μθ, Σθθ)` has no density.
    #[error("Σθθ is not positive definite")]
    ParameterCovarianceNotPositiveDefinite,
}

impl Belief {
    /// The belief `N(mean, cov)` whose first `nx` entries are the plant state.
    pub fn new(mean: DVector<f64>, cov: DMatrix<f64>, nx: usize) -> Self {
        Self {
            mean,
            cov,
            nx,
            factor: None,
        }
    }

    /// This belief with the lower-triangular `factor`, `Σ = factor factorᵀ`, kept beside `Σ`.
    pub(crate) fn with_factor(mut self, factor: DMatrix<f64>) -> Self {
        self.factor = Some(factor);
        self
    }

    /// `L` with `Σ = L Lᵀ`, lower triangular, if the estimator keeps it.
    pub fn covariance_factor(&self) -> Option<&DMatrix<f64>> {
        self.factor.as_ref()
    }

    /// Whether `Σ` is positive definite on the components it is uncertain about (docs/spec.md
    /// §1's failure test; see [`is_positive_definite`]). With a factor `L`, whether `L` is
    /// finite with a non-zero diagonal on those components: then `L Lᵀ` is, whatever rounding
    /// did to the product.
    pub fn is_positive_definite(&self) -> bool {
        match &self.factor {
            Some(l) => {
                let n = l.ncols();
                let known = |i: usize| l.row(i).iter().all(|v| *v == 0.0);
                let triangular_row = |i: usize| (i + 1..n).all(|j| l[(i, j)] == 0.0);
                l.iter().all(|v| v.is_finite())
                    && (0..n).all(|i| known(i) || (l[(i, i)] != 0.0 && triangular_row(i)))
            }
            None => is_positive_definite(&self.cov),
        }
    }

    /// The belief equal to a plant's prior, where every episode starts (docs/spec.md §1).
    pub fn from_prior(prior: &Gaussian, nx: usize) -> Self {
        Self::new(prior.mean.clone(), prior.cov.clone(), nx)
    }

    /// This belief with θ known exactly: `μθ = theta`, and the rows and columns of θ in `Σ`
    /// zero, so `Σθθ = 0` and θ is uncorrelated with `x`; the state part is kept. The oracle's
    /// belief (docs/spec.md §4 "Oracle"): an EKF started from it keeps θ exact.
    pub fn knowing_theta(mut self, theta: &[f64]) -> Self {
        let nx = self.nx;
        self.mean.rows_mut(nx, self.ntheta()).copy_from_slice(theta);
        let n = self.mean.len();
        self.cov.view_mut((nx, 0), (n - nx, n)).fill(0.0);
        self.cov.view_mut((0, nx), (n, n - nx)).fill(0.0);
        self.factor = None;
        self
    }

    /// Whether θ is known exactly: `Σθθ` and the cross-covariance of θ with `x` are zero (see
    /// [`Self::knowing_theta`]); there are then no θ metrics to score.
    pub fn knows_theta(&self) -> bool {
        let nx = self.nx;
        self.ntheta() > 0
            && self
                .cov
                .columns(nx, self.ntheta())
                .iter()
                .all(|v| *v == 0.0)
    }

    /// `nx`, the size of the plant state.
    pub fn nx(&self) -> usize {
        self.nx
    }

    /// `nθ`, the number of unknown parameters.
    pub fn ntheta(&self) -> usize {
        self.mean.len() - self.nx
    }

    /// `μx`, the mean of the plant state.
    pub fn state_mean(&self) -> DVectorView<'_, f64> {
        self.mean.rows(0, self.nx)
    }

    /// `μθ`, the mean of the parameters.
    pub fn theta_mean(&self) -> DVectorView<'_, f64> {
        self.mean.rows(self.nx, self.ntheta())
    }

    /// `Σθθ`, the parameters' block of `Σ` (nθ×nθ).
    pub fn theta_cov(&self) -> DMatrixView<'_, f64> {
        let nt = self.ntheta();
        self.cov.view((self.nx, self.nx), (nt, nt))
    }

    /// `tr(Σθθ)`.
    pub fn theta_trace(&self) -> f64 {
        self.theta_cov().trace()
    }

    /// `log N(θ_true; μθ, Σθθ)`, the full multivariate density (docs/spec.md §5).
    pub fn theta_log_density(&self, theta_true: &[f64]) -> Result<f64, BeliefError> {
        let l = self
            .theta_cov_factor()
            .ok_or(BeliefError::ParameterCovarianceNotPositiveDefinite)?;
        let error = DVector::from_column_slice(theta_true) - self.theta_mean();
        let whitened = l
            .solve_lower_triangular(&error)
            .expect("Cholesky factor is invertible");
        let log_det: f64 = l.diagonal().iter().map(|d| 2.0 * d.abs().ln()).sum();
        let k = theta_true.len() as f64;
        Ok(-0.5 * (whitened.norm_squared() + log_det + k * (2.0 * PI).ln()))
    }

    /// A lower-triangular `M` with `Σθθ = M Mᵀ` and a non-zero diagonal: the Cholesky factor of
    /// `Σθθ`, or with a factor `L`, `Rᵀ` of the QR factorisation of `Lθᵀ` (`Lθ` the θ rows of
    /// `L`), so that `Σθθ = Lθ Lθᵀ = Rᵀ R` is never formed.
    fn theta_cov_factor(&self) -> Option<DMatrix<f64>> {
        let l = match &self.factor {
            Some(factor) => {
                let rows = factor.rows(self.nx, self.ntheta()).transpose();
                nalgebra::QR::new(rows).unpack_r().transpose()
            }
            None => self.theta_cov().into_owned().cholesky()?.unpack(),
        };
        let invertible = l.diagonal().iter().all(|d| *d != 0.0 && d.is_finite());
        invertible.then_some(l)
    }

    /// Whether every entry of `μ` and `Σ` is finite.
    pub fn is_finite(&self) -> bool {
        self.mean
            .iter()
            .chain(self.cov.iter())
            .all(|v| v.is_finite())
    }
}

/// The components a covariance is uncertain about: those whose row is not exactly zero. A zero
/// row and column is a component the belief knows exactly, as the oracle knows θ (docs/spec.md
/// §4 "Oracle"); the EKF keeps it exact, since every product with it is zero.
pub(crate) fn uncertain_components(cov: &DMatrix<f64>) -> Vec<usize> {
    (0..cov.nrows())
        .filter(|&i| cov.row(i).iter().any(|v| *v != 0.0))
        .collect()
}

/// Whether `cov` is positive definite on the components it is uncertain about (all of them,
/// unless some are known exactly); the EKF's and the harness's test of a belief (docs/spec.md §1).
pub fn is_positive_definite(cov: &DMatrix<f64>) -> bool {
    let uncertain = uncertain_components(cov);
    if uncertain.len() == cov.nrows() {
        cov.clone().cholesky().is_some()
    } else {
        cov.select_rows(&uncertain)
            .select_columns(&uncertain)
            .cholesky()
            .is_some()
    }
}
