//! The joint EKF over `s = [x, θ]` in square-root form (docs/spec.md §4 "EKF"): the same model,
//! noise and linearisation points as [`crate::Ekf`], but it keeps a factor `L` with `Σ = L Lᵀ`
//! and never forms a covariance that could lose definiteness. Each step triangularises a
//! pre-array by Householder QR (nalgebra's `QR`, which reflects every column, however small):
//!
//! - predict: `[A L, G]ᵀ = Q R` gives `Lp = Rᵀ` with `Lp Lpᵀ = A Σ Aᵀ + W` (`W = G Gᵀ`);
//! - update: `[[F, C Lp], [0, Lp]]ᵀ = Q R` (`V = F Fᵀ`) gives
//!   `Rᵀ = [[S½, 0], [K̄, L⁺]]` with `S = S½ S½ᵀ = C Σp Cᵀ + V`, the gain `K = K̄ S½⁻¹` and the
//!   posterior factor `L⁺`, `L⁺ L⁺ᵀ = Σp − K S Kᵀ`, the Joseph form's posterior in exact
//!   arithmetic.
//!
//! The belief keeps `L` ([`Belief::covariance_factor`]), and its `Σ` is `L Lᵀ`, formed for the
//! planner; definiteness and the density are read off `L`. A row of `L` that is zero (a
//! component known exactly, the oracle's θ) stays exactly zero through both steps.

use std::sync::Arc;

use domains::Plant;
use nalgebra::{DMatrix, DVector, QR};

use crate::belief::Belief;
use crate::dense::{copy_block, set_product, transpose_into, view};
use crate::ekf::{CovarianceStep, Estimator, EstimatorError, symmetrise};

/// The square-root joint EKF estimator.
pub struct SquareRootEkf {
    plant: Arc<dyn Plant>,
    belief: Belief,
    /// `A`, `B` and `μp` at each step; its covariance buffers are not used.
    model: CovarianceStep,
    /// `Gᵀ` and `Fᵀ`, transposed square roots of `W` and `V`.
    process_root_t: DMatrix<f64>,
    observation_root_t: DMatrix<f64>,
    /// `[A L, G]ᵀ` (2n×n) and `[[F, C Lp], [0, Lp]]ᵀ` ((ny+n)×(ny+n)).
    predict_array: DMatrix<f64>,
    update_array: DMatrix<f64>,
    /// `Lp`, `A L`, `C Lp` and its transpose.
    predicted_factor: DMatrix<f64>,
    n_n: DMatrix<f64>,
    ny_n: DMatrix<f64>,
    n_ny: DMatrix<f64>,
    predicted_obs: DVector<f64>,
    innovation: DVector<f64>,
}

impl SquareRootEkf {
    /// A square-root EKF on `plant` that starts from the belief `prior`.
    pub fn new(plant: Arc<dyn Plant>, prior: Belief) -> Self {
        let spec = plant.spec();
        let (n, ny) = (spec.dims.n(), spec.dims.ny);
        let model = CovarianceStep::new(plant.as_ref());
        let prior_factor = square_root(&prior.cov);
        Self {
            process_root_t: square_root(&model.w).transpose(),
            observation_root_t: square_root(&model.v).transpose(),
            predict_array: DMatrix::zeros(2 * n, n),
            update_array: DMatrix::zeros(ny + n, ny + n),
            predicted_factor: DMatrix::zeros(n, n),
            n_n: DMatrix::zeros(n, n),
            ny_n: DMatrix::zeros(ny, n),
            n_ny: DMatrix::zeros(n, ny),
            predicted_obs: DVector::zeros(ny),
            innovation: DVector::zeros(ny),
            model,
            belief: prior.with_factor(prior_factor),
            plant,
        }
    }

    /// `L`, the factor of the current covariance: `Σ = L Lᵀ`.
    fn factor(&self) -> &DMatrix<f64> {
        self.belief.factor.as_ref().expect("kept from the start")
    }

    /// `Lp` with `Lp Lpᵀ = A L Lᵀ Aᵀ + G Gᵀ`, after `predict_mean`.
    fn predict_factor(&mut self) {
        let n = self.n_n.nrows();
        let factor = self.belief.factor.as_ref().expect("kept from the start");
        set_product(&mut self.n_n, 1.0, view(&self.model.a), view(factor));
        transpose_into_block(&mut self.predict_array, (0, 0), &self.n_n);
        copy_block(&mut self.predict_array, (n, 0), &self.process_root_t);
        let r = upper_factor(&self.predict_array);
        transpose_into(&mut self.predicted_factor, &r);
        domains::perturb::ulp_all(
            domains::perturb::Point::PredictedCovariance,
            self.predicted_factor.as_mut_slice(),
        );
    }

