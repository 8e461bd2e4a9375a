//! The layout the recordings of an experiment open on, written once beside them as a blueprint
//! file (docs/design.md, "Recordings"): each quantity in one
//! time-series view with every solver overlaid, each solver's cart-pole in a 2-D view of its own,
//! the plans' horizons in views of their own, the experiment and each solver's status at the
//! side, the time panel on `step`. A view names each entity it shows (the viewer's path filters
//! have no wildcard inside a path) and only entities the rollouts left, so no view is empty.
//! The plots carry no legend: the colours are the same in every view, and `/status` is their key.

use std::cell::RefCell;
use std::path::Path;

use rerun::blueprint::components::{PanelState, PlayState};
use rerun::blueprint::{
    Blueprint, BlueprintActivation, ContainerLike, Grid, Horizontal, SelectionPanel, Spatial2DView,
    Tabs, TextDocumentView, TimePanel, TimeSeriesView, Vertical,
};
use rerun::external::re_log_types::BlueprintActivationCommand;
use rerun::external::re_sdk_types::blueprint::archetypes::PlotLegend;
use rerun::log::LogMsg;
use rerun::sink::{FileSink, LogSink, MemorySinkStorage};
use rerun::{ApplicationId, EntityPath, RecordingStream, RecordingStreamBuilder};

use super::layout::{Layout, Paths, Summary};

/// Widths of the main area and of the side column (status, experiment, horizons).
const COLUMN_SHARES: [f32; 2] = [3.0, 1.0];
/// Heights of the plant's drawings and of the plots under them.
const DRAWING_ROW_SHARES: [f32; 2] = [2.0, 3.0];
/// Heights of the status and of the tabs under it.
const SIDE_ROW_SHARES: [f32; 2] = [1.4, 3.0];
/// Columns of the aircraft's grids: a state or parameter group per row.
const AIRCRAFT_COLUMNS: u32 = 4;

fn include(path: &EntityPath) -> String {
    format!("+ {path}")
}

fn view_2d(name: String, contents: String) -> ContainerLike {
    Spatial2DView::new(name).with_contents([contents]).into()
}

/// A grid of `views`; `None` if there are none.
fn grid(name: &str, views: Vec<ContainerLike>, columns: Option<u32>) -> Option<ContainerLike> {
    if views.is_empty() {
        return None;
    }
    let grid = Grid::new(views).with_name(name);
    Some(match columns {
        Some(columns) => grid.with_grid_columns(columns).into(),
        None => grid.into(),
    })
}

/// The solvers that applied, with their paths, in the experiment's order, and the blueprint paths
/// of the time-series views made so far.
struct Applied<'a> {
    solvers: Vec<(&'a Summary, Paths)>,
    plots: RefCell<Vec<EntityPath>>,
}

