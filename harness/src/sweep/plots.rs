//! A sweep's figures as SVG (plotters): each metric against each numeric axis, a line per solver
//! (and per combination of the other axes, dashed after the first) with ±1 s.e. bars; and for a
//! MIAC sweep over `cost.lambda_theta`, the trade-off of cost against `tr(Σθθ)`, each line
//! running through the `λθ` values in order, each point labelled with its `λθ`. Values that span
//! more than three decades are drawn on a log scale; an axis whose values span more than two (or
//! include 0 among such values) is drawn evenly spaced, labelled with its values.

use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use crate::experiment::Task;
use crate::figures::{PlotError, solver_colour};
use crate::score::{MeanSe, Metric};

use super::axes::{Axis, label, number};
use crate::score::{quantile, values};

use super::tables::SweepView;

/// The axis whose trade-off a MIAC sweep plots.
pub const LAMBDA_THETA: &str = "cost.lambda_theta";

/// One point with its bars along x and y (`low..high`), and what to write beside it.
struct Mark {
    x: f64,
    y: f64,
    x_bar: (f64, f64),
    y_bar: (f64, f64),
    note: Option<String>,
}

struct Line {
    label: String,
    colour: RGBColor,
    dashed: bool,
    marks: Vec<Mark>,
}

/// How values map onto a chart axis.
#[derive(Clone)]
enum Scale {
    Linear,
    Log10,
    /// Evenly spaced: the sorted distinct values and their labels.
    Evenly(Vec<(f64, String)>),
}

impl Scale {
    /// For these values: evenly spaced if `allow_even` and they span over two decades, log if
    /// they are positive and span over three, else linear.
    fn of(values: &[f64], allow_even: Option<Vec<(f64, String)>>) -> Self {
        let positive: Vec<f64> = values.iter().copied().filter(|v| *v > 0.0).collect();
        let spread = |vs: &[f64]| {
            let (lo, hi) = vs
                .iter()
                .fold((f64::INFINITY, 0.0f64), |(l, h), v| (l.min(*v), h.max(*v)));
            if lo > 0.0 { hi / lo } else { 1.0 }
        };
        if let Some(ticks) = allow_even {
            if spread(&positive) > 100.0 {
                return Scale::Evenly(ticks);
            }
            return Scale::Linear;
        }
        if positive.len() == values.len() && spread(&positive) > 1e3 {
            Scale::Log10
        } else {
            Scale::Linear
        }
    }

    fn at(&self, v: f64) -> f64 {
        match self {
            Scale::Linear => v,
            Scale::Log10 => v.log10(),
            Scale::Evenly(ticks) => ticks
                .iter()
                .position(|(t, _)| *t == v)
                .map_or(f64::NAN, |i| i as f64),
        }
    }

    fn tick(&self, position: f64) -> String {
        match self {
            Scale::Linear => {
                // Six decimals, trailing zeros dropped: 0.9 rather than 0.8999999999999999.
                let text = format!("{position:.6}");
                let text = text.trim_end_matches('0').trim_end_matches('.');
                if text == "-0" {
                    "0".to_owned()
                } else {
                    text.to_owned()
                }
            }
            Scale::Log10 => format!("1e{position:.1}").replace(".0", ""),
            Scale::Evenly(ticks) => {
                let i = position.round();
                if (position - i).abs() > 1e-6 || i < 0.0 {
                    return String::new();
                }
                ticks
                    .get(i as usize)
                    .map_or(String::new(), |(_, l)| l.clone())
            }
        }
    }
}

struct Figure<'a> {
    name: String,
    title: String,
    x_label: &'a str,
    y_label: &'a str,
    lines: Vec<Line>,
    x_scale: Scale,
    y_scale: Scale,
}

