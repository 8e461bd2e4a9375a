//! Tunable settings of the iterative planners, read from an experiment file. Defaults are the
//! docs/spec.md §4 values; `validate` names the field and the allowed range.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A planner setting outside its range, named by its experiment field.
#[derive(Debug, Error, PartialEq)]
#[error("{field} = {value} is out of range: {allowed}")]
pub struct SettingsError {
    /// The field at fault, with its table, e.g. `mpc.horizon`.
    pub field: String,
    /// The value given, as text.
    pub value: String,
    /// The range the field allows.
    pub allowed: String,
}

/// The backward pass's model of the belief dynamics `F` (docs/design.md, "Backward pass").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BilqrModel {
    /// Gauss–Newton under the quadratic measure, adaptive under trace and logdet: the choices
    /// that measured as few iterations a plan as any, or fewer, without identifying worse in any
    /// Table I cell (docs/results.md, "Uncertainty measures").
    #[default]
    Auto,
    /// `F` to first order: `Q_bb = ℓ_bb + Ãᵀ V_bb Ã`, `Q_ab = B̃ᵀ V_bb Ã`, `Q_aa = ℓ_aa + B̃ᵀ V_bb B̃`.
    GaussNewton,
    /// Gauss–Newton plus `F`'s second derivatives contracted with the next node's `V_b` in every
    /// pair of `(b, a)`, as far as the plant's derivatives reach (its Hessians); a node whose
    /// `Q_aa` is then indefinite has its negative curvature mirrored instead of failing. Local:
    /// where the cost is concave in the inputs with a small gradient it can settle there
    /// (docs/design.md, "Trace and logdet").
    Ddp,
    /// Gauss–Newton until a step is accepted only below `short_step` or the line search fails,
    /// then DDP, for that plan and every later one of the planner: once Gauss–Newton's model has
    /// misjudged the cost.
    Adaptive,
}

/// BiLQR (docs/spec.md §4): receding-horizon iLQR on the belief. The fields from `mu_min` on
/// tune the optimiser's regularisation and line search (docs/design.md, "Line search").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BilqrSettings {
    /// `N`, the number of steps planned ahead. Default 10.
    pub horizon: usize,
    /// The backward pass's model of `F`. Default `auto`.
    pub model: BilqrModel,
    /// Converged when an accepted step changes no input by more than this.
    pub tolerance: f64,
    /// Iterations a plan may take before it stops with `MaxIterations`. Default 100.
    pub max_iterations: usize,
    /// Smallest Levenberg term μ of `Q_aa + μI` once raised; lowered below it, μ switches off.
    /// Default 1e-6.
    pub mu_min: f64,
    /// Largest μ: a plan whose backward pass or line search still fails above it stops.
    /// Default 1e10.
    pub mu_max: f64,
    /// Growth of μ's factor in Tassa et al.'s (2012) schedule: a failure multiplies the factor
    /// by this (to at least this) and μ by the factor; a success divides it. Default 1.6.
    pub mu_factor: f64,
    /// The line search gives up below this step: a smaller accepted step would move no input by
    /// the default tolerance and end the plan as converged. Default 2⁻¹⁰.
    pub smallest_step: f64,
    /// Each backtracking step lies at the fitted parabola's minimiser, but at least this
    /// fraction of the last step. Default 0.1.
    pub backtrack_min: f64,
    /// And at most this fraction of the last step; also the factor after a non-finite rollout.
    /// Default 0.5.
    pub backtrack_max: f64,
    /// After an accepted step α, its fitted step is also tried when it lies outside
    /// `[r α, α / r]` for this `r`; 0 never tries it. Default 0.75.
    pub refine_outside_ratio: f64,
    /// The fitted step tried is at most this many times the accepted step. Default 4.
    pub largest_extrapolation: f64,
    /// A step accepted only below this size was far shorter than the model's, so μ rises as
    /// after a failed step (a trust region's rule for a poor model); 0 never does. Default 2⁻⁴.
    pub short_step: f64,
    /// Fraction of the predicted decrease a step must realise (Armijo). Default 1e-4.
    pub armijo: f64,
    /// The input every step of an episode's first plan starts from, clamped into the bounds;
    /// zero inputs by default. Where θ reaches the state only through an input (a thrust, a
    /// wheel speed), the information is quadratic in the inputs and zero inputs are a
    /// stationary point that no step leaves (docs/spec.md §2.5, §2.7).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_inputs: Option<Vec<f64>>,
}

impl Default for BilqrSettings {
    fn default() -> Self {
        Self {
            horizon: 10,
            model: BilqrModel::Auto,
            tolerance: 1e-3,
            max_iterations: 100,
            mu_min: 1e-6,
            mu_max: 1e10,
            mu_factor: 1.6,
            smallest_step: 1.0 / 1024.0,
            backtrack_min: 0.1,
            backtrack_max: 0.5,
            refine_outside_ratio: 0.75,
            largest_extrapolation: 4.0,
            short_step: 1.0 / 16.0,
            armijo: 1e-4,
            first_inputs: None,
        }
    }
}

/// Certainty-equivalent MPC (docs/spec.md §4): linearise about the previous plan, solve a QP, repeat.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MpcSettings {
    /// `N`, the number of steps planned ahead. Default 10.
    pub horizon: usize,
    /// Re-linearise until no input of the plan moves by more than this. Default 1e-4.
    pub tolerance: f64,
    /// The most QP solves per plan; reaching it ends the plan as `max-iterations`. Default 10.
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
            allowed: format!("a whole number from 1 to {max}"),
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
            allowed: "a finite number > 0".into(),
        })
    }
}

