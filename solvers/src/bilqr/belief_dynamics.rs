//! Belief dynamics `b' = F(b, a)` of BiLQR (paper eq. for `F` and `Σ_{t+1}`) and their exact
//! Jacobians `Ã = ∂F/∂b`, `B̃ = ∂F/∂a` (paper eq. `superAB`, with the terms the paper omits).
//!
//! The belief vector is `b = [μ, vech(Σ)]`, `vech` the upper triangle column by column, so Σ stays
//! symmetric by construction. The covariance goes through one EKF step with the
//! maximum-likelihood observation. At the optimal gain the Joseph form is stationary in `K`, so
//! `dΣ' = L dΣp Lᵀ − K dC Σp Lᵀ − (K dC Σp Lᵀ)ᵀ` with `L = I − K C` and
//! `dΣp = dA Σ Aᵀ + A Σ dAᵀ + A dΣ Aᵀ`: `dA` comes from the plant's Hessians (the mean and the
//! input move `A`), `dC` from the observation Hessians at the predicted mean.

use domains::Plant;
use nalgebra::{DMatrix, DVector};

use crate::dense::{add_symmetric_sum, copy_block, set_product, view};
use crate::ekf::{CovarianceStep, EstimatorError};

/// Index bookkeeping between `Σ` and `vech(Σ)`.
#[derive(Debug, Clone)]
pub struct VechLayout {
    n: usize,
    pairs: Vec<(usize, usize)>,
}

impl VechLayout {
    /// The layout of `vech(Σ)` for an `n×n` Σ: `n(n+1)/2` entries.
    pub fn new(n: usize) -> Self {
        let pairs = (0..n).flat_map(|j| (0..=j).map(move |i| (i, j))).collect();
        Self { n, pairs }
    }

    /// Number of covariance entries, `n(n+1)/2`.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// `(i, j)` with `i ≤ j` of each vech entry.
    pub fn pairs(&self) -> &[(usize, usize)] {
        &self.pairs
    }

    /// Writes the upper triangle of `cov` into `out`, column by column.
    pub fn pack(&self, cov: &DMatrix<f64>, out: &mut [f64]) {
        debug_assert_eq!(cov.nrows(), self.n);
        let entries = cov.as_slice();
        for (j, column) in self.columns_mut(out).enumerate() {
            column.copy_from_slice(&entries[j * self.n..j * self.n + j + 1]);
        }
    }

    /// `vech` cut into the columns of the upper triangle, in the order of [`Self::pairs`]:
    /// column `j` holds rows `0..=j`.
    pub fn columns_mut<'a>(&self, mut vech: &'a mut [f64]) -> impl Iterator<Item = &'a mut [f64]> {
        debug_assert_eq!(vech.len(), self.len());
        (0..self.n).map(move |j| {
            let (column, rest) = std::mem::take(&mut vech).split_at_mut(j + 1);
            vech = rest;
            column
        })
    }

    /// Writes the symmetric matrix that `vech` holds into `cov`.
    pub fn unpack(&self, vech: &[f64], cov: &mut DMatrix<f64>) {
        debug_assert_eq!(cov.nrows(), self.n);
        for (v, (i, j)) in vech.iter().zip(&self.pairs) {
            cov[(*i, *j)] = *v;
            cov[(*j, *i)] = *v;
        }
    }
}

/// The data of one node of a belief trajectory: the EKF step of its transition, kept beside the
/// trajectory so that linearising at its beliefs reuses the steps its rollout already took, and
/// what [`BeliefDynamics::linearize`] finds there.
#[derive(Debug, Clone)]
pub struct BeliefStep {
    ekf: CovarianceStep,
    /// `Σ` of the belief the step started from.
    cov: DMatrix<f64>,
    /// `z = [μ, a]`: the mean of the belief the step started from and its input.
    z: DVector<f64>,
    /// `∂²f_i/∂z²` at `z`, one nz×nz matrix per state, from the last linearisation at this step.
    dynamics_hessians: Vec<DMatrix<f64>>,
}

impl BeliefStep {
    /// The buffers of one belief step of `plant`, sized once.
    pub fn new(plant: &dyn Plant) -> Self {
        let d = plant.spec().dims;
        Self {
            ekf: CovarianceStep::new(plant),
            cov: DMatrix::zeros(d.n(), d.n()),
            z: DVector::zeros(d.nz()),
            dynamics_hessians: vec![DMatrix::zeros(d.nz(), d.nz()); d.nx],
        }
    }

    /// The EKF step's matrices (`A`, `C`, `Σp`, `L`, …).
    pub(super) fn ekf(&self) -> &CovarianceStep {
        &self.ekf
    }

    /// `Σ` of the belief the step started from.
    pub(super) fn cov(&self) -> &DMatrix<f64> {
        &self.cov
    }

