//! A differential-drive robot with unknown wheel radius `r` and axle length `L` (docs/spec.md
//! §2.7): the odometry-calibration problem (Borenstein & Feng 1996, "Measurement and correction of
//! systematic odometry errors in mobile robots", IEEE T-RA 12(6); Antonelli, Chiaverini &
//! Fusco 2005, IEEE T-RO 21(5)).
//!
//! `x = [p_x, p_y, ψ]`, position and heading; `θ = [r, L]`; `a = [ω_R, ω_L]`, the wheels' angular
//! speeds. The unicycle kinematics `v = r (ω_R + ω_L) / 2`, `ψ̇ = r (ω_R − ω_L) / L`, integrated
//! with explicit Euler: a wheel speed moves the robot by `r` per radian and turns it by `r / L`, so
//! a controller with the wrong `r` over- or undershoots, one with the wrong `L` turns too far.

use nalgebra::DVector;

use crate::plant::{Bounds, Description, Dims, Gaussian, PlantSpec, Quantity, Sketch};
use crate::smooth::{DualNumber, SmoothDynamics, SmoothPlant};

use super::{diagonal, leading_diagonal, sample_truth_above};

const DT: f64 = 0.1;
/// A true radius or axle below these is drawn again, m.
const MIN_RADIUS: f64 = 0.02;
const MIN_AXLE: f64 = 0.1;
/// Success: the position within this of the goal's, m.
const SUCCESS_BAND: f64 = 0.03;
/// The goal: 0.3 m straight ahead of the start, facing the same way.
const GOAL: [f64; 3] = [0.3, 0.0, 0.0];

/// The robot's equations, `nx = 3`, `nθ = 2`, `na = 2`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DiffDrive;

impl DiffDrive {
    /// The plant observing the pose `[p_x, p_y, ψ]` (`full`) or the position alone.
    pub fn plant(full_observation: bool) -> SmoothPlant<Self, 3, 2, 2, 7> {
        let ny = if full_observation { 3 } else { 2 };
        let name = if full_observation { "full" } else { "partial" };
        SmoothPlant::new(
            Self,
            PlantSpec {
                name: format!("diff-drive-{name}"),
                dims: Dims {
                    nx: 3,
                    ntheta: 2,
                    na: 2,
                    ny,
                },
                prior: Gaussian {
                    mean: DVector::from_row_slice(&[0.0, 0.0, 0.0, 0.05, 0.3]),
                    cov: diagonal(&[1e-6, 1e-6, 1e-6, 2.5e-5, 9e-4]),
                },
                process_noise: diagonal(&[1e-6, 1e-6, 1e-5]),
                parameter_noise: diagonal(&[0.0, 0.0]),
                observation_noise: leading_diagonal(&[1e-4, 1e-4, 1e-4], ny),
                bounds: Bounds::symmetric(20.0, 2),
                episode_length: 50,
                time_step: DT,
                goal: DVector::from_row_slice(&GOAL),
            },
        )
    }
}

impl SmoothDynamics<3, 2, 2, 7> for DiffDrive {
    fn step<D: DualNumber>(&self, x: &[D; 3], theta: &[D; 2], a: &[D; 2]) -> [D; 3] {
        let ([px, py, heading], [radius, axle], [right, left]) = (*x, *theta, *a);
        let speed = radius * (right + left) * 0.5;
        let turn = radius * (right - left) / axle;
        [
            px + speed * heading.cos() * DT,
            py + speed * heading.sin() * DT,
            heading + turn * DT,
        ]
    }

    fn success(&self, x: &[f64; 3], spec: &PlantSpec) -> bool {
        (x[0] - spec.goal[0]).hypot(x[1] - spec.goal[1]) <= SUCCESS_BAND
    }

    fn sample_truth(
        &self,
        spec: &PlantSpec,
        rng: &mut dyn rand::RngCore,
    ) -> (DVector<f64>, DVector<f64>) {
        sample_truth_above(spec, &[MIN_RADIUS, MIN_AXLE], rng)
    }

    fn describe(&self) -> Description {
        Description {
            states: vec![
                Quantity::new("p_x", "p_x", "m"),
                Quantity::new("p_y", "p_y", "m"),
                Quantity::new("psi", "ψ", "rad"),
            ],
            parameters: vec![Quantity::new("r", "r", "m"), Quantity::new("L", "L", "m")],
            inputs: vec![
                Quantity::new("omega_r", "ω_R", "rad/s"),
                Quantity::new("omega_l", "ω_L", "rad/s"),
            ],
        }
    }

    /// The chassis a line across the axle, the wheels boxes of the radius `r` at its ends, a
    /// heading line forward, and the goal a cross; the window follows the robot.
    fn sketch(&self, x: &[f64; 3], theta: &[f64; 2]) -> Option<Sketch> {
        let [px, py, heading] = *x;
        let (radius, half_axle) = (theta[0].abs().max(0.01), 0.5 * theta[1].abs().max(0.05));
        let (sin, cos) = heading.sin_cos();
        let wheel = |side: f64| [px - side * half_axle * sin, py + side * half_axle * cos];
        let nose = [px + 2.0 * radius * cos, py + 2.0 * radius * sin];
        let mark = 0.03;
        let (cx, cy) = (0.5 * (px + GOAL[0]), 0.5 * (py + GOAL[1]));
        let reach = 0.5_f64.max(0.5 * (px - GOAL[0]).abs().max((py - GOAL[1]).abs()) + 0.3);
        Some(Sketch {
            boxes: vec![(wheel(1.0), [radius, 0.01]), (wheel(-1.0), [radius, 0.01])],
            lines: vec![
                vec![wheel(1.0), wheel(-1.0)],
                vec![[px, py], nose],
                vec![[GOAL[0] - mark, GOAL[1]], [GOAL[0] + mark, GOAL[1]]],
                vec![[GOAL[0], GOAL[1] - mark], [GOAL[0], GOAL[1] + mark]],
            ],
            window: [[cx - reach, cy - reach], [cx + reach, cy + reach]],
            track: None,
        })
    }
}
