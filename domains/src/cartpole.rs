//! Cart-pole with unknown pole mass `θ = m_p` (docs/spec.md §2.1, the paper's cart-pole equations),
//! integrated with explicit Euler and written once as a [`SmoothDynamics`], so its Jacobians,
//! Hessians and third derivatives are exact by construction.

use nalgebra::{DMatrix, DVector};
use std::f64::consts::{FRAC_PI_2, PI};

use crate::plant::{
    Bounds, Description, Dims, Gaussian, PlantSpec, Quantity, Sketch, sample_gaussian, split_joint,
};
use crate::smooth::{DualNumber, SmoothDynamics, SmoothPlant};

const DT: f64 = 0.1;
const CART_MASS: f64 = 1.0;
const GRAVITY: f64 = 9.81;
const POLE_LENGTH: f64 = 1.0;
/// The reference took `|m_p|` of a draw; we redraw below this instead (docs/spec.md §2.1).
const MIN_TRUE_POLE_MASS: f64 = 0.1;
const SUCCESS_BAND: f64 = 12.0 * PI / 180.0;
const ANGLE: usize = 1;
/// The drawing: the cart's half width and height, the window at least this far either side of
/// the cart-pole and this far beyond its reach, in metres.
const CART_HALF_SIZE: [f64; 2] = [0.2, 0.1];
const SKETCH_HALF_WIDTH: f64 = 2.0;
const SKETCH_MARGIN: f64 = 0.3;

/// Which cart-pole preset to build (docs/spec.md §2.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CartPoleVariant {
    /// The paper's preset: goal `ψ = π/2`, large process noise.
    Paper {
        /// Observe `g(x) = x` if true, `g(x) = [p, ψ]` if false.
        full_observation: bool,
    },
    /// Balancing near upright, full observation (docs/spec.md §2.1 `cartpole-upright`).
    Upright,
}

/// The cart-pole's equations, `nx = 4`, `nθ = 1` (the pole mass `m_p`), `na = 1`
/// (docs/spec.md §2.1): `x = [p, ψ, ṗ, ψ̇]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CartPole;

impl CartPole {
    /// The cart-pole of `variant`, with its prior, noise, bounds, goal and episode length.
    pub fn plant(variant: CartPoleVariant) -> SmoothPlant<Self, 4, 1, 1, 6> {
        SmoothPlant::new(Self, spec(variant))
    }
}

fn spec(variant: CartPoleVariant) -> PlantSpec {
    let (angle, process, full_observation) = match variant {
        CartPoleVariant::Paper { full_observation } => (
            FRAC_PI_2,
            DMatrix::from_diagonal(&DVector::from_vec(vec![0.5, 0.1, 0.5, 0.1])),
            full_observation,
        ),
        CartPoleVariant::Upright => (PI - 0.2, DMatrix::identity(4, 4) * 1e-4, true),
    };
    let goal_angle = match variant {
        CartPoleVariant::Paper { .. } => FRAC_PI_2,
        CartPoleVariant::Upright => PI,
    };
    let ny = if full_observation { 4 } else { 2 };
    let name = match variant {
        CartPoleVariant::Paper {
            full_observation: true,
        } => "cartpole-full",
        CartPoleVariant::Paper {
            full_observation: false,
        } => "cartpole-partial",
        CartPoleVariant::Upright => "cartpole-upright",
    };
    PlantSpec {
        name: name.to_owned(),
        dims: Dims {
            nx: 4,
            ntheta: 1,
            na: 1,
            ny,
        },
        prior: Gaussian {
            mean: DVector::from_vec(vec![0.0, angle, 0.0, 0.0, 2.0]),
            cov: DMatrix::from_diagonal(&DVector::from_vec(vec![1e-4, 1e-4, 1e-4, 1e-4, 2.0])),
        },
        process_noise: process,
        parameter_noise: DMatrix::zeros(1, 1),
        observation_noise: DMatrix::identity(ny, ny) * 0.01,
        bounds: Bounds::symmetric(10.0, 1),
        episode_length: 30,
        time_step: DT,
        goal: DVector::from_vec(vec![0.0, goal_angle, 0.0, 0.0]),
    }
}