    /// `z = [μ, a]`, the mean and input the step started from.
    pub(super) fn z(&self) -> &DVector<f64> {
        &self.z
    }

    /// The Hessians of `f` (one nz×nz matrix per state) at [`Self::z`], once
    /// [`BeliefDynamics::linearize`] has linearised at this step.
    pub(super) fn dynamics_hessians(&self) -> &[DMatrix<f64>] {
        &self.dynamics_hessians
    }

    /// `G = (I − K C) A`: at fixed mean and input, the step maps `Σ` to `G Σ Gᵀ` plus a constant.
    pub fn covariance_map(&self, g: &mut DMatrix<f64>) {
        set_product(g, 1.0, view(&self.ekf.gain_complement), view(&self.ekf.a));
    }
}

/// Preallocated workspace for `F` and its Jacobians on one plant.
pub struct BeliefDynamics {
    n: usize,
    nx: usize,
    na: usize,
    layout: VechLayout,
    observation_hessians: Vec<DMatrix<f64>>,
    /// Whether `g` is curved at the predicted mean, so that the mean moves `C`.
    observation_curved: bool,
    /// `G = L A`: the covariance block of `Ã` is `vech(G dΣ Gᵀ)`.
    g: DMatrix<f64>,
    /// `Σ Gᵀ`: the mean's and inputs' share is `L dA (Σ Gᵀ)` plus its transpose.
    cov_gt: DMatrix<f64>,
    /// `dA`; its parameter rows stay zero, the parameter rows of `A` are constant.
    d_a: DMatrix<f64>,
    d_c: DMatrix<f64>,
    d_mean: DVector<f64>,
    d_post: DMatrix<f64>,
    tmp: DMatrix<f64>,
    tmp2: DMatrix<f64>,
}

impl BeliefDynamics {
    /// The belief dynamics `b' = F(b, a)` of `plant`, with their work buffers.
    pub fn new(plant: &dyn Plant) -> Self {
        let d = plant.spec().dims;
        let n = d.n();
        let nn = || DMatrix::zeros(n, n);
        Self {
            n,
            nx: d.nx,
            na: d.na,
            layout: VechLayout::new(n),
            observation_hessians: vec![DMatrix::zeros(d.nx, d.nx); d.ny],
            observation_curved: false,
            g: nn(),
            cov_gt: nn(),
            d_a: nn(),
            d_c: DMatrix::zeros(d.ny, n),
            d_mean: DVector::zeros(n),
            d_post: nn(),
            tmp: nn(),
            tmp2: nn(),
        }
    }

    /// How `vech(Σ)` is laid out in the belief vector.
    pub fn layout(&self) -> &VechLayout {
        &self.layout
    }

    /// Size of the belief vector, `n + n(n+1)/2`.
    pub fn belief_len(&self) -> usize {
        self.n + self.layout.len()
    }

    /// `n = nx + nθ`, the size of the joint state.
    pub fn n(&self) -> usize {
        self.n
    }

    /// `nx`, the size of the plant state.
    pub fn nx(&self) -> usize {
        self.nx
    }

    /// `next = F(b, a)`, the EKF step kept in `transition`.
    pub fn step(
        &self,
        plant: &dyn Plant,
        transition: &mut BeliefStep,
        b: &DVector<f64>,
        a: &[f64],
        next: &mut DVector<f64>,
    ) -> Result<(), EstimatorError> {
        let n = self.n;
        let BeliefStep { ekf, cov, z, .. } = transition;
        z.as_mut_slice()[..n].copy_from_slice(&b.as_slice()[..n]);
        z.as_mut_slice()[n..].copy_from_slice(a);
        self.layout.unpack(&b.as_slice()[n..], cov);
        ekf.predict_mean(plant, &b.as_slice()[..n], a);
        ekf.predict_cov(cov);
        ekf.update_cov(plant)?;
        next.rows_mut(0, n).copy_from(&ekf.predicted_mean);
        self.layout.pack(&ekf.cov, &mut next.as_mut_slice()[n..]);
        Ok(())
    }

