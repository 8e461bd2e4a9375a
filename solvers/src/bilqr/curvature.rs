//! The second derivatives of the belief dynamics `F` contracted with the next node's value
//! gradient, `φ = V_b · F(b, a)`: the terms `φ_bb`, `φ_ab`, `φ_aa` that DDP adds to the
//! Q-function (Tassa, Erez & Todorov 2012, eq. 5) and that the Gauss–Newton model leaves out.
//!
//! With `M` the symmetric matrix of `V_b`'s covariance part (`tr(M dΣ) = V_Σ · vech(dΣ)`),
//! `P = A Σ Aᵀ + W`, `U = Cᵀ S⁻¹ C` and `M̃ = Lᵀ M L`, the update `Σ' = P − P U P`-form has
//! `dΣ' = L dP Lᵀ` and `d²Σ'[u, w] = L d²P Lᵀ − L (dP_u U dP_w + dP_w U dP_u) Lᵀ`. So for
//! `z = [μ, a]` and `E` the change of `Σ` by a unit change of one `vech(Σ)` entry:
//!
//! - `φ_zkzl = v_μ · ∂²f̄/∂z_k∂z_l + 2 tr(M̃ A_k Σ A_lᵀ) − 2 tr(M̃ dP_k U dP_l)`,
//! - `φ_zkE = 2 tr(D_k E)` with `D_k = Aᵀ (M̃ A_k − M̃ dP_k U A)`,
//! - `φ_EE' = −2 tr(Ĝ E Ŭ E')` with `Ĝ = Aᵀ M̃ A`, `Ŭ = Aᵀ U A`,
//!
//! where `A_k = ∂A/∂z_k` comes from the plant's Hessians and `dP_k = A_k Σ Aᵀ + A Σ A_kᵀ`.
//! Everything but `M` is known when the nominal is linearised, so each node keeps `L A_k Σ`,
//! `L A_k`, `L dP_k`, `L dP_k U` and `L (A_k − dP_k U A)`, and the backward pass, with `G = L A`,
//! forms `tr(M̃ A_k Σ A_lᵀ) = ⟨M (L A_k Σ), L A_l⟩`, `tr(M̃ dP_k U dP_l) = ⟨M (L dP_k U), L dP_l⟩`,
//! `D_k = (Gᵀ M) L (A_k − dP_k U A)` and `Ĝ = (Gᵀ M) G`: `2 + 3 k` products of n×n matrices for
//! the `k` entries of `z` that move `A`, through `dense::small`, because at these sizes a call
//! to a blocked product costs more than its arithmetic.
//!
//! As in crocoddyl's split of an action model from its data, [`BeliefCurvature`] holds the
//! sizes and the scratch, [`NodeTerms`] what one node keeps between `prepare` and `add_to_q`,
//! and the node's [`BeliefStep`] the rest: `z`, `L`, `Σ` and the plant's Hessians there.
//!
//! `d²P` also holds `A_kl Σ Aᵀ + A Σ A_klᵀ` with `A_kl = ∂²A/∂z_k∂z_l`, third derivatives of `f`,
//! which add `2 ⟨M̃ A Σ, A_kl⟩` to `φ_zkzl`: the Hessian in `z` of `⟨W, ∂f/∂s⟩` with
//! `W = 2 M̃ A Σ` (its state rows; `θ' = θ` has no curvature), which the plant gives through
//! `Plant::weighted_jacobian_hessian` once per node and backward pass, `M̃ A Σ = Lᵀ (Gᵀ M)ᵀ Σ`.
//! A plant without third derivatives leaves the term out (zero anyway where `f` is at most
//! quadratic, as on the aircraft). The motion of `C` with the mean is left out: zero for a
//! linear observation, as on every plant here.

use domains::Plant;
use nalgebra::{Cholesky, DMatrix, DVector, Dyn};

