//! The dominant product of BiLQR's backward pass, `Q_bb = Ãᵀ (V Ã)`, with nalgebra and with faer
//! at the belief sizes of cart-pole (20), the aircraft (90) and the scaling study (~1,000), to
//! choose the dense back end on numbers rather than on reputation. Fixed-size nalgebra storage is
//! timed beside them at the cart-pole's sizes, for the backward pass and for the EKF's `A Σ Aᵀ` at
//! joint size 5, where the sizes are known at compile time.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use faer::{Accum, Mat, Par, linalg::matmul::matmul};
use nalgebra::{DMatrix, SMatrix};

fn filled(nb: usize, salt: f64) -> DMatrix<f64> {
    DMatrix::from_fn(nb, nb, |i, j| {
        ((i * 31 + j * 17) as f64 * 0.001 + salt).sin()
    })
}

fn fixed<const N: usize>(m: &DMatrix<f64>) -> SMatrix<f64, N, N> {
    SMatrix::from_column_slice(m.as_slice())
}

fn faer_copy(m: &DMatrix<f64>) -> Mat<f64> {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
}

/// `out = left · right` (transposed as asked) through faer, single-threaded.
fn faer_product(out: &mut Mat<f64>, left: faer::MatRef<f64>, right: faer::MatRef<f64>) {
    matmul(out.as_mut(), Accum::Replace, left, right, 1.0, Par::Seq);
}

fn backward_product(c: &mut Criterion) {
    let mut group = c.benchmark_group("backward_pass_product");
    for nb in [20usize, 90, 275, 1000] {
        let (a, v) = (filled(nb, 0.1), filled(nb, 0.7));
        let a_t = a.transpose();
        let (mut va, mut q) = (DMatrix::zeros(nb, nb), DMatrix::zeros(nb, nb));
        group.bench_with_input(BenchmarkId::new("nalgebra", nb), &nb, |b, _| {
            b.iter(|| {
                va.gemm(1.0, black_box(&v), black_box(&a), 0.0);
                q.gemm(1.0, &a_t, &va, 0.0);
            })
        });
        let (fa, fv) = (faer_copy(&a), faer_copy(&v));
        let (mut fva, mut fq) = (Mat::<f64>::zeros(nb, nb), Mat::<f64>::zeros(nb, nb));
        group.bench_with_input(BenchmarkId::new("faer", nb), &nb, |b, _| {
            b.iter(|| {
                faer_product(&mut fva, black_box(fv.as_ref()), black_box(fa.as_ref()));
                faer_product(&mut fq, fa.transpose(), fva.as_ref());
            })
        });
        if nb == 20 {
            let (sa, sv) = (fixed::<20>(&a), fixed::<20>(&v));
            group.bench_with_input(BenchmarkId::new("nalgebra-fixed", nb), &nb, |b, _| {
                b.iter(|| black_box(&sa).tr_mul(&(black_box(&sv) * black_box(&sa))))
            });
        }
    }
    group.finish();
}

/// The EKF's predicted covariance `A Σ Aᵀ` at the cart-pole's joint size, the kind of small
/// product the linearisation and the line search's EKF steps make by the hundred an iteration.
fn ekf_product(c: &mut Criterion) {
    let mut group = c.benchmark_group("ekf_product");
    let n = 5;
    let (a, sigma) = (filled(n, 0.3), filled(n, 0.9));
    let (fa, fs) = (faer_copy(&a), faer_copy(&sigma));
    let (mut fas, mut out) = (Mat::<f64>::zeros(n, n), Mat::<f64>::zeros(n, n));
    group.bench_with_input(BenchmarkId::new("faer", n), &n, |b, _| {
        b.iter(|| {
            faer_product(&mut fas, black_box(fa.as_ref()), black_box(fs.as_ref()));
            faer_product(&mut out, fas.as_ref(), fa.transpose());
        })
    });
    let (sa, ss) = (fixed::<5>(&a), fixed::<5>(&sigma));
    group.bench_with_input(BenchmarkId::new("nalgebra-fixed", n), &n, |b, _| {
        b.iter(|| black_box(&sa) * black_box(&ss) * black_box(&sa).transpose())
    });
    group.finish();
}

criterion_group!(benches, backward_product, ekf_product);
criterion_main!(benches);
