//! Random inputs, uniform inside the plant's box bounds (docs/spec.md §4 "Random").

use domains::Bounds;
use nalgebra::DVector;
use rand::{Rng, RngCore};

use crate::{Belief, Plan, PlanError, PlanReport, Planner, Termination};

/// The Random planner: each input uniform in `[a_min, a_max]`, drawn from the seed's planner
/// stream (docs/spec.md §7).
pub struct RandomPlanner {
    bounds: Bounds,
}

impl RandomPlanner {
    /// A planner whose inputs lie inside `bounds`.
    pub fn new(bounds: Bounds) -> Self {
        Self { bounds }
    }
}

impl Planner for RandomPlanner {
    fn plan(
        &mut self,
        _belief: &Belief,
        _step: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Plan, PlanError> {
        let na = self.bounds.lower.len();
        let action = DVector::from_iterator(
            na,
            (0..na).map(|i| rng.random_range(self.bounds.lower[i]..=self.bounds.upper[i])),
        );
        Ok(Plan {
            action,
            report: PlanReport {
                termination: Termination::NotIterative,
                iterations: 0,
                predicted: None,
            },
        })
    }
}
