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

/// `$files`, the experiment files of a set relative to the experiments folder with where each
/// cell's numbers go, and `$texts`, the same files' texts compiled in (in the same order), for
/// front ends without the experiments folder (the Python package's environments): one list, so
/// the two cannot drift apart.
macro_rules! cell_files {
    ($(#[$doc:meta])* $files:ident, $texts:ident: [$($file:literal => $role:ident,)*]) => {
        $(#[$doc])*
        pub const $files: &[(&str, Role)] = &[$(($file, Role::$role)),*];
        #[doc = concat!("The texts of [`", stringify!($files), "`], in its order.")]
        pub const $texts: &[&str] = &[$(include_str!(concat!("../../experiments/", $file))),*];
    };
}

cell_files! {
    /// The suite's experiment files, relative to the experiments folder: per plant SysID then
    /// MIAC, full then partial.
    SUITE_CELLS, SUITE_CELL_TEXTS: [
        "suite/sysid-mass-spring-damper-full.toml" => TableOne,
        "suite/sysid-mass-spring-damper-partial.toml" => TableOne,
        "suite/sysid-quadrotor-full.toml" => TableOne,
        "suite/sysid-quadrotor-partial.toml" => TableOne,
        "suite/sysid-two-link-arm-full.toml" => TableOne,
        "suite/sysid-two-link-arm-partial.toml" => TableOne,
        "suite/sysid-diff-drive-full.toml" => TableOne,
        "suite/sysid-diff-drive-partial.toml" => TableOne,
        "suite/miac-mass-spring-damper-full.toml" => TableTwo,
        "suite/miac-mass-spring-damper-partial.toml" => TableTwo,
        "suite/miac-quadrotor-full.toml" => TableTwo,
        "suite/miac-quadrotor-partial.toml" => TableTwo,
        "suite/miac-two-link-arm-full.toml" => TableTwo,
        "suite/miac-two-link-arm-partial.toml" => TableTwo,
        "suite/miac-diff-drive-full.toml" => TableTwo,
        "suite/miac-diff-drive-partial.toml" => TableTwo,
    ]
}

cell_files! {
    /// The experiment files, relative to the experiments folder, in the tables' order.
    CELLS, CELL_TEXTS: [
        "table1/cartpole-full.toml" => TableOne,
        "table1/cartpole-partial.toml" => TableOne,
        "table1/aircraft-full.toml" => TableOne,
        "table1/aircraft-partial.toml" => TableOne,
        "table2/cartpole-full.toml" => TableTwo,
        "table2/cartpole-partial.toml" => TableTwo,
        "table2/aircraft-full.toml" => TableTwo,
        "table2/aircraft-partial.toml" => TableTwo,
        "table2/cartpole-upright-full.toml" => TableTwo,
        "table2/aircraft-trim-full.toml" => TableTwo,
        "time-varying.toml" => TimeVarying,
    ]
}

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
            CellSet::Paper => CELLS,
            CellSet::Suite => SUITE_CELLS,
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
