//! `miac._miac`, the native half of the Python package `miac`: experiments and sweeps run by the
//! harness's own functions (the files the CLI writes, byte for byte), Python planners registered
//! beside the built-in solvers, the plant and the belief as numpy, and the episode a Gymnasium
//! environment steps. The Python half (`miac/__init__.py`) shapes the results.
//!
//! The GIL: a run holds it only to poll for Ctrl-C; the harness's rayon workers run without it
//! and take it only inside a Python planner, so built-in solvers run in parallel and Python ones
//! never deadlock with the pool.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::Duration;

use harness::batch::Part;
use harness::experiment::{ConfigError, Experiment, file_name_of, load_experiment};
use harness::output;
use harness::paired::PairedComparison;
use harness::registry::Registry;
use harness::run::{
    ExperimentResults, NoObservers, NoStore, ObserveRuns, RunOptions, run_observed,
};
use harness::score::Metric;
use harness::seed_files::ProgramId;
use harness::shards::Shard;
use harness::sweep::{self, SweepOptions};
use harness::writers::{Registration, Writer};
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

mod convert;
mod env;
mod objects;
mod planner;

create_exception!(
    miac,
    MiacError,
    PyException,
    "An error of the harness: its message is the CLI's one line after `error: `."
);
create_exception!(
    miac,
    NotApplicableError,
    PyException,
    "Raised by a planner's factory: the solver does not apply to this cell (tables show –)."
);

fn miac_error(e: impl std::fmt::Display) -> PyErr {
    MiacError::new_err(e.to_string())
}

/// An experiment given as `("path", file)`, `("text", TOML)` or `("json", a dict as JSON)`.
fn load(kind: &str, value: &str, registry: &Registry, seeds: Option<u32>) -> PyResult<Experiment> {
    let text = match kind {
        "path" => return load_experiment(Path::new(value), registry, seeds).map_err(miac_error),
        "text" => value.to_owned(),
        "json" => {
            let json: serde_json::Value = serde_json::from_str(value).map_err(miac_error)?;
            let table = toml::Value::try_from(json)
                .map_err(|e| miac_error(format!("the experiment dict is no TOML table: {e}")))?;
            toml::to_string(&table).map_err(miac_error)?
        }
        _ => {
            return Err(PyValueError::new_err(format!(
                "unknown experiment kind {kind:?}"
            )));
        }
    };
    // As the CLI names the file at fault, an experiment given in memory is `experiment`.
    let in_memory = |e: ConfigError| miac_error(format!("experiment: {e}"));
    let mut experiment = Experiment::from_toml(&text, registry).map_err(in_memory)?;
    if let Some(seeds) = seeds {
        experiment.set_seeds(seeds).map_err(in_memory)?;
    }
    Ok(experiment)
}

/// Runs `work` on a thread of its own while this one, without the GIL, waits for it and checks
/// for Ctrl-C every 50 ms: on one, `cancel` is set (no further seed starts) and, once `work` has
/// returned, the `KeyboardInterrupt` is raised.
fn interruptible<T: Send>(
    py: Python<'_>,
    cancel: &AtomicBool,
    work: impl FnOnce() -> T + Send,
) -> PyResult<T> {
    std::thread::scope(|scope| {
        let (done, finished) = mpsc::channel::<()>();
        let worker = scope.spawn(move || {
            let result = work();
            let _ = done.send(());
            result
        });
        let mut interrupted = None;
        let mut finished = Some(finished);
        loop {
            let receiver = finished.take().expect("put back below");
            let (receiver, waited) = py.detach(move || {
                let waited = receiver.recv_timeout(Duration::from_millis(50));
                (receiver, waited)
            });
            finished = Some(receiver);
            if !matches!(waited, Err(RecvTimeoutError::Timeout)) {
                break;
            }
            if interrupted.is_none()
                && let Err(e) = py.check_signals()
            {
                cancel.store(true, Ordering::Relaxed);
                interrupted = Some(e);
            }
        }
        let result = match py.detach(move || worker.join()) {
            Ok(result) => result,
            Err(panic) => std::panic::resume_unwind(panic),
        };
        match interrupted {
            Some(e) => Err(e),
            None => Ok(result),
        }
    })
}