impl Applied<'_> {
    /// A time-series view of `paths`, one per solver; `None` if no solver left one.
    fn series(&self, name: &str, paths: Vec<EntityPath>) -> Option<ContainerLike> {
        if paths.is_empty() {
            return None;
        }
        let view = TimeSeriesView::new(name)
            .with_contents(paths.iter().map(include))
            .into();
        if let ContainerLike::View(view) = &view {
            self.plots.borrow_mut().push(view.blueprint_path());
        }
        Some(view)
    }

    /// The entity `path` of every solver for which `has` holds.
    fn each(
        &self,
        has: impl Fn(&Summary) -> bool,
        path: impl Fn(&Paths) -> &EntityPath,
    ) -> Vec<EntityPath> {
        self.solvers
            .iter()
            .filter(|(s, _)| has(s))
            .map(|(_, p)| path(p).clone())
            .collect()
    }

    /// One view per state.
    fn states(&self, layout: &Layout) -> Vec<ContainerLike> {
        let labels = &layout.labels.states;
        (0..labels.len())
            .filter_map(|j| self.series(&labels[j].1, self.each(|_| true, |p| &p.joint[j])))
            .collect()
    }

    /// One view per parameter, in groups by name (`θ_A[0]` … `θ_A[3]`, then `θ_B[…]`).
    fn thetas(&self, layout: &Layout) -> Vec<(String, Vec<ContainerLike>)> {
        let nx = layout.labels.states.len();
        let mut groups: Vec<(String, Vec<ContainerLike>)> = Vec::new();
        for (i, (_, name)) in layout.labels.thetas.iter().enumerate() {
            let title = format!("{name}: estimate ± 2σ");
            let Some(view) = self.series(&title, self.each(|_| true, |p| &p.joint[nx + i])) else {
                continue;
            };
            let group = name.split('[').next().unwrap_or(name);
            match groups.last_mut() {
                Some((last, views)) if last == group => views.push(view),
                _ => groups.push((group.to_owned(), vec![view])),
            }
        }
        groups
    }

    /// `tr(Σθθ)`, `log p(θ̂)`, the inputs, the planner's iterations and, for MIAC, the stage
    /// cost and the success so far.
    fn scores(&self, layout: &Layout) -> Vec<ContainerLike> {
        let stepped = |s: &Summary| s.steps > 0;
        let mut views = vec![
            self.series("tr(Σθθ)", self.each(|_| true, |p| &p.theta_trace)),
            self.series("log p(θ̂)", self.each(|s| s.log_p, |p| &p.log_p)),
        ];
        for (i, (_, label)) in layout.labels.inputs.iter().enumerate() {
            let name = format!("input {label} and its bounds");
            views.push(self.series(&name, self.each(stepped, |p| &p.inputs[i])));
        }
        views.push(self.series("planner iterations", self.each(stepped, |p| &p.iterations)));
        if layout.miac.is_some() {
            views.push(self.series("stage cost", self.each(stepped, |p| &p.stage_cost)));
            views.push(self.series("success so far", self.each(stepped, |p| &p.success)));
        }
        views.into_iter().flatten().collect()
    }

    /// Each solver's true and believed plant, one 2-D view each.
    fn drawings(&self, layout: &Layout) -> Vec<ContainerLike> {
        self.solvers
            .iter()
            .filter_map(|(s, p)| {
                let root = &p.drawing.as_ref()?.root;
                let name = format!("{} {}", s.name, layout.domain);
                Some(view_2d(name, format!("{}/**", include(root))))
            })
            .collect()
    }

    /// Per solver that predicts, its horizons: the means in `(step, value)` and `tr(Σθθ)`.
    fn horizons(&self) -> Vec<ContainerLike> {
        let mut tabs = Vec::new();
        for (summary, paths) in &self.solvers {
            let name = &summary.name;
            let mut views = Vec::new();
            if summary.predicted_means {
                let states = include(&paths.predicted_states);
                views.push(view_2d(format!("{name}: predicted states"), states));
                let thetas = include(&paths.predicted_thetas);
                views.push(view_2d(format!("{name}: predicted parameters"), thetas));
            }
            if summary.predicted_trace {
                let trace = include(&paths.predicted_trace);
                views.push(view_2d(format!("{name}: predicted tr(Σθθ)"), trace));
            }
            tabs.extend(grid(&format!("{name} horizon"), views, Some(1)));
        }
        tabs
    }
}

/// A blueprint, and the time-series views whose legends it hides.
pub(super) struct Dashboard {
    blueprint: Blueprint,
    plots: Vec<EntityPath>,
}

/// A blueprint as the messages that write it, and the command that activates it.
#[derive(Clone)]
pub(super) struct BlueprintMessages {
    messages: Vec<LogMsg>,
    activation: BlueprintActivationCommand,
}

impl BlueprintMessages {
    /// Writes the blueprint to `path` as a blueprint file (`.rbl`: an RRD stream of the one
    /// blueprint store) that the viewer opens beside the recordings of its application and
    /// makes their active and default layout.
    pub(super) fn save(&self, path: &Path) -> Result<(), String> {
        let sink = FileSink::new(path).map_err(|e| e.to_string())?;
        sink.send_blueprint(self.messages.clone(), self.activation.clone());
        // Joins the file writer, which writes the footer.
        drop(sink);
        Ok(())
    }
}

/// A stream into memory, for blueprint messages; `take` empties it and lets it go.
fn in_memory(
    builder: RecordingStreamBuilder,
) -> Result<(RecordingStream, MemorySinkStorage), String> {
    builder
        .send_properties(false)
        .enabled(true)
        .memory()
        .map_err(|e| e.to_string())
}

/// The messages `stream` received. The memory sink holds its own stream, so a stream that keeps
/// it is never dropped and keeps its threads: the sink is swapped out first.
fn take(stream: RecordingStream, storage: MemorySinkStorage) -> Vec<LogMsg> {
    let messages = storage.take();
    stream.disconnect();
    messages
}

