//! BiLQR's backward pass, node by node from the end as in crocoddyl's `SolverDDP`: the
//! Q-function of the Gauss–Newton model, plus `F`'s second derivatives under DDP
//! (`curvature.rs`), the box-constrained gains, and the value function those gains leave (Tassa
//! et al. 2012, eq. 11; Tassa, Mansard & Todorov 2014 for the box).

use faer::linalg::matmul::triangular::BlockStructure::{Rectangular, TriangularUpper};
use nalgebra::DMatrix;

use super::Bilqr;
use super::belief_dynamics::{BeliefDynamics, BeliefStep};
use super::covariance_map::CovarianceMapProduct;
use crate::box_qp::NotPositiveDefinite;
use crate::dense::{add_product, set_block_product, set_product, transpose_into, view, view_mut};

/// The model's cost change along the step `α`: `α · linear + α² · quadratic`, with
/// `linear = Σ_t k_tᵀ Q_a` and `quadratic = Σ_t ½ k_tᵀ Q_aa k_t`.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct PredictedChange {
    pub(super) linear: f64,
    pub(super) quadratic: f64,
}

impl PredictedChange {
    /// The decrease the model predicts for step `alpha`.
    pub(super) fn decrease(&self, alpha: f64) -> f64 {
        -(alpha * self.linear + alpha * alpha * self.quadratic)
    }
}

impl Bilqr {
    /// Gains `k_t`, `K_t` of every node with Levenberg term `mu`; fails if some `Q_aa + μI` is
    /// not positive definite on the free inputs.
    pub(super) fn backward_pass(
        &mut self,
        mu: f64,
    ) -> Result<PredictedChange, NotPositiveDefinite> {
        let horizon = self.trajectories.nominal.actions.len();
        self.compute_terminal_value_function(horizon);
        let mut predicted = PredictedChange::default();
        for t in (0..horizon).rev() {
            self.compute_q_function(t);
            self.compute_gains(t, mu)?;
            let (linear, quadratic) = self.compute_value_function(t);
            predicted.linear += linear;
            predicted.quadratic += quadratic;
        }
        Ok(predicted)
    }

    /// `V_b = ℓ_b`, `V_bb = ℓ_bb` of the terminal cost at `b̄_N`.
    fn compute_terminal_value_function(&mut self, horizon: usize) {
        let (l, v) = (&self.linearisation.cost[horizon], &mut self.value);
        v.v_b.copy_from(&l.l_b);
        v.v_bb.fill(0.0);
        v.v_bb.set_diagonal(&l.l_bb);
    }

    /// `Q_b = ℓ_b + Ãᵀ V_b`, `Q_a = ℓ_a + B̃ᵀ V_b`, `Q_bb = ℓ_bb + Ãᵀ V_bb Ã`,
    /// `Q_ab = B̃ᵀ V_bb Ã`, `Q_aa = ℓ_aa + B̃ᵀ V_bb B̃` at node `t`, with `V` of node `t + 1`;
    /// while `F`'s second derivatives are in use, plus `V_b · ∂²F` in each pair.
    fn compute_q_function(&mut self, t: usize) {
        let model = &self.linearisation;
        let (a_t, b_t, l) = (&model.a_tilde[t], &model.b_tilde[t], &model.cost[t]);
        let (v, q, w) = (&self.value, &mut self.q, &mut self.workspace);
        q.q_b.copy_from(&l.l_b);
        q.q_b.gemv_tr(1.0, a_t, &v.v_b, 1.0);
        q.q_a.copy_from(&l.l_a);
        q.q_a.gemv_tr(1.0, b_t, &v.v_b, 1.0);
        belief_gauss_newton(
            &v.v_bb,
            a_t,
            &self.problem.dynamics,
            &self.trajectories.nominal.steps[t],
            &mut w.covariance_map,
            &mut w.va,
            &mut q.q_bb,
        );
        set_product(&mut w.vb, 1.0, view(&v.v_bb), view(b_t));
        for i in 0..q.q_bb.nrows() {
            q.q_bb[(i, i)] += l.l_bb[i];
        }
        set_product(&mut q.q_ab, 1.0, view(b_t).transpose(), view(&w.va));
        set_product(&mut q.q_aa, 1.0, view(b_t).transpose(), view(&w.vb));
        for i in 0..q.q_aa.nrows() {
            q.q_aa[(i, i)] += l.l_aa[i];
        }
        if let (Some(curvature), true) = (
            &mut self.linearisation.curvature,
            self.linearisation.second_order,
        ) {
            let step = &self.trajectories.nominal.steps[t];
            curvature.add_to_q(t, self.problem.plant.as_ref(), step, &v.v_b, q);
        }
        crate::ekf::symmetrise(&mut q.q_aa);
    }

