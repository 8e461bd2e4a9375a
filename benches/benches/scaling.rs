//! How one BiLQR iteration grows with the belief: the synthetic bilinear plant with 4 states,
//! 2 inputs and 4 to 40 parameters (joint size n = 8 … 44, belief size n + n(n+1)/2 = 44 … 1034).
//! After criterion's samples, a least-squares fit of log(time) on log(n) prints the exponent.

use std::sync::Arc;
use std::time::Instant;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use domains::{BilinearPlant, Domain, Plant};
use miac_benches::{sizes, sysid_cost};
use solvers::{Belief, Bilqr, BilqrSettings, UncertaintyMeasure};

const PARAMETERS: [usize; 6] = [4, 8, 16, 24, 32, 40];

/// A planner that runs exactly one iteration (linearise, backward pass, line search).
fn one_iteration_planner(ntheta: usize) -> (Bilqr, nalgebra::DVector<f64>, usize) {
    let plant: Arc<dyn Plant> = Arc::new(BilinearPlant::synthetic(4, 2, ntheta, 7));
    let spec = plant.spec().clone();
    // The aircraft's SysID weights: two inputs, as the synthetic plant has.
    let cost = sysid_cost(
        Domain::Aircraft,
        plant.as_ref(),
        UncertaintyMeasure::Quadratic,
    );
    let settings = BilqrSettings {
        max_iterations: 1,
        ..BilqrSettings::default()
    };
    let bilqr = Bilqr::new(plant, cost, settings);
    let b0 = bilqr.belief_vector(&Belief::from_prior(&spec.prior, spec.dims.nx));
    (bilqr, b0, spec.dims.n())
}

fn scaling(c: &mut Criterion) {
    let mut group = c.benchmark_group("bilqr_iteration_scaling");
    group.sample_size(10);
    let mut points = Vec::new();
    for ntheta in PARAMETERS {
        let (mut bilqr, b0, n) = one_iteration_planner(ntheta);
        group.bench_with_input(BenchmarkId::new(sizes(n), ntheta), &ntheta, |b, _| {
            b.iter(|| bilqr.optimise(&b0))
        });
        let started = Instant::now();
        let repeats = 3;
        for _ in 0..repeats {
            bilqr.optimise(&b0);
        }
        points.push((
            (n as f64).ln(),
            (started.elapsed().as_secs_f64() / repeats as f64).ln(),
        ));
    }
    group.finish();
    let count = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / count, b + y / count));
    let (sxy, sxx) = points.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
        (a + (x - mx) * (y - my), b + (x - mx) * (x - mx))
    });
    println!(
        "time per BiLQR iteration grows as n^{:.2} over n = 8 … 44",
        sxy / sxx
    );
}

criterion_group!(benches, scaling);
criterion_main!(benches);
