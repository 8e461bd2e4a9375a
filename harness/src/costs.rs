//! The measured cost of one seed of each cell, for the shards' split (`shards::expected_cost`): per
//! (cell, solver), the mean planning seconds of a seed as a reproduction's `timings.json` records
//! them (the mean, not the median: a shard's work is a sum of seeds, whose expectation is the
//! mean; seeds' times are skewed, the median of the aircraft's partially observed cell is 12%
//! below its mean), shipped as `harness/experiments/costs.toml` (compiled in, so that every shard of
//! one build splits alike) and refreshed by `miac costs`. A cell or solver the table lacks (a new
//! cell, a sweep's point) is estimated from its size, its steps times the square of the belief's
//! length, at the solver's median measured seconds per unit of size.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::experiment::Experiment;

/// The measured cells, by name.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CostTable {
    #[serde(default)]
    pub cells: BTreeMap<String, MeasuredCell>,
}

/// One cell as it was measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeasuredCell {
    /// Its [`size`], for the rate at which a cell without an entry is estimated.
    pub size: f64,
    /// Mean planning seconds of a seed, by solver.
    pub seconds: BTreeMap<String, f64>,
}

/// A cell's expected seconds per seed and the solvers of it the table has no entry for.
#[derive(Debug, Clone, PartialEq)]
pub struct CellCost {
    pub seconds: f64,
    pub estimated: Vec<String>,
}

#[derive(Debug, Error)]
pub enum CostsError {
    #[error("cannot read {path}: {source}")]
    Read { path: PathBuf, source: io::Error },
    #[error("{path}: not a timings.json of this version of miac: {source}")]
    Parse {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("{path}: not a table of measured costs: {source}")]
    Table {
        path: PathBuf,
        source: toml::de::Error,
    },
    #[error(
        "{path}: planning times of {found} seeds, not {expected}; give `miac costs` the --seeds \
         the run used"
    )]
    Seeds {
        path: PathBuf,
        found: usize,
        expected: u32,
    },
}

/// The header of the table's file.
const HEADER: &str = "\
# Measured cost of a seed of each cell, for the shards' split (harness/src/costs.rs): per solver,
# the mean planning seconds of a seed in the cell's timings.json. Refreshed by
# `miac costs --results RESULTS --seeds N [--suite] --write` after
# `miac reproduce --seeds N [--suite] --out RESULTS`;
# compiled in, so a new table takes a rebuild. A cell or solver without an entry is estimated
# from its size (steps times the square of the belief's length) at the solver's median measured
# seconds per unit of size.
";

