//! One solver's data in a seed's recording (docs/design.md, "Recordings"): per step the truth,
//! the belief mean ± 2σ, the input, the plan and, for MIAC, the stage cost and success so far,
//! each row stamped with the `step` and `time` (seconds) timelines rather than a thread's clock.
//! Its styling and the views follow at the end (`style.rs`, `blueprint.rs`), from its summary.

use std::sync::Mutex;

use nalgebra::DVector;
use rerun::archetypes::{Boxes2D, LineStrips2D, Scalars, TextDocument, TextLog};
use rerun::log::PendingRow;
use rerun::{AsComponents, EntityPath, RecordingStream, TimePoint};
use solvers::{Belief, Plan, PlanReport};

use super::layout::{
    CART_HALF_SIZE, Layout, POLE_LENGTH, Paths, Summary, WINDOW_HALF_WIDTH, WINDOW_MARGIN,
};
use crate::experiment::file_name_of;
use crate::registry::NotApplicable;
use crate::rollout::{Rollout, RolloutObserver, StepRecord};

/// The truth and the belief at one time.
struct Slice<'a> {
    state: &'a [f64],
    theta: &'a [f64],
    mean: &'a [f64],
    variance: &'a [f64],
    trace: f64,
    log_p: Option<f64>,
}

pub(super) fn row(
    stream: &RecordingStream,
    path: &EntityPath,
    at: &TimePoint,
    data: &impl AsComponents,
) {
    // An explicit time point, not the thread's clock: the solvers of a seed log from different
    // threads, and what each row says must not depend on which thread ran it. An empty time
    // point makes the row static.
    let row = PendingRow::from_iter(at.clone(), data.as_serialized_batches());
    stream.record_row(path.clone(), row, false);
}

/// Cart at `(p, 0)`, pole to `(p + L sin ψ, L cos ψ)`: Rerun's 2-D views point y down, so
/// `ψ = 0` hangs below the cart and `ψ = π` stands above it.
fn cartpole((p, psi): (f64, f64)) -> (Boxes2D, LineStrips2D) {
    let pivot = [p as f32, 0.0];
    let tip = [
        (p + POLE_LENGTH * psi.sin()) as f32,
        (POLE_LENGTH * psi.cos()) as f32,
    ];
    let cart = Boxes2D::from_centers_and_half_sizes([pivot], [CART_HALF_SIZE]);
    (cart, LineStrips2D::new([[pivot, tip]]))
}

/// The window that frames the true and the believed cart-pole at one step, as its first strip
/// (the styling makes it invisible: a 2-D view frames what it holds), then the track across it
/// and a tick every metre, which show the cart move while the window follows it.
fn track(cartpoles: [(f64, f64); 2]) -> LineStrips2D {
    let reach = cartpoles
        .iter()
        .flat_map(|&(p, psi)| [p, p + POLE_LENGTH * psi.sin()]);
    let (low, high) = reach
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
            (l.min(x), h.max(x))
        });
    let (low, high) = if low <= high { (low, high) } else { (0.0, 0.0) };
    let centre = 0.5 * (low + high);
    let half =
        WINDOW_HALF_WIDTH.max(0.5 * (high - low) + WINDOW_MARGIN + f64::from(CART_HALF_SIZE[0]));
    let (x0, x1) = (centre - half, centre + half);
    let y = (POLE_LENGTH + WINDOW_MARGIN) as f32;
    let (l, r) = (x0 as f32, x1 as f32);
    let mut strips = vec![
        vec![[l, -y], [r, -y], [r, y], [l, y], [l, -y]],
        vec![[l, 0.0], [r, 0.0]],
    ];
    // A long excursion does not draw ten thousand ticks.
    if half < 100.0 {
        let ticks = (x0.ceil() as i64)..=(x1.floor() as i64);
        strips.extend(ticks.map(|k| vec![[k as f32, 0.0], [k as f32, 0.15]]));
    }
    LineStrips2D::new(strips)
}

/// Records one solver's rollout on one seed and, at its end, leaves its summary with the
/// seed's recording.
pub struct SolverRecorder<'s> {
    stream: &'s RecordingStream,
    layout: &'s Layout,
    paths: Paths,
    summary: Summary,
    summaries: &'s Mutex<Vec<Summary>>,
    /// The true state the next input is applied in, for the stage cost.
    state: Vec<f64>,
    /// MIAC: steps whose resulting true state passed the plant's success test.
    successes: usize,
}

impl<'s> SolverRecorder<'s> {
    pub(super) fn new(
        stream: &'s RecordingStream,
        layout: &'s Layout,
        summaries: &'s Mutex<Vec<Summary>>,
        solver: &str,
    ) -> Self {
        Self {
            stream,
            layout,
            paths: Paths::new(solver, layout),
            summary: Summary::new(solver),
            summaries,
            state: Vec::new(),
            successes: 0,
        }
    }

    fn log(&self, path: &EntityPath, at: &TimePoint, data: &impl AsComponents) {
        row(self.stream, path, at, data);
    }