    /// `k_t = argmin ½ kᵀ(Q_aa + μI)k + Q_aᵀk` over `lower ≤ ā_t + k ≤ upper`, from the last
    /// iteration's `k_t`; `K_t = −(Q_aa + μI)_ff⁻¹ Q_ab,f` on the free inputs, zero on the others.
    /// While `F`'s second derivatives are in use `Q_aa` may be indefinite: a node whose
    /// `Q_aa + μI` has its smallest eigenvalue `λ` below `mu_min` takes
    /// `Q_aa + (μ + 2 max(−λ, 0) + mu_min) I` instead, its most negative curvature mirrored. Under
    /// Gauss–Newton `Q_aa` is positive semidefinite, and only rounding makes it fail.
    fn compute_gains(&mut self, t: usize, mu: f64) -> Result<(), NotPositiveDefinite> {
        let (q, w) = (&self.q, &mut self.workspace);
        w.q_aa_reg.copy_from(&q.q_aa);
        for i in 0..w.q_aa_reg.nrows() {
            w.q_aa_reg[(i, i)] += mu;
        }
        let (bounds, action) = (&self.problem.bounds, &self.trajectories.nominal.actions[t]);
        w.lower.copy_from(&bounds.lower);
        w.lower -= action;
        w.upper.copy_from(&bounds.upper);
        w.upper -= action;
        if self.linearisation.second_order {
            // Mirrored before the box QP sees it: a failed factorisation allocates.
            w.eigen_scratch.copy_from(&w.q_aa_reg);
            let lambda = smallest_eigenvalue(&mut w.eigen_scratch);
            let floor = self.settings.mu_min;
            if lambda < floor {
                let shift = 2.0 * (-lambda).max(0.0) + floor;
                for i in 0..w.q_aa_reg.nrows() {
                    w.q_aa_reg[(i, i)] += shift;
                }
            }
        }
        let k = &mut self.gains.feedforward[t];
        w.box_qp.solve(&w.q_aa_reg, &q.q_a, &w.lower, &w.upper, k)?;
        w.box_qp.feedback(&q.q_ab, &mut self.gains.feedback[t]);
        Ok(())
    }

    /// `V_b = Q_b + Kᵀ Q_aa k + Kᵀ Q_a + Q_abᵀ k`, `V_bb = Q_bb + Kᵀ(Q_aa K + Q_ab) + Q_abᵀ K`,
    /// valid for any gains (Tassa et al. 2012, eq. 11); returns node `t`'s `(kᵀ Q_a, ½ kᵀ Q_aa k)`.
    fn compute_value_function(&mut self, t: usize) -> (f64, f64) {
        let (k, big_k) = (&self.gains.feedforward[t], &self.gains.feedback[t]);
        let (q, v, w) = (&self.q, &mut self.value, &mut self.workspace);
        w.q_aa_k.gemv(1.0, &q.q_aa, k, 0.0);
        let terms = (k.dot(&q.q_a), 0.5 * k.dot(&w.q_aa_k));
        v.v_b.copy_from(&q.q_b);
        v.v_b.gemv_tr(1.0, big_k, &w.q_aa_k, 1.0);
        v.v_b.gemv_tr(1.0, big_k, &q.q_a, 1.0);
        v.v_b.gemv_tr(1.0, &q.q_ab, k, 1.0);
        // Rank-na terms on the upper triangle, mirrored, so V_bb is exactly symmetric.
        w.kq.copy_from(&q.q_ab);
        add_product(&mut w.kq, 1.0, view(&q.q_aa), view(big_k));
        w.low_rank
            .apply(&q.q_bb, big_k, &w.kq, &q.q_ab, &mut v.v_bb);
        terms
    }
}

