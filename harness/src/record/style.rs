//! The styling of a recording, static, logged once per entity when the seed's recording closes:
//! then it is known which solvers applied, and each gets the colour the SVG plots give it
//! (`crate::figures::solver_colour`, in the experiment's order of the solvers that apply). Series
//! that every solver shares (the true parameter, the input bounds) carry the same name and
//! colour, so a plot's legend lists them once.

use plotters::style::RGBColor;
use rerun::archetypes::{Boxes2D, LineStrips2D, SeriesLines, TextDocument};
use rerun::components::Radius;
use rerun::{Color, EntityPath, RecordingStream, TimePoint};

use super::layout::{Layout, Paths, Summary};
use super::solver::row;
use crate::figures::solver_colour;

/// The true parameter (black in the SVG plots; the viewer's background is dark).
const TRUTH: [u8; 3] = [235, 235, 235];
const BOUND: [u8; 3] = [150, 150, 150];
const TRACK: [u8; 3] = [110, 110, 110];
/// Alpha of a solver's ±2σ band, and of the belief where the truth is drawn in full colour.
const BAND_ALPHA: u8 = 110;
const BELIEF_ALPHA: u8 = 150;

/// The width of the last solver's lines, and how much wider each one before it is drawn: the
/// viewer draws the solvers in order, so where two lines coincide (the same random inputs, a
/// success of 1) the one below still shows at its edges.
const WIDTH: f32 = 1.25;
const WIDTH_STEP: f32 = 1.0;

/// A solver's colour and line width, from its place among the solvers that applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Pen {
    index: usize,
    width: f32,
}

impl Pen {
    /// The pen of solver `index` of `count` that applied.
    pub(super) fn nth(index: usize, count: usize) -> Self {
        Self {
            index,
            width: WIDTH + WIDTH_STEP * count.saturating_sub(index + 1) as f32,
        }
    }

    fn rgb(self) -> [u8; 3] {
        let RGBColor(r, g, b) = solver_colour(self.index).rgb;
        [r, g, b]
    }

    fn name(self) -> &'static str {
        solver_colour(self.index).name
    }

    fn full(self) -> Color {
        self.rgb().into()
    }

    fn faded(self, alpha: u8) -> Color {
        let [r, g, b] = self.rgb();
        Color::from_unmultiplied_rgba(r, g, b, alpha)
    }
}

/// One series of an entity: its colour, width and name, in the order its scalars are logged.
struct Line(Color, f32, String);

/// Logs the static styling of one solver's entities; `summary` says which exist.
pub(super) fn log_solver_style(
    stream: &RecordingStream,
    layout: &Layout,
    summary: &Summary,
    pen: Pen,
) {
    let style = SolverStyle {
        stream,
        layout,
        paths: Paths::new(&summary.name, layout),
        solver: &summary.name,
        pen,
    };
    style.states();
    style.parameters();
    style.scores(summary);
    style.horizons(summary);
    style.drawing();
}

/// What the styling of one solver's entities writes with: its stream, its paths and its pen.
struct SolverStyle<'a> {
    stream: &'a RecordingStream,
    layout: &'a Layout,
    paths: Paths,
    solver: &'a str,
    pen: Pen,
}

