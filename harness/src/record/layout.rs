//! What a recording knows of its cell, and where everything goes: the names of the plant's
//! quantities and its time step as the plant describes them, whether it draws itself, the bounds
//! and, for MIAC, the cost and success test (docs/spec.md §3, §5), and every entity path of a
//! solver's subtree (docs/design.md, "Recordings").

use std::sync::Arc;

use domains::{Plant, Quantity};
use nalgebra::DVector;
use rerun::{EntityPath, EntityPathPart, TimePoint, Timeline};
use solvers::Cost;

use crate::experiment::{Experiment, Task};

/// What a recording needs to know of the cell.
pub(super) struct Layout {
    pub(super) labels: Labels,
    /// The plant, which draws itself (`Plant::sketch`).
    pub(super) plant: Arc<dyn Plant>,
    /// The domain's name, the root of each solver's drawing.
    pub(super) domain: String,
    pub(super) lower: DVector<f64>,
    pub(super) upper: DVector<f64>,
    /// The experiment's solvers in its order, the order of the views.
    pub(super) solvers: Vec<String>,
    /// MIAC only: the stage cost and success are recorded too.
    pub(super) miac: Option<Miac>,
}

/// What a MIAC recording scores per step, as the scorer does (`score.rs`).
pub(super) struct Miac {
    pub(super) cost: Cost,
    pub(super) plant: Arc<dyn Plant>,
}

/// Entity names (ASCII, for paths) and display names of the plant's quantities.
pub(super) struct Labels {
    pub(super) states: Vec<(String, String)>,
    pub(super) thetas: Vec<(String, String)>,
    pub(super) inputs: Vec<(String, String)>,
    /// The plant's `δt` in seconds.
    pub(super) dt: f64,
    /// Whether the plant draws itself: then each solver has a 2-D view of it.
    pub(super) drawn: bool,
}

impl Labels {
    pub(super) fn of(plant: &dyn Plant) -> Self {
        let named = |quantities: &[Quantity]| {
            quantities
                .iter()
                .map(|q| (q.key.clone(), q.label()))
                .collect()
        };
        let description = plant.describe();
        let spec = plant.spec();
        let (mean, nx) = (spec.prior.mean.as_slice(), spec.dims.nx);
        Self {
            states: named(&description.states),
            thetas: named(&description.parameters),
            inputs: named(&description.inputs),
            dt: spec.time_step,
            drawn: plant.sketch(&mean[..nx], &mean[nx..]).is_some(),
        }
    }
}

impl Layout {
    pub(super) fn of(experiment: &Experiment) -> Self {
        let cell = &experiment.cell;
        let spec = cell.plant.spec();
        Self {
            labels: Labels::of(cell.plant.as_ref()),
            plant: Arc::clone(&cell.plant),
            domain: experiment.domain.clone(),
            lower: spec.bounds.lower.clone(),
            upper: spec.bounds.upper.clone(),
            solvers: experiment.solvers.clone(),
            miac: (cell.task == Task::Miac).then(|| Miac {
                cost: cell.cost.clone(),
                plant: Arc::clone(&cell.plant),
            }),
        }
    }

    pub(super) fn at(&self, step: usize) -> TimePoint {
        let nanos = (step as f64 * self.labels.dt * 1e9).round() as i64;
        TimePoint::from([
            (Timeline::new_sequence("step"), step as i64),
            (Timeline::new_duration("time"), nanos),
        ])
    }
}

/// A plant's drawing (`Plant::sketch`), true and believed: its boxes and its lines.
pub(super) struct Drawing {
    pub(super) true_boxes: EntityPath,
    pub(super) true_lines: EntityPath,
    pub(super) belief_boxes: EntityPath,
    pub(super) belief_lines: EntityPath,
    /// Per step, the window the drawing is framed by and the stretch of track in it, with a
    /// tick every metre.
    pub(super) track: EntityPath,
    /// The subtree a 2-D view shows.
    pub(super) root: EntityPath,
}

/// Every entity path of one solver. Quantities share an entity as series where they share a
/// plot: every entity costs a chunk per batcher flush, most of the recording's cost.
pub(super) struct Paths {
    /// The states, then the parameters; four series each: the truth, the belief mean, mean − 2σ
    /// and mean + 2σ.
    pub(super) joint: Vec<EntityPath>,
    pub(super) theta_trace: EntityPath,
    pub(super) log_p: EntityPath,
    /// Three series each: the input and its lower and upper bound.
    pub(super) inputs: Vec<EntityPath>,
    pub(super) iterations: EntityPath,
    pub(super) termination: EntityPath,
    /// MIAC: the stage cost at the step's true state and input, and the success so far.
    pub(super) stage_cost: EntityPath,
    pub(super) success: EntityPath,
    /// Predicted means, one strip per state and one per parameter.
    pub(super) predicted_states: EntityPath,
    pub(super) predicted_thetas: EntityPath,
    pub(super) predicted_trace: EntityPath,
    pub(super) drawing: Option<Drawing>,
    pub(super) status: EntityPath,
}

