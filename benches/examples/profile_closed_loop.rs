//! Replays the warm-started BiLQR plans of one cell's rollouts once (those `bilqr_plan_closed_loop`
//! times), for instruction-count profiles of them alone:
//! `valgrind --tool=callgrind --toggle-collect='*time_warm_plans*'
//! --toggle-collect='*start_episode*' target/release/examples/profile_closed_loop
//! table1/cartpole-full.toml` (any experiment file under `harness/experiments/`).

use harness::Registry;
use miac_benches::{CLOSED_LOOP_SEEDS, ClosedLoopEpisode, WarmPlanReplay, load_cell};

fn main() {
    let file = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "table1/cartpole-full.toml".to_owned());
    let registry = Registry::builtin();
    let solver = registry.get("bilqr").expect("BiLQR is registered");
    let experiment = load_cell(&file, &registry);
    let episodes = ClosedLoopEpisode::record_seeds(&experiment.cell, solver, CLOSED_LOOP_SEEDS);
    let mut replay = WarmPlanReplay::new(&experiment.cell, solver, &episodes);
    let elapsed = replay.time_warm_plans(replay.warm_plans_per_pass());
    println!(
        "{}: {} warm plans, {} iterations, {elapsed:?}",
        experiment.name,
        replay.plans,
        replay.warm_iterations_per_pass()
    );
}
