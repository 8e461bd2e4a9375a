//! Longitudinal aircraft (docs/spec.md §2.2, after Ott et al.): `x' = x + δt (A x + B a)` with the first
//! columns of `A` and `B` unknown, `θ = [θ_A, θ_B]`. Bilinear in `(x, θ)` and `(a, θ)`, so the
//! Hessians are constant and the information an input buys flows through `θ_B a₀`.

use nalgebra::{DMatrix, DVector, Matrix4};
use std::f64::consts::PI;

use crate::plant::{
    Bounds, Description, Dims, Gaussian, Plant, PlantSpec, Quantity, ThirdDerivativesUnavailable,
    fill_zero, leading_states_jacobian, observe_leading_states,
};

const DT: f64 = 0.1;
const NX: usize = 4;
/// Columns 2 to 4 of `A`, known; column 1 is `θ_A`.
#[rustfmt::skip]
const KNOWN_A: [[f64; NX]; 3] = [
    [0.0, -0.1, -0.5, 0.0],
    [-9.81, 1.0, -0.1, 1.0],
    [0.0, 0.0, 0.0, 0.0],
];
const MAX_ANGLE_OF_ATTACK: f64 = 30.0 * PI / 180.0;

/// `aircraft-trim`'s process noise `W_x` (docs/spec.md §2.2).
const TRIM_PROCESS_NOISE: [f64; NX] = [1e-4, 1e-4, 1e-5, 1e-5];
/// `aircraft-trim`'s observation noise variance on every state.
const TRIM_OBSERVATION_NOISE: f64 = 1e-4;
/// `aircraft-trim`'s success band: `|x[1]| ≤` this, and `|x[2]| ≤` [`TRIM_ANGLE_BAND`].
const TRIM_BAND: f64 = 0.1;
const TRIM_ANGLE_BAND: f64 = 5.0 * PI / 180.0;

/// What the MIAC success test asks of the true state (docs/spec.md §2.2).
#[derive(Debug, Clone, Copy, PartialEq)]
enum SuccessTest {
    /// The paper's: `0 ≤ x[2] ≤ 30°` and `x[1] ≥ 0`.
    Paper,
    /// `aircraft-trim`'s band around the goal: `|x[1] − goal₁| ≤ TRIM_BAND` and
    /// `|x[2] − goal₂| ≤ TRIM_ANGLE_BAND`.
    AroundGoal,
}

/// The longitudinal aircraft, `nx = 4`, `nθ = 8`, `na = 2` (docs/spec.md §2.2).
#[derive(Debug, Clone)]
pub struct Aircraft {
    spec: PlantSpec,
    known_a: Matrix4<f64>,
    success: SuccessTest,
}

impl Aircraft {
    /// The aircraft with the paper's numbers: `ny = 4` with full observation, `ny = 3`
    /// (`x[0..3]`) with partial, each with its own `W_x` and `V` (docs/spec.md §2.2).
    pub fn new(full_observation: bool) -> Self {
        let (ny, observation_noise, process) = if full_observation {
            (4, DMatrix::identity(4, 4), [50.0, 50.0, 0.1, 0.1])
        } else {
            (3, DMatrix::identity(3, 3) * 0.01, [10.0, 10.0, 0.1, 0.1])
        };
        let mut prior_var = vec![1e-5; NX];
        prior_var.extend([10.0; 8]);
        let spec = PlantSpec {
            name: if full_observation {
                "aircraft-full"
            } else {
                "aircraft-partial"
            }
            .to_owned(),
            dims: Dims {
                nx: NX,
                ntheta: 8,
                na: 2,
                ny,
            },
            prior: Gaussian {
                mean: DVector::from_vec(vec![
                    1.0, 0.5, 0.1, 0.05, -0.05, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0,
                ]),
                cov: DMatrix::from_diagonal(&DVector::from_vec(prior_var)),
            },
            process_noise: DMatrix::from_diagonal(&DVector::from_row_slice(&process)),
            parameter_noise: DMatrix::zeros(8, 8),
            observation_noise,
            bounds: Bounds::symmetric(5.0, 2),
            episode_length: 30,
            time_step: DT,
            goal: DVector::from_vec(vec![100.0, 0.0, 0.0, 0.0]),
        };
        let mut known_a = Matrix4::zeros();
        for (col, values) in KNOWN_A.iter().enumerate() {
            for (row, v) in values.iter().enumerate() {
                known_a[(row, col + 1)] = *v;
            }
        }
        Self {
            spec,
            known_a,
            success: SuccessTest::Paper,
        }
    }

