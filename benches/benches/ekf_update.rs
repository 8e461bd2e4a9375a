//! The estimator layer: one joint-EKF update per plant, from the prior, with a fixed action and
//! observation, in Joseph form and in square-root form side by side.

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use domains::{Domain, Observability};
use miac_benches::plant;
use nalgebra::DVector;
use solvers::{Belief, Ekf, Estimator, SquareRootEkf};

fn ekf_layer(c: &mut Criterion) {
    let mut group = c.benchmark_group("ekf_update");
    for (domain, observability, name) in [
        (
            Domain::Cartpole,
            Observability::Full,
            "cartpole-full n=5 ny=4",
        ),
        (
            Domain::Cartpole,
            Observability::Partial,
            "cartpole-partial n=5 ny=2",
        ),
        (
            Domain::Aircraft,
            Observability::Full,
            "aircraft-full n=12 ny=4",
        ),
        (
            Domain::Aircraft,
            Observability::Partial,
            "aircraft-partial n=12 ny=3",
        ),
    ] {
        let plant = plant(domain, observability);
        let spec = plant.spec().clone();
        let prior = Belief::from_prior(&spec.prior, spec.dims.nx);
        let action = DVector::from_element(spec.dims.na, 0.5);
        let observation = DVector::from_fn(spec.dims.ny, |i, _| spec.prior.mean[i]);
        group.bench_function(format!("joseph {name}"), |b| {
            b.iter_batched_ref(
                || Ekf::new(plant.clone(), prior.clone()),
                |ekf| ekf.update(&action, &observation).expect("finite update"),
                BatchSize::SmallInput,
            )
        });
        group.bench_function(format!("square-root {name}"), |b| {
            b.iter_batched_ref(
                || SquareRootEkf::new(plant.clone(), prior.clone()),
                |ekf| ekf.update(&action, &observation).expect("finite update"),
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, ekf_layer);
criterion_main!(benches);