impl Figure<'_> {
    fn svg(&self) -> Result<String, PlotError> {
        let mut svg = String::new();
        self.draw(&mut svg).map_err(|e| PlotError {
            name: self.name.clone(),
            message: e.to_string(),
        })?;
        Ok(svg)
    }

    fn draw(&self, svg: &mut String) -> Result<(), Box<dyn std::error::Error + '_>> {
        let placed: Vec<Vec<Placed>> = self.lines.iter().map(|l| self.placed(l)).collect();
        let all = || placed.iter().flatten();
        let x = padded_range(all().flat_map(|p| [p.x, p.x_lo, p.x_hi]));
        let y = padded_range(all().flat_map(|p| [p.y, p.y_lo, p.y_hi]));
        let root = SVGBackend::with_string(svg, (900, 560)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&self.title, ("sans-serif", 18))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(80)
            .build_cartesian_2d(x.0..x.1, y.0..y.1)?;
        let x_ticks = match &self.x_scale {
            Scale::Evenly(ticks) => ticks.len() * 4,
            _ => 10,
        };
        chart
            .configure_mesh()
            .x_labels(x_ticks)
            .x_label_formatter(&|x| self.x_scale.tick(*x))
            .y_label_formatter(&|y| self.y_scale.tick(*y))
            .x_desc(self.x_label)
            .y_desc(self.y_label)
            .draw()?;
        for (line, marks) in self.lines.iter().zip(&placed) {
            draw_line(&mut chart, line, marks)?;
            draw_error_bars(&mut chart, line.colour, marks)?;
            draw_notes(&mut chart, line, marks, (x.1 - x.0, y.1 - y.0))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
        root.present()?;
        Ok(())
    }

    /// The chart positions of `line`'s marks, with their error bars.
    fn placed(&self, line: &Line) -> Vec<Placed> {
        line.marks
            .iter()
            .map(|m| {
                // A bar that reaches 0 or below on a log scale stops at a thousandth.
                let low = |low: f64, at: f64| low.max(at * 1e-3);
                Placed {
                    x: self.x_scale.at(m.x),
                    y: self.y_scale.at(m.y),
                    y_lo: self.y_scale.at(low(m.y_bar.0, m.y)),
                    y_hi: self.y_scale.at(m.y_bar.1),
                    x_lo: self.x_scale.at(low(m.x_bar.0, m.x)),
                    x_hi: self.x_scale.at(m.x_bar.1),
                }
            })
            .collect()
    }
}

/// A mark's position on the chart and the ends of its bars; any may be non-finite (a value a
/// log scale cannot show, a metric with no seeds).
struct Placed {
    x: f64,
    y: f64,
    y_lo: f64,
    y_hi: f64,
    x_lo: f64,
    x_hi: f64,
}

type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;
type Drawn = Result<(), DrawingAreaErrorKind<std::io::Error>>;

/// The finite values' range with 6% to spare at each end; a single value gets ±0.5.
fn padded_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
            (l.min(v), h.max(v))
        });
    match (lo, hi) {
        (l, h) if l < h => (l - 0.06 * (h - l), h + 0.06 * (h - l)),
        (l, _) if l.is_finite() => (l - 0.5, l + 0.5),
        _ => (0.0, 1.0),
    }
}

