//! Rerun recordings of rollouts, streamed while they run: one `.rrd` file per cell and seed, with
//! every solver of the seed in its own entity subtree, so solvers are compared on the same truth
//! and noise (docs/spec.md §5), and beside them one blueprint file per cell (`<name>.rbl`) that
//! opens its recordings on that comparison (`miac view`). A [`Recorder`] is a [`RunObserver`];
//! docs/design.md lists the entity paths and the views. Behind the `record` feature, as the only
//! part of the harness that needs `rerun`.

mod blueprint;
mod layout;
mod seed_list;
mod solver;
mod style;
mod view;

use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};
use std::time::Duration;

use rerun::archetypes::TextDocument;
use rerun::external::re_log_encoding::{Decodable, DecoderApp, StreamFooter};
use rerun::log::{Chunk, ChunkBatcherConfig, LogMsg};
use rerun::sink::{FileSink, FileSinkOptions};
use rerun::{
    ApplicationId, EntityPath, EntityPathPart, RecordingStream, RecordingStreamBuilder, StoreKind,
    TimePoint,
};

pub use seed_list::{SeedList, SeedListError};
pub use solver::SolverRecorder;
pub use view::{ViewError, find_viewer, open_in_viewer, shell_command, viewer_files};

use crate::experiment::Experiment;
use crate::rollout::RolloutObserver;
use crate::run::{Interest, ObserveRuns, RunObserver, SeedObserver, Warn};
use crate::streams::Seed;
use layout::{Layout, Shown, Summary};
use style::Pen;

/// The viewer that reads these files: `pip install rerun-sdk==0.36.3` (the `rerun` crate's
/// version; older viewers cannot open newer files).
pub const VIEWER_VERSION: &str = "0.36.3";

/// A seed's rows stay in memory until its recording closes (or 2 MiB gathered), so each entity
/// is one chunk instead of one per 200 ms of the run: every chunk costs its schema and a row of
/// the file's index, and how a file is chunked no longer depends on the machine's speed.
const BATCHING: ChunkBatcherConfig = ChunkBatcherConfig {
    flush_tick: Duration::MAX,
    ..ChunkBatcherConfig::DEFAULT
};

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
    /// The most seeds any run had: a selected seed from there on was in no run.
    most_seeds: Mutex<Option<u32>>,
}

impl Recordings {
    pub fn new(options: RecordOptions) -> Self {
        Self {
            options,
            report: Mutex::new(RecordingReport::default()),
            most_seeds: Mutex::new(None),
        }
    }