    /// `aircraft-trim` (docs/spec.md §2.2), where MIAC can be won: the paper's dynamics and prior
    /// over θ with full observation, started at trim and held there (goal `x = 0`) within a band
    /// centred on the goal, with process and observation noise small enough for a controller
    /// that knows θ to stay in it.
    pub fn trim() -> Self {
        let mut plant = Self::new(true);
        let spec = &mut plant.spec;
        spec.name = "aircraft-trim".to_owned();
        spec.prior.mean.rows_mut(0, NX).fill(0.0);
        spec.process_noise = DMatrix::from_diagonal(&DVector::from_row_slice(&TRIM_PROCESS_NOISE));
        spec.observation_noise = DMatrix::identity(NX, NX) * TRIM_OBSERVATION_NOISE;
        spec.goal = DVector::zeros(NX);
        plant.success = SuccessTest::AroundGoal;
        plant
    }
}

impl Plant for Aircraft {
    fn spec(&self) -> &PlantSpec {
        &self.spec
    }

    fn spec_mut(&mut self) -> &mut PlantSpec {
        &mut self.spec
    }

    fn step(&self, x: &[f64], theta: &[f64], a: &[f64], next: &mut [f64]) {
        for i in 0..NX {
            let known: f64 = (1..NX).map(|j| self.known_a[(i, j)] * x[j]).sum();
            let drift = theta[i] * x[0] + known + theta[NX + i] * a[0];
            next[i] = x[i] + DT * drift;
        }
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
        ftheta.fill(0.0);
        fa.fill(0.0);
        for i in 0..NX {
            for j in 0..NX {
                let a_ij = if j == 0 {
                    theta[i]
                } else {
                    self.known_a[(i, j)]
                };
                fx[(i, j)] = f64::from(u8::from(i == j)) + DT * a_ij;
            }
            ftheta[(i, i)] = DT * x[0];
            ftheta[(i, NX + i)] = DT * a[0];
            fa[(i, 0)] = DT * theta[NX + i];
        }
    }

    fn observation_jacobian(&self, _x: &[f64], gx: &mut DMatrix<f64>) {
        leading_states_jacobian(gx);
    }

    fn dynamics_hessians(&self, _x: &[f64], _theta: &[f64], _a: &[f64], out: &mut [DMatrix<f64>]) {
        let first_input = self.spec.dims.n();
        for (i, h) in out.iter_mut().enumerate() {
            h.as_mut_slice().fill(0.0);
            let (theta_a, theta_b) = (NX + i, 2 * NX + i);
            h[(0, theta_a)] = DT;
            h[(theta_a, 0)] = DT;
            h[(first_input, theta_b)] = DT;
            h[(theta_b, first_input)] = DT;
        }
    }

    fn observation_hessians(&self, _x: &[f64], out: &mut [DMatrix<f64>]) {
        fill_zero(out);
    }

    /// `x[i]` and `a[i]`; `θ_A[i]` and `θ_B[i]`, the unknown first columns of `A` and `B`.
    fn describe(&self) -> Description {
        let mut description = Description::indexed(self.spec.dims);
        description.parameters = (0..2 * NX)
            .map(|k| {
                let (column, i) = if k < NX { ("a", k) } else { ("b", k - NX) };
                let symbol = format!("θ_{}[{i}]", column.to_uppercase());
                Quantity::new(&format!("theta_{column}{i}"), &symbol, "")
            })
            .collect();
        description
    }

    /// Zero: `∂f/∂s` is affine in `z = [x, θ, a]`.
    fn weighted_jacobian_hessian(
        &self,
        _x: &[f64],
        _theta: &[f64],
        _a: &[f64],
        _weights: &DMatrix<f64>,
        out: &mut DMatrix<f64>,
    ) -> Result<(), ThirdDerivativesUnavailable> {
        out.fill(0.0);
        Ok(())
    }

    fn success(&self, x: &[f64]) -> bool {
        match self.success {
            SuccessTest::Paper => (0.0..=MAX_ANGLE_OF_ATTACK).contains(&x[2]) && x[1] >= 0.0,
            SuccessTest::AroundGoal => {
                let goal = &self.spec.goal;
                (x[1] - goal[1]).abs() <= TRIM_BAND && (x[2] - goal[2]).abs() <= TRIM_ANGLE_BAND
            }
        }
    }
}
