//! Random inputs, uniform inside the plant's box bounds (SPEC §4 "Random").

use domains::Bounds;
use nalgebra::DVector;
use rand::{Rng, RngCore};

use crate::{Belief, Plan, PlanError, PlanReport, Planner, Termination};

pub struct RandomPlanner {
    bounds: Bounds,
}

impl RandomPlanner {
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