impl CostTable {
    /// The table this build ships, `harness/experiments/costs.toml`.
    pub fn shipped() -> &'static CostTable {
        static SHIPPED: OnceLock<CostTable> = OnceLock::new();
        SHIPPED.get_or_init(|| {
            // A unit test parses the file: a build whose table does not parse fails its tests.
            toml::from_str(include_str!("../experiments/costs.toml")).unwrap_or_default()
        })
    }

    /// The table in `path` (a `costs.toml`), empty where there is no such file.
    pub fn read(path: &Path) -> Result<Self, CostsError> {
        match std::fs::read_to_string(path) {
            Ok(text) => toml::from_str(&text).map_err(|source| CostsError::Table {
                path: path.to_owned(),
                source,
            }),
            Err(error) if error.kind() == io::ErrorKind::NotFound => Ok(Self::default()),
            Err(source) => Err(CostsError::Read {
                path: path.to_owned(),
                source,
            }),
        }
    }

    /// The table of `experiments` as measured in `results/<name>/timings.json`, with the
    /// measured planning seconds of every seed (`None` where a seed has no time: a failed seed,
    /// one resumed from its per-seed file), summed over the solvers of its cell.
    pub fn measure(
        results: &Path,
        experiments: &[Experiment],
    ) -> Result<(Self, Vec<Vec<f64>>), CostsError> {
        #[derive(Deserialize)]
        struct Timings {
            solvers: Vec<SolverTimes>,
        }
        #[derive(Deserialize)]
        struct SolverTimes {
            solver: String,
            planning_seconds_per_seed: Vec<Option<f64>>,
        }
        let mut table = CostTable::default();
        let mut per_seed = Vec::with_capacity(experiments.len());
        for experiment in experiments {
            let path = results.join(&experiment.name).join("timings.json");
            let text = std::fs::read_to_string(&path).map_err(|source| CostsError::Read {
                path: path.clone(),
                source,
            })?;
            let timings: Timings =
                serde_json::from_str(&text).map_err(|source| CostsError::Parse {
                    path: path.clone(),
                    source,
                })?;
            let mut seeds = vec![0.0; experiment.seeds as usize];
            let mut seconds = BTreeMap::new();
            for solver in timings.solvers {
                let times = &solver.planning_seconds_per_seed;
                if times.len() != seeds.len() {
                    return Err(CostsError::Seeds {
                        path,
                        found: times.len(),
                        expected: experiment.seeds,
                    });
                }
                for (total, time) in seeds.iter_mut().zip(times) {
                    *total += time.unwrap_or(0.0);
                }
                let measured: Vec<f64> = times.iter().flatten().copied().collect();
                if !measured.is_empty() {
                    let mean = measured.iter().sum::<f64>() / measured.len() as f64;
                    seconds.insert(solver.solver, mean);
                }
            }
            // A solver of the cell that did not run does not apply to it: it costs nothing.
            for solver in &experiment.solvers {
                seconds.entry(solver.clone()).or_insert(0.0);
            }
            table.cells.insert(
                experiment.name.clone(),
                MeasuredCell {
                    size: size(experiment),
                    seconds,
                },
            );
            per_seed.push(seeds);
        }
        Ok((table, per_seed))
    }

    /// The table as the text of `costs.toml`, each time to 3 significant digits.
    pub fn to_toml(&self) -> String {
        let mut out = HEADER.to_owned();
        for (name, cell) in &self.cells {
            let _ = write!(
                out,
                "\n[cells.{name}]\nsize = {:.3e}\nseconds = {{ ",
                cell.size
            );
            let entries: Vec<String> = cell
                .seconds
                .iter()
                .map(|(solver, seconds)| format!("{:?} = {:.3e}", solver, seconds))
                .collect();
            let _ = writeln!(out, "{} }}", entries.join(", "));
        }
        out
    }

    /// The expected seconds of one seed of `experiment`: the sum over its solvers of their
    /// measured means, each missing one estimated from the cell's size.
    pub fn cell_cost(&self, experiment: &Experiment) -> CellCost {
        let cell = self.cells.get(&experiment.name);
        let mut cost = CellCost {
            seconds: 0.0,
            estimated: Vec::new(),
        };
        for solver in &experiment.solvers {
            match cell.and_then(|c| c.seconds.get(solver)) {
                Some(seconds) => cost.seconds += seconds,
                None => {
                    cost.seconds += self.seconds_per_size(solver) * size(experiment);
                    cost.estimated.push(solver.clone());
                }
            }
        }
        cost
    }

    /// The median over the table's cells of `solver`'s seconds per unit of [`size`]; over every
    /// solver where none has measured `solver`; a microsecond where the table is empty.
    fn seconds_per_size(&self, solver: &str) -> f64 {
        let rates = |only: Option<&str>| {
            let mut rates: Vec<f64> = self
                .cells
                .values()
                .flat_map(|cell| {
                    cell.seconds
                        .iter()
                        .map(move |(name, s)| (name, s / cell.size))
                })
                .filter(|(name, _)| only.is_none_or(|only| only == name.as_str()))
                .map(|(_, rate)| rate)
                .collect();
            rates.sort_by(f64::total_cmp);
            median(&rates)
        };
        rates(Some(solver)).or_else(|| rates(None)).unwrap_or(1e-6)
    }
}

/// The size of one seed of `experiment` for one solver: its steps times the square of the
/// belief's length `n + n(n+1)/2`, the size of the planners' and the filter's matrices.
pub fn size(experiment: &Experiment) -> f64 {
    let n = experiment.cell.plant.spec().dims.n() as f64;
    let belief = n + n * (n + 1.0) / 2.0;
    experiment.cell.steps as f64 * belief * belief
}

