//! A planner of your own, scored beside the built-in ones with the whole `miac` command line.
//!
//! `chirp+ekf` excites the plant with a linear chirp, a sine whose frequency sweeps from
//! `start_hz` to `end_hz` over the episode at the full amplitude the bounds allow, and estimates
//! with the harness's joint EKF. Its frequencies are settings of its own, read from the
//! experiment file's `[planner."chirp+ekf"]` table (`chirp.toml` beside this crate). Run it beside
//! Random + EKF and BiLQR on Table I's cart-pole:
//!
//! ```sh
//! cargo run --release -- run chirp.toml --seeds 20
//! ```

use harness::prelude::*;
use serde::Deserialize;

/// The chirp's own settings: the lowest and highest frequency of the sweep, in Hz of simulated
/// time. A file without `[planner."chirp+ekf"]` runs the defaults.
#[derive(Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ChirpSettings {
    start_hz: f64,
    end_hz: f64,
}

impl Default for ChirpSettings {
    fn default() -> Self {
        Self {
            start_hz: 0.1,
            end_hz: 2.0,
        }
    }
}

impl SolverSettings for ChirpSettings {
    fn validate(&self) -> Result<(), SettingsError> {
        let out_of_range = |field: &str, value: f64, allowed: &str| SettingsError {
            field: field.to_owned(),
            value: value.to_string(),
            allowed: allowed.to_owned(),
        };
        if !(self.start_hz.is_finite() && self.start_hz >= 0.0) {
            return Err(out_of_range(
                "start_hz",
                self.start_hz,
                "a finite number ≥ 0",
            ));
        }
        if !(self.end_hz.is_finite() && self.end_hz > self.start_hz) {
            return Err(out_of_range(
                "end_hz",
                self.end_hz,
                "a finite number > start_hz",
            ));
        }
        Ok(())
    }
}

/// A linear chirp between the input bounds; each input is a quarter period behind the one before.
struct Chirp {
    start_hz: f64,
    end_hz: f64,
    bounds: Bounds,
    /// `δt`, seconds per step.
    time_step: f64,
    /// Seconds the sweep lasts: the episode.
    duration: f64,
}

impl Chirp {
    fn new(spec: &PlantSpec, settings: &ChirpSettings) -> Self {
        Self {
            start_hz: settings.start_hz,
            end_hz: settings.end_hz,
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
            * (self.start_hz * t + (self.end_hz - self.start_hz) * t * t / (2.0 * self.duration));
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
    let registry = Registry::builtin().with_settings(
        "chirp+ekf",
        |context, settings: &ChirpSettings| {
            Ok(Box::new(Chirp::new(context.plant.spec(), settings)))
        },
        registry::ekf,
    );
    harness::cli::main(registry)
}