    /// What to say when `--record-seeds` selected seeds that none of the runs had, and that
    /// were therefore not recorded (`--record-seeds 5` with `--seeds 2`).
    pub fn unmatched_seeds(&self) -> Option<String> {
        let seeds = self.options.seeds.as_ref()?;
        let most = (*self.most_seeds.lock().unwrap_or_else(|e| e.into_inner()))?;
        let beyond: Vec<u32> = seeds.iter().filter(|&s| s >= most).collect();
        let (first, last) = (beyond.first()?, beyond.last()?);
        let names = match beyond.len() {
            1 => format!("seed {first} is"),
            n => format!("{n} seeds ({first} to {last}) are"),
        };
        Some(format!(
            "--record-seeds {seeds}: {names} in no run (the runs had seeds 0 to {}), so not \
             recorded",
            most - 1
        ))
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
        let mut most = self.most_seeds.lock().unwrap_or_else(|e| e.into_inner());
        *most = Some(most.map_or(experiment.seeds, |m| m.max(experiment.seeds)));
        drop(most);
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
    /// What the solvers of the seeds closed so far left, merged (`layout::merged`), once it is
    /// laid out in the blueprint file; `None` before the first.
    laid_out: Mutex<Option<Vec<Summary>>>,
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
            laid_out: Mutex::new(None),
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

    /// The blueprint file of the run's recordings: the layout of every seed this run recorded.
    pub fn blueprint_path(&self) -> PathBuf {
        self.options
            .dir
            .join(view::blueprint_name(&self.experiment.name))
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
                // No footer: its manifest of every chunk, for random access into large files,
                // was a third of each file, and the viewer reads these whole.
                let file = FileSinkOptions {
                    write_footer: false,
                };
                let sink = FileSink::with_options(&partial, file).map_err(|e| e.to_string())?;
                let stream = RecordingStreamBuilder::new(self.application.clone())
                    .recording_name(format!("seed {}", seed.0))
                    // `--record` asked for it: the `RERUN` environment variable must not turn it off.
                    .enabled(true)
                    .batcher_config(BATCHING)
                    .buffered()
                    .map_err(|e| e.to_string())?;
                stream.set_sink(Box::new(sink));
                Ok(stream)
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

    /// Writes the blueprint file anew if the seed just closed, whose solvers left `summaries`,
    /// fills a view the seeds before it did not. Written under a temporary name and renamed.
    fn lay_out(&self, summaries: &[Summary]) -> Result<(), String> {
        let mut laid_out = self.laid_out.lock().unwrap_or_else(|e| e.into_inner());
        let before = laid_out.as_deref().unwrap_or_default();
        let merged = layout::merged(before.iter().chain(summaries), &self.layout);
        let shown = |s: &[Summary]| s.iter().map(Summary::shown).collect::<Vec<Shown>>();
        if laid_out.is_some() && shown(&merged) == shown(before) {
            return Ok(());
        }
        let path = self.blueprint_path();
        let partial = path.with_extension("rbl.part");
        let written = blueprint::dashboard(&self.layout, &merged)
            .messages(self.application.clone())
            .and_then(|messages| messages.save(&partial))
            .and_then(|()| has_footer(&partial))
            .and_then(|()| std::fs::rename(&partial, &path).map_err(|e| e.to_string()));
        if let Err(reason) = written {
            let _ = std::fs::remove_file(&partial);
            return Err(format!("cannot write {}: {reason}", path.display()));
        }
        *laid_out = Some(merged);
        Ok(())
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

    /// The styling, which follows what the solvers left: each solver that applied gets its
    /// colour by its place among them. Returns the summaries, in the experiment's order.
    fn log_styling(&self) -> Vec<Summary> {
        let layout = &self.recorder.layout;
        let left = std::mem::take(&mut *self.summaries.lock().unwrap_or_else(|e| e.into_inner()));
        let summaries = layout::merged(&left, layout);
        let applied: Vec<&Summary> = summaries.iter().filter(|s| s.applied).collect();
        for (i, summary) in applied.iter().enumerate() {
            let pen = Pen::nth(i, applied.len());
            style::log_solver_style(&self.stream, layout, summary, pen);
        }
        // Every other row reaches the file first: a file that ends with the key is whole
        // (`is_complete`).
        let _ = self.stream.flush_blocking();
        style::log_status(&self.stream, &summaries);
        summaries
    }

    /// Writes the styling and the key, closes the file, checks it whole and gives it its final
    /// name; then the blueprint file, if this seed changes the layout.
    pub fn close(self, warn: &Warn<'_>) {
        let summaries = self.log_styling();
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
        let closed = is_complete(&partial).and_then(|()| {
            std::fs::rename(&partial, &path).map_err(|e| format!("cannot rename it: {e}"))
        });
        if let Err(reason) = closed {
            let _ = std::fs::remove_file(&partial);
            return recorder.stop(format!("{} is incomplete ({reason})", path.display()), warn);
        }
        recorder
            .files
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push((seed, path));
        if let Err(reason) = recorder.lay_out(&summaries) {
            recorder.stop(reason, warn);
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

/// Whether the recording at `path` is whole: it decodes to its end, and its last row is the key
/// at `/status`, which a recording writes once every other row reached the file. A full disk or
/// a failed write leaves a file that does not.
pub fn is_complete(path: &Path) -> Result<(), String> {
    let file = std::fs::File::open(path).map_err(|e| format!("cannot read it back: {e}"))?;
    let decoder = DecoderApp::decode_eager(std::io::BufReader::new(file))
        .map_err(|e| format!("it is not a recording: {e}"))?;
    let mut last = None;
    for message in decoder {
        match message.map_err(|e| format!("it ends early ({e}); was the disk full?"))? {
            LogMsg::ArrowMsg(store, arrow) if store.kind() == StoreKind::Recording => {
                last = Some(arrow);
            }
            LogMsg::ArrowMsg(..) => {}
            LogMsg::SetStoreInfo(_) | LogMsg::BlueprintActivationCommand(_) => {}
        }
    }
    let last = last.map(|arrow| Chunk::from_arrow_msg(&arrow).map(|c| c.entity_path().clone()));
    match last {
        Some(Ok(entity)) if entity == EntityPath::from_iter([EntityPathPart::new("status")]) => {
            Ok(())
        }
        _ => Err("it does not end with the key at /status; was the disk full?".to_owned()),
    }
}

/// Whether `path` ends with an RRD stream footer, which the writer adds only after every message
/// reached the file: a full disk or a failed write leaves a file without one. Blueprint files
/// have one; recordings do not (`is_complete`).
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
