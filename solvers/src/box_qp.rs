//! Box-constrained QP `min ½ xᵀHx + gᵀx, lo ≤ x ≤ hi` by projected Newton, as in control-limited
//! DDP (Tassa, Mansard & Todorov 2014): Newton steps on the free inputs, a projected Armijo line
//! search, and the final free set for the feedback gain. Sized for the few inputs of a plant; all
//! buffers are preallocated, one Cholesky buffer per possible number of free inputs.

use nalgebra::{Cholesky, DMatrix, DVector, Dyn};

const MAX_ITERATIONS: usize = 100;
const ARMIJO: f64 = 0.1;
const STEP_SHRINK: f64 = 0.6;
const MIN_STEP: f64 = 1e-12;
const GRADIENT_TOLERANCE: f64 = 1e-12;

/// `H_ff`, the block of `H` on the free inputs, has no Cholesky factor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NotPositiveDefinite;

/// The projected-Newton solver of the box-constrained QP, with its preallocated buffers.
pub struct BoxQp {
    free: Vec<bool>,
    free_count: usize,
    /// `factors[k]` holds the k×k Cholesky buffer of `H_ff` when `k` inputs are free.
    factors: Vec<Option<Cholesky<f64, Dyn>>>,
    /// `rhs[k]`: k×cols buffer to solve `H_ff X = B_f` for the feedback gain.
    rhs: Vec<DMatrix<f64>>,
    grad: DVector<f64>,
    step: DVector<f64>,
    candidate: DVector<f64>,
    hx: DVector<f64>,
    free_grad: Vec<DVector<f64>>,
}

impl BoxQp {
    /// A solver for `n` unknowns whose feedback right-hand sides have `cols` columns.
    pub fn new(n: usize, cols: usize) -> Self {
        Self {
            free: vec![true; n],
            free_count: n,
            factors: (0..=n)
                .map(|k| Some(Cholesky::pack_dirty(DMatrix::zeros(k, k))))
                .collect(),
            rhs: (0..=n).map(|k| DMatrix::zeros(k, cols)).collect(),
            grad: DVector::zeros(n),
            step: DVector::zeros(n),
            candidate: DVector::zeros(n),
            hx: DVector::zeros(n),
            free_grad: (0..=n).map(DVector::zeros).collect(),
        }
    }

    /// Minimises from the start `x` (projected into the box first); `x` holds the solution.
    pub fn solve(
        &mut self,
        h: &DMatrix<f64>,
        g: &DVector<f64>,
        lo: &DVector<f64>,
        hi: &DVector<f64>,
        x: &mut DVector<f64>,
    ) -> Result<(), NotPositiveDefinite> {
        project(x, lo, hi);
        for _ in 0..MAX_ITERATIONS {
            let value = self.value(h, g, x);
            self.mark_free(h, g, lo, hi, x);
            if self.free_count == 0 {
                return Ok(());
            }
            self.factor_free(h)?;
            let k = self.free_count;
            let free_grad = &mut self.free_grad[k];
            for (slot, i) in free_indices(&self.free).enumerate() {
                free_grad[slot] = self.grad[i];
            }
            if free_grad.amax() <= GRADIENT_TOLERANCE {
                return Ok(());
            }
            self.factors[k]
                .as_ref()
                .expect("factored above")
                .solve_mut(free_grad);
            self.step.fill(0.0);
            for (slot, i) in free_indices(&self.free).enumerate() {
                self.step[i] = -self.free_grad[k][slot];
            }
            let slope = self.grad.dot(&self.step);
            let mut alpha = 1.0;
            let mut improved = false;
            while alpha >= MIN_STEP {
                self.candidate.copy_from(x);
                self.candidate.axpy(alpha, &self.step, 1.0);
                project(&mut self.candidate, lo, hi);
                let candidate = std::mem::replace(&mut self.candidate, DVector::zeros(0));
                let new_value = self.value(h, g, &candidate);
                self.candidate = candidate;
                if new_value - value <= ARMIJO * alpha * slope && new_value < value {
                    improved = true;
                    break;
                }
                alpha *= STEP_SHRINK;
            }
            if !improved {
                break;
            }
            x.copy_from(&self.candidate);
        }
        self.mark_free(h, g, lo, hi, x);
        self.factor_free(h)
    }

    /// Which inputs the solution leaves free (not held at a bound by the gradient).
    pub fn free(&self) -> &[bool] {
        &self.free
    }

    /// `out = −H_ff⁻¹ B_f` on the free rows and zero on the clamped rows, after `solve`.
    pub fn feedback(&mut self, b: &DMatrix<f64>, out: &mut DMatrix<f64>) {
        out.fill(0.0);
        let k = self.free_count;
        if k == 0 {
            return;
        }
        let factor = self.factors[k].as_ref().expect("factored by solve");
        let free_rows = free_indices(&self.free);
        if k == 1 {
            // nalgebra's two triangular solves of one unknown are these two divisions, without
            // their set-up for each of the nb columns (cart-pole: 3.4k instructions a call).
            let i = free_rows.clone().next().expect("one input is free");
            let l = factor.l_dirty()[(0, 0)];
            for (o, v) in out.row_mut(i).iter_mut().zip(b.row(i).iter()) {
                *o = -(v / l / l);
            }
            return;
        }
        let rhs = &mut self.rhs[k];
        for (slot, i) in free_rows.clone().enumerate() {
            rhs.row_mut(slot).copy_from(&b.row(i));
        }
        factor.solve_mut(rhs);
        for (slot, i) in free_rows.enumerate() {
            for (o, r) in out.row_mut(i).iter_mut().zip(rhs.row(slot).iter()) {
                *o = -r;
            }
        }
    }