/// The smallest eigenvalue of a small symmetric matrix by cyclic Jacobi rotations, which leave
/// `m` diagonal up to rounding.
fn smallest_eigenvalue(m: &mut DMatrix<f64>) -> f64 {
    let n = m.nrows();
    for _ in 0..JACOBI_SWEEPS {
        let (mut off, mut diagonal) = (0.0, 0.0);
        for j in 0..n {
            diagonal += m[(j, j)] * m[(j, j)];
            for i in 0..j {
                off += m[(i, j)] * m[(i, j)];
            }
        }
        if off <= f64::EPSILON * f64::EPSILON * diagonal {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                if m[(p, q)] == 0.0 {
                    continue;
                }
                // The rotation that zeroes m_pq (Golub & Van Loan, Algorithm 8.5.1).
                let theta = (m[(q, q)] - m[(p, p)]) / (2.0 * m[(p, q)]);
                let tangent = theta.signum() / (theta.abs() + theta.hypot(1.0));
                let (c, s) = (1.0 / tangent.hypot(1.0), tangent / tangent.hypot(1.0));
                for k in 0..n {
                    let (mkp, mkq) = (m[(k, p)], m[(k, q)]);
                    m[(k, p)] = c * mkp - s * mkq;
                    m[(k, q)] = s * mkp + c * mkq;
                }
                for k in 0..n {
                    let (mpk, mqk) = (m[(p, k)], m[(q, k)]);
                    m[(p, k)] = c * mpk - s * mqk;
                    m[(q, k)] = s * mpk + c * mqk;
                }
            }
        }
    }
    (0..n).map(|i| m[(i, i)]).fold(f64::INFINITY, f64::min)
}

/// Enough sweeps for the few inputs of a plant: Jacobi converges quadratically.
const JACOBI_SWEEPS: usize = 30;

/// Blocks of 16 or fewer covariance entries (m = n(n+1)/2, so n ≤ 5) are multiplied whole:
/// faer's triangular product copies blocks of 16 aside, and the two extra calls of the blocked
/// form cost more than Ã's zero block saves.
const SMALLEST_BLOCKED_COVARIANCE: usize = 17;

/// Joint size from which `V_·Σ Dσ` (`Dσ = Ã_ΣΣ`) goes through `G` (`covariance_map`): `2n³`
/// multiply-adds per row against `m²`, which measured faster from here on. The triangular
/// `Dσᵀ (V Ã)_ΣΣ`, which reads `(V Ã)_ΣΣ` across its rows, stays a product: through `G` it
/// measured no faster below n = 44.
const SMALLEST_MAPPED_ROWS: usize = 20;

/// The upper triangle of `Q_bb = Ãᵀ V Ã`, with `va = V Ã`. At belief sizes where it pays, without
/// the products by Ã's zero block (`∂μ'/∂Σ = 0`), with `Ã_ΣΣᵀ (V Ã)_ΣΣ` triangular and, larger
/// still, `V_·Σ Ã_ΣΣ` through `G`: `V Ã = [V Ã_·μ, V_·Σ Ã_ΣΣ]`,
/// `Q_bb = [Ã_·μᵀ (V Ã); Ã_ΣΣᵀ (V Ã)_ΣΣ]`.
fn belief_gauss_newton(
    v: &DMatrix<f64>,
    a_tilde: &DMatrix<f64>,
    dynamics: &BeliefDynamics,
    step: &BeliefStep,
    covariance_map: &mut CovarianceMapProduct,
    va: &mut DMatrix<f64>,
    q_bb: &mut DMatrix<f64>,
) {
    let (n, m) = (dynamics.n(), dynamics.layout().len());
    let (v, a_tilde) = (view(v), view(a_tilde));
    let (mut va, mut q) = (view_mut(va), view_mut(q_bb));
    if m < SMALLEST_BLOCKED_COVARIANCE {
        set_block_product(va.as_mut(), Rectangular, v, a_tilde);
        set_block_product(q, Rectangular, a_tilde.transpose(), va.as_ref());
        return;
    }
    let (a_mean, a_cov) = (a_tilde.subcols(0, n), a_tilde.submatrix(n, n, m, m));
    set_block_product(va.as_mut().subcols_mut(0, n), Rectangular, v, a_mean);
    if n >= SMALLEST_MAPPED_ROWS {
        let (source, out) = (v.subcols(n, m), va.as_mut().subcols_mut(n, m));
        covariance_map.apply(dynamics.layout(), step, source, out);
    } else {
        let va_cov = va.as_mut().subcols_mut(n, m);
        set_block_product(va_cov, Rectangular, v.subcols(n, m), a_cov);
    }
    let q_mean = q.as_mut().subrows_mut(0, n);
    set_block_product(q_mean, Rectangular, a_mean.transpose(), va.as_ref());
    let (q_cov, va_cov) = (
        q.submatrix_mut(n, n, m, m),
        va.as_ref().submatrix(n, n, m, m),
    );
    set_block_product(q_cov, TriangularUpper, a_cov.transpose(), va_cov);
}

