//! A mass–spring–damper with unknown stiffness `k` and damping `c` (docs/spec.md §2.4): linear
//! in the state, so the Fisher information of an input sequence is exact, and the optimal
//! excitation is a sinusoid near resonance (Goodwin & Payne 1977, *Dynamic System
//! Identification*, ch. 6; Ljung 1999, *System Identification*, §13).
//!
//! `x = [p, v]`, the mass's displacement from the spring's rest length and its velocity;
//! `θ = [k, c]`; `a = [F]`, the force on the mass. `m p̈ = F − k p − c v`, integrated with
//! semi-implicit (symplectic) Euler, `v' = v + δt p̈`, `p' = p + δt v'`, which keeps an
//! undamped oscillation's energy bounded for `ω δt < 2`, where explicit Euler would grow it by
//! `√(1 + ω²δt²)` a step.

use nalgebra::DVector;

use crate::plant::{Bounds, Description, Dims, Gaussian, PlantSpec, Quantity, Sketch};
use crate::smooth::{DualNumber, SmoothDynamics, SmoothPlant};

use super::{diagonal, leading_diagonal, leading_states_within, sample_truth_above};

/// `δt`, seconds per step: `ω δt ≈ 1` at the prior's `ω = 20` rad/s, 6.3 steps a period.
const DT: f64 = 0.05;
/// The mass, known, in kg.
const MASS: f64 = 1.0;
/// A true stiffness below this, or a damping below [`MIN_DAMPING`], is drawn again.
const MIN_STIFFNESS: f64 = 100.0;
const MIN_DAMPING: f64 = 0.5;
/// Success: the displacement within this of the goal's, in metres.
pub(crate) const SUCCESS_BAND: f64 = 0.005;
/// The goal's displacement, m: holding it takes the force `k p`, 20 N at the prior's `k`.
const GOAL_DISPLACEMENT: f64 = 0.05;

/// The mass–spring–damper's equations, `nx = 2`, `nθ = 2`, `na = 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MassSpringDamper;

impl MassSpringDamper {
    /// The plant observing `[p, v]` (`full`) or `p` alone.
    pub fn plant(full_observation: bool) -> SmoothPlant<Self, 2, 2, 1, 5> {
        let ny = if full_observation { 2 } else { 1 };
        let name = if full_observation { "full" } else { "partial" };
        SmoothPlant::new(
            Self,
            PlantSpec {
                name: format!("mass-spring-damper-{name}"),
                dims: Dims {
                    nx: 2,
                    ntheta: 2,
                    na: 1,
                    ny,
                },
                prior: Gaussian {
                    mean: DVector::from_row_slice(&[0.0, 0.0, 400.0, 4.0]),
                    cov: diagonal(&[1e-8, 1e-6, 3600.0, 1.0]),
                },
                process_noise: diagonal(&[1e-8, 1e-4]),
                parameter_noise: diagonal(&[0.0, 0.0]),
                observation_noise: leading_diagonal(&[1e-6, 1e-4], ny),
                bounds: Bounds::symmetric(40.0, 1),
                episode_length: 80,
                time_step: DT,
                goal: DVector::from_row_slice(&[GOAL_DISPLACEMENT, 0.0]),
            },
        )
    }
}

impl SmoothDynamics<2, 2, 1, 5> for MassSpringDamper {
    fn step<D: DualNumber>(&self, x: &[D; 2], theta: &[D; 2], a: &[D; 1]) -> [D; 2] {
        let ([p, v], [stiffness, damping], [force]) = (*x, *theta, *a);
        let acceleration = (force - stiffness * p - damping * v) * (1.0 / MASS);
        let v_next = v + acceleration * DT;
        [p + v_next * DT, v_next]
    }

    fn success(&self, x: &[f64; 2], spec: &PlantSpec) -> bool {
        leading_states_within(x, spec, 1, SUCCESS_BAND)
    }

    fn sample_truth(
        &self,
        spec: &PlantSpec,
        rng: &mut dyn rand::RngCore,
    ) -> (DVector<f64>, DVector<f64>) {
        sample_truth_above(spec, &[MIN_STIFFNESS, MIN_DAMPING], rng)
    }

    fn describe(&self) -> Description {
        Description {
            states: vec![Quantity::new("p", "p", "m"), Quantity::new("v", "v", "m/s")],
            parameters: vec![
                Quantity::new("k", "k", "N/m"),
                Quantity::new("c", "c", "N·s/m"),
            ],
            inputs: vec![Quantity::new("force", "F", "N")],
        }
    }

    /// A wall at `−0.3`, the spring a zigzag from it to the mass on the floor, the mass's
    /// displacement drawn ten times larger (it is centimetres) and the goal a tick on the floor.
    fn sketch(&self, x: &[f64; 2], _theta: &[f64; 2]) -> Option<Sketch> {
        const WALL: f64 = -0.3;
        const SCALE: f64 = 10.0;
        const HALF: [f64; 2] = [0.06, 0.06];
        let centre = x[0] * SCALE;
        let end = centre - HALF[0];
        let coils = 8;
        let spring = (0..=2 * coils)
            .map(|i| {
                let t = i as f64 / (2 * coils) as f64;
                let y = if i == 0 || i == 2 * coils {
                    0.0
                } else if i % 2 == 0 {
                    0.03
                } else {
                    -0.03
                };
                [WALL + t * (end - WALL), HALF[1] + y]
            })
            .collect();
        Some(Sketch {
            boxes: vec![([centre, HALF[1]], HALF)],
            lines: vec![
                vec![[WALL, 0.25], [WALL, 0.0], [0.9, 0.0]],
                vec![
                    [GOAL_DISPLACEMENT * SCALE, 0.0],
                    [GOAL_DISPLACEMENT * SCALE, -0.05],
                ],
                spring,
            ],
            window: [[-0.4, -0.3], [0.9, 0.5]],
            track: None,
        })
    }
}
