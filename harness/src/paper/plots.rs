//! The figures of `miac reproduce` as SVG (plotters): `log p(θ̂)` over time per solver for each
//! Table I cell (the paper's figure), and the time-varying run of docs/spec.md §5, one seed's estimate
//! with its ±2σ band against the true parameter, with the tracking error over the last steps.

use std::fmt::Write as _;

use plotters::prelude::*;

pub use crate::figures::PlotError;
use crate::figures::solver_colour;
use crate::output::{mean_se, table_header, table_row};
use crate::run::{CellResults, ScoredSolver};
use crate::score::{MeanSe, SeedOutcome, SeedScore};
use crate::streams::Seed;

/// The time-varying run's tracking error covers this many final steps (docs/spec.md §5).
pub const TRACKING_STEPS: usize = 20;

/// The seed the time-varying plot shows.
pub const SHOWN_SEED: Seed = Seed(0);

/// One line, with an optional band `(x, low, high)` drawn under it.
struct Series {
    label: String,
    colour: RGBColor,
    points: Vec<(f64, f64)>,
    band: Vec<(f64, f64, f64)>,
}

/// The `i`-th solver's colour; black is kept for the truth.
fn colour(i: usize) -> RGBColor {
    solver_colour(i).rgb
}

struct Chart<'a> {
    name: &'a str,
    title: String,
    y_label: &'a str,
    series: Vec<Series>,
}

impl Chart<'_> {
    /// The SVG text; byte-identical for identical series.
    fn svg(&self) -> Result<String, PlotError> {
        let mut svg = String::new();
        self.draw(&mut svg).map_err(|e| PlotError {
            name: self.name.to_owned(),
            message: e.to_string(),
        })?;
        Ok(svg)
    }

    fn draw(&self, svg: &mut String) -> Result<(), Box<dyn std::error::Error + '_>> {
        let values = || {
            self.series.iter().flat_map(|s| {
                s.points
                    .iter()
                    .map(|p| (p.0, p.1))
                    .chain(s.band.iter().flat_map(|b| [(b.0, b.1), (b.0, b.2)]))
            })
        };
        let finite: Vec<(f64, f64)> = values()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        let range = |of: fn(&(f64, f64)) -> f64| {
            let (low, high) = finite
                .iter()
                .map(of)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
                    (l.min(v), h.max(v))
                });
            match (low, high) {
                (l, h) if l < h => (l, h),
                (l, _) if l.is_finite() => (l - 1.0, l + 1.0),
                _ => (0.0, 1.0),
            }
        };
        let (x0, x1) = range(|p| p.0);
        let (y0, y1) = range(|p| p.1);
        let pad = 0.05 * (y1 - y0);
        let root = SVGBackend::with_string(svg, (900, 540)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&self.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?;
        chart
            .configure_mesh()
            .x_label_formatter(&|t| format!("{t:.0}"))
            .x_desc("time step")
            .y_desc(self.y_label)
            .draw()?;
        for series in &self.series {
            let colour = series.colour;
            if !series.band.is_empty() {
                let outline = series
                    .band
                    .iter()
                    .map(|b| (b.0, b.2))
                    .chain(series.band.iter().rev().map(|b| (b.0, b.1)));
                chart.draw_series(std::iter::once(Polygon::new(
                    outline.collect::<Vec<_>>(),
                    colour.mix(0.15),
                )))?;
            }
            chart
                .draw_series(LineSeries::new(
                    series.points.iter().copied(),
                    colour.stroke_width(2),
                ))?
                .label(&series.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::LowerRight)
            .draw()?;
        root.present()?;
        Ok(())
    }
}

fn completed(scored: &ScoredSolver) -> impl Iterator<Item = &SeedScore> {
    scored
        .seeds
        .iter()
        .filter(|s| matches!(s.outcome, SeedOutcome::Completed(_)))
}

fn median(mut values: Vec<f64>) -> Option<f64> {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(values[n / 2]),
        _ => Some(0.5 * (values[n / 2 - 1] + values[n / 2])),
    }
}

