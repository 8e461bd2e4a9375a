//! BiLQR's line search on the policy `a_t = clamp(ā_t + α k_t + K_t (b̂_t − b̄_t))`: accepts only
//! a real decrease of at least `armijo` of the predicted one, backtracks to the minimiser of a
//! fitted parabola, and after an accepted step also tries that parabola's minimiser.

use nalgebra::DVector;

use super::backward_pass::PredictedChange;
use super::{Bilqr, Problem};

/// A step the line search made the nominal.
pub(super) struct AcceptedStep {
    /// Its size, before any refinement.
    pub(super) alpha: f64,
    /// The largest change of any input it made.
    pub(super) largest_change: f64,
}

impl Bilqr {
    /// Tries steps from 1 until one passes the Armijo test, each next one at the minimiser of the
    /// parabola fitted to the last trial (kept within `backtrack_min` to `backtrack_max` of it;
    /// `backtrack_max` after a non-finite rollout). Then tries the fitted step of the accepted
    /// one too and makes the cheaper the nominal; `None` below `smallest_step`.
    pub(super) fn line_search(&mut self, predicted: PredictedChange) -> Option<AcceptedStep> {
        let s = &self.settings;
        let (least, most, smallest) = (s.backtrack_min, s.backtrack_max, s.smallest_step);
        let (armijo, ratio, extrapolation) =
            (s.armijo, s.refine_outside_ratio, s.largest_extrapolation);
        let mut alpha = 1.0;
        while alpha >= smallest {
            if !self.rollout_candidate(alpha) {
                alpha *= most;
                continue;
            }
            let t = &self.trajectories;
            let decrease = t.nominal.cost - t.candidate.cost;
            let expected = predicted.decrease(alpha);
            let fitted = parabola_minimiser(predicted.linear, alpha, -decrease);
            if decrease > 0.0 && (expected <= 0.0 || decrease >= armijo * expected) {
                if let Some(refined) = fitted.filter(|f| worth_refining(*f, alpha, ratio)) {
                    self.try_refined_step(refined.min(extrapolation * alpha));
                }
                let t = &mut self.trajectories;
                let largest_change = largest_difference(&t.nominal.actions, &t.candidate.actions);
                std::mem::swap(&mut t.nominal, &mut t.candidate);
                return Some(AcceptedStep {
                    alpha,
                    largest_change,
                });
            }
            alpha = fitted.map_or(most * alpha, |f| f.max(least * alpha).min(most * alpha));
        }
        None
    }

    /// Rolls out step `alpha` and keeps it as the candidate only if it costs less.
    fn try_refined_step(&mut self, alpha: f64) {
        let t = &mut self.trajectories;
        std::mem::swap(&mut t.candidate, &mut t.spare);
        if !self.rollout_candidate(alpha)
            || self.trajectories.candidate.cost >= self.trajectories.spare.cost
        {
            let t = &mut self.trajectories;
            std::mem::swap(&mut t.candidate, &mut t.spare);
        }
    }

    /// `a_t = clamp(ā_t + α k_t + K_t (b̂_t − b̄_t))` through `F`; false if not finite.
    fn rollout_candidate(&mut self, alpha: f64) -> bool {
        let Problem {
            plant,
            dynamics,
            objective,
            bounds,
        } = &mut self.problem;
        let (nominal, c) = (&self.trajectories.nominal, &mut self.trajectories.candidate);
        let (gains, deviation) = (&self.gains, &mut self.workspace.deviation);
        c.beliefs[0].copy_from(&nominal.beliefs[0]);
        let mut cost = 0.0;
        for t in 0..c.actions.len() {
            deviation.copy_from(&c.beliefs[t]);
            *deviation -= &nominal.beliefs[t];
            let a = &mut c.actions[t];
            a.copy_from(&nominal.actions[t]);
            a.axpy(alpha, &gains.feedforward[t], 1.0);
            a.gemv(1.0, &gains.feedback[t], deviation, 1.0);
            bounds.clamp(a);
            let (done, rest) = c.beliefs.split_at_mut(t + 1);
            let (belief, step) = (&done[t], &mut c.steps[t]);
            if dynamics
                .step(plant.as_ref(), step, belief, a.as_slice(), &mut rest[0])
                .is_err()
            {
                return false;
            }
            cost += objective.stage(belief, a.as_slice());
        }
        cost += objective.terminal(&c.beliefs[c.actions.len()]);
        c.cost = cost;
        cost.is_finite()
    }
}

/// The minimiser of the parabola through the cost at step 0 with slope `linear` (the model's
/// slope, exact when no input bound is active and μ = 0) and the measured `cost_change` at step
/// `alpha`; infinite if that parabola is not convex, `None` unless `linear` is a finite descent
/// slope.
fn parabola_minimiser(linear: f64, alpha: f64, cost_change: f64) -> Option<f64> {
    if !(linear < 0.0 && linear.is_finite()) {
        return None;
    }
    let curvature = (cost_change - linear * alpha) / (alpha * alpha);
    Some(if curvature > 0.0 {
        -linear / (2.0 * curvature)
    } else {
        f64::INFINITY
    })
}

/// The largest change of any input between two input sequences.
fn largest_difference(old: &[DVector<f64>], new: &[DVector<f64>]) -> f64 {
    old.iter()
        .zip(new)
        .flat_map(|(o, n)| o.iter().zip(n.iter()).map(|(a, b)| (a - b).abs()))
        .fold(0.0, f64::max)
}

/// Whether the fitted step lies outside `[ratio α, α / ratio]` and so is worth a rollout. The
/// Gauss–Newton model misjudges the curvature of the belief cost consistently along a plan's
/// step, over or under, and without the fitted step those plans converge linearly.
fn worth_refining(fitted: f64, alpha: f64, ratio: f64) -> bool {
    !(ratio * alpha..=alpha / ratio).contains(&fitted)
}

#[cfg(test)]
mod tests {
    use super::parabola_minimiser;

    #[test]
    fn parabola_minimiser_finds_the_vertex_from_any_trial_step() {
        // φ(α) = 3 − 2α + 0.4α², vertex at 2.5.
        let change = |alpha: f64| -2.0 * alpha + 0.4 * alpha * alpha;
        for alpha in [0.1, 1.0, 2.5, 4.0] {
            let fitted = parabola_minimiser(-2.0, alpha, change(alpha)).unwrap();
            assert!((fitted - 2.5).abs() < 1e-12, "from {alpha}: {fitted}");
        }
        assert_eq!(parabola_minimiser(-2.0, 1.0, -2.5), Some(f64::INFINITY));
        assert_eq!(parabola_minimiser(0.5, 1.0, 0.1), None);
        assert_eq!(parabola_minimiser(0.0, 1.0, 0.1), None);
        assert_eq!(parabola_minimiser(f64::NEG_INFINITY, 1.0, 0.1), None);
        assert_eq!(parabola_minimiser(f64::NAN, 1.0, 0.1), None);
    }
}
