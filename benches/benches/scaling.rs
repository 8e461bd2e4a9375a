//! How one BiLQR iteration grows with the belief: the synthetic bilinear plant with 4 states,
//! 2 inputs and 4 to 40 parameters (joint size n = 8 … 44, belief size n + n(n+1)/2 = 44 … 1034),
//! and beside it the suite's planar quadrotor (joint size 8, belief 44, docs/spec.md §2.5), a
//! plant of the same size with non-polynomial dynamics. After criterion's samples, a
//! least-squares fit of log(time) on log(n) over the synthetic plant prints the exponent, and
//! `scaling.svg` in criterion's folder of the group draws every point with the fit.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use domains::{BilinearPlant, Domain, Observability, Plant};
use miac_benches::{plant, sizes, sysid_cost};
use plotters::prelude::*;
use solvers::{Belief, Bilqr, BilqrSettings, UncertaintyMeasure};

const PARAMETERS: [usize; 6] = [4, 8, 16, 24, 32, 40];
const GROUP: &str = "bilqr_iteration_scaling";

/// A planner on `plant` that runs exactly one iteration (linearise, backward pass, line search)
/// from the prior, under `domain`'s SysID weights with the quadratic measure.
fn one_iteration_planner(
    plant: Arc<dyn Plant>,
    domain: Domain,
) -> (Bilqr, nalgebra::DVector<f64>, usize) {
    let spec = plant.spec().clone();
    let cost = sysid_cost(domain, plant.as_ref(), UncertaintyMeasure::Quadratic);
    let settings = BilqrSettings {
        max_iterations: 1,
        ..BilqrSettings::default()
    };
    let bilqr = Bilqr::new(plant, cost, settings);
    let b0 = bilqr.belief_vector(&Belief::from_prior(&spec.prior, spec.dims.nx));
    (bilqr, b0, spec.dims.n())
}

/// One plant's point: its joint size and the mean seconds of an iteration.
struct Point {
    n: usize,
    seconds: f64,
}

fn time_iterations(
    group: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    label: &str,
    plant: Arc<dyn Plant>,
    domain: Domain,
) -> Point {
    let (mut bilqr, b0, n) = one_iteration_planner(plant, domain);
    group.bench_with_input(BenchmarkId::new(label, sizes(n)), &n, |b, _| {
        b.iter(|| bilqr.optimise(&b0))
    });
    let started = Instant::now();
    let repeats = 3;
    for _ in 0..repeats {
        bilqr.optimise(&b0);
    }
    let seconds = started.elapsed().as_secs_f64() / repeats as f64;
    println!(
        "{GROUP}/{label} {}: {:.3} ms an iteration",
        sizes(n),
        1e3 * seconds
    );
    Point { n, seconds }
}

/// The exponent and intercept of the least-squares line of log(seconds) on log(n).
fn fit(points: &[Point]) -> (f64, f64) {
    let logs: Vec<(f64, f64)> = points
        .iter()
        .map(|p| ((p.n as f64).ln(), p.seconds.ln()))
        .collect();
    let count = logs.len() as f64;
    let (mx, my) = logs
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / count, b + y / count));
    let (sxy, sxx) = logs.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
        (a + (x - mx) * (y - my), b + (x - mx) * (x - mx))
    });
    let exponent = sxy / sxx;
    (exponent, my - exponent * mx)
}

/// Log–log axes: milliseconds an iteration against the joint size, the synthetic plant's points
/// and fit, the quadrotor's point.
fn draw(
    path: &Path,
    synthetic: &[Point],
    quadrotor: &Point,
    (exponent, intercept): (f64, f64),
) -> Result<(), Box<dyn std::error::Error>> {
    let ms = |p: &Point| 1e3 * p.seconds;
    let all = synthetic.iter().chain(std::iter::once(quadrotor));
    let (low, high) = all.fold((f64::INFINITY, 0.0_f64), |(l, h), p| {
        (l.min(ms(p)), h.max(ms(p)))
    });
    let root = SVGBackend::new(path, (720, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("One BiLQR iteration against the joint size n (fit n^{exponent:.2})"),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((6.0..60.0).log_scale(), (low / 2.0..high * 2.0).log_scale())?;
    chart
        .configure_mesh()
        .x_label_formatter(&|n| format!("{n:.0}"))
        .y_label_formatter(&|ms| format!("{ms}"))
        .x_desc("joint size n = nx + nθ")
        .y_desc("ms an iteration")
        .draw()?;
    let line = (0..=40).map(|i| {
        let n = 7.0 * (50.0_f64 / 7.0).powf(f64::from(i) / 40.0);
        (n, 1e3 * (intercept + exponent * n.ln()).exp())
    });
    chart
        .draw_series(LineSeries::new(line, BLUE.mix(0.5)))?
        .label(format!("fit over the synthetic plant, n^{exponent:.2}"))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.mix(0.5)));
    chart
        .draw_series(
            synthetic
                .iter()
                .map(|p| Circle::new((p.n as f64, ms(p)), 5, BLUE.filled())),
        )?
        .label("synthetic bilinear plant, 4 states, 2 inputs, n − 4 parameters")
        .legend(|(x, y)| Circle::new((x + 10, y), 5, BLUE.filled()));
    chart
        .draw_series(std::iter::once(TriangleMarker::new(
            (quadrotor.n as f64, ms(quadrotor)),
            9,
            RED.stroke_width(2),
        )))?
        .label("planar quadrotor (suite), 6 states, 2 inputs, 2 parameters")
        .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, RED.stroke_width(2)));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()?;
    root.present()?;
    Ok(())
}

fn scaling(c: &mut Criterion) {
    let mut group = c.benchmark_group(GROUP);
    group.sample_size(10);
    let synthetic: Vec<Point> = PARAMETERS
        .iter()
        .map(|&ntheta| {
            let plant: Arc<dyn Plant> = Arc::new(BilinearPlant::synthetic(4, 2, ntheta, 7));
            // The aircraft's SysID weights: two inputs, as the synthetic plant has.
            time_iterations(&mut group, "synthetic", plant, Domain::Aircraft)
        })
        .collect();
    let quadrotor = time_iterations(
        &mut group,
        "quadrotor",
        plant(Domain::Quadrotor, Observability::Full),
        Domain::Quadrotor,
    );
    group.finish();
    let line = fit(&synthetic);
    println!(
        "time per BiLQR iteration grows as n^{:.2} over n = 8 … 44; the quadrotor's at n = {} is \
         {:.2} times the synthetic plant's",
        line.0,
        quadrotor.n,
        quadrotor.seconds / synthetic[0].seconds
    );
    miac_benches::write_figure(GROUP, "scaling.svg", |path| {
        draw(path, &synthetic, &quadrotor, line)
    });
}

criterion_group!(benches, scaling);
criterion_main!(benches);
