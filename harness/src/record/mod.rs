//! Rerun recordings of rollouts, streamed while they run (issue 5): one `.rrd` file per cell and
//! seed, with every solver of the seed in its own entity subtree, so solvers are compared on the
//! same truth and noise (SPEC §5). The README's "Recordings" section lists the entity paths.

mod seed_list;
mod solver;

use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use rerun::external::re_log_encoding::{Decodable, StreamFooter};
use rerun::{RecordingStream, RecordingStreamBuilder};

pub use seed_list::{SeedList, SeedListError};
pub use solver::SolverRecorder;

use crate::config::Experiment;
use crate::streams::Seed;
use solver::Layout;

/// The viewer that reads these files: `pip install rerun-sdk==0.36.3` (the `rerun` crate's
/// version; older viewers cannot open newer files).
pub const VIEWER_VERSION: &str = "0.36.3";

const APPLICATION_ID: &str = "miac-bench";

/// What to record; part of `RunOptions`, so any command can pass it.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    pub dir: PathBuf,
    /// `None` records every seed of the run.
    pub seeds: Option<SeedList>,
}

/// The recordings of a run, and why recording stopped if it did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordingReport {
    /// Complete recordings, in seed order.
    pub files: Vec<PathBuf>,
    pub stopped: Option<String>,
}

/// Opens and closes the recordings of one run. Shared by the rayon workers: a failure stops all
/// recording with one warning and leaves the rollouts, and so the metrics, untouched.
pub struct Recorder<'a> {
    experiment: &'a Experiment,
    options: &'a RecordOptions,
    layout: Layout,
    files: Mutex<Vec<(Seed, PathBuf)>>,
    stopped: OnceLock<String>,
    warn: Box<dyn Fn(&str) + Send + Sync + 'a>,
}

impl<'a> Recorder<'a> {
    /// `warn` receives the one warning of a run whose recording stopped.
    pub fn new(
        experiment: &'a Experiment,
        options: &'a RecordOptions,
        warn: impl Fn(&str) + Send + Sync + 'a,
    ) -> Self {
        Self {
            experiment,
            options,
            layout: Layout::of(experiment),
            files: Mutex::new(Vec::new()),
            stopped: OnceLock::new(),
            warn: Box::new(warn),
        }
    }

    /// The file seed `seed` is recorded to.
    pub fn path_of(&self, seed: Seed) -> PathBuf {
        self.options
            .dir
            .join(format!("{}-seed-{}.rrd", self.experiment.name, seed.0))
    }

    /// Whether `seed` is to be recorded: it is selected and recording has not stopped.
    pub fn selects(&self, seed: Seed) -> bool {
        let selected = self.options.seeds.as_ref().is_none_or(|s| s.contains(seed));
        selected && self.stopped.get().is_none()
    }

    /// Starts the recording of `seed`; `None` if the seed is not selected or recording stopped.
    pub fn open(&self, seed: Seed) -> Option<SeedRecording<'_>> {
        if !self.selects(seed) {
            return None;
        }
        let path = self.path_of(seed);
        // Written under a temporary name and renamed once complete, like the result files: a
        // `.rrd` in the folder is always a whole recording.
        let partial = path.with_extension("rrd.part");
        let stream = std::fs::create_dir_all(&self.options.dir)
            .map_err(|e| e.to_string())
            .and_then(|()| {
                RecordingStreamBuilder::new(APPLICATION_ID)
                    .recording_name(format!("{} seed {}", self.experiment.name, seed.0))
                    // `--record` asked for it: the `RERUN` environment variable must not turn it off.
                    .enabled(true)
                    .save(&partial)
                    .map_err(|e| e.to_string())
            });
        let stream = match stream {
            Ok(stream) => stream,
            Err(reason) => {
                // A full disk can fail the header after the file was created.
                let _ = std::fs::remove_file(&partial);
                self.stop(format!("cannot write {}: {reason}", partial.display()));
                return None;
            }
        };
        let recording = SeedRecording {
            recorder: self,
            stream,
            seed,
            partial,
            path,
        };
        self.layout.log_experiment(
            &recording.stream,
            &self.experiment.name,
            seed,
            &self.experiment.source,
        );
        Some(recording)
    }

    /// The files written, once every seed is closed.
    pub fn report(self) -> RecordingReport {
        let mut files = self.files.into_inner().unwrap_or_else(|e| e.into_inner());
        files.sort();
        RecordingReport {
            files: files.into_iter().map(|(_, path)| path).collect(),
            stopped: self.stopped.into_inner(),
        }
    }

    fn stop(&self, reason: String) {
        let message = format!(
            "recording stopped: {reason}; the run goes on, and its results are not affected"
        );
        if self.stopped.set(reason).is_ok() {
            (self.warn)(&message);
        }
    }
}

/// The open recording of one seed; its solvers log into it from their own threads.
pub struct SeedRecording<'r> {
    recorder: &'r Recorder<'r>,
    stream: RecordingStream,
    seed: Seed,
    partial: PathBuf,
    path: PathBuf,
}

impl SeedRecording<'_> {
    /// The observer of solver `name`'s rollout on this seed.
    pub fn solver(&self, name: &str) -> SolverRecorder<'_> {
        SolverRecorder::new(&self.stream, &self.recorder.layout, name)
    }

    /// Writes the footer, checks it and gives the file its final name.
    pub fn close(self) {
        let Self {
            recorder,
            stream,
            seed,
            partial,
            path,
            ..
        } = self;
        // Returns once the file writer has written the footer and closed the file.
        stream.finalize_deferred_sinks();
        drop(stream);
        let closed = has_footer(&partial).and_then(|()| {
            std::fs::rename(&partial, &path).map_err(|e| format!("cannot rename it: {e}"))
        });
        match closed {
            Ok(()) => recorder
                .files
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .push((seed, path)),
            Err(reason) => {
                let _ = std::fs::remove_file(&partial);
                recorder.stop(format!("{} is incomplete ({reason})", path.display()));
            }
        }
    }
}

/// Whether `path` ends with an RRD stream footer, which the writer adds only after every message
/// reached the file: a full disk or a failed write leaves a file without one.
pub fn has_footer(path: &Path) -> Result<(), String> {
    let read = || -> std::io::Result<Vec<u8>> {
        let mut file = std::fs::File::open(path)?;
        let size = StreamFooter::ENCODED_SIZE_BYTES as u64;
        if file.metadata()?.len() < size {
            return Ok(Vec::new());
        }
        file.seek(SeekFrom::End(-(size as i64)))?;
        let mut tail = Vec::new();
        file.read_to_end(&mut tail)?;
        Ok(tail)
    };
    let tail = read().map_err(|e| format!("cannot read it back: {e}"))?;
    StreamFooter::from_rrd_bytes(&tail)
        .map(|_| ())
        .map_err(|_| "it has no RRD footer; was the disk full?".to_owned())
}
