//! Per-step trajectories of a run (`--trajectories`): for every solver and seed, each time step's
//! true state and parameters, observation, input, belief mean and the variances of θ, as one tidy
//! CSV, `trajectories.csv`, beside `seeds.csv` (a row per solver, seed and time; a column per
//! quantity, named after the plant's keys). Each rollout's rows are kept in a per-seed file as it
//! ends, under the cell's fingerprint, and the table is joined from them in (solver, seed) order
//! once every one is there: so it is the same bytes whatever the thread count, and a resumed run
//! reruns only the seeds whose rows an earlier run did not keep.
//!
//! Row `t = 0` is the start (the true initial state and the prior; no input or observation yet);
//! row `t ≥ 1` holds the input applied at `t − 1`, then the true state and the observation at `t`
//! and the belief after its update.

use std::fmt::Write as _;
use std::io;
use std::path::{Path, PathBuf};

use nalgebra::DVector;

use crate::experiment::Experiment;
use crate::fs::write_atomic;
use crate::registry::NotApplicable;
use crate::rollout::{Rollout, RolloutObserver, StepRecord};
use crate::run::{Interest, ObserveRuns, RunObserver, SeedObserver, Warn};
use crate::seed_files::{Fingerprint, ProgramId};
use crate::streams::Seed;
use solvers::{Belief, Plan};

/// The table's file name in a cell's folder.
pub const TABLE: &str = "trajectories.csv";

/// Writes the trajectories of every run it observes into the run's cell folder.
pub struct Trajectories {
    root: PathBuf,
    /// Whether each experiment's folder is `root/<name>/` (`reproduce`, `sweep`) or `root`
    /// itself (`run`).
    per_cell: bool,
    program: ProgramId,
}

impl Trajectories {
    /// Into `out` itself, the folder of `miac run`'s one cell.
    pub fn in_folder(out: &Path) -> io::Result<Self> {
        Self::new(out, false)
    }

    /// Into `out/<name>/` for each cell, as `miac reproduce` and `miac sweep` lay them out.
    pub fn per_cell(out: &Path) -> io::Result<Self> {
        Self::new(out, true)
    }

    fn new(root: &Path, per_cell: bool) -> io::Result<Self> {
        Ok(Self {
            root: root.to_owned(),
            per_cell,
            program: ProgramId::of_running_executable()?,
        })
    }
}

impl ObserveRuns for Trajectories {
    fn observing(&self, experiment: &Experiment, run: &mut dyn FnMut(Option<&dyn RunObserver>)) {
        let dir = match self.per_cell {
            true => self.root.join(&experiment.name),
            false => self.root.clone(),
        };
        let cell = CellTrajectories {
            rows: dir
                .join("trajectories")
                .join(Fingerprint::of(experiment, self.program).hex()),
            dir,
            experiment,
        };
        run(Some(&cell));
        if let Err(e) = cell.write_table() {
            eprintln!(
                "warning: cannot write {}: {e}",
                cell.dir.join(TABLE).display()
            );
        }
    }
}

/// The trajectories of one cell: per-seed rows under `rows`, the table in `dir`.
struct CellTrajectories<'a> {
    dir: PathBuf,
    rows: PathBuf,
    experiment: &'a Experiment,
}

impl CellTrajectories<'_> {
    fn rows_of(&self, solver: &str, seed: Seed) -> PathBuf {
        self.rows.join(solver).join(format!("{seed}.csv"))
    }

    /// The header, then every solver's rows on every seed; nothing (yet) while some are missing,
    /// as in a shard of the cell.
    fn write_table(&self) -> io::Result<()> {
        let mut table = header(self.experiment);
        for solver in &self.experiment.solvers {
            for seed in (0..self.experiment.seeds).map(Seed) {
                match std::fs::read_to_string(self.rows_of(solver, seed)) {
                    Ok(rows) => table += &rows,
                    Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
                    Err(e) => return Err(e),
                }
            }
        }
        write_atomic(&self.dir.join(TABLE), table.as_bytes())
    }
}

impl RunObserver for CellTrajectories<'_> {
    /// A seed whose every solver's rows an earlier run kept needs no rerun.
    fn interest(&self, seed: Seed) -> Interest {
        let kept = |solver: &String| self.rows_of(solver, seed).is_file();
        match self.experiment.solvers.iter().all(kept) {
            true => Interest::Observed,
            false => Interest::Wanted,
        }
    }

    fn open(&self, seed: Seed, _warn: &Warn<'_>) -> Option<Box<dyn SeedObserver + '_>> {
        Some(Box::new(SeedTrajectories { cell: self, seed }))
    }
}

