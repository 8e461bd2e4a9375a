//! The dominant product of BiLQR's backward pass, `Q_bb = Ãᵀ (V Ã)`, with nalgebra and with faer
//! at the belief sizes of cart-pole (20), the aircraft (90) and the scaling study (~1,000), to
//! choose the dense back end on numbers rather than on reputation. Fixed-size nalgebra storage is
//! timed beside them at the cart-pole's sizes, for the backward pass and for the EKF's `A Σ Aᵀ` at
//! joint size 5, where the sizes are known at compile time, and (`small_product_crossover`) the
//! same `A Σ Aᵀ` at every joint size from 2 to 20 both ways, with the figure of where fixed-size
//! storage stops paying.

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use faer::{Accum, Mat, Par, linalg::matmul::matmul};
use nalgebra::{DMatrix, SMatrix};
use plotters::prelude::*;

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

const CROSSOVER: &str = "small_product_crossover";

/// Nanoseconds a call of `product`, the best of nine rounds of 4,000 calls.
fn nanoseconds(mut product: impl FnMut()) -> f64 {
    (0..9)
        .map(|_| {
            let started = Instant::now();
            for _ in 0..4000 {
                product();
            }
            started.elapsed().as_secs_f64() * 1e9 / 4000.0
        })
        .fold(f64::INFINITY, f64::min)
}

/// `A Σ Aᵀ` at joint size `N`: (n, fixed-size nanoseconds, faer nanoseconds).
fn both_ways<const N: usize>() -> (usize, f64, f64) {
    let (a, sigma) = (filled(N, 0.3), filled(N, 0.9));
    let (sa, ss) = (fixed::<N>(&a), fixed::<N>(&sigma));
    let fixed_ns = nanoseconds(|| {
        black_box(black_box(&sa) * black_box(&ss) * black_box(&sa).transpose());
    });
    let (fa, fs) = (faer_copy(&a), faer_copy(&sigma));
    let (mut fas, mut out) = (Mat::<f64>::zeros(N, N), Mat::<f64>::zeros(N, N));
    let faer_ns = nanoseconds(|| {
        faer_product(&mut fas, black_box(fa.as_ref()), black_box(fs.as_ref()));
        faer_product(&mut out, fas.as_ref(), fa.transpose());
        black_box(&out);
    });
    (N, fixed_ns, faer_ns)
}

/// Nanoseconds a product (log axis) against the joint size, both ways.
fn draw_crossover(
    path: &Path,
    points: &[(usize, f64, f64)],
) -> Result<(), Box<dyn std::error::Error>> {
    let high = points.iter().map(|p| p.1.max(p.2)).fold(0.0_f64, f64::max);
    let low = points
        .iter()
        .map(|p| p.1.min(p.2))
        .fold(f64::INFINITY, f64::min);
    let root = SVGBackend::new(path, (720, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "A Σ Aᵀ of size n: fixed-size nalgebra against faer",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(1.0..21.0, (low / 1.5..high * 1.5).log_scale())?;
    chart
        .configure_mesh()
        .x_label_formatter(&|n| format!("{n:.0}"))
        .y_label_formatter(&|ns| format!("{ns:.0}"))
        .x_desc("joint size n")
        .y_desc("ns a product")
        .draw()?;
    for (label, colour, value) in [
        ("fixed size (SMatrix<f64, n, n>)", RED, 1),
        ("faer, sizes at run time (today's path)", BLUE, 2),
    ] {
        let at = |p: &(usize, f64, f64)| (p.0 as f64, if value == 1 { p.1 } else { p.2 });
        chart
            .draw_series(LineSeries::new(
                points.iter().map(at),
                colour.stroke_width(2),
            ))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
        chart.draw_series(
            points
                .iter()
                .map(|p| Circle::new(at(p), 4, colour.filled())),
        )?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()?;
    root.present()?;
    Ok(())
}

/// The crossover: each size both ways, printed and drawn (`small_products.svg`).
fn small_product_crossover(_: &mut Criterion) {
    let points = [
        both_ways::<2>(),
        both_ways::<3>(),
        both_ways::<4>(),
        both_ways::<5>(),
        both_ways::<6>(),
        both_ways::<8>(),
        both_ways::<10>(),
        both_ways::<12>(),
        both_ways::<16>(),
        both_ways::<20>(),
    ];
    for (n, fixed_ns, faer_ns) in points {
        println!(
            "{CROSSOVER}/n={n}: fixed {fixed_ns:.1} ns, faer {faer_ns:.1} ns, ratio {:.2}",
            faer_ns / fixed_ns
        );
    }
    miac_benches::write_figure(CROSSOVER, "small_products.svg", |path| {
        draw_crossover(path, &points)
    });
}

criterion_group!(
    benches,
    backward_product,
    ekf_product,
    small_product_crossover
);
criterion_main!(benches);
