//! A two-link planar arm in a vertical plane with an unknown payload mass `m_p` at its tip and an
//! unknown viscous joint friction `b` (docs/spec.md §2.6): the classic adaptive-manipulator setting
//! (Slotine & Li 1987, "On the adaptive control of robot manipulators", IJRR 6(3); Craig, Hsu &
//! Sastry 1987), with the links' masses lumped at their distal ends.
//!
//! `x = [q₁, q₂, q̇₁, q̇₂]`, the shoulder angle from the horizontal and the elbow angle relative to
//! the first link, and their rates; `θ = [m_p, b]`; `a = [τ₁, τ₂]`, the joint torques:
//!
//! `M(q) q̈ + h(q, q̇) + b q̇ + G(q) = τ`,
//!
//! with the elbow mass `m₁` at `ℓ₁` and `m₂ + m_p` at the tip, `ℓ₂` beyond:
//! `M₁₁ = (m₁ + m₂′) ℓ₁² + m₂′ ℓ₂² + 2 m₂′ ℓ₁ ℓ₂ cos q₂`, `M₁₂ = m₂′ ℓ₂² + m₂′ ℓ₁ ℓ₂ cos q₂`,
//! `M₂₂ = m₂′ ℓ₂²`, `h = m₂′ ℓ₁ ℓ₂ sin q₂ [−q̇₂(2q̇₁ + q̇₂), q̇₁²]`,
//! `G = g [(m₁ + m₂′) ℓ₁ cos q₁ + m₂′ ℓ₂ cos(q₁ + q₂), m₂′ ℓ₂ cos(q₁ + q₂)]`, `m₂′ = m₂ + m_p`;
//! semi-implicit Euler. Holding a pose takes the torque `G(q)`, which grows with the payload.

use std::f64::consts::FRAC_PI_4;

use nalgebra::DVector;

use crate::plant::{Bounds, Description, Dims, Gaussian, PlantSpec, Quantity, Sketch};
use crate::smooth::{DualNumber, SmoothDynamics, SmoothPlant};

use super::{diagonal, leading_diagonal, leading_states_within, sample_truth_above};

const DT: f64 = 0.05;
const GRAVITY: f64 = 9.81;
/// The links' lengths (m) and the masses at their ends (kg), known.
const LENGTHS: [f64; 2] = [0.5, 0.5];
const MASSES: [f64; 2] = [1.0, 1.0];
/// A true payload or friction below these is drawn again.
const MIN_PAYLOAD: f64 = 0.0;
const MIN_FRICTION: f64 = 0.01;
/// Success: both joint angles within this of the goal's, rad (about 3°).
const SUCCESS_BAND: f64 = 0.05;
/// The pose to hold: the upper arm 45° up, the forearm level.
const POSE: [f64; 2] = [FRAC_PI_4, -FRAC_PI_4];

/// The arm's equations, `nx = 4`, `nθ = 2`, `na = 2`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TwoLinkArm;

impl TwoLinkArm {
    /// The plant observing `[q, q̇]` (`full`) or the joint angles `q` alone.
    pub fn plant(full_observation: bool) -> SmoothPlant<Self, 4, 2, 2, 8> {
        let ny = if full_observation { 4 } else { 2 };
        let name = if full_observation { "full" } else { "partial" };
        SmoothPlant::new(
            Self,
            PlantSpec {
                name: format!("two-link-arm-{name}"),
                dims: Dims {
                    nx: 4,
                    ntheta: 2,
                    na: 2,
                    ny,
                },
                prior: Gaussian {
                    mean: DVector::from_row_slice(&[POSE[0], POSE[1], 0.0, 0.0, 1.0, 0.5]),
                    cov: diagonal(&[1e-6, 1e-6, 1e-6, 1e-6, 0.09, 0.04]),
                },
                process_noise: diagonal(&[1e-7, 1e-7, 1e-4, 1e-4]),
                parameter_noise: diagonal(&[0.0, 0.0]),
                observation_noise: leading_diagonal(&[1e-5, 1e-5, 1e-3, 1e-3], ny),
                bounds: Bounds::symmetric(30.0, 2),
                episode_length: 60,
                time_step: DT,
                goal: DVector::from_row_slice(&[POSE[0], POSE[1], 0.0, 0.0]),
            },
        )
    }
}