    fn value(&mut self, h: &DMatrix<f64>, g: &DVector<f64>, x: &DVector<f64>) -> f64 {
        self.hx.gemv(1.0, h, x, 0.0);
        0.5 * x.dot(&self.hx) + g.dot(x)
    }

    fn mark_free(
        &mut self,
        h: &DMatrix<f64>,
        g: &DVector<f64>,
        lo: &DVector<f64>,
        hi: &DVector<f64>,
        x: &DVector<f64>,
    ) {
        self.grad.copy_from(g);
        self.grad.gemv(1.0, h, x, 1.0);
        self.free_count = 0;
        for i in 0..x.len() {
            let held_low = x[i] <= lo[i] && self.grad[i] > 0.0;
            let held_high = x[i] >= hi[i] && self.grad[i] < 0.0;
            self.free[i] = !(held_low || held_high);
            self.free_count += usize::from(self.free[i]);
        }
    }

    fn factor_free(&mut self, h: &DMatrix<f64>) -> Result<(), NotPositiveDefinite> {
        let k = self.free_count;
        let mut buffer = self.factors[k]
            .take()
            .expect("restored after use")
            .unpack_dirty();
        let rows = free_indices(&self.free);
        for (a, i) in rows.clone().enumerate() {
            for (b, j) in rows.clone().enumerate() {
                buffer[(a, b)] = h[(i, j)];
            }
        }
        match Cholesky::new(buffer) {
            Some(chol) => {
                self.factors[k] = Some(chol);
                Ok(())
            }
            None => {
                self.factors[k] = Some(Cholesky::pack_dirty(DMatrix::zeros(k, k)));
                Err(NotPositiveDefinite)
            }
        }
    }
}

fn project(x: &mut DVector<f64>, lo: &DVector<f64>, hi: &DVector<f64>) {
    for i in 0..x.len() {
        x[i] = x[i].clamp(lo[i], hi[i]);
    }
}

fn free_indices(free: &[bool]) -> impl Iterator<Item = usize> + Clone + '_ {
    free.iter().enumerate().filter(|(_, f)| **f).map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `H = [[4, 1], [1, 2.7]]`, `B` 2×40.
    fn problem() -> (DMatrix<f64>, DMatrix<f64>) {
        let h = DMatrix::from_row_slice(2, 2, &[4.0, 1.0, 1.0, 2.7]);
        let b = DMatrix::from_fn(2, 40, |i, j| (1 + i + 3 * j) as f64 / 7.0 - 0.9);
        (h, b)
    }

    #[test]
    fn without_active_bounds_it_is_the_newton_step_and_gain() {
        let (h, b) = problem();
        let g = DVector::from_vec(vec![1.0, -2.0]);
        let wide = DVector::from_element(2, 100.0);
        let mut qp = BoxQp::new(2, 40);
        let mut x = DVector::zeros(2);
        qp.solve(&h, &g, &(-&wide), &wide, &mut x).unwrap();
        let inverse = h.clone().try_inverse().unwrap();
        assert!((&x + &inverse * &g).amax() < 1e-12, "{x}");
        let mut gain = DMatrix::zeros(2, 40);
        qp.feedback(&b, &mut gain);
        assert!((&gain + &inverse * &b).amax() < 1e-12, "{gain}");
    }

    /// The gradient pushes input 0 onto its upper bound: its gain row is zero and input 1's is
    /// nalgebra's Cholesky solve of the 1×1 free block, to the bit.
    #[test]
    fn an_input_held_at_a_bound_gets_no_feedback() {
        let (h, b) = problem();
        let g = DVector::from_vec(vec![-40.0, 0.5]);
        let (lo, hi) = (
            DVector::from_element(2, -1.0),
            DVector::from_element(2, 1.0),
        );
        let mut qp = BoxQp::new(2, 40);
        let mut x = DVector::zeros(2);
        qp.solve(&h, &g, &lo, &hi, &mut x).unwrap();
        assert_eq!(qp.free(), &[false, true]);
        assert_eq!(x[0], 1.0);
        let mut gain = DMatrix::zeros(2, 40);
        qp.feedback(&b, &mut gain);
        let mut expected = b.rows(1, 1).into_owned();
        Cholesky::new(h.view((1, 1), (1, 1)).into_owned())
            .unwrap()
            .solve_mut(&mut expected);
        assert_eq!(gain.row(0).amax(), 0.0);
        assert_eq!(gain.row(1).into_owned(), -expected);
    }
}
