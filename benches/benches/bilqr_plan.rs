//! One BiLQR plan, three ways. `bilqr_plan_closed_loop`: the warm-started plans of the rollouts
//! of every cell of Tables I and II and of the suite's full quadrotor (SysID, MIAC) on seeds
//! `CLOSED_LOOP_SEEDS`, each warm-started from its own
//! previous plan as in a rollout. `bilqr_plan_warm{,_miac}` (quadratic measure): plans from the
//! beliefs of an EKF episode under random inputs, each warm-started from the previous belief's
//! plan, whose first input was not the one applied, so the warm start is off the belief's path
//! (and the sequence wraps from its last belief to the prior); harder, kept for comparison.
//! `bilqr_plan_cold`: a fresh planner per plan.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use domains::{Domain, Observability};
use harness::Registry;
use harness::paper::SUITE_CELLS;
use harness::paper::{CELLS, Role};
use miac_benches::{
    CLOSED_LOOP_SEEDS, ClosedLoopEpisode, WarmPlanReplay, belief_sequence, load_cell, miac_cost,
    plant, sizes, sysid_cost,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use solvers::{Bilqr, BilqrSettings, Cost, Planner, UncertaintyMeasure};

type TaskCost = fn(Domain, &dyn domains::Plant, UncertaintyMeasure) -> Cost;

/// SysID in `bilqr_plan_warm`, MIAC in `bilqr_plan_warm_miac`: the MIAC state cost changes how
/// many iterations a plan takes (the aircraft's, 1.2 → 3.2 per plan), so both are timed.
fn warm_plans(c: &mut Criterion) {
    warm_plans_of_task(c, "bilqr_plan_warm", sysid_cost);
    warm_plans_of_task(c, "bilqr_plan_warm_miac", miac_cost);
}

fn warm_plans_of_task(c: &mut Criterion, group_name: &str, task_cost: TaskCost) {
    let cases = [
        (
            Domain::Cartpole,
            Observability::Full,
            "cartpole-full n=5 nb=20",
        ),
        (
            Domain::Cartpole,
            Observability::Partial,
            "cartpole-partial n=5 nb=20",
        ),
        (
            Domain::Aircraft,
            Observability::Full,
            "aircraft-full n=12 nb=90",
        ),
        (
            Domain::Aircraft,
            Observability::Partial,
            "aircraft-partial n=12 nb=90",
        ),
    ];
    let mut group = c.benchmark_group(group_name);
    for (domain, observability, name) in cases {
        let plant = plant(domain, observability);
        let beliefs = belief_sequence(&plant, 30);
        let cost = task_cost(domain, plant.as_ref(), UncertaintyMeasure::Quadratic);
        let mut bilqr = Bilqr::new(plant.clone(), cost, BilqrSettings::default());
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let (mut plans, mut iterations) = (0usize, 0usize);
        let mut terminations = std::collections::BTreeMap::new();
        let mut step = 0;
        group.bench_function(name, |b| {
            b.iter(|| {
                let belief = &beliefs[step % beliefs.len()];
                let plan = bilqr.plan(black_box(belief), step, &mut rng).expect("plan");
                plans += 1;
                iterations += plan.report.iterations;
                *terminations
                    .entry(plan.report.termination)
                    .or_insert(0usize) += 1;
                step += 1;
            })
        });
        // A benchmark left out by a name filter ran no plans.
        if plans > 0 {
            println!(
                "{group_name}/{name}: {:.2} iterations per plan over {plans} plans, terminations {terminations:?}",
                iterations as f64 / plans as f64
            );
        }
    }
    group.finish();
}

/// A fresh planner per sample: no warm start, zero inputs as the first nominal (Algorithm 1).
fn cold_plans(c: &mut Criterion) {
    let mut group = c.benchmark_group("bilqr_plan_cold");
    for (domain, name) in [
        (Domain::Cartpole, "cartpole-full n=5 nb=20"),
        (Domain::Aircraft, "aircraft-full n=12 nb=90"),
    ] {
        let plant = plant(domain, Observability::Full);
        let belief = &belief_sequence(&plant, 10)[5];
        let cost = sysid_cost(domain, plant.as_ref(), UncertaintyMeasure::Quadratic);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        group.bench_function(name, |b| {
            b.iter_batched_ref(
                || Bilqr::new(plant.clone(), cost.clone(), BilqrSettings::default()),
                |bilqr| bilqr.plan(black_box(belief), 0, &mut rng).expect("plan"),
                criterion::BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

fn closed_loop_plans(c: &mut Criterion) {
    let registry = Registry::builtin();
    let solver = registry.get("bilqr").expect("BiLQR is registered");
    let mut group = c.benchmark_group("bilqr_plan_closed_loop");
    // 5 s hold 100 samples of the cart-pole's plans but not of the aircraft's.
    group.sample_size(30);
    // The suite's quadrotor (joint 8, belief 44) is the largest belief after the aircraft's.
    let quadrotor = SUITE_CELLS
        .iter()
        .filter(|(file, _)| file.contains("quadrotor-full"));
    let tables = CELLS
        .iter()
        .filter(|(_, role)| matches!(role, Role::TableOne | Role::TableTwo))
        .chain(quadrotor);
    for (file, _) in tables {
        let experiment = load_cell(file, &registry);
        let cell = &experiment.cell;
        let episodes = ClosedLoopEpisode::record_seeds(cell, solver, CLOSED_LOOP_SEEDS);
        let mut replay = WarmPlanReplay::new(cell, solver, &episodes);
        let name = format!("{} {}", experiment.name, sizes(cell.plant.spec().dims.n()));
        group.bench_function(&name, |b| {
            b.iter_custom(|plans| replay.time_warm_plans(plans))
        });
        let plans = replay.warm_plans_per_pass();
        println!(
            "bilqr_plan_closed_loop/{name}: {:.2} iterations per plan over its {plans} warm plans",
            replay.warm_iterations_per_pass() as f64 / plans as f64
        );
    }
    group.finish();
}

criterion_group!(benches, closed_loop_plans, warm_plans, cold_plans);
criterion_main!(benches);