impl SmoothDynamics<4, 2, 2, 8> for TwoLinkArm {
    fn step<D: DualNumber>(&self, x: &[D; 4], theta: &[D; 2], a: &[D; 2]) -> [D; 4] {
        let ([q1, q2, r1, r2], [payload, friction], [t1, t2]) = (*x, *theta, *a);
        let [l1, l2] = LENGTHS;
        let tip = payload + MASSES[1];
        let (cos2, sin2) = (q2.cos(), q2.sin());
        let m11 = (tip + MASSES[0]) * (l1 * l1) + tip * (l2 * l2) + tip * cos2 * (2.0 * l1 * l2);
        let m12 = tip * (l2 * l2) + tip * cos2 * (l1 * l2);
        let m22 = tip * (l2 * l2);
        let coriolis = tip * sin2 * (l1 * l2);
        let elbow_gravity = tip * (q1 + q2).cos() * (GRAVITY * l2);
        let shoulder_gravity = (tip + MASSES[0]) * q1.cos() * (GRAVITY * l1) + elbow_gravity;
        let rhs1 = t1 + coriolis * r2 * (r1 * 2.0 + r2) - friction * r1 - shoulder_gravity;
        let rhs2 = t2 - coriolis * r1 * r1 - friction * r2 - elbow_gravity;
        let det = m11 * m22 - m12 * m12;
        let acc1 = (m22 * rhs1 - m12 * rhs2) / det;
        let acc2 = (m11 * rhs2 - m12 * rhs1) / det;
        let (r1, r2) = (r1 + acc1 * DT, r2 + acc2 * DT);
        [q1 + r1 * DT, q2 + r2 * DT, r1, r2]
    }

    fn success(&self, x: &[f64; 4], spec: &PlantSpec) -> bool {
        leading_states_within(x, spec, 2, SUCCESS_BAND)
    }

    fn sample_truth(
        &self,
        spec: &PlantSpec,
        rng: &mut dyn rand::RngCore,
    ) -> (DVector<f64>, DVector<f64>) {
        sample_truth_above(spec, &[MIN_PAYLOAD, MIN_FRICTION], rng)
    }

    fn describe(&self) -> Description {
        Description {
            states: vec![
                Quantity::new("q1", "q₁", "rad"),
                Quantity::new("q2", "q₂", "rad"),
                Quantity::new("q1_dot", "q̇₁", "rad/s"),
                Quantity::new("q2_dot", "q̇₂", "rad/s"),
            ],
            parameters: vec![
                Quantity::new("m_p", "m_p", "kg"),
                Quantity::new("b", "b", "N·m·s/rad"),
            ],
            inputs: vec![
                Quantity::new("tau1", "τ₁", "N·m"),
                Quantity::new("tau2", "τ₂", "N·m"),
            ],
        }
    }

    /// The links from the shoulder at the origin, the elbow and the tip small boxes, the payload
    /// a box growing with `m_p`, and the goal pose as a thin polyline.
    fn sketch(&self, x: &[f64; 4], theta: &[f64; 2]) -> Option<Sketch> {
        let joints = |q1: f64, q2: f64| {
            let elbow = [LENGTHS[0] * q1.cos(), LENGTHS[0] * q1.sin()];
            let tip = [
                elbow[0] + LENGTHS[1] * (q1 + q2).cos(),
                elbow[1] + LENGTHS[1] * (q1 + q2).sin(),
            ];
            (elbow, tip)
        };
        let (elbow, tip) = joints(x[0], x[1]);
        let (goal_elbow, goal_tip) = joints(POSE[0], POSE[1]);
        let payload = 0.03 + 0.03 * theta[0].clamp(0.0, 3.0);
        let reach = LENGTHS[0] + LENGTHS[1] + 0.2;
        Some(Sketch {
            boxes: vec![
                ([0.0, 0.0], [0.03, 0.03]),
                (elbow, [0.03, 0.03]),
                (tip, [payload, payload]),
            ],
            lines: vec![
                vec![[0.0, 0.0], elbow, tip],
                vec![[0.0, 0.0], goal_elbow, goal_tip],
            ],
            window: [[-reach, -reach], [reach, reach]],
            track: None,
        })
    }
}
