//! Rerun recordings of rollouts, streamed while they run: one `.rrd` file per cell and seed, with
//! every solver of the seed in its own entity subtree, so solvers are compared on the same truth
//! and noise (docs/spec.md §5), and a blueprint that opens the file on that comparison. A
//! [`Recorder`] is a [`RunObserver`]; docs/design.md lists the entity paths and the views. Behind
//! the `record` feature, as the only part of the harness that needs `rerun`.

mod blueprint;
mod layout;
mod seed_list;
mod solver;
mod style;

use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use rerun::archetypes::TextDocument;
use rerun::external::re_log_encoding::{Decodable, StreamFooter};
use rerun::{
    ApplicationId, EntityPath, EntityPathPart, RecordingStream, RecordingStreamBuilder, TimePoint,
};

pub use seed_list::{SeedList, SeedListError};
pub use solver::SolverRecorder;

use crate::experiment::Experiment;
use crate::rollout::RolloutObserver;
use crate::run::{Interest, ObserveRuns, RunObserver, SeedObserver, Warn};
use crate::streams::Seed;
use blueprint::BlueprintMessages;
use layout::{Layout, Shown, Summary};
use style::Pen;

/// The viewer that reads these files: `pip install rerun-sdk==0.36.3` (the `rerun` crate's
/// version; older viewers cannot open newer files).
pub const VIEWER_VERSION: &str = "0.36.3";

/// What to record.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    pub dir: PathBuf,
    /// `None` records every seed of the run.
    pub seeds: Option<SeedList>,
}

/// The recordings of every run of a command (`miac reproduce`'s cells) in one folder; once
/// recording stopped in one run, the runs after it record nothing (one warning is enough).
pub struct Recordings {
    options: RecordOptions,
    report: Mutex<RecordingReport>,
}

impl Recordings {
    pub fn new(options: RecordOptions) -> Self {
        Self {
            options,
            report: Mutex::new(RecordingReport::default()),
        }
    }

    pub fn options(&self) -> &RecordOptions {
        &self.options
    }

    /// Every run's recordings, in the order of the runs and then of the seeds.
    pub fn report(&self) -> RecordingReport {
        self.report
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }
}

impl ObserveRuns for Recordings {
    fn observing(&self, experiment: &Experiment, run: &mut dyn FnMut(Option<&dyn RunObserver>)) {
        if self.report().stopped.is_some() {
            return run(None);
        }
        let recorder = Recorder::new(experiment, &self.options);
        run(Some(&recorder));
        let done = recorder.report();
        let mut report = self.report.lock().unwrap_or_else(|e| e.into_inner());
        report.files.extend(done.files);
        report.stopped = report.stopped.take().or(done.stopped);
    }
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
    /// The experiment's name: the viewer keeps one layout per application and lists recordings
    /// under it, so the seeds of a cell share theirs and cells opened together keep their own.
    application: ApplicationId,
    layout: Layout,
    /// Each layout made so far, by what the solvers left.
    blueprints: Mutex<Vec<(Vec<Shown>, BlueprintMessages)>>,
    files: Mutex<Vec<(Seed, PathBuf)>>,
    stopped: OnceLock<String>,
}

