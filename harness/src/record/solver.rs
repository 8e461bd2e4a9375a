//! One solver's entity subtree in a seed's recording (README "Recordings"): its styling once, as
//! static data, then per step the truth, the belief mean ± 2σ, the input and the plan, each row
//! stamped with the `step` and `time` (seconds) timelines rather than a thread's clock.

use domains::Domain;
use nalgebra::DVector;
use rerun::archetypes::{Boxes2D, LineStrips2D, Scalars, SeriesLines, TextDocument, TextLog};
use rerun::components::Radius;
use rerun::log::PendingRow;
use rerun::{AsComponents, EntityPath, EntityPathPart, RecordingStream, TimePoint, Timeline};
use solvers::{Belief, Plan, PlanReport};

use crate::experiment::{Experiment, file_name_of};
use crate::registry::NotApplicable;
use crate::rollout::{Rollout, RolloutObserver, StepRecord};
use crate::streams::Seed;

const TRUTH: [u8; 3] = [230, 120, 20];
const BELIEF: [u8; 3] = [40, 110, 220];
const BAND: [u8; 3] = [150, 185, 240];
const INPUT: [u8; 3] = [40, 160, 80];
const BOUND: [u8; 3] = [150, 150, 150];
const PLAN: [u8; 3] = [170, 60, 200];
/// Cart-pole pole length `L` (docs/spec.md §2.1), for the drawing only.
const POLE_LENGTH: f64 = 1.0;
const CART_HALF_SIZE: [f32; 2] = [0.2, 0.1];

/// What a recording needs to know of the cell: names, the time step and the bounds.
pub(super) struct Layout {
    labels: Labels,
    lower: DVector<f64>,
    upper: DVector<f64>,
}

/// Entity names (ASCII, for paths) and display names of a domain's quantities.
struct Labels {
    states: Vec<(String, String)>,
    thetas: Vec<(String, String)>,
    /// The plant's `δt` in seconds (docs/spec.md §2); `PlantSpec` does not carry it.
    dt: f64,
    cartpole: bool,
}

impl Labels {
    fn of(domain: Domain) -> Self {
        let named = |names: &[(&str, &str)]| {
            names
                .iter()
                .map(|(path, name)| (path.to_string(), name.to_string()))
                .collect()
        };
        let indexed = |path: &str, name: &str, n: usize| {
            (0..n)
                .map(|i| (format!("{path}{i}"), format!("{name}[{i}]")))
                .collect::<Vec<_>>()
        };
        match domain {
            Domain::Cartpole | Domain::CartpoleUpright => Self {
                states: named(&[
                    ("p", "p (m)"),
                    ("psi", "ψ (rad)"),
                    ("p_dot", "ṗ (m/s)"),
                    ("psi_dot", "ψ̇ (rad/s)"),
                ]),
                thetas: named(&[("m_p", "m_p (kg)")]),
                dt: 0.1,
                cartpole: true,
            },
            Domain::Aircraft => Self {
                states: indexed("x", "x", 4),
                thetas: [indexed("theta_a", "θ_A", 4), indexed("theta_b", "θ_B", 4)].concat(),
                dt: 0.1,
                cartpole: false,
            },
        }
    }
}

impl Layout {
    pub(super) fn of(experiment: &Experiment) -> Self {
        let spec = experiment.cell.plant.spec();
        Self {
            labels: Labels::of(experiment.domain),
            lower: spec.bounds.lower.clone(),
            upper: spec.bounds.upper.clone(),
        }
    }

    /// The experiment file and the seed, as a static document at `/experiment`.
    pub(super) fn log_experiment(
        &self,
        stream: &RecordingStream,
        name: &str,
        seed: Seed,
        text: &str,
    ) {
        let document = format!(
            "# {name}, seed {}\n\nSeed {} fixes the truth and the noise of every solver below.\n\n\
             ```toml\n{text}\n```\n",
            seed.0, seed.0
        );
        row(
            stream,
            &EntityPath::from_iter([EntityPathPart::new("experiment")]),
            &TimePoint::default(),
            &TextDocument::from_markdown(document),
        );
    }

