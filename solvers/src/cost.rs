//! Costs seen by planners (docs/spec.md §3, the paper's `R_t(b, a)`): a quadratic stage cost on
//! the mean and the input, and a terminal cost on the mean plus an uncertainty measure of `Σ`.

use domains::Domain;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// How the terminal cost measures the uncertainty `H(Σθθ)` (docs/spec.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UncertaintyMeasure {
    /// The paper's `Σ_ij Λ_ij Σ_ij²` over the Σθθ block.
    #[default]
    Quadratic,
    /// `tr(Σθθ)`.
    Trace,
    /// `log det Σθθ`, Shannon entropy up to constants.
    Logdet,
}

/// Diagonal weights and the goal; `λrest` always weighs the squares of the entries of `Σ` outside
/// the Σθθ block, `λθ` weighs the chosen measure of Σθθ.
#[derive(Debug, Clone, PartialEq)]
pub struct Cost {
    /// `x_goal`, a plant state (nx); never the parameters (docs/spec.md §6.2).
    pub goal: DVector<f64>,
    /// Diagonal of `Q`, the stage weight on `μx − x_goal` (nx).
    pub state_weight: DVector<f64>,
    /// Diagonal of `R`, the weight on the input `a` (na).
    pub input_weight: DVector<f64>,
    /// Diagonal of `Q_N`, the terminal weight on `μx − x_goal` (nx).
    pub terminal_weight: DVector<f64>,
    /// `H`, the measure of `Σθθ` in the terminal cost.
    pub measure: UncertaintyMeasure,
    /// `λθ`, the weight on `H(Σθθ)`.
    pub lambda_theta: f64,
    /// `λrest`, the weight on the squares of the entries of `Σ` outside `Σθθ`.
    pub lambda_rest: f64,
}

/// A cost that does not fit the plant, or a weight that is negative or not finite.
#[derive(Debug, Error, PartialEq)]
#[error("{field}: {problem}")]
pub struct CostError {
    /// The field at fault, as the experiment's `[cost]` names it (`goal`, `q`, `r`, …).
    pub field: &'static str,
    /// What is wrong with its value.
    pub problem: String,
}

impl Cost {
    /// Checks sizes against the plant and that every weight is finite and non-negative.
    pub fn validate(&self, nx: usize, na: usize) -> Result<(), CostError> {
        let check_len = |field: &'static str, v: &DVector<f64>, len: usize| {
            if v.len() == len {
                Ok(())
            } else {
                Err(CostError {
                    field,
                    problem: format!("has {} entries, the plant needs {len}", v.len()),
                })
            }
        };
        let check = |field: &'static str, v: &DVector<f64>, len: usize| {
            check_len(field, v, len)?;
            check_weights(field, v.iter().copied())
        };
        check_len("goal", &self.goal, nx)?;
        if let Some(v) = self.goal.iter().find(|v| !v.is_finite()) {
            return Err(CostError {
                field: "goal",
                problem: format!("{v} is not finite"),
            });
        }
        check("q", &self.state_weight, nx)?;
        check("r", &self.input_weight, na)?;
        check("q_terminal", &self.terminal_weight, nx)?;
        check_weights("lambda_theta", [self.lambda_theta].into_iter())?;
        check_weights("lambda_rest", [self.lambda_rest].into_iter())
    }

    /// `(x − x_goal)ᵀ Q (x − x_goal) + aᵀ R a`, used on beliefs by planners and on the true
    /// states by the scorer.
    pub fn stage(&self, x: &[f64], a: &[f64]) -> f64 {
        weighted_distance(&self.state_weight, x, self.goal.as_slice())
            + weighted_norm(&self.input_weight, a)
    }

    /// `(μx − x_goal)ᵀ Q_N (μx − x_goal)`, the mean part of the terminal cost.
    pub fn terminal_state(&self, x: &[f64]) -> f64 {
        weighted_distance(&self.terminal_weight, x, self.goal.as_slice())
    }

    /// The uncertainty part of the terminal cost; `None` if `logdet` meets a Σθθ that is not
    /// positive definite.
    pub fn uncertainty(&self, cov: &DMatrix<f64>, nx: usize) -> Option<f64> {
        let n = cov.nrows();
        let mut rest = 0.0;
        let mut quadratic_theta = 0.0;
        for j in 0..n {
            for i in 0..n {
                let sq = cov[(i, j)] * cov[(i, j)];
                if i >= nx && j >= nx {
                    quadratic_theta += sq
                } else {
                    rest += sq
                }
            }
        }
        let theta_term = match self.measure {
            UncertaintyMeasure::Quadratic => quadratic_theta,
            UncertaintyMeasure::Trace => (nx..n).map(|i| cov[(i, i)]).sum(),
            UncertaintyMeasure::Logdet => {
                let block = cov.view((nx, nx), (n - nx, n - nx)).into_owned();
                let chol = block.cholesky()?;
                chol.l().diagonal().iter().map(|d| 2.0 * d.ln()).sum()
            }
        };
        Some(self.lambda_theta * theta_term + self.lambda_rest * rest)
    }
}