impl Dashboard {
    /// The blueprint's messages for recordings of `application`, with the plots' legends hidden.
    /// The Rust API of rerun 0.36 sets no time-series view property, so the legends go into the
    /// same blueprint store at the path the viewer reads them from, `view/<id>/PlotLegend`
    /// (where Python's `TimeSeriesView(plot_legend=…)` writes them), before the activation.
    ///
    /// `Blueprint::send` builds the blueprint on a memory stream of its own, which it never lets
    /// go (rerun 0.36.3: two threads a call), so the recorder asks for each layout once.
    pub(super) fn messages(self, application: ApplicationId) -> Result<BlueprintMessages, String> {
        // The SDK's own stream would be off under `RERUN=off`, and the blueprint empty.
        if !rerun::decide_logging_enabled(true) {
            return Err("the RERUN environment variable turns off the viewer's layout".into());
        }
        let (capture, storage) = in_memory(RecordingStreamBuilder::new(application))?;
        let activation = BlueprintActivation {
            make_active: true,
            make_default: true,
        };
        let sent = self.blueprint.send(&capture, activation);
        let mut messages = take(capture, storage);
        sent.map_err(|e| e.to_string())?;
        let activation = messages
            .iter()
            .find_map(|m| match m {
                LogMsg::BlueprintActivationCommand(command) => Some(command.clone()),
                _ => None,
            })
            .ok_or("the SDK wrote no blueprint activation")?;
        let id = activation.blueprint_id.clone();
        messages
            .retain(|m| m.store_id() == &id && !matches!(m, LogMsg::BlueprintActivationCommand(_)));
        let (properties, storage) = in_memory(
            RecordingStreamBuilder::new(id.application_id().clone())
                .recording_id(id.recording_id().clone())
                .blueprint(),
        )?;
        // The timeline the SDK writes blueprints on.
        properties.set_time_sequence("blueprint", 0);
        let logged: Result<(), String> = self.plots.iter().try_for_each(|view| {
            let legend = PlotLegend::new().with_visible(false);
            properties
                .log(format!("{view}/PlotLegend"), &legend)
                .map_err(|e| e.to_string())
        });
        let legends = take(properties, storage);
        logged?;
        messages.extend(
            legends
                .into_iter()
                .filter(|m| matches!(m, LogMsg::ArrowMsg(..))),
        );
        Ok(BlueprintMessages {
            messages,
            activation,
        })
    }
}

/// The layout of a recording whose solvers left `summaries`, in the experiment's order.
pub(super) fn dashboard(layout: &Layout, summaries: &[Summary]) -> Dashboard {
    let applied = Applied {
        solvers: summaries
            .iter()
            .filter(|s| s.applied)
            .map(|s| (s, Paths::new(&s.name, layout)))
            .collect(),
        plots: RefCell::new(Vec::new()),
    };
    let mut tabs: Vec<ContainerLike> = vec![
        TextDocumentView::new("experiment")
            .with_contents(["+ /experiment"])
            .into(),
    ];
    let main: ContainerLike = if layout.labels.drawn {
        // The drawings show the states; their plots are a tab away.
        tabs.extend(grid("states", applied.states(layout), Some(2)));
        let mut plots: Vec<ContainerLike> = applied
            .thetas(layout)
            .into_iter()
            .flat_map(|(_, views)| views)
            .collect();
        plots.extend(applied.scores(layout));
        let drawings = applied.drawings(layout);
        let rows: Vec<ContainerLike> = [
            (!drawings.is_empty()).then(|| Horizontal::new(drawings).into()),
            grid("estimates, inputs and plans", plots, None),
        ]
        .into_iter()
        .flatten()
        .collect();
        let shares = if rows.len() == 2 {
            DRAWING_ROW_SHARES.to_vec()
        } else {
            vec![1.0]
        };
        Vertical::new(rows).with_row_shares(shares).into()
    } else {
        let columns = Some(AIRCRAFT_COLUMNS);
        let mut rows: Vec<ContainerLike> = Vec::new();
        rows.extend(grid("states", applied.states(layout), columns));
        for (group, views) in applied.thetas(layout) {
            rows.extend(grid(&group, views, columns));
        }
        rows.extend(grid(
            "belief, inputs and plans",
            applied.scores(layout),
            columns,
        ));
        Vertical::new(rows).into()
    };
    tabs.extend(applied.horizons());
    let side = Vertical::new([
        TextDocumentView::new("solvers")
            .with_contents(["+ /status"])
            .into(),
        Tabs::new(tabs).into(),
    ])
    .with_row_shares(SIDE_ROW_SHARES);
    let root = Horizontal::new([main, side.into()]).with_column_shares(COLUMN_SHARES);
    let blueprint = Blueprint::new(root)
        .with_auto_layout(false)
        .with_auto_views(false)
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        // Following: the viewer opens at the last step, every plot drawn in full.
        .with_time_panel(
            TimePanel::new()
                .with_timeline("step")
                .with_state(PanelState::Collapsed)
                .with_play_state(PlayState::Following),
        );
    Dashboard {
        blueprint,
        plots: applied.plots.into_inner(),
    }
}