    fn at(&self, step: usize) -> TimePoint {
        let nanos = (step as f64 * self.labels.dt * 1e9).round() as i64;
        TimePoint::from([
            (Timeline::new_sequence("step"), step as i64),
            (Timeline::new_duration("time"), nanos),
        ])
    }
}

struct Drawing {
    true_cart: EntityPath,
    true_pole: EntityPath,
    belief_cart: EntityPath,
    belief_pole: EntityPath,
}

/// Every entity path of one solver, built once per rollout. Quantities share an entity as series
/// where they share a plot: every entity costs a chunk per batcher flush, most of the recording's
/// cost.
struct Paths {
    /// The states, then the parameters; four series each: the truth, the belief mean, mean − 2σ
    /// and mean + 2σ.
    joint: Vec<EntityPath>,
    theta_trace: EntityPath,
    log_p: EntityPath,
    /// Three series each: the input and its lower and upper bound.
    inputs: Vec<EntityPath>,
    iterations: EntityPath,
    termination: EntityPath,
    /// Predicted means, one strip per state and one per parameter.
    predicted_states: EntityPath,
    predicted_thetas: EntityPath,
    predicted_trace: EntityPath,
    drawing: Option<Drawing>,
    status: EntityPath,
}

fn path(root: &str, parts: &[&str]) -> EntityPath {
    std::iter::once(root)
        .chain(parts.iter().copied())
        .map(EntityPathPart::new)
        .collect()
}

impl Paths {
    fn new(solver: &str, layout: &Layout) -> Self {
        let at = |parts: &[&str]| path(solver, parts);
        let labels = &layout.labels;
        let states = labels.states.iter().map(|(n, _)| at(&["state", n]));
        let thetas = labels.thetas.iter().map(|(n, _)| at(&["theta", n]));
        Self {
            joint: states.chain(thetas).collect(),
            theta_trace: at(&["theta_trace"]),
            log_p: at(&["log_p"]),
            inputs: (0..layout.lower.len())
                .map(|i| at(&["action", &format!("a{i}")]))
                .collect(),
            iterations: at(&["plan", "iterations"]),
            termination: at(&["plan", "termination"]),
            predicted_states: at(&["plan", "predicted", "state"]),
            predicted_thetas: at(&["plan", "predicted", "theta"]),
            predicted_trace: at(&["plan", "predicted", "theta_trace"]),
            drawing: labels.cartpole.then(|| Drawing {
                true_cart: at(&["cartpole", "true", "cart"]),
                true_pole: at(&["cartpole", "true", "pole"]),
                belief_cart: at(&["cartpole", "belief", "cart"]),
                belief_pole: at(&["cartpole", "belief", "pole"]),
            }),
            status: at(&["status"]),
        }
    }
}

/// The truth and the belief at one time.
struct Slice<'a> {
    state: &'a [f64],
    theta: &'a [f64],
    mean: &'a [f64],
    variance: &'a [f64],
    trace: f64,
    log_p: Option<f64>,
}

fn row(stream: &RecordingStream, path: &EntityPath, at: &TimePoint, data: &impl AsComponents) {
    // An explicit time point, not the thread's clock: the solvers of a seed log from different
    // threads, and what each row says must not depend on which thread ran it. An empty time
    // point makes the row static.
    let row = PendingRow::from_iter(at.clone(), data.as_serialized_batches());
    stream.record_row(path.clone(), row, false);
}

fn strip_style(colour: [u8; 3], radius: f32) -> LineStrips2D {
    LineStrips2D::update_fields()
        .with_colors([colour])
        .with_radii([Radius::new_ui_points(radius)])
}

/// Records one solver's rollout on one seed; see the README's "Recordings" for what it logs.
pub struct SolverRecorder<'s> {
    stream: &'s RecordingStream,
    layout: &'s Layout,
    paths: Paths,
    /// Whether the predicted horizon's styling went out.
    predicting: bool,
}

impl<'s> SolverRecorder<'s> {
    pub(super) fn new(stream: &'s RecordingStream, layout: &'s Layout, solver: &str) -> Self {
        Self {
            stream,
            layout,
            paths: Paths::new(solver, layout),
            predicting: false,
        }
    }

