//! The cells of the paper's Tables I and II, the cart-pole upright and aircraft trim blocks and the
//! time-varying run (docs/spec.md §5), and of the benchmark suite: which experiment file each is and where its numbers go, and
//! one cell's results as the tables and plots read them.

use std::path::Path;

use crate::experiment::{Experiment, LoadError, load_experiment};
use crate::registry::Registry;
use crate::run::CellResults;
use crate::seed_files::StoreCounts;

/// Where a cell's numbers go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Table I, informative input design (SysID).
    TableOne,
    /// Table II, MIAC.
    TableTwo,
    /// The time-varying run of docs/spec.md §5.
    TimeVarying,
}

/// The suite's experiment files, relative to the experiments folder: per plant SysID then MIAC,
/// full then partial.
pub const SUITE_CELLS: [(&str, Role); 16] = [
    ("suite/sysid-mass-spring-damper-full.toml", Role::TableOne),
    (
        "suite/sysid-mass-spring-damper-partial.toml",
        Role::TableOne,
    ),
    ("suite/sysid-quadrotor-full.toml", Role::TableOne),
    ("suite/sysid-quadrotor-partial.toml", Role::TableOne),
    ("suite/sysid-two-link-arm-full.toml", Role::TableOne),
    ("suite/sysid-two-link-arm-partial.toml", Role::TableOne),
    ("suite/sysid-diff-drive-full.toml", Role::TableOne),
    ("suite/sysid-diff-drive-partial.toml", Role::TableOne),
    ("suite/miac-mass-spring-damper-full.toml", Role::TableTwo),
    ("suite/miac-mass-spring-damper-partial.toml", Role::TableTwo),
    ("suite/miac-quadrotor-full.toml", Role::TableTwo),
    ("suite/miac-quadrotor-partial.toml", Role::TableTwo),
    ("suite/miac-two-link-arm-full.toml", Role::TableTwo),
    ("suite/miac-two-link-arm-partial.toml", Role::TableTwo),
    ("suite/miac-diff-drive-full.toml", Role::TableTwo),
    ("suite/miac-diff-drive-partial.toml", Role::TableTwo),
];

/// The experiment files, relative to the experiments folder, in the tables' order.
pub const CELLS: [(&str, Role); 11] = [
    ("table1/cartpole-full.toml", Role::TableOne),
    ("table1/cartpole-partial.toml", Role::TableOne),
    ("table1/aircraft-full.toml", Role::TableOne),
    ("table1/aircraft-partial.toml", Role::TableOne),
    ("table2/cartpole-full.toml", Role::TableTwo),
    ("table2/cartpole-partial.toml", Role::TableTwo),
    ("table2/aircraft-full.toml", Role::TableTwo),
    ("table2/aircraft-partial.toml", Role::TableTwo),
    ("table2/cartpole-upright-full.toml", Role::TableTwo),
    ("table2/aircraft-trim-full.toml", Role::TableTwo),
    ("time-varying.toml", Role::TimeVarying),
];

/// Which cells a reproduction runs: the paper's ([`CELLS`]) or the benchmark suite's
/// ([`SUITE_CELLS`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellSet {
    Paper,
    Suite,
}

impl CellSet {
    /// The experiment files and roles of this set, in the tables' order.
    pub fn files(self) -> &'static [(&'static str, Role)] {
        match self {
            CellSet::Paper => &CELLS,
            CellSet::Suite => &SUITE_CELLS,
        }
    }
}

/// The suite's cells if `suite` (the CLI's `--suite`), else the paper's.
pub fn cell_set(suite: bool) -> CellSet {
    if suite {
        CellSet::Suite
    } else {
        CellSet::Paper
    }
}

/// Every cell of `set`, loaded from `experiments`.
pub fn load_cells(
    experiments: &Path,
    set: CellSet,
    registry: &Registry,
    seeds: Option<u32>,
) -> Result<Vec<(Role, Experiment)>, LoadError> {
    set.files()
        .iter()
        .map(|(file, role)| {
            Ok((
                *role,
                load_experiment(&experiments.join(file), registry, seeds)?,
            ))
        })
        .collect()
}

/// One cell of a reproduction: where its numbers go, its results and what its per-seed files held.
pub struct ReproducedCell {
    pub role: Role,
    pub cell: CellResults,
    pub store: StoreCounts,
}
