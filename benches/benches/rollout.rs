//! The harness layer: one full 30-step rollout (seed 0) per solver and plant, read from the
//! experiment files of Tables I and II, so the numbers are those of `miac reproduce`.

use criterion::{Criterion, criterion_group, criterion_main};
use harness::{NoObserver, Registry, Seed, rollout};
use miac_benches::load_cell;

const CELLS: [&str; 4] = [
    "table2/cartpole-full.toml",
    "table2/cartpole-partial.toml",
    "table2/aircraft-full.toml",
    "table2/aircraft-partial.toml",
];

fn rollouts(c: &mut Criterion) {
    let registry = Registry::builtin();
    let mut group = c.benchmark_group("rollout_30_steps");
    group.sample_size(10);
    for cell in CELLS {
        let experiment = load_cell(cell, &registry);
        for solver in &experiment.solvers {
            let entry = registry.get(solver).expect("registered solver");
            if rollout(&experiment.cell, entry, Seed(0), &mut NoObserver).is_err() {
                continue; // not applicable to this cell
            }
            let name = format!("{} {solver}", experiment.name);
            group.bench_function(name, |b| {
                b.iter(|| rollout(&experiment.cell, entry, Seed(0), &mut NoObserver))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, rollouts);
criterion_main!(benches);
