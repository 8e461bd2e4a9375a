//! One solver's data in a seed's recording (docs/design.md, "Recordings"): per step the truth,
//! the belief mean ± 2σ, the input, the plan and, for MIAC, the stage cost and success so far,
//! each row stamped with the `step` and `time` (seconds) timelines rather than a thread's clock.
//! Its styling and the views follow at the end (`style.rs`, `blueprint.rs`), from its summary.

use std::sync::Mutex;

use domains::Sketch;
use nalgebra::DVector;
use rerun::archetypes::{Boxes2D, LineStrips2D, Scalars, TextDocument, TextLog};
use rerun::log::PendingRow;
use rerun::{AsComponents, EntityPath, RecordingStream, TimePoint};
use solvers::{Belief, Plan, PlanReport};

use super::layout::{Layout, Paths, Summary};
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

/// A point of a sketch (metres, `y` up) in Rerun's 2-D view, whose `y` points down.
fn on_screen([x, y]: [f64; 2]) -> [f32; 2] {
    [x as f32, -y as f32]
}

/// The boxes and the lines of one drawing of the plant.
fn shapes(sketch: &Sketch) -> (Boxes2D, LineStrips2D) {
    let centres = sketch.boxes.iter().map(|(centre, _)| on_screen(*centre));
    let half_sizes = sketch
        .boxes
        .iter()
        .map(|(_, [w, h])| [*w as f32, *h as f32]);
    let boxes = Boxes2D::from_centers_and_half_sizes(centres, half_sizes);
    let lines = sketch
        .lines
        .iter()
        .map(|line| line.iter().map(|p| on_screen(*p)).collect::<Vec<_>>());
    (boxes, LineStrips2D::new(lines))
}

/// The window that frames the true and the believed plant at one step, the union of their
/// windows, as its first strip (the styling makes it invisible: a 2-D view frames what it
/// holds), then the track across it and a tick every metre, if the plant has one.
fn frame(sketches: [&Sketch; 2]) -> LineStrips2D {
    let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
    let [[x0, y0], [x1, y1]] = sketches.iter().fold(
        [[f64::INFINITY; 2], [f64::NEG_INFINITY; 2]],
        |[low, high], s| {
            let [l, h] = s.window.map(|p| p.map(finite));
            [
                [low[0].min(l[0]), low[1].min(l[1])],
                [high[0].max(h[0]), high[1].max(h[1])],
            ]
        },
    );
    let corners = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]];
    let mut strips = vec![corners.map(on_screen).to_vec()];
    if let Some(height) = sketches[0].track {
        strips.push(vec![on_screen([x0, height]), on_screen([x1, height])]);
        // A long excursion does not draw ten thousand ticks.
        if x1 - x0 < 200.0 {
            let ticks = (x0.ceil() as i64)..=(x1.floor() as i64);
            strips.extend(ticks.map(|k| {
                let k = k as f64;
                vec![on_screen([k, height]), on_screen([k, height - 0.15])]
            }));
        }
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
            let plant = &self.layout.plant;
            let nx = slice.state.len();
            let truth = plant.sketch(slice.state, slice.theta);
            let belief = plant.sketch(&slice.mean[..nx], &slice.mean[nx..]);
            if let (Some(truth), Some(belief)) = (truth, belief) {
                let (boxes, lines) = shapes(&truth);
                self.log(&drawing.true_boxes, at, &boxes);
                self.log(&drawing.true_lines, at, &lines);
                let (boxes, lines) = shapes(&belief);
                self.log(&drawing.belief_boxes, at, &boxes);
                self.log(&drawing.belief_lines, at, &lines);
                self.log(&drawing.track, at, &frame([&truth, &belief]));
            }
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