fn median(sorted: &[f64]) -> Option<f64> {
    let mid = sorted.len() / 2;
    match sorted.len() {
        0 => None,
        len if len % 2 == 1 => Some(sorted[mid]),
        _ => Some((sorted[mid - 1] + sorted[mid]) / 2.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registry::Registry;

    fn cartpole(name: &str, solvers: &[&str]) -> Experiment {
        let registry = Registry::builtin();
        let text = include_str!("../experiments/table1/cartpole-full.toml");
        let mut experiment = Experiment::from_toml(text, &registry).unwrap();
        experiment.name = name.to_owned();
        experiment
            .set_solvers(solvers.iter().map(|s| s.to_string()).collect(), &registry)
            .unwrap();
        experiment
    }

    #[test]
    fn the_shipped_table_parses_and_measures_every_cell_of_the_reproduction() {
        let table = CostTable::read(Path::new("experiments/costs.toml")).unwrap();
        assert_eq!(&table, CostTable::shipped());
        let registry = Registry::builtin();
        let sets = [crate::paper::CellSet::Paper, crate::paper::CellSet::Suite];
        let cells = sets.into_iter().flat_map(|set| {
            crate::paper::load_cells(Path::new("experiments"), set, &registry, None).unwrap()
        });
        for (_, experiment) in cells {
            // Both reproductions' cells are measured.
            assert!(
                table.cells.contains_key(&experiment.name),
                "{}",
                experiment.name
            );
            let cost = table.cell_cost(&experiment);
            assert!(cost.seconds > 0.0, "{}", experiment.name);
            // A cell the table has is measured whole, its solvers that do not apply at 0 s; a
            // cell added since the table was refreshed is estimated.
            if table.cells.contains_key(&experiment.name) {
                assert_eq!(cost.estimated, Vec::<String>::new(), "{}", experiment.name);
            }
        }
    }

    #[test]
    fn a_missing_table_reads_as_empty_and_a_malformed_one_is_an_error() {
        let folder = std::env::temp_dir().join(format!("miac-costs-read-{}", std::process::id()));
        std::fs::create_dir_all(&folder).unwrap();
        let path = folder.join("costs.toml");
        assert_eq!(CostTable::read(&path).unwrap(), CostTable::default());
        std::fs::write(&path, "[cells.x]\nsize = \"big\"\n").unwrap();
        let error = CostTable::read(&path).unwrap_err();
        assert!(matches!(error, CostsError::Table { .. }), "{error}");
        std::fs::remove_dir_all(&folder).unwrap();
    }

    #[test]
    fn measured_solvers_count_as_measured_and_the_others_at_their_solvers_rate() {
        let measured = cartpole("measured", &["bilqr", "random+ekf"]);
        let mut table = CostTable::default();
        let seconds = BTreeMap::from([("bilqr".to_owned(), 2.0), ("random+ekf".to_owned(), 0.5)]);
        table.cells.insert(
            "measured".into(),
            MeasuredCell {
                size: size(&measured),
                seconds,
            },
        );
        let cost = table.cell_cost(&measured);
        assert_eq!((cost.seconds, cost.estimated.len()), (2.5, 0));
        // Another cell of the same size: each solver at its own measured rate.
        let other = cartpole("other", &["bilqr", "random+ekf"]);
        let cost = table.cell_cost(&other);
        assert_eq!(cost.seconds, 2.5);
        assert_eq!(cost.estimated, ["bilqr", "random+ekf"]);
        // A solver measured nowhere: the median rate of all of them, (2 + 0.5) / 2 per size.
        let unmeasured = cartpole("measured", &["bilqr", "mpc+ekf"]);
        let cost = table.cell_cost(&unmeasured);
        assert_eq!(
            (cost.seconds, cost.estimated.clone()),
            (2.0 + 1.25, vec!["mpc+ekf".into()])
        );
        // The text round-trips to within its 3 digits.
        let again: CostTable = toml::from_str(&table.to_toml()).unwrap();
        assert_eq!(again.cell_cost(&measured).seconds, 2.5);
    }
}
