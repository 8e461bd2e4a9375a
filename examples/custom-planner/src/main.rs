//! A planner of your own, scored beside the built-in ones with the whole `miac` command line.
//!
//! `chirp+ekf` excites the plant with a linear chirp, a sine whose frequency sweeps from
//! `START_HZ` to `END_HZ` over the episode at the full amplitude the bounds allow, and estimates
//! with the harness's joint EKF. Run it beside Random + EKF and BiLQR on Table I's cart-pole:
//!
//! ```sh
//! cargo run --release -- run ../../harness/experiments/table1/cartpole-full.toml \
//!     --solvers chirp+ekf,random+ekf,bilqr --reference random+ekf --seeds 20
//! ```

use harness::prelude::*;

/// Lowest and highest frequency of the sweep, in Hz of simulated time.
const START_HZ: f64 = 0.1;
const END_HZ: f64 = 2.0;

/// A linear chirp between the input bounds; each input is a quarter period behind the one before.
struct Chirp {
    bounds: Bounds,
    /// `δt`, seconds per step.
    time_step: f64,
    /// Seconds the sweep lasts: the episode.
    duration: f64,
}

impl Chirp {
    fn new(spec: &PlantSpec) -> Self {
        Self {
            bounds: spec.bounds.clone(),
            time_step: spec.time_step,
            duration: spec.episode_length as f64 * spec.time_step,
        }
    }
}

impl Planner for Chirp {
    /// The contract: `step` counts from 0, the input stays inside the bounds, randomness (none
    /// here) comes from `rng` only, and a planner that does not iterate says so.
    fn plan(
        &mut self,
        _belief: &Belief,
        step: usize,
        _rng: &mut dyn RngCore,
    ) -> Result<Plan, PlanError> {
        let t = step as f64 * self.time_step;
        // Phase of a linear chirp: 2π (f₀ t + (f₁ − f₀) t² / 2T).
        let phase = 2.0
            * std::f64::consts::PI
            * (START_HZ * t + (END_HZ - START_HZ) * t * t / (2.0 * self.duration));
        let (lower, upper) = (&self.bounds.lower, &self.bounds.upper);
        let action = DVector::from_fn(lower.len(), |i, _| {
            let (middle, half_range) = ((upper[i] + lower[i]) / 2.0, (upper[i] - lower[i]) / 2.0);
            let wave = (phase - i as f64 * std::f64::consts::FRAC_PI_2).sin();
            (middle + half_range * wave).clamp(lower[i], upper[i])
        });
        Ok(Plan::not_iterative(action))
    }
}

fn main() -> std::process::ExitCode {
    let registry = Registry::builtin().with(
        "chirp+ekf",
        |context| Ok(Box::new(Chirp::new(context.plant.spec()))),
        registry::ekf,
    );
    harness::cli::main(registry)
}