fn check_weights(field: &'static str, values: impl Iterator<Item = f64>) -> Result<(), CostError> {
    for v in values {
        if !v.is_finite() || v < 0.0 {
            return Err(CostError {
                field,
                problem: format!("{v} is not allowed; weights must be finite and ≥ 0"),
            });
        }
    }
    Ok(())
}

fn weighted_distance(weight: &DVector<f64>, x: &[f64], goal: &[f64]) -> f64 {
    weight
        .iter()
        .zip(x.iter().zip(goal))
        .map(|(w, (xi, gi))| w * (xi - gi) * (xi - gi))
        .sum()
}

fn weighted_norm(weight: &DVector<f64>, a: &[f64]) -> f64 {
    weight.iter().zip(a).map(|(w, ai)| w * ai * ai).sum()
}

/// The costs of docs/spec.md §3's table, the numbers the shipped experiment files write out (a
/// harness test holds them to it): the cart-pole rows also serve `cartpole-upright`, the aircraft
/// rows `aircraft-trim`; the suite's plants (docs/spec.md §2.4–2.7) measure SysID by logdet, since
/// their two parameters have different units. Towards `goal`.
impl Cost {
    /// SysID on `domain`: no state cost, a small input cost and the terminal covariance term.
    pub fn sysid(domain: Domain, goal: DVector<f64>) -> Cost {
        use UncertaintyMeasure::{Logdet, Quadratic};
        let (nx, input, lambda_rest, measure) = match domain {
            Domain::Cartpole | Domain::CartpoleUpright => (4, vec![1e-4], 1e-4, Quadratic),
            Domain::Aircraft | Domain::AircraftTrim => (4, vec![1e-5; 2], 1e-5, Quadratic),
            Domain::MassSpringDamper => (2, vec![1e-6], 0.0, Logdet),
            Domain::Quadrotor => (6, vec![1e-4; 2], 0.0, Logdet),
            Domain::TwoLinkArm => (4, vec![1e-2; 2], 0.0, Logdet),
            Domain::DiffDrive => (3, vec![1e-6; 2], 0.0, Logdet),
        };
        Cost {
            state_weight: DVector::zeros(nx),
            input_weight: DVector::from_vec(input),
            terminal_weight: DVector::zeros(nx),
            measure,
            lambda_theta: 1.0,
            lambda_rest,
            goal,
        }
    }

    /// MIAC on `domain`: the goal's stage and terminal weights and the input cost.
    pub fn miac(domain: Domain, goal: DVector<f64>) -> Cost {
        let diagonal = DVector::from_column_slice;
        let (q, r, q_terminal, lambda_theta, lambda_rest) = match domain {
            Domain::Cartpole | Domain::CartpoleUpright => (
                diagonal(&[1e-10, 0.1, 1e-10, 0.1]),
                diagonal(&[0.05]),
                diagonal(&[1e-4, 0.1, 1e-4, 0.1]),
                1.0,
                1e-4,
            ),
            Domain::Aircraft | Domain::AircraftTrim => (
                diagonal(&[10.0, 50.0, 100.0, 10.0]),
                diagonal(&[1.0, 10.0]),
                diagonal(&[10.0, 50.0, 100.0, 10.0]),
                10.0,
                0.1,
            ),
            Domain::MassSpringDamper => (
                diagonal(&[1e4, 1.0]),
                diagonal(&[1e-4]),
                diagonal(&[1e4, 1.0]),
                1e-6,
                0.0,
            ),
            Domain::Quadrotor => (
                diagonal(&[100.0, 100.0, 1.0, 1.0, 1.0, 0.1]),
                diagonal(&[0.01, 0.01]),
                diagonal(&[100.0, 100.0, 1.0, 1.0, 1.0, 0.1]),
                1e-3,
                0.0,
            ),
            Domain::TwoLinkArm => (
                diagonal(&[100.0, 100.0, 0.1, 0.1]),
                diagonal(&[1e-3, 1e-3]),
                diagonal(&[100.0, 100.0, 0.1, 0.1]),
                1e-3,
                0.0,
            ),
            Domain::DiffDrive => (
                diagonal(&[100.0, 100.0, 0.1]),
                diagonal(&[1e-4, 1e-4]),
                diagonal(&[100.0, 100.0, 0.1]),
                1e-3,
                0.0,
            ),
        };
        Cost {
            goal,
            state_weight: q,
            input_weight: r,
            terminal_weight: q_terminal,
            measure: UncertaintyMeasure::Quadratic,
            lambda_theta,
            lambda_rest,
        }
    }
}
