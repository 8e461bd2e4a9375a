//! Dense products on nalgebra storage through faer's `matmul`: blocked kernels at belief sizes,
//! transposes read in place, and no allocation per call (nalgebra's large-matrix path allocates
//! packing buffers on every product, which a planner iteration must not do).

use faer::linalg::matmul::{
    matmul,
    triangular::{self, BlockStructure},
};
use faer::{Accum, MatMut, MatRef, Par};
use nalgebra::DMatrix;

/// A faer view of a column-major nalgebra matrix, without copying.
pub(crate) fn view(m: &DMatrix<f64>) -> MatRef<'_, f64> {
    MatRef::from_column_major_slice(m.as_slice(), m.nrows(), m.ncols())
}

pub(crate) fn view_mut(m: &mut DMatrix<f64>) -> MatMut<'_, f64> {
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

/// Copies `src` into `out` with its top-left corner at `(row, col)`, a column slice at a time.
pub(crate) fn copy_block(out: &mut DMatrix<f64>, (row, col): (usize, usize), src: &DMatrix<f64>) {
    let (rows, stride) = (src.nrows(), out.nrows());
    assert!(
        row + rows <= stride && col + src.ncols() <= out.ncols(),
        "a {rows}×{} block at ({row}, {col}) does not fit in {stride}×{}",
        src.ncols(),
        out.ncols()
    );
    let out = &mut out.as_mut_slice()[col * stride + row..];
    for (j, column) in src.as_slice().chunks_exact(rows.max(1)).enumerate() {
        out[j * stride..j * stride + rows].copy_from_slice(column);
    }
}

/// `out = srcᵀ`.
pub(crate) fn transpose_into(out: &mut DMatrix<f64>, src: &DMatrix<f64>) {
    let (rows, cols) = src.shape();
    assert_eq!(
        out.shape(),
        (cols, rows),
        "a transpose must have the swapped shape"
    );
    let out = out.as_mut_slice();
    for (j, column) in src.as_slice().chunks_exact(rows.max(1)).enumerate() {
        for (i, v) in column.iter().enumerate() {
            out[i * cols + j] = *v;
        }
    }
}

/// `out = I`.
pub(crate) fn set_identity(out: &mut DMatrix<f64>) {
    let rows = out.nrows();
    let data = out.as_mut_slice();
    data.fill(0.0);
    data.iter_mut().step_by(rows + 1).for_each(|d| *d = 1.0);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numbered(rows: usize, cols: usize) -> DMatrix<f64> {
        DMatrix::from_fn(rows, cols, |i, j| (1 + i + 10 * j) as f64)
    }

    #[test]
    fn slice_helpers_agree_with_nalgebra() {
        let src = numbered(2, 3);
        let mut out = DMatrix::from_element(4, 5, -1.0);
        copy_block(&mut out, (1, 2), &src);
        let mut expected = DMatrix::from_element(4, 5, -1.0);
        expected.view_mut((1, 2), (2, 3)).copy_from(&src);
        assert_eq!(out, expected);

        let mut transposed = DMatrix::zeros(3, 2);
        transpose_into(&mut transposed, &src);
        assert_eq!(transposed, src.transpose());

        let mut identity = numbered(4, 4);
        set_identity(&mut identity);
        assert_eq!(identity, DMatrix::identity(4, 4));

        let (x, mut sum) = (numbered(3, 3), DMatrix::from_element(3, 3, 0.5));
        add_symmetric_sum(&mut sum, -1.0, &x);
        assert_eq!(sum, DMatrix::from_element(3, 3, 0.5) - (&x + x.transpose()));
    }
}