/// The line through the finite marks, solid or dashed, with its legend entry and a dot per mark.
fn draw_line(chart: &mut Chart<'_, '_>, line: &Line, marks: &[Placed]) -> Drawn {
    let colour = line.colour;
    let style = colour.stroke_width(2);
    let points: Vec<(f64, f64)> = marks
        .iter()
        .filter(|m| m.x.is_finite() && m.y.is_finite())
        .map(|m| (m.x, m.y))
        .collect();
    if line.dashed {
        chart
            .draw_series(DashedLineSeries::new(points.clone(), 8, 5, style))?
            .label(&line.label)
            .legend(move |(x, y)| DashedPathElement::new(vec![(x, y), (x + 24, y)], 6, 4, style));
    } else {
        chart
            .draw_series(LineSeries::new(points.clone(), style))?
            .label(&line.label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
    }
    chart.draw_series(points.iter().map(|p| Circle::new(*p, 3, colour.filled())))?;
    Ok(())
}

/// The ±1 s.e. bars: vertical on every mark, horizontal where x has a spread (the trade-off).
fn draw_error_bars(chart: &mut Chart<'_, '_>, colour: RGBColor, marks: &[Placed]) -> Drawn {
    chart.draw_series(
        marks
            .iter()
            .filter(|m| m.x.is_finite() && m.y_lo.is_finite() && m.y_hi.is_finite())
            .map(|m| ErrorBar::new_vertical(m.x, m.y_lo, m.y, m.y_hi, colour.stroke_width(1), 6)),
    )?;
    chart.draw_series(
        marks
            .iter()
            .filter(|m| {
                m.y.is_finite() && m.x_lo.is_finite() && m.x_hi.is_finite() && m.x_lo < m.x_hi
            })
            .map(|m| ErrorBar::new_horizontal(m.y, m.x_lo, m.x, m.x_hi, colour.stroke_width(1), 6)),
    )?;
    Ok(())
}

/// Each mark's note beside it, leaving out a note where the line's last one was (λθ that change
/// nothing); `extent` is the chart's width and height, which "where" is relative to.
fn draw_notes(
    chart: &mut Chart<'_, '_>,
    line: &Line,
    marks: &[Placed],
    extent: (f64, f64),
) -> Drawn {
    let near = |p: (f64, f64), q: (f64, f64)| {
        ((p.0 - q.0) / extent.0).abs() < 0.02 && ((p.1 - q.1) / extent.1).abs() < 0.02
    };
    let mut last_note: Option<(f64, f64)> = None;
    for (mark, place) in line.marks.iter().zip(marks) {
        let Some(note) = &mark.note else { continue };
        let at = (place.x, place.y);
        if at.0.is_finite() && at.1.is_finite() && !last_note.is_some_and(|l| near(l, at)) {
            last_note = Some(at);
            chart.draw_series(std::iter::once(Text::new(
                note.clone(),
                at,
                ("sans-serif", 12).into_font().color(&line.colour),
            )))?;
        }
    }
    Ok(())
}

/// Every figure of the sweep, as `(file name, SVG)`: each metric against each axis that
/// [`not_plotted`] lets through, and the trade-off of a MIAC sweep over `λθ`.
pub fn all(view: &SweepView<'_>) -> Result<Vec<(String, String)>, PlotError> {
    let mut files = Vec::new();
    for (a, axis) in view.axes.iter().enumerate() {
        if not_plotted(axis).is_none() {
            for metric in Metric::of_task(view.task) {
                files.push(metric_against(view, a, *metric)?);
            }
        }
    }
    if view.task == Task::Miac {
        if let Some(a) = view.axes.iter().position(|axis| axis.path == LAMBDA_THETA) {
            files.push(tradeoff(view, a)?);
        }
    }
    Ok(files)
}

/// Why no figure is drawn against `axis`, or `None` if one is.
pub fn not_plotted(axis: &Axis) -> Option<&'static str> {
    if !axis.is_numeric() {
        Some("its values are not all numbers")
    } else if distinct_numbers(axis).len() < 2 {
        Some("it takes fewer than two distinct values")
    } else {
        None
    }
}

/// `metric` against axis `a`: each solver's mean ± s.e.
fn metric_against(
    view: &SweepView<'_>,
    a: usize,
    metric: Metric,
) -> Result<(String, String), PlotError> {
    let axis = &view.axes[a];
    let distinct = distinct_numbers(axis);
    let lines = lines(
        view,
        a,
        |scored| scored.summary.metric(metric),
        |value, mean_se: MeanSe| Mark {
            x: value,
            y: mean_se.mean,
            x_bar: (value, value),
            y_bar: {
                let se = mean_se.se.unwrap_or(0.0);
                (mean_se.mean - se, mean_se.mean + se)
            },
            note: None,
        },
    );
    let y: Vec<f64> = lines
        .iter()
        .flat_map(|l| l.marks.iter().map(|m| m.y))
        .collect();
    let ticks = distinct
        .iter()
        .map(|v| (*v, label(&toml::Value::Float(*v))))
        .collect();
    let figure = Figure {
        name: format!("{}-vs-{}.svg", metric.key(), axis.short_name()),
        title: format!("{}: {} against {}", view.name, metric.markdown(), axis.path),
        x_label: &axis.path,
        y_label: metric.markdown(),
        lines,
        x_scale: Scale::of(&distinct, Some(ticks)),
        y_scale: Scale::of(&y, None),
    };
    Ok((figure.name.clone(), figure.svg()?))
}