/// Median over the completed seeds of `log p(θ̂)` after each step, one line per solver. The
/// median, not the mean: a few seeds whose estimate runs far off reach −1e6 and would flatten
/// every other line.
pub fn log_density_over_time(cell: &CellResults) -> Result<String, PlotError> {
    let series = cell
        .results
        .scored()
        .enumerate()
        .map(|(i, (solver, scored))| {
            let seeds: Vec<&SeedScore> = completed(scored).collect();
            let points = (0..cell.experiment.cell.steps)
                .filter_map(|t| {
                    let at_t = seeds
                        .iter()
                        .filter_map(|s| s.theta.get(t).and_then(|step| step.log_density))
                        .collect();
                    median(at_t).map(|m| ((t + 1) as f64, m))
                })
                .collect();
            Series {
                label: format!("{solver} ({} seeds)", seeds.len()),
                colour: colour(i),
                points,
                band: Vec::new(),
            }
        })
        .collect();
    Chart {
        name: &cell.experiment.name,
        title: format!(
            "{}: median log p(θ̂) over the completed seeds",
            cell.experiment.name
        ),
        y_label: "log p(θ̂)",
        series,
    }
    .svg()
}

/// Seed [`SHOWN_SEED`]'s estimate of the first parameter with its ±2σ band, per solver, and the
/// true value (the same for every solver: common random numbers).
pub fn time_varying(cell: &CellResults) -> Result<String, PlotError> {
    let mut series = Vec::new();
    let mut truth = Vec::new();
    for (i, (solver, scored)) in cell.results.scored().enumerate() {
        let Some(seed) = scored.seeds.iter().find(|s| s.seed == SHOWN_SEED) else {
            continue;
        };
        let time = |t: usize| (t + 1) as f64;
        if truth.is_empty() {
            truth = seed
                .theta
                .iter()
                .enumerate()
                .map(|(t, s)| (time(t), s.truth[0]))
                .collect();
        }
        series.push(Series {
            label: format!("{solver} μθ ± 2σ"),
            colour: colour(i),
            points: seed
                .theta
                .iter()
                .enumerate()
                .map(|(t, s)| (time(t), s.mean[0]))
                .collect(),
            band: seed
                .theta
                .iter()
                .enumerate()
                .map(|(t, s)| {
                    let two_sigma = 2.0 * s.variance[0].sqrt();
                    (time(t), s.mean[0] - two_sigma, s.mean[0] + two_sigma)
                })
                .collect(),
        });
    }
    series.push(Series {
        label: "true θ".to_owned(),
        colour: BLACK,
        points: truth,
        band: Vec::new(),
    });
    Chart {
        name: "time_varying",
        title: format!(
            "{}, seed {SHOWN_SEED}: estimate ± 2σ against the true θ",
            cell.experiment.name
        ),
        y_label: "θ",
        series,
    }
    .svg()
}

/// Mean over the last [`TRACKING_STEPS`] steps and over the parameters of `|μθ − θ_true|`.
fn tracking_error(seed: &SeedScore) -> Option<f64> {
    let last = &seed.theta[seed.theta.len().saturating_sub(TRACKING_STEPS)..];
    let errors: Vec<f64> = last
        .iter()
        .flat_map(|s| s.mean.iter().zip(&s.truth).map(|(m, t)| (m - t).abs()))
        .collect();
    (!errors.is_empty()).then(|| errors.iter().sum::<f64>() / errors.len() as f64)
}

/// `time_varying.md`: the run's set-up and each solver's tracking error.
pub fn tracking_markdown(cell: &CellResults) -> String {
    let e = &cell.experiment;
    let jumps: Vec<String> = e
        .cell
        .parameter_jumps
        .iter()
        .map(|j| format!("{:?} at t = {}", j.delta.as_slice(), j.step))
        .collect();
    let mut out = format!(
        "# Time-varying parameters\n\n{} seeds · {} steps · the true θ changes by {} · the \
         estimator assumes the random walk W_θ = diag({:?}).\n\n",
        e.seeds,
        e.cell.steps,
        jumps.join(", "),
        e.cell.plant.spec().parameter_noise.diagonal().as_slice(),
    );
    table_header(
        &mut out,
        &[
            "solver",
            "tracking error",
            "completed",
            "failed",
            "diverged",
        ],
    );
    for (solver, scored) in cell.results.scored() {
        let error = MeanSe::of(completed(scored).filter_map(tracking_error));
        let s = &scored.summary;
        table_row(
            &mut out,
            &[
                solver.to_owned(),
                mean_se(error),
                (s.seeds - s.failed.len()).to_string(),
                s.failed.len().to_string(),
                s.diverged.to_string(),
            ],
        );
    }
    let _ = writeln!(
        out,
        "\nTracking error: the mean of |μθ − θ_true| over the last {TRACKING_STEPS} steps of a \
         seed, then mean ± standard error over the seeds that did not fail. time_varying.svg \
         shows seed {SHOWN_SEED}."
    );
    out
}