/// The results of one experiment as Python data: the per-seed rows (the JSON of `seeds.json`),
/// the summary and the paired comparisons.
fn results_to_py<'py>(
    py: Python<'py>,
    experiment: &Experiment,
    results: &ExperimentResults,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("name", &experiment.name)?;
    d.set_item("reference", &experiment.reference)?;
    d.set_item("task", file_name_of(&experiment.cell.task))?;
    let metrics = Metric::of_task(experiment.cell.task);
    d.set_item(
        "metrics",
        metrics.iter().map(|m| m.key()).collect::<Vec<_>>(),
    )?;
    d.set_item(
        "seeds_json",
        output::seeds_json(experiment, results).map_err(miac_error)?,
    )?;
    d.set_item(
        "summary_markdown",
        output::summary_markdown(experiment, results),
    )?;
    d.set_item("timing_markdown", output::timing_markdown(results))?;
    d.set_item("wall_seconds", results.wall_time.as_secs_f64())?;
    let planning = PyDict::new(py);
    for (solver, scored) in results.scored() {
        let seconds: f64 = scored
            .planning_time
            .iter()
            .flatten()
            .map(Duration::as_secs_f64)
            .sum();
        let steps: usize = scored.seeds.iter().map(|s| s.steps_completed).sum();
        planning.set_item(solver, (steps > 0).then(|| seconds / steps as f64))?;
    }
    d.set_item("planning_seconds_per_step", planning)?;
    let summary = PyList::empty(py);
    for solver in &results.solvers {
        let row = PyDict::new(py);
        row.set_item("solver", &solver.solver)?;
        match &solver.outcome {
            Ok(scored) => {
                let s = &scored.summary;
                row.set_item("applicable", true)?;
                row.set_item("seeds", s.seeds)?;
                row.set_item("failed", s.failed.len())?;
                row.set_item("diverged", s.diverged)?;
                row.set_item("repaired", s.repaired)?;
                for metric in metrics {
                    let value = s.metric(*metric);
                    row.set_item(metric.key(), value.map(|v| v.mean))?;
                    row.set_item(format!("{}_se", metric.key()), value.and_then(|v| v.se))?;
                }
                row.set_item("mean_iterations", s.mean_iterations.map(|v| v.mean))?;
            }
            Err(reason) => {
                row.set_item("applicable", false)?;
                row.set_item("reason", reason.to_string())?;
            }
        }
        summary.append(row)?;
    }
    d.set_item("summary", summary)?;
    let paired = PyList::empty(py);
    let reference = results
        .scored()
        .find(|(name, _)| *name == experiment.reference);
    if let Some((_, reference_scores)) = reference {
        for (solver, scored) in results
            .scored()
            .filter(|(name, _)| *name != experiment.reference)
        {
            for metric in metrics {
                let c = PairedComparison::of(&scored.seeds, &reference_scores.seeds, *metric);
                let row = PyDict::new(py);
                row.set_item("solver", solver)?;
                row.set_item("reference", &experiment.reference)?;
                row.set_item("metric", metric.key())?;
                row.set_item("common", c.common)?;
                row.set_item("better", c.better)?;
                row.set_item("worse", c.worse)?;
                row.set_item("p_value", c.p_value)?;
                paired.append(row)?;
            }
        }
    }
    d.set_item("paired", paired)?;
    Ok(d)
}

/// Rerun recordings of every seed into `record` (feature `record`), else none.
#[cfg(feature = "record")]
type Recordings = harness::Recordings;
#[cfg(not(feature = "record"))]
type Recordings = std::convert::Infallible;

fn recordings(record: Option<PathBuf>) -> PyResult<Option<Recordings>> {
    #[cfg(feature = "record")]
    {
        Ok(record.map(|dir| harness::Recordings::new(harness::RecordOptions { dir, seeds: None })))
    }
    #[cfg(not(feature = "record"))]
    match record {
        None => Ok(None),
        Some(_) => Err(miac_error(
            "record: this build of miac has no recordings; reinstall it with \
             MATURIN_PEP517_ARGS=\"--features record\" pip install ./python",
        )),
    }
}

fn observers(recordings: &Option<Recordings>) -> &dyn ObserveRuns {
    match recordings {
        #[cfg(feature = "record")]
        Some(recordings) => recordings,
        #[cfg(not(feature = "record"))]
        Some(never) => match *never {},
        None => &NoObservers,
    }
}

fn run_options(threads: Option<usize>, progress: bool) -> PyResult<(RunOptions, Arc<AtomicBool>)> {
    if threads == Some(0) {
        return Err(PyValueError::new_err(
            "threads: a whole number from 1 is needed",
        ));
    }
    let cancel = Arc::new(AtomicBool::new(false));
    Ok((
        RunOptions {
            threads,
            progress,
            cancel: Some(Arc::clone(&cancel)),
            ..RunOptions::default()
        },
        cancel,
    ))
}