    fn log(&self, path: &EntityPath, at: &TimePoint, data: &impl AsComponents) {
        row(self.stream, path, at, data);
    }

    fn log_styles(&self) {
        let fixed = TimePoint::default();
        // One entry per series of the entity, in the order its scalars are logged.
        let lines = |path: &EntityPath, series: &[([u8; 3], f32, String)]| {
            let style = SeriesLines::new()
                .with_colors(series.iter().map(|s| s.0))
                .with_widths(series.iter().map(|s| s.1))
                .with_names(series.iter().map(|s| s.2.clone()));
            self.log(path, &fixed, &style);
        };
        let line = |path: &EntityPath, colour: [u8; 3], name: &str| {
            lines(path, &[(colour, 2.0, name.to_owned())]);
        };
        let labels = &self.layout.labels;
        let names = labels.states.iter().chain(&labels.thetas);
        for (path, (_, name)) in self.paths.joint.iter().zip(names) {
            // Rerun 0.36 has no dashed series lines: the truth is told apart by its colour.
            lines(
                path,
                &[
                    (TRUTH, 1.5, format!("{name}: true")),
                    (BELIEF, 2.0, format!("{name}: mean")),
                    (BAND, 1.0, format!("{name}: mean − 2σ")),
                    (BAND, 1.0, format!("{name}: mean + 2σ")),
                ],
            );
        }
        line(&self.paths.theta_trace, BELIEF, "tr(Σθθ)");
        line(&self.paths.log_p, BELIEF, "log p(θ̂)");
        for (i, input) in self.paths.inputs.iter().enumerate() {
            lines(
                input,
                &[
                    (INPUT, 2.0, format!("a[{i}]")),
                    (BOUND, 1.0, format!("a[{i}] lower bound")),
                    (BOUND, 1.0, format!("a[{i}] upper bound")),
                ],
            );
        }
        line(&self.paths.iterations, PLAN, "iterations");
        if let Some(drawing) = &self.paths.drawing {
            for (cart, pole, colour, label) in [
                (&drawing.true_cart, &drawing.true_pole, TRUTH, "true"),
                (
                    &drawing.belief_cart,
                    &drawing.belief_pole,
                    BELIEF,
                    "belief mean",
                ),
            ] {
                let style = Boxes2D::update_fields()
                    .with_colors([colour])
                    .with_labels([label]);
                self.log(cart, &fixed, &style);
                self.log(pole, &fixed, &strip_style(colour, 3.0));
            }
        }
    }

    fn log_slice(&self, at: &TimePoint, slice: &Slice<'_>) {
        let scalar = |path: &EntityPath, value: f64| self.log(path, at, &Scalars::single(value));
        let truth = slice.state.iter().chain(slice.theta);
        for (j, (path, truth)) in self.paths.joint.iter().zip(truth).enumerate() {
            let (mean, sd) = (slice.mean[j], slice.variance[j].sqrt());
            let series = Scalars::new([*truth, mean, mean - 2.0 * sd, mean + 2.0 * sd]);
            self.log(path, at, &series);
        }
        scalar(&self.paths.theta_trace, slice.trace);
        if let Some(log_p) = slice.log_p {
            scalar(&self.paths.log_p, log_p);
        }
        if let Some(drawing) = &self.paths.drawing {
            let (p, psi) = (slice.state[0], slice.state[1]);
            self.log_cartpole(at, &drawing.true_cart, &drawing.true_pole, p, psi);
            let (p, psi) = (slice.mean[0], slice.mean[1]);
            self.log_cartpole(at, &drawing.belief_cart, &drawing.belief_pole, p, psi);
        }
    }

    /// Cart at `(p, 0)`, pole to `(p + L sin ψ, L cos ψ)`: Rerun's 2-D views point y down, so
    /// `ψ = 0` hangs below the cart and `ψ = π` stands above it.
    fn log_cartpole(&self, at: &TimePoint, cart: &EntityPath, pole: &EntityPath, p: f64, psi: f64) {
        let pivot = [p as f32, 0.0];
        let tip = [
            (p + POLE_LENGTH * psi.sin()) as f32,
            (POLE_LENGTH * psi.cos()) as f32,
        ];
        let boxes = Boxes2D::from_centers_and_half_sizes([pivot], [CART_HALF_SIZE]);
        self.log(cart, at, &boxes);
        self.log(pole, at, &LineStrips2D::new([[pivot, tip]]));
    }

