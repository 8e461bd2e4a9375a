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