use super::QFunction;
use super::belief_dynamics::{BeliefStep, VechLayout};
use crate::dense::small::{
    add_own_transpose, add_product_nt, frobenius, multiply, multiply_nt, multiply_tn,
};

/// What one node's contraction needs that does not depend on `V_b`, prepared when the nominal
/// is linearised; the per-`k` matrices are kept for `k` in `moving` only.
struct NodeTerms {
    /// The entries `k` of `z` that move `A` (`A_k ≠ 0`); the others add only `v_μ · ∂²f̄`.
    moving: Vec<usize>,
    /// `L A_k`.
    la_k: Vec<DMatrix<f64>>,
    /// `L A_k Σ`.
    la_sigma_k: Vec<DMatrix<f64>>,
    /// `L dP_k`.
    l_dp_k: Vec<DMatrix<f64>>,
    /// `L dP_k U`.
    l_dp_u_k: Vec<DMatrix<f64>>,
    /// `L (A_k − dP_k U A)`.
    l_e_k: Vec<DMatrix<f64>>,
    /// `G = L A`.
    g: DMatrix<f64>,
    /// `Ŭ = Aᵀ U A`.
    u_hat: DMatrix<f64>,
    /// Whether the terms were prepared (false if `S` did not factorise).
    ready: bool,
}

/// The scratch of `prepare` and `add_to_q`, shared by the nodes.
struct Scratch {
    n: usize,
    /// `S = C P Cᵀ + V`, factorised in place.
    innovation: Option<Cholesky<f64, Dyn>>,
    /// `C P`, then `S⁻¹ C`.
    ny_n: DMatrix<f64>,
    /// `U = Cᵀ S⁻¹ C`.
    u: DMatrix<f64>,
    /// `A_k`, zero below the state rows.
    a_k: DMatrix<f64>,
    /// n×n scratch.
    x: DMatrix<f64>,
    y: DMatrix<f64>,
    /// `M`.
    m: DMatrix<f64>,
    /// `Gᵀ M`.
    gt_m: DMatrix<f64>,
    /// `M (L A_k Σ)` and `M (L dP_k U)`, for `k` in `moving`.
    w_k: Vec<DMatrix<f64>>,
    r_k: Vec<DMatrix<f64>>,
    /// `φ_zz`, nz×nz, lower triangle.
    phi_zz: DMatrix<f64>,
    /// The state rows of `W = 2 M̃ A Σ` (nx×n), and the Hessian of `⟨W, ∂f/∂s⟩` (nz×nz).
    weights: DMatrix<f64>,
    third: DMatrix<f64>,
}

/// The terms of every node of a horizon and the contraction's scratch, sized once.
pub(super) struct BeliefCurvature {
    nodes: Vec<NodeTerms>,
    scratch: Scratch,
    layout: VechLayout,
    /// Whether the plant gives third derivatives; false after it first says it has none.
    third_derivatives: bool,
}

impl BeliefCurvature {
    pub(super) fn new(n: usize, nx: usize, na: usize, ny: usize, horizon: usize) -> Self {
        let nz = n + na;
        let nn = || DMatrix::zeros(n, n);
        let per_k = || vec![nn(); nz];
        let node = || NodeTerms {
            moving: Vec::with_capacity(nz),
            la_k: per_k(),
            la_sigma_k: per_k(),
            l_dp_k: per_k(),
            l_dp_u_k: per_k(),
            l_e_k: per_k(),
            g: nn(),
            u_hat: nn(),
            ready: false,
        };
        Self {
            nodes: (0..horizon).map(|_| node()).collect(),
            scratch: Scratch {
                n,
                innovation: Some(Cholesky::pack_dirty(DMatrix::zeros(ny, ny))),
                ny_n: DMatrix::zeros(ny, n),
                u: nn(),
                a_k: nn(),
                x: nn(),
                y: nn(),
                m: nn(),
                gt_m: nn(),
                w_k: per_k(),
                r_k: per_k(),
                phi_zz: DMatrix::zeros(nz, nz),
                weights: DMatrix::zeros(nx, n),
                third: DMatrix::zeros(nz, nz),
            },
            layout: VechLayout::new(n),
            third_derivatives: true,
        }
    }