    /// The post-array's `R = [[S½ᵀ, K̄ᵀ], [0, L⁺ᵀ]]` into `update_array` and `L⁺` into `factor`,
    /// with `C` at the predicted mean.
    fn update_factor(&mut self) {
        let ny = self.innovation.len();
        self.model.observation_jacobian(self.plant.as_ref());
        set_product(
            &mut self.ny_n,
            1.0,
            view(&self.model.c),
            view(&self.predicted_factor),
        );
        self.update_array.fill(0.0);
        copy_block(&mut self.update_array, (0, 0), &self.observation_root_t);
        transpose_into(&mut self.n_ny, &self.ny_n);
        copy_block(&mut self.update_array, (ny, 0), &self.n_ny);
        transpose_into_block(&mut self.update_array, (ny, ny), &self.predicted_factor);
        let r = upper_factor(&self.update_array);
        self.update_array.copy_from(&r);
        let n = self.n_n.nrows();
        let factor = self.belief.factor.as_mut().expect("kept from the start");
        factor.tr_copy_from(&r.view((ny, ny), (n, n)));
    }
}

impl Estimator for SquareRootEkf {
    fn belief(&self) -> &Belief {
        &self.belief
    }

    fn update(
        &mut self,
        action: &DVector<f64>,
        observation: &DVector<f64>,
    ) -> Result<(), EstimatorError> {
        let (nx, ny) = (self.belief.nx(), self.innovation.len());
        self.model.predict_mean(
            self.plant.as_ref(),
            self.belief.mean.as_slice(),
            action.as_slice(),
        );
        self.predict_factor();
        let finite = |m: &DMatrix<f64>| m.iter().all(|v| v.is_finite());
        if !finite(&self.predicted_factor)
            || !self.model.predicted_mean.iter().all(|v| v.is_finite())
        {
            return Err(EstimatorError::NonFinite);
        }
        self.update_factor();
        // μ⁺ = μp + K̄ S½⁻¹ (o − g(μp)); `R`'s leading block is S½ᵀ, upper triangular.
        self.plant.observe(
            &self.model.predicted_mean.as_slice()[..nx],
            self.predicted_obs.as_mut_slice(),
        );
        self.innovation.copy_from(observation);
        self.innovation -= &self.predicted_obs;
        let r = &self.update_array;
        if (0..ny).any(|i| r[(i, i)] == 0.0 || !r[(i, i)].is_finite()) {
            return Err(EstimatorError::InnovationNotPositiveDefinite);
        }
        let solved = r
            .view((0, 0), (ny, ny))
            .tr_solve_upper_triangular_mut(&mut self.innovation);
        debug_assert!(solved, "S½ has a non-zero diagonal");
        self.belief.mean.copy_from(&self.model.predicted_mean);
        self.belief.mean.gemv_tr(
            1.0,
            &r.view((0, ny), (ny, self.n_n.nrows())),
            &self.innovation,
            1.0,
        );
        let factor = self.belief.factor.as_ref().expect("kept from the start");
        set_product(
            &mut self.belief.cov,
            1.0,
            view(factor),
            view(factor).transpose(),
        );
        symmetrise(&mut self.belief.cov);
        if self.belief.is_finite() && self.factor().iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(EstimatorError::NonFinite)
        }
    }
}

/// `out`'s block at `(row, col)` = `srcᵀ`.
fn transpose_into_block(out: &mut DMatrix<f64>, (row, col): (usize, usize), src: &DMatrix<f64>) {
    out.view_mut((row, col), (src.ncols(), src.nrows()))
        .tr_copy_from(src);
}

/// `R` of the QR factorisation of a tall `array` (m×n, m ≥ n): upper triangular with a
/// non-negative diagonal and `Rᵀ R = arrayᵀ array`. It allocates `R`, once per filter step.
fn upper_factor(array: &DMatrix<f64>) -> DMatrix<f64> {
    QR::new(array.clone()).unpack_r()
}

/// A lower-triangular square root `M = G Gᵀ` of a positive semi-definite matrix: the Cholesky
/// factor of the components with a non-zero row, zero rows and columns for the others (a
/// component known exactly, or noise-free); triangularised from the eigenvalue square root if
/// that has no Cholesky factor.
pub(crate) fn square_root(m: &DMatrix<f64>) -> DMatrix<f64> {
    let n = m.nrows();
    let uncertain: Vec<usize> = (0..n)
        .filter(|&i| m.row(i).iter().any(|v| *v != 0.0))
        .collect();
    let block = m.select_rows(&uncertain).select_columns(&uncertain);
    let mut root = DMatrix::zeros(n, n);
    if let Some(chol) = block.clone().cholesky() {
        let l = chol.l();
        for (bj, &j) in uncertain.iter().enumerate() {
            for (bi, &i) in uncertain.iter().enumerate() {
                root[(i, j)] = l[(bi, bj)];
            }
        }
    } else {
        let eigen = m.clone().symmetric_eigen();
        let roots = eigen.eigenvalues.map(|v| v.max(0.0).sqrt());
        let symmetric_root = &eigen.eigenvectors * DMatrix::from_diagonal(&roots);
        root = upper_factor(&symmetric_root.transpose()).transpose();
    }
    root
}