/// Cost against `tr(Σθθ)` as `λθ` (axis `a`) grows: medians and quartiles, since a few diverged
/// seeds rule the means of cost.
fn tradeoff(view: &SweepView<'_>, a: usize) -> Result<(String, String), PlotError> {
    let lines = lines(
        view,
        a,
        |scored| {
            Some((
                values(&scored.seeds, Metric::ThetaTrace),
                values(&scored.seeds, Metric::Cost),
            ))
        },
        |value, (trace, cost): (Vec<f64>, Vec<f64>)| {
            let quartiles = |v: &[f64]| {
                let at = |q| quantile(v, q).unwrap_or(f64::NAN);
                (at(0.5), (at(0.25), at(0.75)))
            };
            let ((x, x_bar), (y, y_bar)) = (quartiles(&trace), quartiles(&cost));
            Mark {
                x,
                y,
                x_bar,
                y_bar,
                note: Some(format!(" λθ={}", label(&toml::Value::Float(value)))),
            }
        },
    );
    let along = |of: fn(&Mark) -> f64| -> Vec<f64> {
        lines.iter().flat_map(|l| l.marks.iter().map(of)).collect()
    };
    let (x, y) = (along(|m| m.x), along(|m| m.y));
    let figure = Figure {
        name: "tradeoff.svg".to_owned(),
        title: format!(
            "{}: cost against tr(Σθθ) as λθ grows (medians, bars: quartiles)",
            view.name
        ),
        x_label: "tr(Σθθ) at the end",
        y_label: "cost",
        lines,
        x_scale: Scale::of(&x, None),
        y_scale: Scale::of(&y, None),
    };
    Ok((figure.name.clone(), figure.svg()?))
}

fn distinct_numbers(axis: &Axis) -> Vec<f64> {
    let mut values: Vec<f64> = axis.values.iter().filter_map(number).collect();
    values.sort_by(f64::total_cmp);
    values.dedup();
    values
}

/// A line per solver and combination of the other axes' values, through the points in the order
/// of axis `a`'s values; `mark` turns a point's value of axis `a` and what `read` took from the
/// solver's results into a mark.
fn lines<T>(
    view: &SweepView<'_>,
    a: usize,
    read: impl Fn(&crate::run::ScoredSolver) -> Option<T>,
    mark: impl Fn(f64, T) -> Mark,
) -> Vec<Line> {
    let others = |levels: &[(String, toml::Value)]| -> Vec<String> {
        levels
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != a)
            .map(|(_, (_, v))| label(v))
            .collect()
    };
    let mut groups: Vec<Vec<String>> = Vec::new();
    for levels in view.levels {
        let key = others(levels);
        if !groups.contains(&key) {
            groups.push(key);
        }
    }
    let mut result = Vec::new();
    for (s, solver) in view.solvers().into_iter().enumerate() {
        for (g, group) in groups.iter().enumerate() {
            let mut marks: Vec<(f64, Mark)> = view
                .levels
                .iter()
                .enumerate()
                .filter(|(_, levels)| others(levels) == *group)
                .filter_map(|(index, levels)| {
                    let value = number(&levels[a].1)?;
                    let scored = view.scored(index, solver)?;
                    Some((value, mark(value, read(scored)?)))
                })
                .collect();
            if marks.is_empty() {
                continue;
            }
            marks.sort_by(|p, q| p.0.total_cmp(&q.0));
            let label = match group.is_empty() {
                true => solver.to_owned(),
                false => format!("{solver} · {}", group.join(" · ")),
            };
            result.push(Line {
                label,
                colour: solver_colour(s).rgb,
                dashed: g > 0,
                marks: marks.into_iter().map(|(_, m)| m).collect(),
            });
        }
    }
    result
}