    /// Prepares node `t` from its linearised belief step (which holds `z`, `L`, `Σ` and the
    /// plant's Hessians there). A node whose `S` does not factorise (only rounding could do that
    /// after a successful step) keeps the Gauss–Newton model.
    pub(super) fn prepare(&mut self, t: usize, step: &BeliefStep) {
        let (node, scratch) = (&mut self.nodes[t], &mut self.scratch);
        node.ready = scratch.observation_information(step);
        if !node.ready {
            return;
        }
        node.prepare_covariance_maps(step, scratch);
        node.find_moving_entries(step, scratch.n);
        for position in 0..node.moving.len() {
            node.prepare_moving_entry(node.moving[position], step, scratch);
        }
    }

    /// Adds node `t`'s `φ_bb` to the upper triangle of `q.q_bb`, `φ_ab` to `q.q_ab` and `φ_aa`
    /// to `q.q_aa`, contracted with `v_b` (the next node's `V_b`); nothing if the node is not
    /// ready. `plant` gives the third derivatives of `f` at the node's `z`, if it has them.
    pub(super) fn add_to_q(
        &mut self,
        t: usize,
        plant: &dyn Plant,
        step: &BeliefStep,
        v_b: &DVector<f64>,
        q: &mut QFunction,
    ) {
        let (node, scratch) = (&self.nodes[t], &mut self.scratch);
        if !node.ready {
            return;
        }
        scratch.contract_with_covariance_gradient(node, &self.layout, v_b);
        scratch.mean_and_covariance_curvature(node, step, v_b);
        if self.third_derivatives {
            self.third_derivatives = scratch.add_third_derivatives(plant, step);
        }
        scratch.add_phi_zz(q);
        scratch.add_phi_z_sigma(node, &self.layout, q);
        scratch.add_phi_sigma_sigma(node, &self.layout, q);
    }
}

impl NodeTerms {
    /// `Ŭ = Aᵀ U A` and `G = L A`, with `U` in `scratch`.
    fn prepare_covariance_maps(&mut self, step: &BeliefStep, scratch: &mut Scratch) {
        let (a, l) = (&step.ekf().a, &step.ekf().gain_complement);
        multiply(&mut scratch.x, &scratch.u, a);
        multiply_tn(&mut self.u_hat, a, &scratch.x);
        multiply(&mut self.g, l, a);
    }

    /// The entries `k` of `z = [μ, a]` whose column of some state row's Hessian is not zero.
    fn find_moving_entries(&mut self, step: &BeliefStep, n: usize) {
        let hessians = step.dynamics_hessians();
        self.moving.clear();
        for k in 0..hessians.first().map_or(0, |h| h.ncols()) {
            let moves_a = hessians
                .iter()
                .any(|h| hessian_column(h, k, n).iter().any(|v| *v != 0.0));
            if moves_a {
                self.moving.push(k);
            }
        }
    }

    /// `L A_k`, `L A_k Σ`, `L dP_k`, `L dP_k U` and `L (A_k − dP_k U A)` of one entry `k` that
    /// moves `A`.
    fn prepare_moving_entry(&mut self, k: usize, step: &BeliefStep, scratch: &mut Scratch) {
        let n = scratch.n;
        let (a, l, cov) = (&step.ekf().a, &step.ekf().gain_complement, step.cov());
        // Row i of A_k is column k of f_i's Hessian, over the joint state.
        let a_k = scratch.a_k.as_mut_slice();
        for (i, h) in step.dynamics_hessians().iter().enumerate() {
            for (j, v) in hessian_column(h, k, n).iter().enumerate() {
                a_k[j * n + i] = *v;
            }
        }
        multiply(&mut self.la_k[k], l, &scratch.a_k);
        multiply(&mut self.la_sigma_k[k], &self.la_k[k], cov);
        // dP_k = X + Xᵀ with X = A_k Σ Aᵀ.
        multiply(&mut scratch.x, &scratch.a_k, cov);
        multiply_nt(&mut scratch.y, &scratch.x, a);
        add_own_transpose(&mut scratch.y);
        multiply(&mut self.l_dp_k[k], l, &scratch.y);
        multiply(&mut self.l_dp_u_k[k], &self.l_dp_k[k], &scratch.u);
        multiply(&mut scratch.x, &self.l_dp_u_k[k], a);
        self.l_e_k[k].copy_from(&self.la_k[k]);
        self.l_e_k[k] -= &scratch.x;
    }
}