/// `Ok` if `value` is `allowed`, as `ok` tests it (false for NaN by any comparison).
fn check_number(
    field: &str,
    value: f64,
    ok: bool,
    allowed: &'static str,
) -> Result<(), SettingsError> {
    if ok {
        Ok(())
    } else {
        Err(SettingsError {
            field: field.to_owned(),
            value: value.to_string(),
            allowed: allowed.into(),
        })
    }
}

impl BilqrSettings {
    /// Checks every field against its range; the error names the first one outside it.
    pub fn validate(&self) -> Result<(), SettingsError> {
        check_count("bilqr.horizon", self.horizon, 1000)?;
        check_count("bilqr.max_iterations", self.max_iterations, 1000)?;
        for (i, a) in self.first_inputs.iter().flatten().enumerate() {
            check_number(
                &format!("bilqr.first_inputs[{i}]"),
                *a,
                a.is_finite(),
                "a finite number",
            )?;
        }
        check_tolerance("bilqr.tolerance", self.tolerance)?;
        check_tolerance("bilqr.mu_min", self.mu_min)?;
        let mu_max = self.mu_max;
        check_number(
            "bilqr.mu_max",
            mu_max,
            mu_max.is_finite() && mu_max > self.mu_min,
            "a finite number > bilqr.mu_min",
        )?;
        let mu_factor = self.mu_factor;
        check_number(
            "bilqr.mu_factor",
            mu_factor,
            mu_factor.is_finite() && mu_factor > 1.0,
            "a finite number > 1",
        )?;
        let smallest = self.smallest_step;
        check_number(
            "bilqr.smallest_step",
            smallest,
            smallest > 0.0 && smallest <= 1.0,
            "a number in (0, 1]",
        )?;
        let (least, most) = (self.backtrack_min, self.backtrack_max);
        check_number(
            "bilqr.backtrack_min",
            least,
            least > 0.0 && least < 1.0,
            "a number in (0, 1)",
        )?;
        check_number(
            "bilqr.backtrack_max",
            most,
            most >= least && most < 1.0,
            "a number in [bilqr.backtrack_min, 1)",
        )?;
        let ratio = self.refine_outside_ratio;
        check_number(
            "bilqr.refine_outside_ratio",
            ratio,
            (0.0..=1.0).contains(&ratio),
            "a number in [0, 1]",
        )?;
        let extrapolation = self.largest_extrapolation;
        check_number(
            "bilqr.largest_extrapolation",
            extrapolation,
            extrapolation.is_finite() && extrapolation >= 1.0,
            "a finite number ≥ 1",
        )?;
        check_number(
            "bilqr.short_step",
            self.short_step,
            (0.0..=1.0).contains(&self.short_step),
            "a number in [0, 1]",
        )?;
        check_number(
            "bilqr.armijo",
            self.armijo,
            (0.0..1.0).contains(&self.armijo),
            "a number in [0, 1)",
        )
    }
}

impl MpcSettings {
    /// Checks every field against its range; the error names the first one outside it.
    pub fn validate(&self) -> Result<(), SettingsError> {
        check_count("mpc.horizon", self.horizon, 1000)?;
        check_count("mpc.max_qp_solves", self.max_qp_solves, 1000)?;
        check_tolerance("mpc.tolerance", self.tolerance)
    }
}

#[cfg(test)]
mod tests {
    use super::{BilqrSettings, MpcSettings};

    #[test]
    fn default_settings_are_valid() {
        assert_eq!(BilqrSettings::default().validate(), Ok(()));
        assert_eq!(MpcSettings::default().validate(), Ok(()));
    }

    /// Sets one field of the settings out of its range.
    type Breaks = fn(&mut BilqrSettings);

    #[test]
    fn optimiser_settings_out_of_range_name_their_field() {
        let cases: [(&str, Breaks); 10] = [
            ("bilqr.mu_min", |s| s.mu_min = 0.0),
            ("bilqr.mu_max", |s| s.mu_max = 1e-7),
            ("bilqr.mu_factor", |s| s.mu_factor = 1.0),
            ("bilqr.smallest_step", |s| s.smallest_step = 2.0),
            ("bilqr.backtrack_min", |s| s.backtrack_min = 0.0),
            ("bilqr.backtrack_max", |s| s.backtrack_max = 0.05),
            ("bilqr.refine_outside_ratio", |s| {
                s.refine_outside_ratio = 1.5
            }),
            ("bilqr.largest_extrapolation", |s| {
                s.largest_extrapolation = 0.5
            }),
            ("bilqr.short_step", |s| s.short_step = f64::NAN),
            ("bilqr.armijo", |s| s.armijo = 1.0),
        ];
        for (field, breaks) in cases {
            let mut settings = BilqrSettings::default();
            breaks(&mut settings);
            let error = settings.validate().expect_err(field);
            assert_eq!(error.field, field);
        }
    }

    #[test]
    fn zero_switches_off_the_refined_step_the_short_step_rule_and_armijo() {
        let settings = BilqrSettings {
            refine_outside_ratio: 0.0,
            short_step: 0.0,
            armijo: 0.0,
            ..BilqrSettings::default()
        };
        assert_eq!(settings.validate(), Ok(()));
    }
}