/// Runs an experiment as `miac run` does; see `miac.run`.
#[pyfunction]
#[pyo3(signature = (kind, value, seeds=None, solvers=None, planners=None, reference=None, out=None, threads=None, progress=false, record=None))]
#[allow(clippy::too_many_arguments)]
fn run<'py>(
    py: Python<'py>,
    kind: &str,
    value: &str,
    seeds: Option<u32>,
    solvers: Option<Vec<String>>,
    planners: Option<Bound<'py, PyDict>>,
    reference: Option<String>,
    out: Option<PathBuf>,
    threads: Option<usize>,
    progress: bool,
    record: Option<PathBuf>,
) -> PyResult<Bound<'py, PyDict>> {
    let registry = planner::registry_with(planners.as_ref())?;
    let recordings = recordings(record)?;
    let mut experiment = load(kind, value, &registry, seeds)?;
    if let Some(solvers) = solvers {
        experiment
            .set_solvers(solvers, &registry)
            .map_err(miac_error)?;
    }
    if let Some(reference) = reference {
        experiment.set_reference(reference).map_err(miac_error)?;
    }
    let (options, cancel) = run_options(threads, progress)?;
    let me = Writer::this_process(format!("run {}", experiment.name), None);
    let warn = |w: &str| eprintln!("warning: {w}");
    let registration = out
        .as_ref()
        .map(|out| Registration::acquire(out, &me, &warn))
        .transpose()
        .map_err(miac_error)?;
    let results = interruptible(py, &cancel, || {
        run_observed(
            &experiment,
            &registry,
            &options,
            &NoStore,
            observers(&recordings),
        )
    })?
    .map_err(miac_error)?;
    if let Some(out) = &out {
        output::write_outputs(out, &experiment, &results).map_err(miac_error)?;
    }
    drop(registration);
    let d = results_to_py(py, &experiment, &results)?;
    d.set_item("out", out)?;
    Ok(d)
}

/// What per-seed files of a run from Python are fingerprinted with: this extension module and
/// the identity of every Python planner.
fn program_id(py: Python<'_>, identities: &[String]) -> PyResult<ProgramId> {
    let module: PathBuf = py.import("miac._miac")?.getattr("__file__")?.extract()?;
    let program = ProgramId::of_file(&module)
        .map_err(|e| miac_error(format!("cannot fingerprint {}: {e}", module.display())))?;
    Ok(program.with(identities))
}

/// Runs a sweep as `miac sweep` does; see `miac.sweep`.
#[pyfunction(name = "sweep")]
#[pyo3(signature = (file, seeds=None, planners=None, identities=Vec::new(), out=None, threads=None, shard=None, merge=false, progress=false, record=None))]
#[allow(clippy::too_many_arguments)]
fn run_sweep<'py>(
    py: Python<'py>,
    file: PathBuf,
    seeds: Option<u32>,
    planners: Option<Bound<'py, PyDict>>,
    identities: Vec<String>,
    out: Option<PathBuf>,
    threads: Option<usize>,
    shard: Option<&str>,
    merge: bool,
    progress: bool,
    record: Option<PathBuf>,
) -> PyResult<Bound<'py, PyDict>> {
    let registry = planner::registry_with(planners.as_ref())?;
    let recordings = recordings(record)?;
    let loaded = sweep::load_sweep(&file, &registry, seeds).map_err(miac_error)?;
    let (mut run, cancel) = run_options(threads, progress)?;
    run.program = Some(program_id(py, &identities)?);
    let shard = shard
        .map(str::parse::<Shard>)
        .transpose()
        .map_err(miac_error)?;
    let part = if merge {
        if shard.is_some() {
            return Err(PyValueError::new_err("shard and merge exclude each other"));
        }
        Part::Merge
    } else {
        Part::of(shard).map_err(miac_error)?
    };
    let options = SweepOptions {
        out: out.unwrap_or_else(|| PathBuf::from("results/sweeps").join(&loaded.name)),
        run,
        part,
    };
    let done = interruptible(py, &cancel, || {
        sweep::run_sweep(loaded, &options, &registry, observers(&recordings))
    })?
    .map_err(miac_error)?;
    let d = PyDict::new(py);
    d.set_item("markdown", &done.markdown)?;
    d.set_item("out", &options.out)?;
    d.set_item("wall_seconds", done.wall_time.as_secs_f64())?;
    let cells = PyList::empty(py);
    for cell in &done.cells {
        let c = results_to_py(py, &cell.cell.experiment, &cell.cell.results)?;
        c.set_item("resumed", cell.store.resumed)?;
        cells.append(c)?;
    }
    d.set_item("cells", cells)?;
    Ok(d)
}

#[pymodule]
fn _miac(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("MiacError", m.py().get_type::<MiacError>())?;
    m.add("NotApplicable", m.py().get_type::<NotApplicableError>())?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(run_sweep, m)?)?;
    m.add_class::<objects::Plant>()?;
    m.add_class::<objects::Cost>()?;
    m.add_class::<objects::Belief>()?;
    m.add_class::<objects::Plan>()?;
    m.add_class::<objects::Context>()?;
    m.add_class::<planner::BuiltinPlanner>()?;
    env::register(m)?;
    Ok(())
}