    /// `Ã = ∂F/∂b` (nb×nb) and `B̃ = ∂F/∂a` (nb×na) at the belief and input `transition` stepped
    /// from; keeps the plant's Hessians there in `transition`.
    pub fn linearize(
        &mut self,
        plant: &dyn Plant,
        transition: &mut BeliefStep,
        a_tilde: &mut DMatrix<f64>,
        b_tilde: &mut DMatrix<f64>,
    ) {
        let (n, nx) = (self.n, self.nx);
        let (x, rest) = transition.z.as_slice().split_at(nx);
        let (theta, a) = rest.split_at(n - nx);
        plant.dynamics_hessians(x, theta, a, &mut transition.dynamics_hessians);
        let transition = &*transition;
        let ekf = &transition.ekf;
        plant.observation_hessians(
            &ekf.predicted_mean.as_slice()[..nx],
            &mut self.observation_hessians,
        );
        self.observation_curved = self
            .observation_hessians
            .iter()
            .any(|h| h.as_slice().iter().any(|v| *v != 0.0));

        // The mean does not move with Σ; every other block of Ã is written below.
        let nb = a_tilde.nrows();
        for column in a_tilde.as_mut_slice()[n * nb..].chunks_exact_mut(nb) {
            column[..n].fill(0.0);
        }
        copy_block(a_tilde, (0, 0), &ekf.a);
        copy_block(b_tilde, (0, 0), &ekf.b);
        transition.covariance_map(&mut self.g);
        self.fill_covariance_block(a_tilde);
        set_product(
            &mut self.cov_gt,
            1.0,
            view(&transition.cov),
            view(&self.g).transpose(),
        );
        for r in 0..n {
            self.covariance_derivative(transition, r);
            self.layout
                .pack(&self.d_post, &mut a_tilde.column_mut(r).as_mut_slice()[n..]);
        }
        for j in 0..self.na {
            self.covariance_derivative(transition, n + j);
            self.layout
                .pack(&self.d_post, &mut b_tilde.column_mut(j).as_mut_slice()[n..]);
        }
    }

    /// `∂vech(Σ')/∂vech(Σ)`: entry `(p, q)` of `vech(G (E_kl + E_lk) Gᵀ)`.
    fn fill_covariance_block(&self, a_tilde: &mut DMatrix<f64>) {
        let n = self.n;
        let g = self.g.as_slice();
        let nb = a_tilde.nrows();
        let data = a_tilde.as_mut_slice();
        for (q, &(k, l)) in self.layout.pairs().iter().enumerate() {
            let (gk, gl) = (&g[k * n..(k + 1) * n], &g[l * n..(l + 1) * n]);
            let twin = if k == l { 0.5 } else { 1.0 };
            let column = &mut data[(n + q) * nb + n..(n + q + 1) * nb];
            for (j, rows) in self.layout.columns_mut(column).enumerate() {
                for (out, (gki, gli)) in rows.iter_mut().zip(gk.iter().zip(gl)) {
                    *out = twin * (gki * gl[j] + gli * gk[j]);
                }
            }
        }
    }

    /// `d_post = ∂Σ'/∂z_k` for `z = [μ, a]` (the mean or an input moves `A` and `C`).
    fn covariance_derivative(&mut self, transition: &BeliefStep, k: usize) {
        let (n, nx, ekf) = (self.n, self.nx, &transition.ekf);
        // dA: only the state rows of the joint A depend on z; row i is column k of the symmetric
        // Hessian of f_i.
        let mut moves_a = false;
        let d_a = self.d_a.as_mut_slice();
        for (i, h) in transition.dynamics_hessians.iter().enumerate() {
            let h_k = &h.as_slice()[k * h.nrows()..k * h.nrows() + n];
            for (j, v) in h_k.iter().enumerate() {
                d_a[j * n + i] = *v;
                moves_a |= *v != 0.0;
            }
        }
        self.d_post.as_mut_slice().fill(0.0);
        if moves_a {
            // L (dA Σ Aᵀ + A Σ dAᵀ) Lᵀ = X + Xᵀ with X = L dA (Σ Gᵀ).
            set_product(
                &mut self.tmp,
                1.0,
                view(&ekf.gain_complement),
                view(&self.d_a),
            );
            set_product(&mut self.tmp2, 1.0, view(&self.tmp), view(&self.cov_gt));
            add_symmetric_sum(&mut self.d_post, 1.0, &self.tmp2);
        }

        if !self.observation_curved {
            return;
        }
        // dC from the move of the predicted mean, dμ' = A e_k or B e_j.
        let column = if k < n {
            ekf.a.column(k)
        } else {
            ekf.b.column(k - n)
        };
        self.d_mean.copy_from(&column);
        self.d_c.fill(0.0);
        let mut moves_c = false;
        for (o, h) in self.observation_hessians.iter().enumerate() {
            for l in 0..nx {
                let v: f64 = (0..nx).map(|m| h[(l, m)] * self.d_mean[m]).sum();
                self.d_c[(o, l)] = v;
                moves_c |= v != 0.0;
            }
        }
        if moves_c {
            // − K dC Σp Lᵀ − its transpose
            set_product(&mut self.tmp, 1.0, view(&ekf.gain), view(&self.d_c));
            set_product(
                &mut self.tmp2,
                1.0,
                view(&self.tmp),
                view(&ekf.predicted_cov),
            );
            let l_t = view(&ekf.gain_complement).transpose();
            set_product(&mut self.tmp, 1.0, view(&self.tmp2), l_t);
            add_symmetric_sum(&mut self.d_post, -1.0, &self.tmp);
        }
    }
}
