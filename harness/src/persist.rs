//! Per-seed result files, so that an interrupted `miac reproduce` resumes (SPEC §5: a seed's
//! result depends only on the cell, the solver and the seed). A file is trusted only if its
//! schema, its fingerprint (configuration and program) and the checksum of its score all match.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use serde::{Deserialize, Serialize};

use crate::config::Experiment;
use crate::report::{WriteError, remove_stale_temporaries, write_atomic};
use crate::run::SeedStore;
use crate::score::SeedScore;
use crate::streams::{Seed, fnv1a64};

/// Bumped whenever the layout of a per-seed file or of `SeedScore` changes.
pub const SCHEMA: u32 = 1;

/// What fixes a cell's per-seed results: the experiment's settings (not its name, seed count or
/// list of solvers, which change nobody's numbers) and the program that computes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fingerprint(u64);

/// A hash of the running executable: results of another build of the code are recomputed,
/// never trusted, since the experiment file alone cannot tell a changed planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProgramId(u64);

impl ProgramId {
    pub fn of_running_executable() -> io::Result<Self> {
        let exe = std::env::current_exe()?;
        Ok(Self(fnv1a64(&fs::read(exe)?)))
    }
}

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

    fn hex(self) -> String {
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

impl SeedFiles {
    /// Removes the temporary files an interrupted run left in `cell_dir/seeds/*/`.
    pub fn open(cell_dir: &Path, fingerprint: Fingerprint) -> Result<Self, WriteError> {
        let dir = cell_dir.join("seeds");
        if let Ok(entries) = fs::read_dir(&dir) {
            for entry in entries.flatten() {
                remove_stale_temporaries(&entry.path())?;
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
            Err(_) => return Err(Rejected::Corrupt),
        };
        let file: SeedFile<SeedScore> =
            serde_json::from_str(&text).map_err(|_| Rejected::Corrupt)?;
        if file.schema != SCHEMA || file.fingerprint != self.fingerprint.hex() {
            return Err(Rejected::Stale);
        }
        let matches = file.solver == solver
            && file.seed == seed
            && file.score.seed == seed
            && checksum(&file.score).is_ok_and(|sum| sum == file.checksum);
        if matches {
            Ok(Some(file.score))
        } else {
            Err(Rejected::Corrupt)
        }
    }
}

enum Rejected {
    Stale,
    Corrupt,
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
            Err(Rejected::Corrupt) => &self.corrupt,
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

/// serde for `f64` that keeps non-finite values: JSON has no infinity or NaN (serde_json would
/// write `null`, which reads back as `None` for an `Option<f64>`), so they are written as the
/// strings `"inf"`, `"-inf"` and `"nan"`. Finite values are plain JSON numbers.
pub(crate) mod float {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    #[serde(untagged)]
    enum Float {
        Finite(f64),
        NonFinite(NonFinite),
    }

    #[derive(Serialize, Deserialize)]
    enum NonFinite {
        #[serde(rename = "inf")]
        Infinity,
        #[serde(rename = "-inf")]
        NegativeInfinity,
        #[serde(rename = "nan")]
        NaN,
    }

    impl From<f64> for Float {
        fn from(x: f64) -> Self {
            match x {
                x if x.is_finite() => Float::Finite(x),
                x if x.is_nan() => Float::NonFinite(NonFinite::NaN),
                x if x > 0.0 => Float::NonFinite(NonFinite::Infinity),
                _ => Float::NonFinite(NonFinite::NegativeInfinity),
            }
        }
    }

    impl From<Float> for f64 {
        fn from(x: Float) -> Self {
            match x {
                Float::Finite(x) => x,
                Float::NonFinite(NonFinite::Infinity) => f64::INFINITY,
                Float::NonFinite(NonFinite::NegativeInfinity) => f64::NEG_INFINITY,
                Float::NonFinite(NonFinite::NaN) => f64::NAN,
            }
        }
    }

    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        Float::from(*x).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Float::deserialize(d).map(f64::from)
    }

    pub mod option {
        use super::*;

        pub fn serialize<S: Serializer>(x: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
            x.map(Float::from).serialize(s)
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
            Option::<Float>::deserialize(d).map(|x| x.map(f64::from))
        }
    }

    pub mod vec {
        use super::*;

        pub fn serialize<S: Serializer>(x: &[f64], s: S) -> Result<S::Ok, S::Error> {
            s.collect_seq(x.iter().map(|v| Float::from(*v)))
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
            Vec::<Float>::deserialize(d).map(|x| x.into_iter().map(f64::from).collect())
        }
    }
}

#[cfg(test)]
mod tests {
    use serde::{Deserialize, Serialize};

    #[derive(Debug, Serialize, Deserialize)]
    struct Sample {
        #[serde(with = "super::float")]
        x: f64,
        #[serde(with = "super::float::option")]
        y: Option<f64>,
        #[serde(with = "super::float::vec")]
        z: Vec<f64>,
    }

    #[test]
    fn floats_round_trip_bit_for_bit_including_non_finite_values() {
        let sample = Sample {
            x: 0.1 + 0.2,
            y: Some(f64::NEG_INFINITY),
            z: vec![
                f64::INFINITY,
                f64::NAN,
                -1.234_567_890_123_456_7e-300,
                2.0,
                f64::MAX,
            ],
        };
        let json = serde_json::to_string(&sample).unwrap();
        assert!(
            json.contains("\"-inf\"") && json.contains("\"nan\""),
            "{json}"
        );
        let back: Sample = serde_json::from_str(&json).unwrap();
        assert_eq!(back.x.to_bits(), sample.x.to_bits());
        assert_eq!(back.y, sample.y);
        assert!(back.z[1].is_nan());
        for i in [0, 2, 3, 4] {
            assert_eq!(back.z[i].to_bits(), sample.z[i].to_bits());
        }
        let none: Sample = serde_json::from_str(r#"{"x": 1.0, "y": null, "z": []}"#).unwrap();
        assert_eq!(none.y, None);
    }
}