impl SolverStyle<'_> {
    fn row(&self, path: &EntityPath, style: &impl rerun::AsComponents) {
        row(self.stream, path, &TimePoint::default(), style);
    }

    /// The series of `path`, in the order its scalars are logged.
    fn lines(&self, path: &EntityPath, series: &[Line]) {
        let style = SeriesLines::new()
            .with_colors(series.iter().map(|s| s.0))
            .with_widths(series.iter().map(|s| s.1))
            .with_names(series.iter().map(|s| s.2.clone()));
        self.row(path, &style);
    }

    /// One series in the solver's colour, named after it.
    fn line(&self, path: &EntityPath) {
        let pen = self.pen;
        self.lines(path, &[Line(pen.full(), pen.width, self.solver.to_owned())]);
    }

    /// The two edges of the solver's ±2σ band.
    fn band(&self) -> [Line; 2] {
        let band = format!("{} ± 2σ", self.solver);
        let edge = || Line(self.pen.faded(BAND_ALPHA), 1.0, band.clone());
        [edge(), edge()]
    }

    /// States: each solver's own truth in its colour, its belief fainter. Rerun 0.36 has no
    /// dashed series lines.
    fn states(&self) {
        let (pen, solver) = (self.pen, self.solver);
        for path in self.paths.states(self.layout) {
            let [lower, upper] = self.band();
            self.lines(
                path,
                &[
                    Line(pen.full(), pen.width, format!("{solver} true")),
                    Line(pen.faded(BELIEF_ALPHA), WIDTH, format!("{solver} mean")),
                    lower,
                    upper,
                ],
            );
        }
    }

    /// Parameters: one truth for every solver (common random numbers), the estimates in colour.
    fn parameters(&self) {
        let pen = self.pen;
        let names = &self.layout.labels.thetas;
        for (path, (_, name)) in self.paths.thetas(self.layout).iter().zip(names) {
            let [lower, upper] = self.band();
            self.lines(
                path,
                &[
                    Line(TRUTH.into(), 1.5, format!("true {name}")),
                    Line(pen.full(), pen.width, self.solver.to_owned()),
                    lower,
                    upper,
                ],
            );
        }
    }

    /// `tr(Σθθ)`, `log p(θ̂)` where recorded and, once a step was, the inputs with their bounds,
    /// the planner's iterations and, for MIAC, the stage cost and the success.
    fn scores(&self, summary: &Summary) {
        let paths = &self.paths;
        self.line(&paths.theta_trace);
        if summary.log_p {
            self.line(&paths.log_p);
        }
        if summary.steps == 0 {
            return;
        }
        for path in &paths.inputs {
            self.lines(
                path,
                &[
                    Line(self.pen.full(), self.pen.width, self.solver.to_owned()),
                    Line(BOUND.into(), 1.0, "lower bound".to_owned()),
                    Line(BOUND.into(), 1.0, "upper bound".to_owned()),
                ],
            );
        }
        self.line(&paths.iterations);
        if self.layout.miac.is_some() {
            self.line(&paths.stage_cost);
            self.line(&paths.success);
        }
    }

    /// The predicted horizons' strips, one label per quantity.
    fn horizons(&self, summary: &Summary) {
        let strips = |path: &EntityPath, names: &[(String, String)]| {
            let style =
                strip_style(self.pen.full(), 1.5).with_labels(names.iter().map(|(_, n)| n.clone()));
            self.row(path, &style);
        };
        let (paths, labels) = (&self.paths, &self.layout.labels);
        if summary.predicted_means {
            strips(&paths.predicted_states, &labels.states);
            strips(&paths.predicted_thetas, &labels.thetas);
        }
        if summary.predicted_trace {
            strips(
                &paths.predicted_trace,
                &[(String::new(), "tr(Σθθ)".to_owned())],
            );
        }
    }

    /// The plant's drawing: the truth in full colour, the belief fainter, the track grey.
    fn drawing(&self) {
        let Some(drawing) = &self.paths.drawing else {
            return;
        };
        let pen = self.pen;
        for (boxes, lines, colour) in [
            (&drawing.true_boxes, &drawing.true_lines, pen.full()),
            (
                &drawing.belief_boxes,
                &drawing.belief_lines,
                pen.faded(BELIEF_ALPHA),
            ),
        ] {
            self.row(boxes, &Boxes2D::update_fields().with_colors([colour]));
            self.row(lines, &strip_style(colour, 3.0));
        }
        // The window (first strip) unseen, the track and its ticks after it in grey: a colour
        // list shorter than the strips repeats its last entry.
        let unseen = Color::from_unmultiplied_rgba(0, 0, 0, 0);
        let track = strip_style(TRACK.into(), 1.0).with_colors([unseen, TRACK.into()]);
        self.row(&drawing.track, &track);
    }
}

/// `/status`: every solver's colour and how its rollout ended, the key to every view.
pub(super) fn log_status(stream: &RecordingStream, summaries: &[Summary]) {
    let mut document = String::from("| solver | colour | status |\n|---|---|---|\n");
    let count = summaries.iter().filter(|s| s.applied).count();
    let mut applied = 0;
    for summary in summaries {
        let colour = if summary.applied {
            applied += 1;
            Pen::nth(applied - 1, count).name()
        } else {
            "–"
        };
        let status = summary.status.replace('|', "\\|");
        document.push_str(&format!("| {} | {colour} | {status} |\n", summary.name));
    }
    document.push_str(
        "\nThe colours of every view. Parameters: the estimate, its ±2σ band faded, the truth \
         white. States and drawings: the truth, the belief mean faded; a drawing's window \
         follows the plant (the cart-pole's track has a tick a metre). Inputs: the bounds grey.\n",
    );
    row(
        stream,
        &EntityPath::from_iter([rerun::EntityPathPart::new("status")]),
        &TimePoint::default(),
        &TextDocument::from_markdown(document),
    );
}

fn strip_style(colour: Color, radius: f32) -> LineStrips2D {
    LineStrips2D::update_fields()
        .with_colors([colour])
        .with_radii([Radius::new_ui_points(radius)])
}
