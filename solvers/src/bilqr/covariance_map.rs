//! The covariance block of `Ã`, `Dσ = ∂vech(Σ')/∂vech(Σ)`, is the map `Σ ↦ G Σ Gᵀ` on vech
//! vectors (`G = (I − K C) A`). At large joint sizes the backward pass's `V_·Σ Dσ` goes through
//! `G` instead of the m×m block. With `W` the symmetric matrix of a vech row `w`
//! (`W_ii = w_ii`, `W_ij = W_ji = w_ij / 2`) and `R = Gᵀ W G`, `(w Dσ)_kl = R_kl + R_lk` for
//! `k < l` and `R_kk` on the diagonal: `2n³` multiply-adds a row against `m² ≈ n⁴/4`, the same
//! mathematics with other rounding.

use faer::linalg::matmul::triangular::BlockStructure::Rectangular;
use faer::{MatMut, MatRef};
use nalgebra::DMatrix;

use super::{BeliefStep, VechLayout};
use crate::dense::{set_block_product, view};

/// Rows per batch: the products stay tall, the batch's tensors stay in cache.
const CHUNK: usize = 64;

/// Workspace for `w ↦ w Dσ` on the rows of a matrix, at one joint size `n`.
pub struct CovarianceMapProduct {
    g: DMatrix<f64>,
    /// A batch of `c` rows as the c×n×n tensor `W[ρ, i, j]`, then `R`.
    tensor: Vec<f64>,
    /// `(W G)[ρ, i, l]`.
    half_mapped: Vec<f64>,
}

impl CovarianceMapProduct {
    pub fn new(n: usize) -> Self {
        Self {
            g: DMatrix::zeros(n, n),
            tensor: vec![0.0; CHUNK * n * n],
            half_mapped: vec![0.0; CHUNK * n * n],
        }
    }

    /// `out = source · Dσ`, both with m columns in `layout`'s order, `Dσ` of the belief
    /// transition `step`.
    pub fn apply(
        &mut self,
        layout: &VechLayout,
        step: &BeliefStep,
        source: MatRef<'_, f64>,
        mut out: MatMut<'_, f64>,
    ) {
        step.covariance_map(&mut self.g);
        let n = self.g.nrows();
        debug_assert_eq!(source.ncols(), layout.len());
        debug_assert_eq!(source.shape(), out.shape());
        for first in (0..source.nrows()).step_by(CHUNK) {
            let c = CHUNK.min(source.nrows() - first);
            let (tensor, half_mapped) = (
                &mut self.tensor[..c * n * n],
                &mut self.half_mapped[..c * n * n],
            );
            // Element (ρ, i, j) at ρ + c (i + n j): a c×n block per j, or one (c n)×n matrix.
            for (p, &(i, j)) in layout.pairs().iter().enumerate() {
                let rows = source.col(p).subrows(first, c);
                let scale = if i == j { 1.0 } else { 0.5 };
                for (rho, v) in rows.iter().enumerate() {
                    let half = scale * v;
                    tensor[rho + c * (i + n * j)] = half;
                    tensor[rho + c * (j + n * i)] = half;
                }
            }
            let g = view(&self.g);
            set_block_product(
                MatMut::from_column_major_slice_mut(half_mapped, c * n, n),
                Rectangular,
                MatRef::from_column_major_slice(tensor, c * n, n),
                g,
            );
            // R[ρ, k, l] = Σ_i (W G)[ρ, i, l] G[i, k]: one c×n product per l.
            let blocks = half_mapped
                .chunks_exact(c * n)
                .zip(tensor.chunks_exact_mut(c * n));
            for (source_block, out_block) in blocks {
                set_block_product(
                    MatMut::from_column_major_slice_mut(out_block, c, n),
                    Rectangular,
                    MatRef::from_column_major_slice(source_block, c, n),
                    g,
                );
            }
            for (p, &(k, l)) in layout.pairs().iter().enumerate() {
                let column = out.as_mut().col_mut(p).subrows_mut(first, c);
                let at = |rho: usize, i: usize, j: usize| tensor[rho + c * (i + n * j)];
                if k == l {
                    for (rho, value) in column.iter_mut().enumerate() {
                        *value = at(rho, k, k);
                    }
                } else {
                    for (rho, value) in column.iter_mut().enumerate() {
                        *value = at(rho, k, l) + at(rho, l, k);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use domains::{Domain, Observability, build_plant};
    use nalgebra::DVector;

    use super::*;
    use crate::Belief;
    use crate::bilqr::BeliefDynamics;
    use crate::dense::view_mut;

    /// Against `V_·Σ Ã_ΣΣ` with the `Ã` that `linearize` fills, on the aircraft (n = 12) at its
    /// prior, for more rows than one batch.
    #[test]
    fn multiplies_by_the_covariance_block_of_the_belief_jacobian() {
        let plant = build_plant(Domain::Aircraft, Observability::Full).unwrap();
        let spec = plant.spec();
        let n = spec.dims.n();
        let mut dynamics = BeliefDynamics::new(plant.as_ref());
        let (nb, m) = (dynamics.belief_len(), dynamics.layout().len());
        let prior = Belief::from_prior(&spec.prior, spec.dims.nx);
        let mut b = DVector::zeros(nb);
        b.rows_mut(0, n).copy_from(&prior.mean);
        dynamics
            .layout()
            .pack(&prior.cov, &mut b.as_mut_slice()[n..]);
        let a = [0.7, -1.3];
        let (mut step, mut next) = (BeliefStep::new(plant.as_ref()), DVector::zeros(nb));
        dynamics
            .step(plant.as_ref(), &mut step, &b, &a, &mut next)
            .unwrap();
        let (mut a_tilde, mut b_tilde) = (DMatrix::zeros(nb, nb), DMatrix::zeros(nb, 2));
        dynamics.linearize(plant.as_ref(), &mut step, &mut a_tilde, &mut b_tilde);

        let rows = CHUNK + 5;
        let source = DMatrix::from_fn(rows, m, |r, p| ((p * 7 + r * 3) % 11) as f64 - 5.0);
        let expected = &source * a_tilde.view((n, n), (m, m));
        let mut map = CovarianceMapProduct::new(n);
        let mut out = DMatrix::zeros(rows, m);
        map.apply(dynamics.layout(), &step, view(&source), view_mut(&mut out));
        let error = (&out - &expected).amax();
        assert!(error <= 1e-12 * expected.amax(), "error {error}");
    }
}
