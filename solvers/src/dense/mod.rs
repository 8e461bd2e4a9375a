//! The one place that multiplies dense matrices in `solvers`, with the copies and sums around
//! the products. Two kernels, each where it is faster, and each call site keeps its own, so that
//! every sum keeps its order of accumulation:
//!
//! - [`blocked`]: faer's `matmul` on nalgebra storage, at belief sizes and for the EKF's products;
//! - [`small`]: loops over column-major slices, with kernels of fixed size up to 12, for the
//!   joint-size products of BiLQR's curvature terms, where a call to a blocked product costs more
//!   than its arithmetic.
//!
//! Both read their operands through [`ColumnMajor`], which every contiguous nalgebra matrix is:
//! `DMatrix` today, and `SMatrix` (fixed-size kernels) or contiguous views the same way.

use nalgebra::{Dim, IsContiguous, Matrix, RawStorage, RawStorageMut};

pub(crate) mod blocked;
pub(crate) mod small;

pub(crate) use blocked::{add_product, set_block_product, set_product, view, view_mut};

/// A dense matrix stored column by column without gaps, read in place by the kernels.
pub(crate) trait ColumnMajor {
    /// `(rows, columns)`.
    fn shape(&self) -> (usize, usize);
    /// The entries, column after column.
    fn entries(&self) -> &[f64];
}

/// A [`ColumnMajor`] matrix the kernels may write.
pub(crate) trait ColumnMajorMut: ColumnMajor {
    fn entries_mut(&mut self) -> &mut [f64];
}

impl<R: Dim, C: Dim, S: RawStorage<f64, R, C> + IsContiguous> ColumnMajor for Matrix<f64, R, C, S> {
    fn shape(&self) -> (usize, usize) {
        Matrix::shape(self)
    }

    fn entries(&self) -> &[f64] {
        self.as_slice()
    }
}

impl<R: Dim, C: Dim, S: RawStorageMut<f64, R, C> + IsContiguous> ColumnMajorMut
    for Matrix<f64, R, C, S>
{
    fn entries_mut(&mut self) -> &mut [f64] {
        self.as_mut_slice()
    }
}

/// `out += sign · (x + xᵀ)` for square `x`, entry by entry as `(out + sign·x) + sign·xᵀ`: the
/// result is symmetric whenever `out` was. On slices, because nalgebra's element iterators cost
/// several instructions per entry, as much as the small products themselves.
pub(crate) fn add_symmetric_sum(out: &mut impl ColumnMajorMut, sign: f64, x: &impl ColumnMajor) {
    let n = x.shape().0;
    debug_assert_eq!((out.shape(), x.shape()), ((n, n), (n, n)));
    let (out, x) = (out.entries_mut(), x.entries());
    for j in 0..n {
        for i in 0..n {
            out[j * n + i] = (out[j * n + i] + sign * x[j * n + i]) + sign * x[i * n + j];
        }
    }
}

/// Copies `src` into `out` with its top-left corner at `(row, col)`, a column slice at a time.
pub(crate) fn copy_block(
    out: &mut impl ColumnMajorMut,
    (row, col): (usize, usize),
    src: &impl ColumnMajor,
) {
    let ((rows, src_cols), (stride, out_cols)) = (src.shape(), out.shape());
    assert!(
        row + rows <= stride && col + src_cols <= out_cols,
        "a {rows}×{src_cols} block at ({row}, {col}) does not fit in {stride}×{out_cols}"
    );
    let out = &mut out.entries_mut()[col * stride + row..];
    for (j, column) in src.entries().chunks_exact(rows.max(1)).enumerate() {
        out[j * stride..j * stride + rows].copy_from_slice(column);
    }
}

/// `out = srcᵀ`.
pub(crate) fn transpose_into(out: &mut impl ColumnMajorMut, src: &impl ColumnMajor) {
    let (rows, cols) = src.shape();
    assert_eq!(
        out.shape(),
        (cols, rows),
        "a transpose must have the swapped shape"
    );
    let out = out.entries_mut();
    for (j, column) in src.entries().chunks_exact(rows.max(1)).enumerate() {
        for (i, v) in column.iter().enumerate() {
            out[i * cols + j] = *v;
        }
    }
}

/// `out = I`.
pub(crate) fn set_identity(out: &mut impl ColumnMajorMut) {
    let rows = out.shape().0;
    let data = out.entries_mut();
    data.fill(0.0);
    data.iter_mut().step_by(rows + 1).for_each(|d| *d = 1.0);
}

#[cfg(test)]
mod tests {
    use nalgebra::DMatrix;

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
