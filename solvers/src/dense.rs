//! Dense products on nalgebra storage through faer's `matmul`: blocked kernels at belief sizes,
//! transposes read in place, and no allocation per call (nalgebra's large-matrix path allocates
//! packing buffers on every product, which a planner iteration must not do).

use faer::{Accum, MatMut, MatRef, Par, linalg::matmul::matmul};
use nalgebra::DMatrix;

/// A faer view of a column-major nalgebra matrix, without copying.
pub(crate) fn view(m: &DMatrix<f64>) -> MatRef<'_, f64> {
    MatRef::from_column_major_slice(m.as_slice(), m.nrows(), m.ncols())
}

fn view_mut(m: &mut DMatrix<f64>) -> MatMut<'_, f64> {
    let (rows, cols) = m.shape();
    MatMut::from_column_major_slice_mut(m.as_mut_slice(), rows, cols)
}

/// `out = alpha · a · b`.
pub(crate) fn set_product(
    out: &mut DMatrix<f64>,
    alpha: f64,
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
) {
    matmul(view_mut(out), Accum::Replace, a, b, alpha, Par::Seq);
}

/// `out += alpha · a · b`.
pub(crate) fn add_product(
    out: &mut DMatrix<f64>,
    alpha: f64,
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
) {
    matmul(view_mut(out), Accum::Add, a, b, alpha, Par::Seq);
}

/// `out += sign · (x + xᵀ)` for square `x`, entry by entry as `(out + sign·x) + sign·xᵀ`: the
/// result is symmetric whenever `out` was. On slices, because nalgebra's element iterators cost
/// several instructions per entry, as much as the small products themselves.
pub(crate) fn add_symmetric_sum(out: &mut DMatrix<f64>, sign: f64, x: &DMatrix<f64>) {
    let n = x.nrows();
    debug_assert_eq!((out.shape(), x.ncols()), ((n, n), n));
    let (out, x) = (out.as_mut_slice(), x.as_slice());
    for j in 0..n {
        for i in 0..n {
            out[j * n + i] = (out[j * n + i] + sign * x[j * n + i]) + sign * x[i * n + j];
        }
    }
}