    fn log_slice(&mut self, at: &TimePoint, slice: &Slice<'_>) {
        let truth = slice.state.iter().chain(slice.theta);
        for (j, (path, truth)) in self.paths.joint.iter().zip(truth).enumerate() {
            let (mean, sd) = (slice.mean[j], slice.variance[j].sqrt());
            let series = Scalars::new([*truth, mean, mean - 2.0 * sd, mean + 2.0 * sd]);
            self.log(path, at, &series);
        }
        self.log(&self.paths.theta_trace, at, &Scalars::single(slice.trace));
        if let Some(log_p) = slice.log_p {
            self.log(&self.paths.log_p, at, &Scalars::single(log_p));
            self.summary.log_p = true;
        }
        if let Some(drawing) = &self.paths.drawing {
            let truth = (slice.state[0], slice.state[1]);
            let belief = (slice.mean[0], slice.mean[1]);
            let (cart, pole) = cartpole(truth);
            self.log(&drawing.true_cart, at, &cart);
            self.log(&drawing.true_pole, at, &pole);
            let (cart, pole) = cartpole(belief);
            self.log(&drawing.belief_cart, at, &cart);
            self.log(&drawing.belief_pole, at, &pole);
            self.log(&drawing.track, at, &track([truth, belief]));
        }
    }

    fn log_plan(&mut self, t: usize, action: &DVector<f64>, report: &PlanReport) {
        let at = self.layout.at(t);
        for (i, input) in self.paths.inputs.iter().enumerate() {
            let (lower, upper) = (self.layout.lower[i], self.layout.upper[i]);
            self.log(input, &at, &Scalars::new([action[i], lower, upper]));
        }
        let iterations = Scalars::single(report.iterations as f64);
        self.log(&self.paths.iterations, &at, &iterations);
        let termination = TextLog::new(file_name_of(&report.termination));
        self.log(&self.paths.termination, &at, &termination);
        let Some(predicted) = &report.predicted else {
            return;
        };
        let labels = &self.layout.labels;
        // x is the step of each predicted point, so the strips line up with `step`; in steps
        // rather than seconds, a horizon is as wide as the states are high, and a 2-D view, which
        // scales x and y alike, shows its shape.
        let strip = |values: &mut dyn Iterator<Item = f64>| -> Vec<[f32; 2]> {
            values
                .enumerate()
                .map(|(k, v)| [(t + k) as f32, v as f32])
                .collect()
        };
        let nx = labels.states.len();
        let entries = |range: std::ops::Range<usize>| {
            LineStrips2D::new(range.map(|j| strip(&mut predicted.means.iter().map(|m| m[j]))))
        };
        let n = nx + labels.thetas.len();
        self.log(&self.paths.predicted_states, &at, &entries(0..nx));
        self.log(&self.paths.predicted_thetas, &at, &entries(nx..n));
        self.summary.predicted_means = true;
        // Certainty-equivalent planners (MPC) predict the mean but no covariance.
        if !predicted.theta_traces.is_empty() {
            let traces = LineStrips2D::new([strip(&mut predicted.theta_traces.iter().copied())]);
            self.log(&self.paths.predicted_trace, &at, &traces);
            self.summary.predicted_trace = true;
        }
    }

    /// MIAC: the stage cost of input `a_t` in the true state it was applied in, at step `t`, and
    /// the fraction of steps `0..=t` whose resulting true state passed, at time `t + 1`; the
    /// scorer's mean cost and success are the last step's mean and fraction.
    fn log_score(&mut self, record: &StepRecord) {
        let Some(miac) = &self.layout.miac else {
            return;
        };
        let cost = miac.cost.stage(&self.state, record.action.as_slice());
        self.log(
            &self.paths.stage_cost,
            &self.layout.at(record.t),
            &Scalars::single(cost),
        );
        self.successes += usize::from(miac.plant.success(record.state.as_slice()));
        let success = self.successes as f64 / (record.t + 1) as f64;
        self.log(
            &self.paths.success,
            &self.layout.at(record.t + 1),
            &Scalars::single(success),
        );
    }
}

impl RolloutObserver for SolverRecorder<'_> {
    /// Time 0; a solver that does not apply to the cell is never started and leaves nothing but
    /// its status.
    fn on_start(&mut self, state: &DVector<f64>, theta: &DVector<f64>, belief: &Belief) {
        self.summary.applied = true;
        self.state = state.as_slice().to_vec();
        let variance = belief.cov.diagonal();
        self.log_slice(
            &self.layout.at(0),
            &Slice {
                state: state.as_slice(),
                theta: theta.as_slice(),
                mean: belief.mean.as_slice(),
                variance: variance.as_slice(),
                trace: belief.theta_trace(),
                log_p: belief.theta_log_density(theta.as_slice()).ok(),
            },
        );
    }

    /// Logs how the rollout ended, as a static document at `/<solver>/status`, and hands the
    /// summary to the seed's recording.
    fn on_end(&mut self, outcome: &Result<Rollout, NotApplicable>) {
        let status = match outcome {
            Err(reason) => format!("not applicable: {reason}"),
            Ok(rollout) => match &rollout.failure {
                None => format!("completed {} steps", rollout.steps.len()),
                Some(failure) => format!("failed at {failure}"),
            },
        };
        self.log(
            &self.paths.status,
            &TimePoint::default(),
            &TextDocument::new(status.as_str()),
        );
        self.summary.status = status;
        self.summaries
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(self.summary.clone());
    }

    fn on_step(&mut self, record: &StepRecord, _belief: &Belief, plan: &Plan) {
        self.log_plan(record.t, &plan.action, &plan.report);
        self.log_score(record);
        self.summary.steps = record.t + 1;
        self.state = record.state.as_slice().to_vec();
        self.log_slice(
            &self.layout.at(record.t + 1),
            &Slice {
                state: record.state.as_slice(),
                theta: record.theta.as_slice(),
                mean: record.belief_mean.as_slice(),
                variance: record.belief_variance.as_slice(),
                trace: record.theta_trace,
                log_p: record.theta_log_density,
            },
        );
    }
}