impl Scratch {
    /// `U = Cᵀ S⁻¹ C` with `S = C Σp Cᵀ + V`, the information one observation adds; false if
    /// `S` does not factorise.
    fn observation_information(&mut self, step: &BeliefStep) -> bool {
        let ekf = step.ekf();
        let mut s = self
            .innovation
            .take()
            .expect("restored after every use")
            .unpack_dirty();
        s.copy_from(&ekf.v);
        multiply(&mut self.ny_n, &ekf.c, &ekf.predicted_cov);
        add_product_nt(&mut s, &self.ny_n, &ekf.c);
        let Some(chol) = Cholesky::new(s) else {
            let ny = ekf.v.nrows();
            self.innovation = Some(Cholesky::pack_dirty(DMatrix::zeros(ny, ny)));
            return false;
        };
        self.ny_n.copy_from(&ekf.c);
        chol.solve_mut(&mut self.ny_n);
        self.innovation = Some(chol);
        multiply_tn(&mut self.u, &ekf.c, &self.ny_n);
        true
    }

    /// `M` from the covariance part of `v_b`, `Gᵀ M`, and for each moving `k` the products
    /// `M (L A_k Σ)` and `M (L dP_k U)`.
    fn contract_with_covariance_gradient(
        &mut self,
        node: &NodeTerms,
        layout: &VechLayout,
        v_b: &DVector<f64>,
    ) {
        for (&(i, j), v) in layout.pairs().iter().zip(&v_b.as_slice()[self.n..]) {
            let v = if i == j { *v } else { 0.5 * v };
            self.m[(i, j)] = v;
            self.m[(j, i)] = v;
        }
        multiply_tn(&mut self.gt_m, &node.g, &self.m);
        for &k in &node.moving {
            multiply(&mut self.w_k[k], &self.m, &node.la_sigma_k[k]);
            multiply(&mut self.r_k[k], &self.m, &node.l_dp_u_k[k]);
        }
    }

    /// `φ_zz`: the mean's curvature `v_μ · ∂²f̄` everywhere, and where both entries move `A`
    /// the covariance's `2 tr(M̃ A_k Σ A_lᵀ) − 2 tr(M̃ dP_k U dP_l)`.
    fn mean_and_covariance_curvature(
        &mut self,
        node: &NodeTerms,
        step: &BeliefStep,
        v_b: &DVector<f64>,
    ) {
        let hessians = step.dynamics_hessians();
        let nz = self.phi_zz.nrows();
        let v_mean = &v_b.as_slice()[..hessians.len()];
        for l in 0..nz {
            for k in l..nz {
                self.phi_zz[(k, l)] = hessians
                    .iter()
                    .zip(v_mean)
                    .map(|(h, v)| v * h[(k, l)])
                    .sum();
            }
        }
        for (position, &l) in node.moving.iter().enumerate() {
            for &k in &node.moving[position..] {
                self.phi_zz[(k, l)] += 2.0 * frobenius(&self.w_k[k], &node.la_k[l])
                    - 2.0 * frobenius(&self.r_k[k], &node.l_dp_k[l]);
            }
        }
    }

