//! The dominant product of BiLQR's backward pass, `Q_bb = Ãᵀ (V Ã)`, with nalgebra and with faer
//! at the belief sizes of cart-pole (20), the aircraft (90) and the scaling study (~1,000), to
//! choose the dense back end on numbers rather than on reputation.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use faer::{Accum, Mat, Par, linalg::matmul::matmul};
use nalgebra::DMatrix;

fn filled(nb: usize, salt: f64) -> DMatrix<f64> {
    DMatrix::from_fn(nb, nb, |i, j| {
        ((i * 31 + j * 17) as f64 * 0.001 + salt).sin()
    })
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
        let fa = Mat::<f64>::from_fn(nb, nb, |i, j| a[(i, j)]);
        let fv = Mat::<f64>::from_fn(nb, nb, |i, j| v[(i, j)]);
        let (mut fva, mut fq) = (Mat::<f64>::zeros(nb, nb), Mat::<f64>::zeros(nb, nb));
        group.bench_with_input(BenchmarkId::new("faer", nb), &nb, |b, _| {
            b.iter(|| {
                matmul(
                    fva.as_mut(),
                    Accum::Replace,
                    black_box(fv.as_ref()),
                    black_box(fa.as_ref()),
                    1.0,
                    Par::Seq,
                );
                matmul(
                    fq.as_mut(),
                    Accum::Replace,
                    fa.transpose(),
                    fva.as_ref(),
                    1.0,
                    Par::Seq,
                );
            })
        });
    }
    group.finish();
}

criterion_group!(benches, backward_product);
criterion_main!(benches);
