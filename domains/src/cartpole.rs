//! Cart-pole with unknown pole mass `θ = m_p` (docs/spec.md §2.1, the paper's cart-pole equations),
//! integrated with explicit Euler. The accelerations are written once, generic over dual
//! numbers, so the Jacobians and Hessians are exact by construction.

use nalgebra::{DMatrix, DVector, SVector};
use num_dual::{Dual2SVec64, DualNum, DualSVec64, gradient, hessian};
use std::f64::consts::{FRAC_PI_2, PI};

use crate::plant::{
    Bounds, Dims, Gaussian, Plant, PlantSpec, fill_zero, leading_states_jacobian,
    observe_leading_states, sample_gaussian, split_joint,
};

const DT: f64 = 0.1;
const CART_MASS: f64 = 1.0;
const GRAVITY: f64 = 9.81;
const POLE_LENGTH: f64 = 1.0;
/// The reference took `|m_p|` of a draw; we redraw below this instead (docs/spec.md §2.1).
const MIN_TRUE_POLE_MASS: f64 = 0.1;
const SUCCESS_BAND: f64 = 12.0 * PI / 180.0;
const ANGLE: usize = 1;

/// Index map from the accelerations' arguments `u = [ψ, ψ̇, m_p, a]` into `z = [x, θ, a]`.
const U_IN_Z: [usize; 4] = [1, 3, 4, 5];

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

/// The cart-pole, `nx = 4`, `nθ = 1` (the pole mass `m_p`), `na = 1` (docs/spec.md §2.1).
#[derive(Debug, Clone)]
pub struct CartPole {
    spec: PlantSpec,
}

impl CartPole {
    /// The cart-pole of `variant`, with its prior, noise, bounds, goal and episode length.
    pub fn new(variant: CartPoleVariant) -> Self {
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
        let spec = PlantSpec {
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
        };
        Self { spec }
    }
}

/// `[p̈, ψ̈]` of the paper's equations, `h = m_c + m_p sin²ψ`.
fn accelerations<D: DualNum<Primitive = f64> + Copy>(
    psi: D,
    omega: D,
    mass: D,
    force: D,
) -> [D; 2] {
    let (sin, cos) = (psi.sin(), psi.cos());
    let h = mass * sin * sin + CART_MASS;
    let omega_sq = omega * omega;
    let cart = (mass * sin * (omega_sq * POLE_LENGTH + cos * GRAVITY) + force) / h;
    let pole = -((mass + CART_MASS) * sin * GRAVITY
        + mass * omega_sq * sin * cos * POLE_LENGTH
        + force * cos)
        / (h * POLE_LENGTH);
    [cart, pole]
}

fn accelerations_args(x: &[f64], theta: &[f64], a: &[f64]) -> SVector<f64, 4> {
    SVector::from([x[1], x[3], theta[0], a[0]])
}

impl Plant for CartPole {
    fn spec(&self) -> &PlantSpec {
        &self.spec
    }

    fn spec_mut(&mut self) -> &mut PlantSpec {
        &mut self.spec
    }

    fn step(&self, x: &[f64], theta: &[f64], a: &[f64], next: &mut [f64]) {
        let [cart, pole] = accelerations(x[1], x[3], theta[0], a[0]);
        next[0] = x[0] + DT * x[2];
        next[1] = x[1] + DT * x[3];
        next[2] = x[2] + DT * cart;
        next[3] = x[3] + DT * pole;
        crate::perturb::ulp_all(crate::perturb::Point::PlantStep, next);
    }

    fn observe(&self, x: &[f64], out: &mut [f64]) {
        observe_leading_states(x, out);
    }

    fn dynamics_jacobians(
        &self,
        x: &[f64],
        theta: &[f64],
        a: &[f64],
        fx: &mut DMatrix<f64>,
        ftheta: &mut DMatrix<f64>,
        fa: &mut DMatrix<f64>,
    ) {
        fx.fill_with_identity();
        fx[(0, 2)] = DT;
        fx[(1, 3)] = DT;
        ftheta.fill(0.0);
        let u = accelerations_args(x, theta, a);
        // Both accelerations from one evaluation.
        let rows = gradient(
            |u: SVector<DualSVec64<4>, 4>| accelerations(u[0], u[1], u[2], u[3]),
            &u,
        );
        for (row, (_, grad)) in rows.iter().enumerate() {
            fx[(2 + row, ANGLE)] = DT * grad[0];
            fx[(2 + row, 3)] += DT * grad[1];
            ftheta[(2 + row, 0)] = DT * grad[2];
            fa[(2 + row, 0)] = DT * grad[3];
        }
        fa[(0, 0)] = 0.0;
        fa[(1, 0)] = 0.0;
    }

    fn observation_jacobian(&self, _x: &[f64], gx: &mut DMatrix<f64>) {
        leading_states_jacobian(gx);
    }

    fn dynamics_hessians(&self, x: &[f64], theta: &[f64], a: &[f64], out: &mut [DMatrix<f64>]) {
        fill_zero(out);
        let u = accelerations_args(x, theta, a);
        let rows = hessian(
            |u: SVector<Dual2SVec64<4>, 4>| accelerations(u[0], u[1], u[2], u[3]),
            &u,
        );
        for (row, (_, _, hess)) in rows.iter().enumerate() {
            for (i, zi) in U_IN_Z.iter().enumerate() {
                for (j, zj) in U_IN_Z.iter().enumerate() {
                    out[2 + row][(*zi, *zj)] = DT * hess[(i, j)];
                }
            }
        }
    }

    fn observation_hessians(&self, _x: &[f64], out: &mut [DMatrix<f64>]) {
        fill_zero(out);
    }

    fn success(&self, x: &[f64]) -> bool {
        wrap_angle(x[ANGLE] - self.spec.goal[ANGLE]).abs() <= SUCCESS_BAND
    }

    fn sample_truth(&self, rng: &mut dyn rand::RngCore) -> (DVector<f64>, DVector<f64>) {
        loop {
            let s = sample_gaussian(&self.spec.prior, rng);
            if s[4] >= MIN_TRUE_POLE_MASS {
                return split_joint(&s, 4);
            }
        }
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