fn path(root: &str, parts: &[&str]) -> EntityPath {
    std::iter::once(root)
        .chain(parts.iter().copied())
        .map(EntityPathPart::new)
        .collect()
}

impl Paths {
    pub(super) fn new(solver: &str, layout: &Layout) -> Self {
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
            stage_cost: at(&["stage_cost"]),
            success: at(&["success"]),
            predicted_states: at(&["plan", "predicted", "state"]),
            predicted_thetas: at(&["plan", "predicted", "theta"]),
            predicted_trace: at(&["plan", "predicted", "theta_trace"]),
            drawing: labels.drawn.then(|| {
                let root = layout.domain.as_str();
                Drawing {
                    true_boxes: at(&[root, "true", "boxes"]),
                    true_lines: at(&[root, "true", "lines"]),
                    belief_boxes: at(&[root, "belief", "boxes"]),
                    belief_lines: at(&[root, "belief", "lines"]),
                    track: at(&[root, "track"]),
                    root: at(&[root]),
                }
            }),
            status: at(&["status"]),
        }
    }

    /// The states' entities.
    pub(super) fn states(&self, layout: &Layout) -> &[EntityPath] {
        &self.joint[..layout.labels.states.len()]
    }

    /// The parameters' entities.
    pub(super) fn thetas(&self, layout: &Layout) -> &[EntityPath] {
        &self.joint[layout.labels.states.len()..]
    }
}

/// What one solver's rollout left in the recording, which the styling and the views at the end
/// follow: a view shows only entities that exist.
#[derive(Debug, Clone)]
pub(super) struct Summary {
    pub(super) name: String,
    /// Whether the solver applied to the cell; if not, it left only its status.
    pub(super) applied: bool,
    /// Steps recorded: inputs and plans exist only if one was.
    pub(super) steps: usize,
    /// Whether any `log p(θ̂)` was recorded (Σθθ had a Cholesky factor at some time).
    pub(super) log_p: bool,
    /// Whether the planner predicted a horizon of means, and of `tr(Σθθ)`.
    pub(super) predicted_means: bool,
    pub(super) predicted_trace: bool,
    /// `completed N steps`, `failed at step k: …` or `not applicable: …`.
    pub(super) status: String,
}

/// What of a [`Summary`] the views follow: seeds whose solvers leave the same share a layout.
pub(super) type Shown = (String, bool, bool, bool, bool, bool);

/// The solvers of every seed in `seeds`, each as what it left on any of them, in the
/// experiment's order: the one layout of the experiment's recordings. A solver that failed
/// before its first step on one seed keeps its views from the others.
pub(super) fn merged<'s>(
    seeds: impl IntoIterator<Item = &'s Summary>,
    layout: &Layout,
) -> Vec<Summary> {
    let mut solvers: Vec<Summary> = Vec::new();
    for summary in seeds {
        match solvers.iter_mut().find(|s| s.name == summary.name) {
            Some(solver) => solver.merge(summary),
            None => solvers.push(summary.clone()),
        }
    }
    solvers.sort_by(|a, b| (a.order(layout), &a.name).cmp(&(b.order(layout), &b.name)));
    solvers
}

impl Summary {
    pub(super) fn shown(&self) -> Shown {
        (
            self.name.clone(),
            self.applied,
            self.steps > 0,
            self.log_p,
            self.predicted_means,
            self.predicted_trace,
        )
    }

    pub(super) fn new(name: &str) -> Self {
        Self {
            name: name.to_owned(),
            applied: false,
            steps: 0,
            log_p: false,
            predicted_means: false,
            predicted_trace: false,
            status: String::new(),
        }
    }

    /// What `self` or `other`, the same solver on another seed, left: a view is laid out if
    /// either seed fills it.
    fn merge(&mut self, other: &Summary) {
        self.applied |= other.applied;
        self.steps = self.steps.max(other.steps);
        self.log_p |= other.log_p;
        self.predicted_means |= other.predicted_means;
        self.predicted_trace |= other.predicted_trace;
    }

    /// Where the solver stands among the experiment's: its views come in this order.
    pub(super) fn order(&self, layout: &Layout) -> usize {
        layout
            .solvers
            .iter()
            .position(|s| *s == self.name)
            .unwrap_or(layout.solvers.len())
    }
}

#[cfg(test)]
mod tests {
    use crate::Registry;

    use super::*;

    #[test]
    fn labels_name_every_state_and_parameter_of_every_plant() {
        for (domain, plant) in Registry::builtin().plants().every_plant() {
            let dims = plant.spec().dims;
            let labels = Labels::of(plant.as_ref());
            assert_eq!(labels.states.len(), dims.nx, "{domain}");
            assert_eq!(labels.thetas.len(), dims.ntheta, "{domain}");
            assert_eq!(labels.inputs.len(), dims.na, "{domain}");
            // Every plant draws itself but the aircraft.
            assert_eq!(labels.drawn, !domain.starts_with("aircraft"), "{domain}");
        }
    }
}