/// The backward pass's update of `V_bb` by rank-na terms, with its buffers sized once.
pub(super) struct LowRankUpdate {
    x_t: DMatrix<f64>,
    z_t: DMatrix<f64>,
    /// The two sums of one column, nb each.
    sums: Vec<f64>,
}

impl LowRankUpdate {
    pub(super) fn new(nb: usize, na: usize) -> Self {
        Self {
            x_t: DMatrix::zeros(nb, na),
            z_t: DMatrix::zeros(nb, na),
            sums: vec![0.0; 2 * nb],
        }
    }

    /// `out = base + Xᵀ Y + Zᵀ X` for thin `X`, `Y`, `Z` (na×nb), computed on the upper
    /// triangle and mirrored. `X` and `Z` are read transposed, so that, column by column, the two
    /// rank-na sums run over contiguous rows with the input index outermost.
    fn apply(
        &mut self,
        base: &DMatrix<f64>,
        x: &DMatrix<f64>,
        y: &DMatrix<f64>,
        z: &DMatrix<f64>,
        out: &mut DMatrix<f64>,
    ) {
        let (rank, nb) = x.shape();
        transpose_into(&mut self.x_t, x);
        transpose_into(&mut self.z_t, z);
        let (xs, ys) = (x.as_slice(), y.as_slice());
        let (x_t, z_t) = (self.x_t.as_slice(), self.z_t.as_slice());
        let (base, out) = (base.as_slice(), out.as_mut_slice());
        let (xy, zx) = self.sums.split_at_mut(nb);
        for j in 0..nb {
            let (xy, zx) = (&mut xy[..=j], &mut zx[..=j]);
            xy.fill(0.0);
            zx.fill(0.0);
            for r in 0..rank {
                let (y_rj, x_rj) = (ys[j * rank + r], xs[j * rank + r]);
                let (x_r, z_r) = (&x_t[r * nb..=r * nb + j], &z_t[r * nb..=r * nb + j]);
                let rows = x_r.iter().zip(z_r);
                for ((a, b), (x_ri, z_ri)) in xy.iter_mut().zip(zx.iter_mut()).zip(rows) {
                    *a += x_ri * y_rj;
                    *b += z_ri * x_rj;
                }
            }
            for (i, (a, b)) in xy.iter().zip(zx.iter()).enumerate() {
                let v = base[j * nb + i] + a + b;
                out[j * nb + i] = v;
                out[i * nb + j] = v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::DMatrix;

    use super::smallest_eigenvalue;

    #[test]
    fn smallest_eigenvalue_matches_nalgebra_on_small_symmetric_matrices() {
        let cases = [
            DMatrix::from_row_slice(1, 1, &[-3.5]),
            DMatrix::from_row_slice(2, 2, &[1e-4, 2e-3, 2e-3, -5e-4]),
            DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 3.0]),
            DMatrix::from_row_slice(3, 3, &[4.0, 1.0, -2.0, 1.0, 0.5, 0.3, -2.0, 0.3, -1.0]),
        ];
        for m in cases {
            let expected = m.clone().symmetric_eigen().eigenvalues.min();
            let got = smallest_eigenvalue(&mut m.clone());
            assert!(
                (got - expected).abs() <= 1e-12 * m.amax(),
                "{m}: {got} vs {expected}"
            );
        }
    }
}
