//! Dense products on nalgebra storage through faer's `matmul`: blocked kernels at belief sizes,
//! transposes read in place, and no allocation per call (nalgebra's large-matrix path allocates
//! packing buffers on every product, which a planner iteration must not do).

use faer::linalg::matmul::{
    matmul,
    triangular::{self, BlockStructure},
};
use faer::{Accum, MatMut, MatRef, Par};

use super::{ColumnMajor, ColumnMajorMut};

/// A faer view of a column-major matrix, without copying.
pub(crate) fn view(m: &impl ColumnMajor) -> MatRef<'_, f64> {
    let (rows, cols) = m.shape();
    MatRef::from_column_major_slice(m.entries(), rows, cols)
}

pub(crate) fn view_mut(m: &mut impl ColumnMajorMut) -> MatMut<'_, f64> {
    let (rows, cols) = m.shape();
    MatMut::from_column_major_slice_mut(m.entries_mut(), rows, cols)
}

/// `out = alpha · a · b`.
pub(crate) fn set_product(
    out: &mut impl ColumnMajorMut,
    alpha: f64,
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
) {
    matmul(view_mut(out), Accum::Replace, a, b, alpha, Par::Seq);
}

/// `out = a · b` on the `structure` part of a view. A rectangular one skips the triangular
/// product's dispatch, which costs as much as a small product.
pub(crate) fn set_block_product(
    out: MatMut<'_, f64>,
    structure: BlockStructure,
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
) {
    if structure.is_dense() {
        matmul(out, Accum::Replace, a, b, 1.0, Par::Seq);
    } else {
        let whole = BlockStructure::Rectangular;
        triangular::matmul(
            out,
            structure,
            Accum::Replace,
            a,
            whole,
            b,
            whole,
            1.0,
            Par::Seq,
        );
    }
}

/// `out += alpha · a · b`.
pub(crate) fn add_product(
    out: &mut impl ColumnMajorMut,
    alpha: f64,
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
) {
    matmul(view_mut(out), Accum::Add, a, b, alpha, Par::Seq);
}
