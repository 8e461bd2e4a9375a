//! The belief-space cost of BiLQR (docs/spec.md §3, paper eq. for `R_t(b, a)`) as a function of the
//! belief vector `b = [μ, vech(Σ)]`, with its gradient and a diagonal positive semidefinite
//! Hessian.
//!
//! An off-diagonal vech entry stands for two entries of Σ, so its weight counts twice. Trace has
//! no curvature, and logdet is concave in Σ: iLQR keeps their positive semidefinite part (zero)
//! and leaves step control to the regularisation and the line search.

use nalgebra::{DMatrix, DVector};

use super::belief_dynamics::VechLayout;
use crate::cost::{Cost, UncertaintyMeasure};

/// First and second derivatives of one stage's cost; the Hessians are diagonal.
pub struct Derivatives {
    pub l_b: DVector<f64>,
    pub l_bb: DVector<f64>,
    pub l_a: DVector<f64>,
    pub l_aa: DVector<f64>,
}

impl Derivatives {
    pub fn new(nb: usize, na: usize) -> Self {
        Self {
            l_b: DVector::zeros(nb),
            l_bb: DVector::zeros(nb),
            l_a: DVector::zeros(na),
            l_aa: DVector::zeros(na),
        }
    }
}

pub struct Objective {
    cost: Cost,
    n: usize,
    nx: usize,
    layout: VechLayout,
    /// Buffers for logdet: Σθθ (factorised in place) and its inverse.
    theta_block: DMatrix<f64>,
    theta_inverse: DMatrix<f64>,
}

impl Objective {
    pub fn new(cost: Cost, n: usize, nx: usize) -> Self {
        Self {
            cost,
            n,
            nx,
            layout: VechLayout::new(n),
            theta_block: DMatrix::zeros(n - nx, n - nx),
            theta_inverse: DMatrix::zeros(n - nx, n - nx),
        }
    }

    fn is_theta(&self, i: usize, j: usize) -> bool {
        i >= self.nx && j >= self.nx
    }

    /// Weight of a vech entry's square in the quadratic measure, counting symmetric twins.
    fn square_weight(&self, i: usize, j: usize) -> f64 {
        let multiplicity = if i == j { 1.0 } else { 2.0 };
        let lambda = if self.is_theta(i, j) && self.cost.measure == UncertaintyMeasure::Quadratic {
            self.cost.lambda_theta
        } else if self.is_theta(i, j) {
            0.0
        } else {
            self.cost.lambda_rest
        };
        multiplicity * lambda
    }

    pub fn stage(&self, b: &DVector<f64>, a: &[f64]) -> f64 {
        self.cost.stage(&b.as_slice()[..self.nx], a)
    }

    /// Terminal cost; infinite where logdet meets a Σθθ that is not positive definite.
    pub fn terminal(&mut self, b: &DVector<f64>) -> f64 {
        let vech = &b.as_slice()[self.n..];
        let mut total = self.cost.terminal_state(&b.as_slice()[..self.nx]);
        for (v, (i, j)) in vech.iter().zip(self.layout.pairs()) {
            total += self.square_weight(*i, *j) * v * v;
        }
        total
            + match self.cost.measure {
                UncertaintyMeasure::Quadratic => 0.0,
                UncertaintyMeasure::Trace => self.cost.lambda_theta * self.theta_trace(vech),
                UncertaintyMeasure::Logdet => match self.theta_logdet(vech) {
                    Some(logdet) => self.cost.lambda_theta * logdet,
                    None => f64::INFINITY,
                },
            }
    }

    fn theta_trace(&self, vech: &[f64]) -> f64 {
        let pairs = self.layout.pairs().iter();
        vech.iter()
            .zip(pairs)
            .filter(|(_, (i, j))| i == j && self.is_theta(*i, *j))
            .map(|(v, _)| *v)
            .sum()
    }

