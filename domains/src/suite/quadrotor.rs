//! A planar quadrotor with unknown mass `m` and moment of inertia `J` (docs/spec.md §2.5), the
//! 2-D quadrotor of the safe-control benchmarks (Yuan et al. 2022, *safe-control-gym*, IEEE RA-L
//! 7(4)), with a 1 kg airframe instead of the Crazyflie's 27 g.
//!
//! `x = [p_x, p_z, φ, v_x, v_z, ω]`, position, pitch and their rates; `θ = [m, J]`;
//! `a = [T₁, T₂]`, the two rotors' thrusts, each at the arm `ℓ` from the centre:
//!
//! `m v̇_x = −(T₁ + T₂) sin φ`, `m v̇_z = (T₁ + T₂) cos φ − m g`, `J ω̇ = ℓ (T₂ − T₁)`,
//!
//! integrated with semi-implicit Euler (rates first, then positions with the new rates). Hovering
//! takes the total thrust `m g`: a controller that gets `m` wrong climbs or sinks, one that gets
//! `J` wrong over- or under-rotates.

use nalgebra::DVector;

use crate::plant::{Bounds, Description, Dims, Gaussian, PlantSpec, Quantity, Sketch};
use crate::smooth::{DualNumber, SmoothDynamics, SmoothPlant};

use super::{diagonal, leading_diagonal, leading_states_within, sample_truth_above};

const DT: f64 = 0.05;
const GRAVITY: f64 = 9.81;
/// `ℓ`, the arm from the centre to each rotor, m.
const ARM: f64 = 0.2;
/// A true mass or inertia below these is drawn again.
const MIN_MASS: f64 = 0.3;
const MIN_INERTIA: f64 = 0.002;
/// Success: both position coordinates within this of the goal's, m.
const SUCCESS_BAND: f64 = 0.1;
/// The hover point, m.
const HOVER: [f64; 2] = [0.0, 1.0];

/// The planar quadrotor's equations, `nx = 6`, `nθ = 2`, `na = 2`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Quadrotor;

impl Quadrotor {
    /// The plant observing the whole state (`full`) or the pose `[p_x, p_z, φ]`.
    pub fn plant(full_observation: bool) -> SmoothPlant<Self, 6, 2, 2, 10> {
        let ny = if full_observation { 6 } else { 3 };
        let name = if full_observation { "full" } else { "partial" };
        let mut mean = vec![HOVER[0], HOVER[1], 0.0, 0.0, 0.0, 0.0];
        mean.extend([1.0, 0.02]);
        SmoothPlant::new(
            Self,
            PlantSpec {
                name: format!("quadrotor-{name}"),
                dims: Dims {
                    nx: 6,
                    ntheta: 2,
                    na: 2,
                    ny,
                },
                prior: Gaussian {
                    mean: DVector::from_vec(mean),
                    cov: diagonal(&[1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 0.0225, 2.5e-5]),
                },
                process_noise: diagonal(&[1e-6, 1e-6, 1e-6, 1e-4, 1e-4, 1e-3]),
                parameter_noise: diagonal(&[0.0, 0.0]),
                observation_noise: leading_diagonal(&[1e-4, 1e-4, 1e-4, 1e-3, 1e-3, 1e-2], ny),
                bounds: Bounds {
                    lower: DVector::from_element(2, 0.0),
                    upper: DVector::from_element(2, 10.0),
                },
                episode_length: 60,
                time_step: DT,
                goal: DVector::from_row_slice(&[HOVER[0], HOVER[1], 0.0, 0.0, 0.0, 0.0]),
            },
        )
    }
}

impl SmoothDynamics<6, 2, 2, 10> for Quadrotor {
    fn step<D: DualNumber>(&self, x: &[D; 6], theta: &[D; 2], a: &[D; 2]) -> [D; 6] {
        let ([px, pz, pitch, vx, vz, rate], [mass, inertia], [t1, t2]) = (*x, *theta, *a);
        let thrust = t1 + t2;
        let vx_next = vx - thrust * pitch.sin() / mass * DT;
        let vz_next = vz + (thrust * pitch.cos() / mass - GRAVITY) * DT;
        let rate_next = rate + (t2 - t1) * ARM / inertia * DT;
        [
            px + vx_next * DT,
            pz + vz_next * DT,
            pitch + rate_next * DT,
            vx_next,
            vz_next,
            rate_next,
        ]
    }

    fn success(&self, x: &[f64; 6], spec: &PlantSpec) -> bool {
        leading_states_within(x, spec, 2, SUCCESS_BAND)
    }

    fn sample_truth(
        &self,
        spec: &PlantSpec,
        rng: &mut dyn rand::RngCore,
    ) -> (DVector<f64>, DVector<f64>) {
        sample_truth_above(spec, &[MIN_MASS, MIN_INERTIA], rng)
    }

    fn describe(&self) -> Description {
        Description {
            states: vec![
                Quantity::new("p_x", "p_x", "m"),
                Quantity::new("p_z", "p_z", "m"),
                Quantity::new("phi", "φ", "rad"),
                Quantity::new("v_x", "v_x", "m/s"),
                Quantity::new("v_z", "v_z", "m/s"),
                Quantity::new("omega", "ω", "rad/s"),
            ],
            parameters: vec![
                Quantity::new("m", "m", "kg"),
                Quantity::new("J", "J", "kg·m²"),
            ],
            inputs: vec![
                Quantity::new("t1", "T₁", "N"),
                Quantity::new("t2", "T₂", "N"),
            ],
        }
    }

    /// The airframe a bar of `2ℓ` through `(p_x, p_z)` tilted by `φ`, a rotor box at each end,
    /// the hover point a cross; the window follows the quadrotor.
    fn sketch(&self, x: &[f64; 6], _theta: &[f64; 2]) -> Option<Sketch> {
        let [px, pz, pitch, ..] = *x;
        let (sin, cos) = pitch.sin_cos();
        // T₁ at −ℓ along the body axis, T₂ at +ℓ: T₂ > T₁ turns φ positive (counter-clockwise).
        let rotor = |side: f64| [px + side * ARM * cos, pz + side * ARM * sin];
        let (left, right) = (rotor(-1.0), rotor(1.0));
        let mark = 0.05;
        let half = 1.0_f64;
        let (cx, cz) = (0.5 * (px + HOVER[0]), 0.5 * (pz + HOVER[1]));
        let reach = half.max(0.5 * (px - HOVER[0]).abs().max((pz - HOVER[1]).abs()) + 0.5);
        Some(Sketch {
            boxes: vec![(left, [0.05, 0.02]), (right, [0.05, 0.02])],
            lines: vec![
                vec![left, right],
                vec![[HOVER[0] - mark, HOVER[1]], [HOVER[0] + mark, HOVER[1]]],
                vec![[HOVER[0], HOVER[1] - mark], [HOVER[0], HOVER[1] + mark]],
            ],
            window: [[cx - reach, cz - reach], [cx + reach, cz + reach]],
            track: Some(0.0),
        })
    }
}
