//! The MPC layer: one warm-started certainty-equivalent MPC step per plant (MIAC costs of
//! docs/spec.md §3), each sample planning from the next belief of an EKF episode.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use domains::{Domain, Observability};
use miac_benches::{belief_sequence, miac_cost, plant};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use solvers::{Mpc, MpcSettings, Planner, UncertaintyMeasure};

fn mpc_layer(c: &mut Criterion) {
    let mut group = c.benchmark_group("mpc_plan_warm");
    for (domain, observability, name) in [
        (
            Domain::Cartpole,
            Observability::Full,
            "cartpole-full N=10 vars=10",
        ),
        (
            Domain::CartpoleUpright,
            Observability::Full,
            "cartpole-upright N=10 vars=10",
        ),
        (
            Domain::Aircraft,
            Observability::Full,
            "aircraft-full N=10 vars=20",
        ),
    ] {
        let plant = plant(domain, observability);
        let beliefs = belief_sequence(&plant, 30);
        let cost = miac_cost(domain, plant.as_ref(), UncertaintyMeasure::Quadratic);
        let mut mpc = Mpc::new(plant.clone(), cost, MpcSettings::default());
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let (mut plans, mut solves, mut step) = (0usize, 0usize, 0usize);
        group.bench_function(name, |b| {
            b.iter(|| {
                let belief = &beliefs[step % beliefs.len()];
                let plan = mpc.plan(black_box(belief), step, &mut rng).expect("plan");
                plans += 1;
                solves += plan.report.iterations;
                step += 1;
            })
        });
        println!(
            "{name}: {:.2} QP solves per step over {plans} plans",
            solves as f64 / plans as f64
        );
    }
    group.finish();
}

criterion_group!(benches, mpc_layer);
criterion_main!(benches);
