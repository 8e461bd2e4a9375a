//! A torque-driven pendulum with unknown length `ℓ` and damping `c` (docs/spec.md §2.3): the
//! whole plant in one file. The step is written once, generic over the number type, and
//! `SmoothPlant` derives its Jacobians, Hessians and third derivatives from it, exactly.
//!
//! `x = [φ, ω]`, the angle from hanging straight down and its rate; `θ = [ℓ, c]`; `a = [τ]`, the
//! torque at the pivot. With a point mass `m` at the end of a massless rod,
//!
//! `m ℓ² φ̈ = τ − c ω − m g ℓ sin φ`,
//!
//! integrated with explicit Euler. A torque excites both unknowns: it turns through the inertia
//! `m ℓ²`, and the rate it builds is braked through `c`. Holding the pendulum horizontal, the
//! MIAC goal, takes the torque `m g ℓ`, so a controller that gets `ℓ` wrong misses the goal.

use std::f64::consts::{FRAC_PI_2, PI};

use harness::prelude::*;

/// `δt`, seconds per step.
const DT: f64 = 0.05;
/// The bob's mass `m` (kg) and gravity `g` (m/s²), both known.
const MASS: f64 = 1.0;
const GRAVITY: f64 = 9.81;
/// A true length below this, or a negative damping, is drawn again: neither is a pendulum.
const MIN_TRUE_LENGTH: f64 = 0.3;
/// Success: the angle within this of the goal's (12°).
const SUCCESS_BAND: f64 = 12.0 * PI / 180.0;

/// The pendulum's equations; its numbers are in [`build`].
struct Pendulum;

// nx = 2 states, nθ = 2 parameters, na = 1 input, and nz = 2 + 2 + 1 (checked when built).
impl SmoothDynamics<2, 2, 1, 5> for Pendulum {
    fn step<D: DualNumber>(&self, x: &[D; 2], theta: &[D; 2], a: &[D; 1]) -> [D; 2] {
        let ([angle, rate], [length, damping], [torque]) = (*x, *theta, *a);
        let inertia = length * length * MASS;
        let acceleration = (torque - damping * rate) / inertia - angle.sin() * GRAVITY / length;
        [angle + rate * DT, rate + acceleration * DT]
    }

    // `observe` keeps its default: the first `ny` states, the angle (and the rate).

    fn success(&self, x: &[f64; 2], spec: &PlantSpec) -> bool {
        let error = (x[0] - spec.goal[0] + PI).rem_euclid(2.0 * PI) - PI;
        error.abs() <= SUCCESS_BAND
    }

    fn sample_truth(
        &self,
        spec: &PlantSpec,
        rng: &mut dyn RngCore,
    ) -> (DVector<f64>, DVector<f64>) {
        loop {
            let s = sample_gaussian(&spec.prior, rng);
            if s[2] >= MIN_TRUE_LENGTH && s[3] >= 0.0 {
                return (s.rows(0, 2).into_owned(), s.rows(2, 2).into_owned());
            }
        }
    }

    fn describe(&self) -> Description {
        Description {
            states: vec![
                Quantity::new("phi", "φ", "rad"),
                Quantity::new("omega", "ω", "rad/s"),
            ],
            parameters: vec![
                Quantity::new("length", "ℓ", "m"),
                Quantity::new("damping", "c", "N·m·s/rad"),
            ],
            inputs: vec![Quantity::new("torque", "τ", "N·m")],
        }
    }

    /// The rod from the pivot to the bob, the bob a small square, framed by the rod's reach.
    fn sketch(&self, x: &[f64; 2], theta: &[f64; 2]) -> Option<Sketch> {
        let length = theta[0].abs();
        let bob = [length * x[0].sin(), -length * x[0].cos()];
        let reach = length + 0.3;
        Some(Sketch {
            boxes: vec![(bob, [0.06, 0.06]), ([0.0, 0.0], [0.03, 0.03])],
            lines: vec![vec![[0.0, 0.0], bob]],
            window: [[-reach, -reach], [reach, reach]],
            track: None,
        })
    }
}

/// The pendulum with its numbers (docs/spec.md §2.3): it starts hanging at rest; the goal is
/// horizontal, `φ = π/2`. Full observation measures `[φ, ω]`, partial the angle alone.
pub fn build(observability: Observability) -> Option<Box<dyn Plant>> {
    let ny = match observability {
        Observability::Full => 2,
        Observability::Partial => 1,
    };
    let diagonal = |values: &[f64]| DMatrix::from_diagonal(&DVector::from_row_slice(values));
    let spec = PlantSpec {
        name: format!("pendulum-{}", observability.name()),
        dims: Dims {
            nx: 2,
            ntheta: 2,
            na: 1,
            ny,
        },
        prior: Gaussian {
            mean: DVector::from_row_slice(&[0.0, 0.0, 1.0, 0.5]),
            cov: diagonal(&[1e-4, 1e-4, 0.04, 0.04]),
        },
        process_noise: diagonal(&[1e-4, 1e-2]),
        parameter_noise: DMatrix::zeros(2, 2),
        observation_noise: DMatrix::identity(ny, ny) * 1e-3,
        bounds: Bounds::symmetric(15.0, 1),
        episode_length: 40,
        time_step: DT,
        goal: DVector::from_row_slice(&[FRAC_PI_2, 0.0]),
    };
    Some(Box::new(SmoothPlant::new(Pendulum, spec)))
}
