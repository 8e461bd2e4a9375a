//! The plant layer: one step `f`, its Jacobians and its Hessians, per plant.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use domains::{Domain, Observability};
use miac_benches::plant;
use nalgebra::DMatrix;

fn plant_layer(c: &mut Criterion) {
    let mut group = c.benchmark_group("plant");
    for (domain, name) in [
        (Domain::Cartpole, "cartpole nx=4 nθ=1"),
        (Domain::Aircraft, "aircraft nx=4 nθ=8"),
    ] {
        let plant = plant(domain, Observability::Full);
        let spec = plant.spec().clone();
        let d = spec.dims;
        let (x, theta) = spec.prior.mean.as_slice().split_at(d.nx);
        let a = vec![0.5; d.na];
        let mut next = vec![0.0; d.nx];
        group.bench_function(format!("step {name}"), |b| {
            b.iter(|| plant.step(black_box(x), black_box(theta), black_box(&a), &mut next))
        });
        let (mut fx, mut ft, mut fa) = (
            DMatrix::zeros(d.nx, d.nx),
            DMatrix::zeros(d.nx, d.ntheta),
            DMatrix::zeros(d.nx, d.na),
        );
        group.bench_function(format!("jacobians {name}"), |b| {
            b.iter(|| plant.dynamics_jacobians(black_box(x), theta, &a, &mut fx, &mut ft, &mut fa))
        });
        let mut hessians = vec![DMatrix::zeros(d.nz(), d.nz()); d.nx];
        group.bench_function(format!("hessians {name}"), |b| {
            b.iter(|| plant.dynamics_hessians(black_box(x), theta, &a, &mut hessians))
        });
    }
    group.finish();
}

criterion_group!(benches, plant_layer);
criterion_main!(benches);
