//! A sweep's figures as SVG (plotters): each metric against each numeric axis, a line per solver
//! (and per combination of the other axes, dashed after the first) with ±1 s.e. bars; and for a
//! MIAC sweep over `cost.lambda_theta`, the trade-off of cost against `tr(Σθθ)`, each line
//! running through the `λθ` values in order, each point labelled with its `λθ`. Values that span
//! more than three decades are drawn on a log scale; an axis whose values span more than two (or
//! include 0 among such values) is drawn evenly spaced, labelled with its values.

use plotters::element::DashedPathElement;
use plotters::prelude::*;

use crate::experiment::Task;
use crate::figures::{PlotError, solver_colour};
use crate::score::{MeanSe, Metric};

use super::axes::{Axis, label, number};
use super::tables::{SweepView, quantile, values};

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
        // Positions on the chart, with their error bars, of every finite mark.
        let placed: Vec<Vec<(f64, f64, f64, f64, f64, f64)>> = self
            .lines
            .iter()
            .map(|line| {
                line.marks
                    .iter()
                    .map(|m| {
                        let (x, y) = (self.x_scale.at(m.x), self.y_scale.at(m.y));
                        // A bar that reaches 0 or below on a log scale stops at a thousandth.
                        let low = |low: f64, at: f64| low.max(at * 1e-3);
                        let y_lo = self.y_scale.at(low(m.y_bar.0, m.y));
                        let y_hi = self.y_scale.at(m.y_bar.1);
                        let x_lo = self.x_scale.at(low(m.x_bar.0, m.x));
                        let x_hi = self.x_scale.at(m.x_bar.1);
                        (x, y, y_lo, y_hi, x_lo, x_hi)
                    })
                    .collect()
            })
            .collect();
        let finite = |v: &f64| v.is_finite();
        let range = |values: Vec<f64>| {
            let (lo, hi) = values
                .into_iter()
                .filter(finite)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
                    (l.min(v), h.max(v))
                });
            match (lo, hi) {
                (l, h) if l < h => (l - 0.06 * (h - l), h + 0.06 * (h - l)),
                (l, _) if l.is_finite() => (l - 0.5, l + 0.5),
                _ => (0.0, 1.0),
            }
        };
        let all = || placed.iter().flatten();
        let (x0, x1) = range(all().flat_map(|p| [p.0, p.4, p.5]).collect());
        let (y0, y1) = range(all().flat_map(|p| [p.1, p.2, p.3]).collect());
        let root = SVGBackend::with_string(svg, (900, 560)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&self.title, ("sans-serif", 18))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, y0..y1)?;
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
            let colour = line.colour;
            let style = colour.stroke_width(2);
            let points: Vec<(f64, f64)> = marks
                .iter()
                .filter(|m| m.0.is_finite() && m.1.is_finite())
                .map(|m| (m.0, m.1))
                .collect();
            if line.dashed {
                chart
                    .draw_series(DashedLineSeries::new(points.clone(), 8, 5, style))?
                    .label(&line.label)
                    .legend(move |(x, y)| {
                        DashedPathElement::new(vec![(x, y), (x + 24, y)], 6, 4, style)
                    });
            } else {
                chart
                    .draw_series(LineSeries::new(points.clone(), style))?
                    .label(&line.label)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
            }
            chart.draw_series(points.iter().map(|p| Circle::new(*p, 3, colour.filled())))?;
            chart.draw_series(
                marks
                    .iter()
                    .filter(|m| m.0.is_finite() && m.2.is_finite() && m.3.is_finite())
                    .map(|m| ErrorBar::new_vertical(m.0, m.2, m.1, m.3, colour.stroke_width(1), 6)),
            )?;
            chart.draw_series(
                marks
                    .iter()
                    .filter(|m| m.1.is_finite() && m.4.is_finite() && m.5.is_finite() && m.4 < m.5)
                    .map(|m| {
                        ErrorBar::new_horizontal(m.1, m.4, m.0, m.5, colour.stroke_width(1), 6)
                    }),
            )?;
            // A note where the line's last one was (λθ that change nothing) is left out.
            let near = |p: (f64, f64), q: (f64, f64)| {
                ((p.0 - q.0) / (x1 - x0)).abs() < 0.02 && ((p.1 - q.1) / (y1 - y0)).abs() < 0.02
            };
            let mut last_note: Option<(f64, f64)> = None;
            for (mark, place) in line.marks.iter().zip(marks) {
                if let Some(note) = &mark.note {
                    let at = (place.0, place.1);
                    if at.0.is_finite()
                        && at.1.is_finite()
                        && !last_note.is_some_and(|l| near(l, at))
                    {
                        last_note = Some(at);
                        chart.draw_series(std::iter::once(Text::new(
                            note.clone(),
                            (place.0, place.1),
                            ("sans-serif", 12).into_font().color(&colour),
                        )))?;
                    }
                }
            }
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
}

/// Every figure of the sweep, as `(file name, SVG)`.
pub fn all(view: &SweepView<'_>) -> Result<Vec<(String, String)>, PlotError> {
    let mut files = Vec::new();
    for (a, axis) in view.axes.iter().enumerate() {
        let distinct = distinct_numbers(axis);
        if !axis.is_numeric() || distinct.len() < 2 {
            continue;
        }
        for metric in Metric::of_task(view.task) {
            let lines = lines(
                view,
                a,
                |scored| scored.summary.metric(*metric),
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
            files.push((figure.name.clone(), figure.svg()?));
        }
    }
    if view.task == Task::Miac {
        if let Some(a) = view.axes.iter().position(|axis| axis.path == LAMBDA_THETA) {
            // Medians and quartiles: a few diverged seeds rule the means of cost.
            let lines = lines(
                view,
                a,
                |scored| {
                    Some((
                        values(scored, Metric::ThetaTrace),
                        values(scored, Metric::Cost),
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
            let x: Vec<f64> = lines
                .iter()
                .flat_map(|l| l.marks.iter().map(|m| m.x))
                .collect();
            let y: Vec<f64> = lines
                .iter()
                .flat_map(|l| l.marks.iter().map(|m| m.y))
                .collect();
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
            files.push((figure.name.clone(), figure.svg()?));
        }
    }
    Ok(files)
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