    /// `log det Σθθ`, leaving `Σθθ⁻¹` in `theta_inverse` for the gradient. Factorises in the
    /// preallocated buffer; only a failed factorisation allocates a new one.
    fn theta_logdet(&mut self, vech: &[f64]) -> Option<f64> {
        let nx = self.nx;
        let mut block = std::mem::replace(&mut self.theta_block, DMatrix::zeros(0, 0));
        for (v, (i, j)) in vech.iter().zip(self.layout.pairs()) {
            if self.is_theta(*i, *j) {
                block[(i - nx, j - nx)] = *v;
                block[(j - nx, i - nx)] = *v;
            }
        }
        let Some(chol) = block.cholesky() else {
            self.theta_block = DMatrix::zeros(self.n - nx, self.n - nx);
            return None;
        };
        let factor = chol.l_dirty();
        let logdet = (0..factor.nrows()).map(|i| 2.0 * factor[(i, i)].ln()).sum();
        self.theta_inverse.fill_with_identity();
        chol.solve_mut(&mut self.theta_inverse);
        self.theta_block = chol.unpack_dirty();
        Some(logdet)
    }

    pub fn stage_derivatives(&self, b: &DVector<f64>, a: &[f64], out: &mut Derivatives) {
        out.l_b.fill(0.0);
        out.l_bb.fill(0.0);
        self.mean_derivatives(b, &self.cost.state_weight, out);
        for (i, ai) in a.iter().enumerate() {
            let r = self.cost.input_weight[i];
            out.l_a[i] = 2.0 * r * ai;
            out.l_aa[i] = 2.0 * r;
        }
    }

    pub fn terminal_derivatives(&mut self, b: &DVector<f64>, out: &mut Derivatives) {
        out.l_b.fill(0.0);
        out.l_bb.fill(0.0);
        self.mean_derivatives(b, &self.cost.terminal_weight, out);
        let n = self.n;
        let vech = &b.as_slice()[n..];
        for (p, (v, (i, j))) in vech.iter().zip(self.layout.pairs()).enumerate() {
            let w = self.square_weight(*i, *j);
            out.l_b[n + p] = 2.0 * w * v;
            out.l_bb[n + p] = 2.0 * w;
        }
        let lambda = self.cost.lambda_theta;
        match self.cost.measure {
            UncertaintyMeasure::Quadratic => {}
            UncertaintyMeasure::Trace => {
                for (p, (i, j)) in self.layout.pairs().iter().enumerate() {
                    if i == j && self.is_theta(*i, *j) {
                        out.l_b[n + p] += lambda;
                    }
                }
            }
            UncertaintyMeasure::Logdet => {
                // d log det Σθθ = tr(Σθθ⁻¹ dΣθθ); callers only linearise finite trajectories.
                if self.theta_logdet(vech).is_some() {
                    let nx = self.nx;
                    for (p, (i, j)) in self.layout.pairs().iter().enumerate() {
                        if self.is_theta(*i, *j) {
                            let multiplicity = if i == j { 1.0 } else { 2.0 };
                            out.l_b[n + p] +=
                                lambda * multiplicity * self.theta_inverse[(i - nx, j - nx)];
                        }
                    }
                }
            }
        }
    }