    /// `φ_zz += 2 ⟨M̃ A Σ, A_kl⟩`, the Hessian in `z` of `⟨W, ∂f/∂s⟩` with
    /// `W = 2 M̃ A Σ = 2 Lᵀ (Gᵀ M)ᵀ Σ` (its state rows), from the plant; false if the plant has
    /// no third derivatives.
    fn add_third_derivatives(&mut self, plant: &dyn Plant, step: &BeliefStep) -> bool {
        let n = self.n;
        multiply(&mut self.x, &self.gt_m, &step.ekf().gain_complement);
        multiply_tn(&mut self.y, &self.x, step.cov());
        let nx = self.weights.nrows();
        for j in 0..n {
            for i in 0..nx {
                self.weights[(i, j)] = 2.0 * self.y[(i, j)];
            }
        }
        let (x, rest) = step.z().as_slice().split_at(nx);
        let (theta, a) = rest.split_at(n - nx);
        if plant
            .weighted_jacobian_hessian(x, theta, a, &self.weights, &mut self.third)
            .is_err()
        {
            return false;
        }
        let nz = self.phi_zz.nrows();
        for l in 0..nz {
            for k in l..nz {
                self.phi_zz[(k, l)] += self.third[(k, l)];
            }
        }
        true
    }

    /// `φ_zz`'s lower triangle into the upper triangle of `Q_bb`, into `Q_ab` and into `Q_aa`.
    fn add_phi_zz(&self, q: &mut QFunction) {
        let (n, nz) = (self.n, self.phi_zz.nrows());
        for l in 0..nz {
            for k in l..nz {
                let value = self.phi_zz[(k, l)];
                if k < n {
                    q.q_bb[(l, k)] += value;
                } else if l < n {
                    q.q_ab[(k - n, l)] += value;
                } else {
                    q.q_aa[(k - n, l - n)] += value;
                    if k != l {
                        q.q_aa[(l - n, k - n)] += value;
                    }
                }
            }
        }
    }

    /// `φ_zΣ = 2 tr(D_k E)` with `D_k = (Gᵀ M) L (A_k − dP_k U A)`, into `Q_bb`'s and `Q_ab`'s
    /// covariance columns.
    fn add_phi_z_sigma(&mut self, node: &NodeTerms, layout: &VechLayout, q: &mut QFunction) {
        let n = self.n;
        for &k in &node.moving {
            multiply(&mut self.x, &self.gt_m, &node.l_e_k[k]);
            let d = self.x.as_slice();
            for (p, &(i, j)) in layout.pairs().iter().enumerate() {
                let value = if i == j {
                    2.0 * d[i * n + i]
                } else {
                    2.0 * (d[j * n + i] + d[i * n + j])
                };
                if k < n {
                    q.q_bb[(k, n + p)] += value;
                } else {
                    q.q_ab[(k - n, n + p)] += value;
                }
            }
        }
    }

    /// `φ_ΣΣ = −2 tr(Ĝ E Ŭ E')` over pairs of vech entries, upper triangle, `Ĝ = (Gᵀ M) G`.
    fn add_phi_sigma_sigma(&mut self, node: &NodeTerms, layout: &VechLayout, q: &mut QFunction) {
        let n = self.n;
        multiply(&mut self.y, &self.gt_m, &node.g);
        let (g, u) = (self.y.as_slice(), node.u_hat.as_slice());
        let at = |m: &[f64], i: usize, j: usize| m[j * n + i];
        let pairs = layout.pairs();
        let nb = q.q_bb.nrows();
        let q = q.q_bb.as_mut_slice();
        for (column, &(r, s)) in pairs.iter().enumerate() {
            let out = &mut q[(n + column) * nb + n..(n + column) * nb + n + column + 1];
            for (value, &(p, q)) in out.iter_mut().zip(pairs) {
                // Σ of Ĝ_li Ŭ_jk over (i, j) ∈ {(p, q), (q, p)} and (k, l) ∈ {(r, s), (s, r)},
                // each pair once when its two entries coincide.
                let mut sum = at(g, s, p) * at(u, q, r);
                if r != s {
                    sum += at(g, r, p) * at(u, q, s);
                }
                if p != q {
                    sum += at(g, s, q) * at(u, p, r);
                    if r != s {
                        sum += at(g, r, q) * at(u, p, s);
                    }
                }
                *value -= 2.0 * sum;
            }
        }
    }
}