impl<'a> Recorder<'a> {
    pub fn new(experiment: &'a Experiment, options: &'a RecordOptions) -> Self {
        Self {
            experiment,
            options,
            application: ApplicationId::new_or_unknown(&experiment.name),
            layout: Layout::of(experiment),
            blueprints: Mutex::new(Vec::new()),
            files: Mutex::new(Vec::new()),
            stopped: OnceLock::new(),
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
    /// `warn` receives the one warning of a run whose recording stopped.
    pub fn open(&self, seed: Seed, warn: &Warn<'_>) -> Option<SeedRecording<'_>> {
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
                RecordingStreamBuilder::new(self.application.clone())
                    .recording_name(format!("seed {}", seed.0))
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
                self.stop(
                    format!("cannot write {}: {reason}", partial.display()),
                    warn,
                );
                return None;
            }
        };
        let recording = SeedRecording {
            recorder: self,
            stream,
            seed,
            partial,
            path,
            summaries: Mutex::new(Vec::new()),
        };
        recording.log_experiment();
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

    fn stop(&self, reason: String, warn: &Warn<'_>) {
        let message = format!(
            "recording stopped: {reason}; the run goes on, and its results are not affected"
        );
        if self.stopped.set(reason).is_ok() {
            warn(&message);
        }
    }
}

impl RunObserver for Recorder<'_> {
    /// A selected seed whose file an earlier run left complete needs no new recording.
    fn interest(&self, seed: Seed) -> Interest {
        if !self.selects(seed) {
            Interest::None
        } else if self.path_of(seed).exists() {
            Interest::Observed
        } else {
            Interest::Wanted
        }
    }

    fn open(&self, seed: Seed, warn: &Warn<'_>) -> Option<Box<dyn SeedObserver + '_>> {
        Recorder::open(self, seed, warn).map(|r| Box::new(r) as Box<dyn SeedObserver>)
    }
}

/// The open recording of one seed; its solvers log into it from their own threads.
pub struct SeedRecording<'r> {
    recorder: &'r Recorder<'r>,
    stream: RecordingStream,
    seed: Seed,
    partial: PathBuf,
    path: PathBuf,
    /// What each solver's rollout left, as it ended.
    summaries: Mutex<Vec<Summary>>,
}

impl SeedRecording<'_> {
    /// The observer of solver `name`'s rollout on this seed.
    pub fn solver(&self, name: &str) -> SolverRecorder<'_> {
        SolverRecorder::new(&self.stream, &self.recorder.layout, &self.summaries, name)
    }

    /// The experiment file and the seed, as a static document at `/experiment`.
    fn log_experiment(&self) {
        let experiment = self.recorder.experiment;
        let (name, seed) = (&experiment.name, self.seed.0);
        let document = format!(
            "# {name}, seed {seed}\n\nSeed {seed} fixes the truth and the noise of every solver \
             of this recording.\n\n```toml\n{}\n```\n",
            experiment.source
        );
        solver::row(
            &self.stream,
            &EntityPath::from_iter([EntityPathPart::new("experiment")]),
            &TimePoint::default(),
            &TextDocument::from_markdown(document),
        );
    }

    /// The styling and the layout, which follow what the solvers left: each solver that applied
    /// gets its colour by its place among them, and the views show only what exists.
    fn log_presentation(&self) -> Result<(), String> {
        let layout = &self.recorder.layout;
        let mut summaries =
            std::mem::take(&mut *self.summaries.lock().unwrap_or_else(|e| e.into_inner()));
        summaries.sort_by(|a, b| (a.order(layout), &a.name).cmp(&(b.order(layout), &b.name)));
        let applied: Vec<&Summary> = summaries.iter().filter(|s| s.applied).collect();
        for (i, summary) in applied.iter().enumerate() {
            let pen = Pen::nth(i, applied.len());
            style::log_solver_style(&self.stream, layout, summary, pen);
        }
        style::log_status(&self.stream, &summaries);
        let shown: Vec<Shown> = summaries.iter().map(Summary::shown).collect();
        let mut blueprints = self
            .recorder
            .blueprints
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        if let Some((_, messages)) = blueprints.iter().find(|(s, _)| *s == shown) {
            messages.send(&self.stream);
            return Ok(());
        }
        let messages = blueprint::dashboard(layout, &summaries)
            .messages(self.recorder.application.clone())
            .map_err(|e| format!("cannot write its blueprint: {e}"))?;
        messages.send(&self.stream);
        blueprints.push((shown, messages));
        Ok(())
    }

    /// Writes the styling, the layout and the footer, checks it and gives the file its final
    /// name.
    pub fn close(self, warn: &Warn<'_>) {
        let presented = self.log_presentation();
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
        let closed = presented
            .and_then(|()| has_footer(&partial))
            .and_then(|()| {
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
                recorder.stop(format!("{} is incomplete ({reason})", path.display()), warn);
            }
        }
    }
}

impl SeedObserver for SeedRecording<'_> {
    fn solver(&self, name: &str) -> Box<dyn RolloutObserver + '_> {
        Box::new(SeedRecording::solver(self, name))
    }

    fn close(self: Box<Self>, warn: &Warn<'_>) {
        SeedRecording::close(*self, warn);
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
