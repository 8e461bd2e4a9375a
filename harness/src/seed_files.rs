//! Per-seed result files, so that an interrupted `miac reproduce` resumes (docs/spec.md §5: a seed's
//! result depends only on the cell, the solver and the seed). A file is trusted only if its
//! schema, its fingerprint (configuration and program) and the checksum of its score all match.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use serde::{Deserialize, Serialize};

use crate::experiment::Experiment;
use crate::fs::{WriteError, remove_stale_temporaries, write_atomic};
use crate::run::SeedStore;
use crate::score::SeedScore;
use crate::streams::{Seed, fnv1a64};

/// Bumped whenever the layout of a per-seed file or of `SeedScore` changes.
pub const SCHEMA: u32 = 1;

/// What fixes a cell's per-seed results: the experiment's settings (not its name, seed count or
/// list of solvers, which change nobody's numbers) and the program that computes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fingerprint(u64);

/// Defined with the run options that carry it; fingerprints read it here.
pub use crate::run::ProgramId;

impl Fingerprint {
    pub fn of(experiment: &Experiment, program: ProgramId) -> Self {
        let cell = &experiment.cell;
        // Debug output of the parsed settings, not the file's text: comments, key order and
        // spelling of numbers do not matter, every value that reaches the rollout does.
        let description = format!(
            "schema {SCHEMA}\nprogram {:016x}\n{:?} {:?} {:?}\n{:?}\n{:?}\n{:?}\n\
             steps {}\njumps {:?}\nstreams {:?}",
            program.0,
            experiment.domain,
            experiment.observability,
            cell.task,
            cell.plant.spec(),
            cell.cost,
            cell.settings,
            cell.steps,
            cell.parameter_jumps,
            cell.streams.name(),
        );
        Self(fnv1a64(description.as_bytes()))
    }

    /// Its 16 hex digits, as per-seed files name it.
    pub fn hex(self) -> String {
        format!("{:016x}", self.0)
    }
}

/// One seed of one solver on disk.
#[derive(Serialize, Deserialize)]
struct SeedFile<S> {
    schema: u32,
    fingerprint: String,
    solver: String,
    seed: Seed,
    /// FNV-1a 64 of the compact JSON of `score`, in hex.
    checksum: String,
    score: S,
}

fn checksum(score: &SeedScore) -> io::Result<String> {
    let compact = serde_json::to_string(score).map_err(io::Error::other)?;
    Ok(format!("{:016x}", fnv1a64(compact.as_bytes())))
}

/// `<cell folder>/seeds/<solver>/<seed>.json`, written atomically as each seed finishes.
pub struct SeedFiles {
    dir: PathBuf,
    fingerprint: Fingerprint,
    resumed: AtomicUsize,
    stale: AtomicUsize,
    corrupt: AtomicUsize,
}

/// What a run found in its per-seed files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StoreCounts {
    pub resumed: usize,
    /// Files of another configuration, program or schema.
    pub stale: usize,
    /// Files that did not parse, or whose checksum, solver or seed did not match.
    pub corrupt: usize,
}

impl StoreCounts {
    /// Both counts, added up.
    pub fn add(self, other: Self) -> Self {
        Self {
            resumed: self.resumed + other.resumed,
            stale: self.stale + other.stale,
            corrupt: self.corrupt + other.corrupt,
        }
    }
}

impl SeedFiles {
    /// Removes the temporary files an interrupted run left in `cell_dir/seeds/*/`: those of
    /// writers that are not `live`.
    pub fn open(
        cell_dir: &Path,
        fingerprint: Fingerprint,
        live: &dyn Fn(&str) -> bool,
    ) -> Result<Self, WriteError> {
        let dir = cell_dir.join("seeds");
        if let Ok(entries) = fs::read_dir(&dir) {
            for entry in entries.flatten() {
                remove_stale_temporaries(&entry.path(), live)?;
            }
        }
        Ok(Self {
            dir,
            fingerprint,
            resumed: AtomicUsize::new(0),
            stale: AtomicUsize::new(0),
            corrupt: AtomicUsize::new(0),
        })
    }

    pub fn counts(&self) -> StoreCounts {
        StoreCounts {
            resumed: self.resumed.load(Ordering::Relaxed),
            stale: self.stale.load(Ordering::Relaxed),
            corrupt: self.corrupt.load(Ordering::Relaxed),
        }
    }

    fn path(&self, solver: &str, seed: Seed) -> PathBuf {
        self.dir.join(solver).join(format!("{seed}.json"))
    }

    fn read(&self, solver: &str, seed: Seed) -> Result<Option<SeedScore>, Rejected> {
        let text = match fs::read_to_string(self.path(solver, seed)) {
            Ok(text) => text,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(Rejected::Damaged(format!("cannot be read ({e})"))),
        };
        let file: SeedFile<SeedScore> = serde_json::from_str(&text).map_err(|e| {
            Rejected::Damaged(match text.trim().is_empty() {
                true => "is empty".to_owned(),
                false if e.is_eof() => "is truncated".to_owned(),
                false => format!("is not a per-seed file ({e})"),
            })
        })?;
        if file.schema != SCHEMA || file.fingerprint != self.fingerprint.hex() {
            return Err(Rejected::Stale);
        }
        if file.solver != solver || file.seed != seed || file.score.seed != seed {
            return Err(Rejected::Damaged(format!(
                "holds {} seed {} where {solver} seed {seed} belongs",
                file.solver, file.score.seed
            )));
        }
        match checksum(&file.score).is_ok_and(|sum| sum == file.checksum) {
            true => Ok(Some(file.score)),
            false => Err(Rejected::Damaged("does not match its checksum".to_owned())),
        }
    }
}

/// Why a per-seed file is not taken.
enum Rejected {
    /// Another configuration, program or schema wrote it: expected after any change, counted.
    Stale,
    /// It is damaged (truncated, not JSON, empty, altered): counted and said in a warning.
    Damaged(String),
}

impl SeedStore for SeedFiles {
    fn load(&self, solver: &str, seed: Seed) -> Option<SeedScore> {
        let counter = match self.read(solver, seed) {
            Ok(None) => return None,
            Ok(Some(score)) => {
                self.resumed.fetch_add(1, Ordering::Relaxed);
                return Some(score);
            }
            Err(Rejected::Stale) => &self.stale,
            Err(Rejected::Damaged(why)) => {
                eprintln!(
                    "warning: {} {why}; its seed runs again",
                    self.path(solver, seed).display()
                );
                &self.corrupt
            }
        };
        counter.fetch_add(1, Ordering::Relaxed);
        None
    }

    fn save(&self, solver: &str, seed: Seed, score: &SeedScore) -> Result<(), WriteError> {
        let path = self.path(solver, seed);
        let written = (|| {
            fs::create_dir_all(path.parent().unwrap_or(&self.dir))?;
            let file = SeedFile {
                schema: SCHEMA,
                fingerprint: self.fingerprint.hex(),
                solver: solver.to_owned(),
                seed,
                checksum: checksum(score)?,
                score,
            };
            // Compact: the step-by-step traces make pretty files ten times longer.
            let text = serde_json::to_string(&file).map_err(io::Error::other)? + "\n";
            write_atomic(&path, text.as_bytes())
        })();
        written.map_err(|source| WriteError { path, source })
    }
}
