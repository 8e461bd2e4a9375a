//! Recording overhead per rollout (issues 5 and 18): one aircraft-full BiLQR rollout with Table I's
//! SysID costs (T = 30), without and with streaming it to a Rerun recording, which includes opening
//! the file and, on closing it, writing its styling, checking it whole and, for the first seed,
//! writing the experiment's blueprint file. The target is an overhead under 25% of the rollout's
//! own time.

use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use harness::solvers::{Belief, Plan};
use harness::{
    Experiment, NoObserver, NotApplicable, RecordOptions, Recorder, Registry, Rollout,
    RolloutObserver, Seed, SolverEntry, StepRecord, rollout,
};
use nalgebra::DVector;

const EXPERIMENT: &str = include_str!("../../harness/experiments/table1/aircraft-full.toml");
/// Rollouts of each kind in the paired comparison.
const PAIRS: usize = 40;

/// Times the recorder's work on the rollout's own thread.
struct Timed<'a, O>(&'a mut O, Duration);

impl<O: RolloutObserver> RolloutObserver for Timed<'_, O> {
    fn on_start(&mut self, state: &DVector<f64>, theta: &DVector<f64>, belief: &Belief) {
        let started = Instant::now();
        self.0.on_start(state, theta, belief);
        self.1 += started.elapsed();
    }

    fn on_end(&mut self, outcome: &Result<Rollout, NotApplicable>) {
        let started = Instant::now();
        self.0.on_end(outcome);
        self.1 += started.elapsed();
    }

    fn on_step(&mut self, record: &StepRecord, belief: &Belief, plan: &Plan) {
        let started = Instant::now();
        self.0.on_step(record, belief, plan);
        self.1 += started.elapsed();
    }
}

/// One recorded rollout: its wall time, the time logging took on its thread and the time closing
/// the file took.
fn recorded(
    recorder: &Recorder<'_>,
    experiment: &Experiment,
    solver: &SolverEntry,
) -> [Duration; 3] {
    let started = Instant::now();
    let recording = recorder
        .open(Seed(0), &|warning| panic!("{warning}"))
        .expect("the temporary folder is writable");
    let mut observer = recording.solver(solver.name());
    let mut timed = Timed(&mut observer, Duration::ZERO);
    let done = rollout(&experiment.cell, solver, Seed(0), &mut timed);
    let logging = timed.1;
    let closing = Instant::now();
    recording.close(&|warning| panic!("{warning}"));
    done.expect("bilqr applies");
    [started.elapsed(), logging, closing.elapsed()]
}

/// CPU time of the whole process (every thread), from `/proc/self/stat` in clock ticks of 10 ms;
/// `None` where that file does not exist.
fn process_cpu() -> Option<Duration> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name, which is in parentheses: utime and stime are 12th and 13th.
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks: u64 = fields.get(11)?.parse::<u64>().ok()? + fields.get(12)?.parse::<u64>().ok()?;
    Some(Duration::from_millis(ticks * 10))
}

fn median(mut times: Vec<Duration>) -> Duration {
    times.sort();
    times[times.len() / 2]
}

fn recording_overhead(c: &mut Criterion) {
    let registry = Registry::builtin();
    let experiment = Experiment::from_toml(EXPERIMENT, &registry).expect("the Table I file loads");
    let bilqr = registry.get("bilqr").expect("bilqr is registered");
    let options = RecordOptions {
        dir: std::env::temp_dir().join(format!("miac-bench-recording-{}", std::process::id())),
        seeds: None,
    };
    let recorder = Recorder::new(&experiment, &options);
    let plain = || {
        rollout(&experiment.cell, bilqr, Seed(0), &mut NoObserver).expect("bilqr applies");
    };
    let mut group = c.benchmark_group("rollout aircraft-full bilqr T=30");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(20));
    group.bench_function("without recording", |b| b.iter(plain));
    group.bench_function("with recording", |b| {
        b.iter(|| recorded(&recorder, &experiment, bilqr))
    });
    // The fixed cost of a recording (file, writer threads, footer) without any rows.
    group.bench_function("open and close only", |b| {
        b.iter(|| {
            recorder
                .open(Seed(0), &|warning| panic!("{warning}"))
                .expect("the temporary folder is writable")
                .close(&|warning| panic!("{warning}"))
        })
    });
    group.finish();

    // The machine is shared, so the two kinds are also timed in alternation, where a change of
    // load touches both alike.
    let (mut without, mut with) = (Vec::new(), Vec::new());
    let (mut logging, mut closing) = (Vec::new(), Vec::new());
    let mut cpu = [Some(Duration::ZERO); 2];
    let mut add_cpu = |kind: usize, before: Option<Duration>| {
        cpu[kind] = cpu[kind]
            .zip(before.zip(process_cpu()))
            .map(|(sum, (a, b))| sum + (b - a));
    };
    for _ in 0..PAIRS {
        let (started, before) = (Instant::now(), process_cpu());
        plain();
        without.push(started.elapsed());
        add_cpu(0, before);
        let before = process_cpu();
        let [wall, log, close] = recorded(&recorder, &experiment, bilqr);
        add_cpu(1, before);
        with.push(wall);
        logging.push(log);
        closing.push(close);
    }
    let (without, with) = (median(without), median(with));
    let percent = |with: Duration, without: Duration| {
        100.0 * (with.as_secs_f64() / without.as_secs_f64() - 1.0)
    };
    println!(
        "paired medians over {PAIRS} rollouts: {without:.1?} without, {with:.1?} with recording \
         ({:+.1}%); logging on the rollout's thread {:.1?}, closing the file {:.1?}",
        percent(with, without),
        median(logging),
        median(closing),
    );
    if let [Some(without), Some(with)] = cpu {
        println!(
            "CPU time of all threads over the {PAIRS} pairs: {without:.2?} without, {with:.2?} with \
             recording ({:+.1}%)",
            percent(with, without)
        );
    }
    let _ = std::fs::remove_dir_all(&options.dir);
}

criterion_group!(benches, recording_overhead);
criterion_main!(benches);