struct SeedTrajectories<'a> {
    cell: &'a CellTrajectories<'a>,
    seed: Seed,
}

impl SeedObserver for SeedTrajectories<'_> {
    fn solver(&self, name: &str) -> Box<dyn RolloutObserver + '_> {
        Box::new(RolloutRows {
            path: self.cell.rows_of(name, self.seed),
            prefix: format!("{},{}", csv_field(name), self.seed),
            blank_step: blank_step(self.cell.experiment),
            rows: String::new(),
        })
    }

    fn close(self: Box<Self>, _warn: &Warn<'_>) {}
}

/// One rollout's rows, kept in its per-seed file when it ends.
struct RolloutRows {
    path: PathBuf,
    /// `solver,seed`.
    prefix: String,
    /// The empty input and observation columns of row 0.
    blank_step: String,
    rows: String,
}

impl RolloutObserver for RolloutRows {
    fn on_start(&mut self, state: &DVector<f64>, theta: &DVector<f64>, belief: &Belief) {
        let _ = write!(self.rows, "{},0{}", self.prefix, self.blank_step);
        self.push_state_and_belief(state, theta, belief);
    }

    fn on_step(&mut self, record: &StepRecord, belief: &Belief, _plan: &Plan) {
        let _ = write!(self.rows, "{},{}", self.prefix, record.t + 1);
        push_values(&mut self.rows, &record.action);
        push_values(&mut self.rows, &record.observation);
        self.push_state_and_belief(&record.state, &record.theta, belief);
    }

    /// A solver that does not apply to the cell keeps an empty file: its rows are complete.
    fn on_end(&mut self, _outcome: &Result<Rollout, NotApplicable>) {
        let written = std::fs::create_dir_all(self.path.parent().unwrap_or(Path::new(".")))
            .and_then(|()| write_atomic(&self.path, self.rows.as_bytes()));
        if let Err(e) = written {
            eprintln!("warning: cannot write {}: {e}", self.path.display());
        }
    }
}

impl RolloutRows {
    /// The true state and parameters, the belief mean and `diag(Σθθ)`, and the row's end.
    fn push_state_and_belief(
        &mut self,
        state: &DVector<f64>,
        theta: &DVector<f64>,
        belief: &Belief,
    ) {
        push_values(&mut self.rows, state);
        push_values(&mut self.rows, theta);
        push_values(&mut self.rows, &belief.mean);
        let nx = state.len();
        let variances: Vec<f64> = (nx..nx + theta.len()).map(|i| belief.cov[(i, i)]).collect();
        push_values(&mut self.rows, &variances);
        self.rows.push('\n');
    }
}

/// `,v` for each value, in Rust's shortest round-trip form (`NaN`, `inf` for non-finite ones).
fn push_values<'v>(row: &mut String, values: impl IntoIterator<Item = &'v f64>) {
    for v in values {
        let _ = write!(row, ",{v}");
    }
}

/// The columns: `solver`, `seed`, `t`, then `action.<a>`, `observation.<i>`, `state.<x>`,
/// `theta.<θ>`, `mean.<x or θ>` and `variance.<θ>`, with the plant's keys.
fn header(experiment: &Experiment) -> String {
    let plant = &experiment.cell.plant;
    let names = plant.describe();
    let keys = |quantities: &[domains::Quantity]| -> Vec<String> {
        quantities.iter().map(|q| q.key.clone()).collect()
    };
    let (states, parameters) = (keys(&names.states), keys(&names.parameters));
    let observations: Vec<String> = (0..plant.spec().dims.ny).map(|i| i.to_string()).collect();
    let mut columns = vec!["solver".to_owned(), "seed".to_owned(), "t".to_owned()];
    let mut group = |prefix: &str, keys: &[String]| {
        columns.extend(keys.iter().map(|k| format!("{prefix}.{k}")));
    };
    group("action", &keys(&names.inputs));
    group("observation", &observations);
    group("state", &states);
    group("theta", &parameters);
    group("mean", &states);
    group("mean", &parameters);
    group("variance", &parameters);
    columns.join(",") + "\n"
}

/// Row 0's empty input and observation columns.
fn blank_step(experiment: &Experiment) -> String {
    let dims = experiment.cell.plant.spec().dims;
    ",".repeat(dims.na + dims.ny)
}

/// A solver's name as a CSV field: quoted if it holds a comma or a quote.
fn csv_field(text: &str) -> String {
    match text.contains([',', '"', '\n']) {
        true => format!("\"{}\"", text.replace('"', "\"\"")),
        false => text.to_owned(),
    }
}