    fn mean_derivatives(&self, b: &DVector<f64>, weight: &DVector<f64>, out: &mut Derivatives) {
        for i in 0..self.nx {
            out.l_b[i] = 2.0 * weight[i] * (b[i] - self.cost.goal[i]);
            out.l_bb[i] = 2.0 * weight[i];
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha20Rng;

    use super::*;

    const N: usize = 6;
    const NX: usize = 3;

    fn objective(measure: UncertaintyMeasure) -> Objective {
        let cost = Cost {
            goal: DVector::from_vec(vec![0.5, -1.0, 2.0]),
            state_weight: DVector::from_vec(vec![1.0, 0.0, 3.0]),
            input_weight: DVector::from_vec(vec![0.1]),
            terminal_weight: DVector::from_vec(vec![2.0, 0.5, 0.0]),
            measure,
            lambda_theta: 1.7,
            lambda_rest: 0.3,
        };
        Objective::new(cost, N, NX)
    }

    /// `[μ, vech(Σ)]` with a random mean and a random positive definite Σ.
    fn belief(rng: &mut ChaCha20Rng) -> DVector<f64> {
        let a = DMatrix::from_fn(N, N, |_, _| rng.random_range(-1.0..1.0));
        let cov = &a * a.transpose() + DMatrix::identity(N, N) * 0.5;
        let layout = VechLayout::new(N);
        let mut b = DVector::zeros(N + layout.len());
        for i in 0..N {
            b[i] = rng.random_range(-2.0..2.0);
        }
        layout.pack(&cov, &mut b.as_mut_slice()[N..]);
        b
    }

    /// Central differences of `f` along coordinate `k`: first and second derivative.
    fn differences(
        f: &mut dyn FnMut(&DVector<f64>) -> f64,
        b: &DVector<f64>,
        k: usize,
    ) -> (f64, f64) {
        let h = 1e-4;
        let (mut up, mut down) = (b.clone(), b.clone());
        up[k] += h;
        down[k] -= h;
        let (fu, f0, fd) = (f(&up), f(b), f(&down));
        ((fu - fd) / (2.0 * h), (fu - 2.0 * f0 + fd) / (h * h))
    }

    /// The terminal cost of docs/spec.md §3 from the whole matrix Σ: `(μx − g)ᵀ Q_N (μx − g) +
    /// Σ_ij Λ_ij Σ_ij²` plus `λθ H(Σθθ)` for the trace and logdet measures.
    fn assert_terminal_value(objective: &mut Objective, b: &DVector<f64>) {
        let cost = objective.cost.clone();
        let mut cov = DMatrix::zeros(N, N);
        VechLayout::new(N).unpack(&b.as_slice()[N..], &mut cov);
        let mut expected: f64 = (0..NX)
            .map(|i| cost.terminal_weight[i] * (b[i] - cost.goal[i]).powi(2))
            .sum();
        let theta = cov.view((NX, NX), (N - NX, N - NX)).into_owned();
        for i in 0..N {
            for j in 0..N {
                let in_theta = i >= NX && j >= NX;
                let lambda = match (in_theta, cost.measure) {
                    (true, UncertaintyMeasure::Quadratic) => cost.lambda_theta,
                    (true, _) => 0.0,
                    (false, _) => cost.lambda_rest,
                };
                expected += lambda * cov[(i, j)].powi(2);
            }
        }
        expected += cost.lambda_theta
            * match cost.measure {
                UncertaintyMeasure::Quadratic => 0.0,
                UncertaintyMeasure::Trace => theta.trace(),
                UncertaintyMeasure::Logdet => theta.determinant().ln(),
            };
        let got = objective.terminal(b);
        assert!(
            (got - expected).abs() < 1e-12 * (1.0 + expected.abs()),
            "{:?}: terminal {got}, from the whole Σ {expected}",
            cost.measure
        );
    }

    #[test]
    fn terminal_gradient_and_hessian_match_central_differences_for_every_measure() {
        let mut rng = ChaCha20Rng::seed_from_u64(7);
        for measure in [
            UncertaintyMeasure::Quadratic,
            UncertaintyMeasure::Trace,
            UncertaintyMeasure::Logdet,
        ] {
            let mut objective = objective(measure);
            let mut quadratic_part = self::objective(measure);
            for _ in 0..5 {
                let b = belief(&mut rng);
                assert_terminal_value(&mut objective, &b);
                let mut out = Derivatives::new(b.len(), 1);
                out.l_b.fill(f64::NAN);
                out.l_bb.fill(f64::NAN);
                objective.terminal_derivatives(&b, &mut out);
                for k in 0..b.len() {
                    let (slope, curvature) = differences(&mut |b| objective.terminal(b), &b, k);
                    let scale = 1.0 + slope.abs();
                    assert!(
                        (out.l_b[k] - slope).abs() < 1e-6 * scale,
                        "{measure:?} ∂/∂b{k}: analytic {}, differences {slope}",
                        out.l_b[k]
                    );
                    // The Hessian keeps the positive semidefinite part: all of the quadratic
                    // measure's, none of logdet's concave curvature (trace has none).
                    let (_, convex) = differences(
                        &mut |b| {
                            let measure_part = match measure {
                                UncertaintyMeasure::Logdet => {
                                    let vech = &b.as_slice()[N..];
                                    quadratic_part.cost.lambda_theta
                                        * quadratic_part.theta_logdet(vech).unwrap()
                                }
                                _ => 0.0,
                            };
                            quadratic_part.terminal(b) - measure_part
                        },
                        &b,
                        k,
                    );
                    assert!(
                        (out.l_bb[k] - convex).abs() < 1e-5 * (1.0 + convex.abs()),
                        "{measure:?} ∂²/∂b{k}²: analytic {}, differences {convex}",
                        out.l_bb[k]
                    );
                    if measure != UncertaintyMeasure::Logdet {
                        assert!((curvature - convex).abs() < 1e-4 * (1.0 + convex.abs()));
                    }
                }
            }
        }
    }
}