    fn log_plan(&mut self, t: usize, action: &DVector<f64>, report: &PlanReport) {
        let at = self.layout.at(t);
        let scalar = |path: &EntityPath, value: f64| self.log(path, &at, &Scalars::single(value));
        for (i, input) in self.paths.inputs.iter().enumerate() {
            let (lower, upper) = (self.layout.lower[i], self.layout.upper[i]);
            self.log(input, &at, &Scalars::new([action[i], lower, upper]));
        }
        scalar(&self.paths.iterations, report.iterations as f64);
        let termination = TextLog::new(file_name_of(&report.termination));
        self.log(&self.paths.termination, &at, &termination);
        let Some(predicted) = &report.predicted else {
            return;
        };
        let labels = &self.layout.labels;
        // Styled with the first plan that has a horizon: planners without one leave no entity.
        if !std::mem::replace(&mut self.predicting, true) {
            let fixed = TimePoint::default();
            for (path, names) in [
                (&self.paths.predicted_states, &labels.states),
                (&self.paths.predicted_thetas, &labels.thetas),
            ] {
                let style =
                    strip_style(PLAN, 1.5).with_labels(names.iter().map(|(_, n)| n.clone()));
                self.log(path, &fixed, &style);
            }
            if !predicted.theta_traces.is_empty() {
                self.log(&self.paths.predicted_trace, &fixed, &strip_style(PLAN, 1.5));
            }
        }
        // x is the time in seconds of each predicted point, so the strips line up with `time`.
        let strip = |values: &mut dyn Iterator<Item = f64>| -> Vec<[f32; 2]> {
            values
                .enumerate()
                .map(|(k, v)| [((t + k) as f64 * labels.dt) as f32, v as f32])
                .collect()
        };
        let nx = labels.states.len();
        let entries = |range: std::ops::Range<usize>| {
            LineStrips2D::new(range.map(|j| strip(&mut predicted.means.iter().map(|m| m[j]))))
        };
        let n = nx + labels.thetas.len();
        self.log(&self.paths.predicted_states, &at, &entries(0..nx));
        self.log(&self.paths.predicted_thetas, &at, &entries(nx..n));
        // Certainty-equivalent planners (MPC) predict the mean but no covariance.
        if !predicted.theta_traces.is_empty() {
            let traces = LineStrips2D::new([strip(&mut predicted.theta_traces.iter().copied())]);
            self.log(&self.paths.predicted_trace, &at, &traces);
        }
    }
}

impl RolloutObserver for SolverRecorder<'_> {
    /// Styling and time 0 go out here, so a solver that does not apply to the cell leaves nothing
    /// but its status.
    fn on_start(&mut self, state: &DVector<f64>, theta: &DVector<f64>, belief: &Belief) {
        self.log_styles();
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

    /// Logs how the rollout ended, as a static document at `/<solver>/status`.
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
            &TextDocument::new(status),
        );
    }

    fn on_step(&mut self, record: &StepRecord, _belief: &Belief, plan: &Plan) {
        self.log_plan(record.t, &plan.action, &plan.report);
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

#[cfg(test)]
mod tests {
    use domains::{Observability, build_plant};

    use super::*;

    #[test]
    fn labels_name_every_state_and_parameter_of_every_plant() {
        for (domain, observability) in [
            (Domain::Cartpole, Observability::Full),
            (Domain::CartpoleUpright, Observability::Full),
            (Domain::Aircraft, Observability::Partial),
        ] {
            let dims = build_plant(domain, observability).unwrap().spec().dims;
            let labels = Labels::of(domain);
            assert_eq!(labels.states.len(), dims.nx, "{domain:?}");
            assert_eq!(labels.thetas.len(), dims.ntheta, "{domain:?}");
        }
    }
}