/// The first `n` entries of column `k` of a Hessian.
fn hessian_column(h: &DMatrix<f64>, k: usize, n: usize) -> &[f64] {
    &h.as_slice()[k * h.nrows()..k * h.nrows() + n]
}

#[cfg(test)]
mod tests {
    use domains::{BilinearPlant, Domain, Observability, Plant, build_plant};
    use nalgebra::{DMatrix, DVector};

    use super::*;
    use crate::Belief;
    use crate::bilqr::BeliefDynamics;

    /// `[Ã B̃]ᵀ v` at `(b, a)`: the gradient of `φ = v · F(b, a)` in `(b, a)`, from the exact
    /// Jacobians.
    fn gradient(
        plant: &dyn Plant,
        dynamics: &mut BeliefDynamics,
        b: &DVector<f64>,
        a: &[f64],
        v: &DVector<f64>,
    ) -> DVector<f64> {
        let (nb, na) = (dynamics.belief_len(), a.len());
        let (mut step, mut next) = (BeliefStep::new(plant), DVector::zeros(nb));
        dynamics.step(plant, &mut step, b, a, &mut next).unwrap();
        let (mut a_tilde, mut b_tilde) = (DMatrix::zeros(nb, nb), DMatrix::zeros(nb, na));
        dynamics.linearize(plant, &mut step, &mut a_tilde, &mut b_tilde);
        let mut g = DVector::zeros(nb + na);
        g.rows_mut(0, nb).copy_from(&(a_tilde.transpose() * v));
        g.rows_mut(nb, na).copy_from(&(b_tilde.transpose() * v));
        g
    }

    /// The Hessian of `v · F` in `(b, a)` from the contraction (NaN where it writes nothing) and
    /// by central differences of [`gradient`], at a belief off the prior with correlations.
    fn hessians(plant: &dyn Plant) -> (DMatrix<f64>, DMatrix<f64>) {
        let spec = plant.spec();
        let (n, na) = (spec.dims.n(), spec.dims.na);
        let mut dynamics = BeliefDynamics::new(plant);
        let nb = dynamics.belief_len();
        let prior = Belief::from_prior(&spec.prior, spec.dims.nx);
        let mut b = DVector::zeros(nb);
        b.rows_mut(0, n).copy_from(&prior.mean);
        for i in 0..spec.dims.nx {
            b[i] += 0.1 * (i as f64 + 1.0);
        }
        let coupling = DMatrix::from_fn(n, n, |i, j| 0.02 * ((i + 2 * j) % 5) as f64);
        let cov = &prior.cov + &coupling * coupling.transpose();
        dynamics.layout().pack(&cov, &mut b.as_mut_slice()[n..]);
        let a: Vec<f64> = (0..na).map(|j| 0.7 - 1.1 * j as f64).collect();
        let v = DVector::from_fn(nb, |i, _| ((i * 7) % 11) as f64 / 11.0 - 0.3);

        let (mut step, mut next) = (BeliefStep::new(plant), DVector::zeros(nb));
        dynamics.step(plant, &mut step, &b, &a, &mut next).unwrap();
        let (mut a_tilde, mut b_tilde) = (DMatrix::zeros(nb, nb), DMatrix::zeros(nb, na));
        dynamics.linearize(plant, &mut step, &mut a_tilde, &mut b_tilde);
        let mut curvature = BeliefCurvature::new(n, spec.dims.nx, na, spec.dims.ny, 1);
        curvature.prepare(0, &step);
        let mut q = QFunction {
            q_b: DVector::zeros(nb),
            q_a: DVector::zeros(na),
            q_bb: DMatrix::zeros(nb, nb),
            q_ab: DMatrix::zeros(na, nb),
            q_aa: DMatrix::zeros(na, na),
        };
        curvature.add_to_q(0, plant, &step, &v, &mut q);
        let (q_bb, q_ab, q_aa) = (&q.q_bb, &q.q_ab, &q.q_aa);
        let mut analytic = DMatrix::from_element(nb + na, nb + na, f64::NAN);
        for j in 0..nb {
            for i in 0..=j {
                analytic[(i, j)] = q_bb[(i, j)];
                analytic[(j, i)] = q_bb[(i, j)];
            }
        }
        analytic.view_mut((nb, 0), (na, nb)).copy_from(q_ab);
        analytic
            .view_mut((0, nb), (nb, na))
            .copy_from(&q_ab.transpose());
        analytic.view_mut((nb, nb), (na, na)).copy_from(q_aa);

        let h = 1e-5;
        let mut differences = DMatrix::zeros(nb + na, nb + na);
        for c in 0..nb + na {
            let (mut bp, mut bm, mut ap, mut am) = (b.clone(), b.clone(), a.clone(), a.clone());
            if c < nb {
                bp[c] += h;
                bm[c] -= h;
            } else {
                ap[c - nb] += h;
                am[c - nb] -= h;
            }
            let gp = gradient(plant, &mut dynamics, &bp, &ap, &v);
            let gm = gradient(plant, &mut dynamics, &bm, &am, &v);
            differences.set_column(c, &((gp - gm) / (2.0 * h)));
        }
        (analytic, differences)
    }

