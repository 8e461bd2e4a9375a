//! Tunable settings of the iterative planners, read from an experiment file. Defaults are the
//! SPEC §4 values; `validate` names the field and the allowed range.

use serde::{Deserialize, Serialize};
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
#[error("{field} = {value} is out of range: {allowed}")]
pub struct SettingsError {
    pub field: String,
    pub value: String,
    pub allowed: &'static str,
}

/// BiLQR (SPEC §4): receding-horizon iLQR on the belief.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BilqrSettings {
    pub horizon: usize,
    /// Converged when an accepted step changes no input by more than this.
    pub tolerance: f64,
    pub max_iterations: usize,
}

impl Default for BilqrSettings {
    fn default() -> Self {
        Self {
            horizon: 10,
            tolerance: 1e-3,
            max_iterations: 100,
        }
    }
}

/// Certainty-equivalent MPC (SPEC §4): linearise about the previous plan, solve a QP, repeat.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MpcSettings {
    pub horizon: usize,
    /// Re-linearise until no input of the plan moves by more than this.
    pub tolerance: f64,
    pub max_qp_solves: usize,
}

impl Default for MpcSettings {
    fn default() -> Self {
        Self {
            horizon: 10,
            tolerance: 1e-4,
            max_qp_solves: 10,
        }
    }
}

fn check_count(field: &str, value: usize, max: usize) -> Result<(), SettingsError> {
    if (1..=max).contains(&value) {
        Ok(())
    } else {
        Err(SettingsError {
            field: field.to_owned(),
            value: value.to_string(),
            allowed: "a whole number from 1 to 1000",
        })
    }
}

fn check_tolerance(field: &str, value: f64) -> Result<(), SettingsError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SettingsError {
            field: field.to_owned(),
            value: value.to_string(),
            allowed: "a finite number > 0",
        })
    }
}

impl BilqrSettings {
    pub fn validate(&self) -> Result<(), SettingsError> {
        check_count("bilqr.horizon", self.horizon, 1000)?;
        check_count("bilqr.max_iterations", self.max_iterations, 1000)?;
        check_tolerance("bilqr.tolerance", self.tolerance)
    }
}

impl MpcSettings {
    pub fn validate(&self) -> Result<(), SettingsError> {
        check_count("mpc.horizon", self.horizon, 1000)?;
        check_count("mpc.max_qp_solves", self.max_qp_solves, 1000)?;
        check_tolerance("mpc.tolerance", self.tolerance)
    }
}