/// `[p̈, ψ̈]` of the paper's equations, `h = m_c + m_p sin²ψ`.
fn accelerations<D: DualNumber>(psi: D, omega: D, mass: D, force: D) -> [D; 2] {
    let trig = |v| crate::perturb::ulp_value(crate::perturb::Point::Transcendental, v);
    let (sin, cos) = (trig(psi.sin()), trig(psi.cos()));
    let h = mass * sin * sin + CART_MASS;
    let omega_sq = omega * omega;
    let cart = (mass * sin * (omega_sq * POLE_LENGTH + cos * GRAVITY) + force) / h;
    let pole = -((mass + CART_MASS) * sin * GRAVITY
        + mass * omega_sq * sin * cos * POLE_LENGTH
        + force * cos)
        / (h * POLE_LENGTH);
    [cart, pole]
}

impl SmoothDynamics<4, 1, 1, 6> for CartPole {
    /// Explicit Euler on `[ṗ, ψ̇, p̈, ψ̈]`.
    fn step<D: DualNumber>(&self, x: &[D; 4], theta: &[D; 1], a: &[D; 1]) -> [D; 4] {
        let [p, psi, velocity, omega] = *x;
        let [cart, pole] = accelerations(psi, omega, theta[0], a[0]);
        [
            p + velocity * DT,
            psi + omega * DT,
            velocity + cart * DT,
            omega + pole * DT,
        ]
    }

    fn success(&self, x: &[f64; 4], spec: &PlantSpec) -> bool {
        wrap_angle(x[ANGLE] - spec.goal[ANGLE]).abs() <= SUCCESS_BAND
    }

    /// `f` is nonlinear in `ψ`, `ψ̇`, `m_p` and the force; `p` and `ṗ` enter it linearly.
    fn nonlinear_arguments(&self) -> [bool; 6] {
        [false, true, false, true, true, true]
    }

    fn sample_truth(
        &self,
        spec: &PlantSpec,
        rng: &mut dyn rand::RngCore,
    ) -> (DVector<f64>, DVector<f64>) {
        loop {
            let s = sample_gaussian(&spec.prior, rng);
            if s[4] >= MIN_TRUE_POLE_MASS {
                return split_joint(&s, 4);
            }
        }
    }

    fn describe(&self) -> Description {
        Description {
            states: vec![
                Quantity::new("p", "p", "m"),
                Quantity::new("psi", "ψ", "rad"),
                Quantity::new("p_dot", "ṗ", "m/s"),
                Quantity::new("psi_dot", "ψ̇", "rad/s"),
            ],
            parameters: vec![Quantity::new("m_p", "m_p", "kg")],
            inputs: vec![Quantity::new("a0", "a[0]", "N")],
        }
    }

    /// The cart at `(p, 0)`, the pole to `(p + L sin ψ, −L cos ψ)`: `ψ = 0` hangs below the
    /// cart, `ψ = π` stands above it; the window follows the cart along its track.
    fn sketch(&self, x: &[f64; 4], _theta: &[f64; 1]) -> Option<Sketch> {
        let [p, psi, ..] = *x;
        let tip = [p + POLE_LENGTH * psi.sin(), -POLE_LENGTH * psi.cos()];
        let (low, high) = (p.min(tip[0]), p.max(tip[0]));
        let (centre, half) = (
            0.5 * (low + high),
            SKETCH_HALF_WIDTH.max(0.5 * (high - low) + SKETCH_MARGIN + CART_HALF_SIZE[0]),
        );
        let height = POLE_LENGTH + SKETCH_MARGIN;
        Some(Sketch {
            boxes: vec![([p, 0.0], CART_HALF_SIZE)],
            lines: vec![vec![[p, 0.0], tip]],
            window: [[centre - half, -height], [centre + half, height]],
            track: Some(0.0),
        })
    }
}

/// Wraps an angle to `(−π, π]`.
pub fn wrap_angle(angle: f64) -> f64 {
    let wrapped = angle.rem_euclid(2.0 * PI);
    if wrapped > PI {
        wrapped - 2.0 * PI
    } else {
        wrapped
    }
}
