//! Products of small matrices as loops over column-major slices: at the joint sizes of the
//! plants (5, 12) a loop of unknown length costs several times its arithmetic, and a call to a
//! blocked product more than that, so square operands of size 12 or less go through a kernel of
//! fixed size. The results are those of the plain sums in the order written here.

use super::{ColumnMajor, ColumnMajorMut};

/// `⟨X, Y⟩ = Σ_ij X_ij Y_ij`.
pub(crate) fn frobenius(x: &impl ColumnMajor, y: &impl ColumnMajor) -> f64 {
    debug_assert_eq!(x.shape(), y.shape());
    x.entries()
        .iter()
        .zip(y.entries())
        .map(|(a, b)| a * b)
        .sum()
}

/// `out = a b`.
pub(crate) fn multiply(out: &mut impl ColumnMajorMut, a: &impl ColumnMajor, b: &impl ColumnMajor) {
    let ((a_rows, a_cols), (b_rows, b_cols)) = (a.shape(), b.shape());
    debug_assert_eq!((a_cols, out.shape()), (b_rows, (a_rows, b_cols)));
    product(out, a, b, false, false);
}

/// `out = aᵀ b`.
pub(crate) fn multiply_tn(
    out: &mut impl ColumnMajorMut,
    a: &impl ColumnMajor,
    b: &impl ColumnMajor,
) {
    let ((a_rows, a_cols), (b_rows, b_cols)) = (a.shape(), b.shape());
    debug_assert_eq!((a_rows, out.shape()), (b_rows, (a_cols, b_cols)));
    product(out, a, b, true, false);
}

/// `out = a bᵀ`.
pub(crate) fn multiply_nt(
    out: &mut impl ColumnMajorMut,
    a: &impl ColumnMajor,
    b: &impl ColumnMajor,
) {
    let ((a_rows, a_cols), (b_rows, b_cols)) = (a.shape(), b.shape());
    debug_assert_eq!((a_cols, out.shape()), (b_cols, (a_rows, b_rows)));
    product(out, a, b, false, true);
}

/// `out = op(a) op(b)`, through a kernel of fixed size when all three are square of size 12 or
/// less: at the joint sizes of the plants (5, 12) a loop of unknown length costs several times
/// its arithmetic.
fn product(
    out: &mut impl ColumnMajorMut,
    a: &impl ColumnMajor,
    b: &impl ColumnMajor,
    ta: bool,
    tb: bool,
) {
    let (rows, cols) = out.shape();
    let square = [a.shape(), b.shape()] == [(rows, rows); 2] && rows == cols;
    let (o, a, b) = (out.entries_mut(), a.entries(), b.entries());
    macro_rules! fixed {
        ($($size:literal)*) => {
            match rows {
                $($size if square => return square_product::<$size>(o, a, b, ta, tb),)*
                _ => {}
            }
        };
    }
    fixed!(1 2 3 4 5 6 7 8 9 10 11 12);
    let inner = a.len() / rows.max(1);
    for (j, column) in o.chunks_exact_mut(rows.max(1)).take(cols).enumerate() {
        column.fill(0.0);
        for p in 0..inner {
            let b_pj = if tb {
                b[p * cols + j]
            } else {
                b[j * inner + p]
            };
            if ta {
                for (i, c) in column.iter_mut().enumerate() {
                    *c += a[i * inner + p] * b_pj;
                }
            } else {
                for (c, a_ip) in column.iter_mut().zip(&a[p * rows..(p + 1) * rows]) {
                    *c += a_ip * b_pj;
                }
            }
        }
    }
}

