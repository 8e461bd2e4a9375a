//! Runs 30 warm-started BiLQR plans on one plant, for instruction-count profiles
//! (`valgrind --tool=callgrind target/release/examples/profile_plans cartpole [full|partial]
//! [quadratic|trace|logdet]`).

use domains::{Domain, Observability};
use miac_benches::{belief_sequence, plant, sysid_cost};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use solvers::{Bilqr, BilqrSettings, Planner, UncertaintyMeasure};

fn main() {
    let domain = match std::env::args().nth(1).as_deref() {
        Some("aircraft") => Domain::Aircraft,
        _ => Domain::Cartpole,
    };
    let observability = match std::env::args().nth(2).as_deref() {
        Some("partial") => Observability::Partial,
        _ => Observability::Full,
    };
    let plant = plant(domain, observability);
    let beliefs = belief_sequence(&plant, 30);
    let measure = match std::env::args().nth(3).as_deref() {
        Some("trace") => UncertaintyMeasure::Trace,
        Some("logdet") => UncertaintyMeasure::Logdet,
        _ => UncertaintyMeasure::Quadratic,
    };
    let cost = sysid_cost(domain, plant.as_ref(), measure);
    let mut bilqr = Bilqr::new(plant.clone(), cost, BilqrSettings::default());
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let iterations: usize = beliefs
        .iter()
        .enumerate()
        .map(|(t, b)| bilqr.plan(b, t, &mut rng).expect("plan").report.iterations)
        .sum();
    println!("{} plans, {iterations} iterations", beliefs.len());
}