    /// The blocks of `(b, a) = ([μ, vech Σ], a)`: `(name, first, len)`.
    fn blocks(plant: &dyn Plant) -> [(&'static str, usize, usize); 3] {
        let d = plant.spec().dims;
        let nb = d.n() + d.n() * (d.n() + 1) / 2;
        [("μ", 0, d.n()), ("Σ", d.n(), nb - d.n()), ("a", nb, d.na)]
    }

    fn assert_block_matches(
        plant: &dyn Plant,
        (analytic, differences): &(DMatrix<f64>, DMatrix<f64>),
        rows: (&str, usize, usize),
        columns: (&str, usize, usize),
    ) {
        let view = |m: &DMatrix<f64>| {
            m.view((rows.1, columns.1), (rows.2, columns.2))
                .into_owned()
        };
        let (got, want) = (view(analytic), view(differences));
        let error = (&got - &want).amax();
        assert!(
            error <= 1e-6 * (1.0 + want.amax()),
            "{} {}-{}: error {error:e} against differences of size {:e}",
            plant.spec().name,
            rows.0,
            columns.0,
            want.amax()
        );
    }

    /// With the plant's Hessians and third derivatives every second derivative of `F` is there:
    /// every block matches on the aircraft and a bilinear plant (where `f` is at most quadratic)
    /// and on the cart-pole (where `φ_μμ` and `φ_aμ` need `∂²A/∂z²`).
    #[test]
    fn every_block_matches_differences_of_the_jacobians_on_every_plant() {
        let plants: [Box<dyn Plant>; 5] = [
            build_plant(Domain::Aircraft, Observability::Full).unwrap(),
            build_plant(Domain::Aircraft, Observability::Partial).unwrap(),
            Box::new(BilinearPlant::synthetic(3, 2, 5, 2)),
            build_plant(Domain::Cartpole, Observability::Full).unwrap(),
            build_plant(Domain::Cartpole, Observability::Partial).unwrap(),
        ];
        for plant in plants {
            let hessians = hessians(plant.as_ref());
            for rows in blocks(plant.as_ref()) {
                for columns in blocks(plant.as_ref()) {
                    assert_block_matches(plant.as_ref(), &hessians, rows, columns);
                }
            }
        }
    }
}