/// `out = op(a) op(b)` for N×N column-major matrices.
fn square_product<const N: usize>(out: &mut [f64], a: &[f64], b: &[f64], ta: bool, tb: bool) {
    let (a, _) = a.as_chunks::<N>();
    let (b, _) = b.as_chunks::<N>();
    let (out, _) = out.as_chunks_mut::<N>();
    match (ta, tb) {
        (false, false) => {
            for (o, b_j) in out.iter_mut().zip(b) {
                let mut column = [0.0; N];
                for (a_p, b_pj) in a.iter().zip(b_j) {
                    for (c, a_ip) in column.iter_mut().zip(a_p) {
                        *c += a_ip * b_pj;
                    }
                }
                *o = column;
            }
        }
        (true, false) => {
            for (o, b_j) in out.iter_mut().zip(b) {
                for (c, a_i) in o.iter_mut().zip(a) {
                    *c = a_i.iter().zip(b_j).map(|(x, y)| x * y).sum();
                }
            }
        }
        (false, true) => {
            for (j, o) in out.iter_mut().enumerate() {
                let mut column = [0.0; N];
                for (a_p, b_p) in a.iter().zip(b) {
                    let b_jp = b_p[j];
                    for (c, a_ip) in column.iter_mut().zip(a_p) {
                        *c += a_ip * b_jp;
                    }
                }
                *o = column;
            }
        }
        (true, true) => unreachable!("no product of two transposes is formed"),
    }
}

/// `out += a bᵀ`, each entry's sum over the inner index formed first and then added.
pub(crate) fn add_product_nt(
    out: &mut impl ColumnMajorMut,
    a: &impl ColumnMajor,
    b: &impl ColumnMajor,
) {
    let ((rows, inner), (cols, b_inner)) = (a.shape(), b.shape());
    debug_assert_eq!((inner, out.shape()), (b_inner, (rows, cols)));
    let (o, a, b) = (out.entries_mut(), a.entries(), b.entries());
    for j in 0..cols {
        for i in 0..rows {
            o[j * rows + i] += (0..inner)
                .map(|p| a[p * rows + i] * b[p * cols + j])
                .sum::<f64>();
        }
    }
}

/// `m = m + mᵀ` for square `m`, in place: each pair below the diagonal summed once, the
/// diagonal doubled.
pub(crate) fn add_own_transpose(m: &mut impl ColumnMajorMut) {
    let n = m.shape().0;
    debug_assert_eq!(m.shape(), (n, n));
    let m = m.entries_mut();
    for j in 0..n {
        for i in 0..j {
            let sum = m[j * n + i] + m[i * n + j];
            m[j * n + i] = sum;
            m[i * n + j] = sum;
        }
        m[j * n + j] *= 2.0;
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::DMatrix;

    use super::*;

    /// Each kernel against nalgebra's product, at fixed sizes and beyond them, square or not.
    #[test]
    fn products_match_nalgebra_at_every_size_and_transpose() {
        let numbered = |rows: usize, cols: usize, seed: usize| {
            DMatrix::from_fn(rows, cols, |i, j| {
                ((i * 7 + j * 3 + seed) % 11) as f64 - 5.0
            })
        };
        for (rows, inner, cols) in [(5, 5, 5), (12, 12, 12), (1, 1, 1), (13, 13, 13), (3, 5, 4)] {
            let (a, b) = (numbered(rows, inner, 1), numbered(inner, cols, 2));
            let mut out = DMatrix::from_element(rows, cols, f64::NAN);
            multiply(&mut out, &a, &b);
            assert_eq!(out, &a * &b, "{rows}×{inner}×{cols}");
            let at = a.transpose();
            multiply_tn(&mut out, &at, &b);
            assert_eq!(out, &a * &b, "ᵀ {rows}×{inner}×{cols}");
            let bt = b.transpose();
            multiply_nt(&mut out, &a, &bt);
            assert_eq!(out, &a * &b, "{rows}×{inner}×{cols} ᵀ");
        }
    }

    #[test]
    fn sums_match_nalgebra() {
        let a = DMatrix::from_fn(3, 4, |i, j| (i * 5 + j * 2) as f64 - 4.0);
        let b = DMatrix::from_fn(2, 4, |i, j| (i * 3 + j * 7 % 5) as f64 - 1.5);
        let mut out = DMatrix::from_element(3, 2, 0.25);
        add_product_nt(&mut out, &a, &b);
        assert_eq!(out, DMatrix::from_element(3, 2, 0.25) + &a * b.transpose());

        let m = DMatrix::from_fn(4, 4, |i, j| (i * 4 + j) as f64);
        let mut sum = m.clone();
        add_own_transpose(&mut sum);
        assert_eq!(sum, &m + m.transpose());
        assert_eq!(frobenius(&a, &a), a.norm_squared());
    }
}
