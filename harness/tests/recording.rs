//! Rerun recordings (issues 5 and 18): read back with the rerun crate's own decoder they hold the
//! rollouts' own numbers on the `step` and `time` timelines, end with a footer and carry a blueprint
//! that overlays every solver that applied; recording never changes a result, and a recording that
//! cannot be written stops with one warning.
//!
//! `MIAC_RECORDINGS_DIR` keeps the recordings for `rerun rrd verify` (see `.ci/run`).

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

use common::{experiment_toml, scratch_dir};
use harness::record::{has_footer, is_complete};
use harness::score::{SeedOutcome, score_rollout};
use harness::{
    Experiment, NoStore, RecordOptions, Recorder, Recordings, Registry, Rollout, RunOptions, Seed,
    rollout,
};
use rerun::archetypes::{
    Boxes2D, LineStrips2D, RecordingInfo, Scalars, SeriesLines, TextDocument, TextLog,
};
use rerun::external::re_log_encoding::DecoderApp;
use rerun::external::re_sdk_types::blueprint::archetypes::{
    ContainerBlueprint, PlotLegend, TimePanelBlueprint, ViewBlueprint, ViewContents,
};
use rerun::log::{Chunk, LogMsg};
use rerun::{ComponentDescriptor, EntityPath, EntityPathPart, StoreKind};

/// A folder for this test's recordings: under `MIAC_RECORDINGS_DIR` when set, else scratch.
fn recordings_dir(name: &str) -> PathBuf {
    match std::env::var_os("MIAC_RECORDINGS_DIR") {
        Some(root) => {
            let dir = PathBuf::from(root).join(name);
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            dir
        }
        None => scratch_dir(name),
    }
}

/// `experiment_toml` of SysID with an episode of `steps` steps.
fn short_experiment(
    domain: &str,
    observability: &str,
    solvers: &[&str],
    seeds: u32,
    steps: usize,
) -> String {
    short_task(domain, observability, "sysid", solvers, seeds, steps)
}

fn short_task(
    domain: &str,
    observability: &str,
    task: &str,
    solvers: &[&str],
    seeds: u32,
    steps: usize,
) -> String {
    experiment_toml(domain, observability, task, solvers, seeds).replacen(
        "\n[cost]",
        &format!("steps = {steps}\n\n[cost]"),
        1,
    )
}

/// `/part/part/…` as the decoder spells it (a `+` in a solver name is escaped).
fn entity(parts: &[&str]) -> String {
    parts
        .iter()
        .copied()
        .map(EntityPathPart::new)
        .collect::<EntityPath>()
        .to_string()
}

/// One decoded row: its `step` and `time` (nanoseconds), both `None` for static rows.
#[derive(Debug, Clone, Default)]
struct Row {
    timelines: BTreeSet<String>,
    step: Option<i64>,
    time: Option<i64>,
    scalars: Vec<f64>,
    text: Vec<String>,
    centers: Vec<[f32; 2]>,
    strips: Vec<Vec<[f32; 2]>>,
    /// `SeriesLines` colours as RGBA, and series names.
    colours: Vec<u32>,
    names: Vec<String>,
}

/// A view of a recording's blueprint: its class (`TimeSeries`, `2D`, `TextDocument`) and its
/// entity filters.
#[derive(Debug, Clone, Default)]
struct View {
    name: String,
    class: String,
    contents: Vec<String>,
    /// `PlotLegend:visible`, if the blueprint sets it.
    legend: Option<bool>,
}

/// The blueprint a recording carries: its views and named containers, whether it is activated,
/// and the time panel's timeline.
#[derive(Debug, Default)]
struct Blueprint {
    views: Vec<View>,
    containers: BTreeSet<String>,
    activated: bool,
    timeline: Option<String>,
}

impl Blueprint {
    fn view(&self, name: &str) -> &View {
        let mut found = self.views.iter().filter(|v| v.name == name);
        let view = found
            .next()
            .unwrap_or_else(|| panic!("no view {name:?} in {:#?}", self.views));
        assert!(found.next().is_none(), "two views {name:?}");
        view
    }

    fn of_class(&self, class: &str) -> Vec<&View> {
        self.views.iter().filter(|v| v.class == class).collect()
    }
}

/// Every message of an RRD stream (a recording or a blueprint file), by kind.
#[derive(Default)]
struct Stream {
    recording_chunks: Vec<Chunk>,
    blueprint_chunks: Vec<Chunk>,
    activated: bool,
    /// The application of each store, recording or blueprint.
    applications: BTreeSet<(StoreKind, String)>,
    has_manifest: bool,
}

impl Stream {
    fn read(path: &Path) -> Self {
        let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
        let mut decoder = DecoderApp::decode_eager(file).unwrap();
        let mut stream = Self::default();
        for message in decoder.by_ref() {
            match message.unwrap() {
                LogMsg::ArrowMsg(store, arrow) => {
                    let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
                    match store.kind() {
                        StoreKind::Recording => stream.recording_chunks.push(chunk),
                        StoreKind::Blueprint => stream.blueprint_chunks.push(chunk),
                    }
                }
                LogMsg::BlueprintActivationCommand(command) => {
                    stream.activated |= command.make_active;
                }
                LogMsg::SetStoreInfo(info) => {
                    let id = &info.info.store_id;
                    let application = id.application_id().to_string();
                    stream.applications.insert((id.kind(), application));
                }
            }
        }
        // The decoder reads RRD manifests from the footer only.
        stream.has_manifest = !decoder.rrd_manifests().unwrap().is_empty();
        stream
    }
}

/// Every row of a recording by entity path, and the blueprint of its cell's `.rbl` beside it,
/// as the viewer opens them together (`miac view`).
struct Decoded {
    rows: BTreeMap<String, Vec<Row>>,
    /// `None` if there is no blueprint file.
    blueprint: Option<Blueprint>,
    application: Option<String>,
}

impl Decoded {
    fn read(path: &Path) -> Self {
        let recording = Stream::read(path);
        assert!(
            recording.blueprint_chunks.is_empty(),
            "the recording carries its own blueprint"
        );
        // Read whole by the viewer: no footer, whose chunk manifest was a third of the file.
        assert!(!recording.has_manifest);
        assert!(is_complete(path).is_ok());
        let mut rows: BTreeMap<String, Vec<Row>> = BTreeMap::new();
        for chunk in &recording.recording_chunks {
            rows.entry(chunk.entity_path().to_string())
                .or_default()
                .extend(decode_chunk(chunk));
        }
        let application = recording
            .applications
            .iter()
            .find(|(kind, _)| *kind == StoreKind::Recording)
            .map(|(_, application)| application.clone());
        let stem = path.file_stem().unwrap().to_str().unwrap();
        let (cell, _) = stem.rsplit_once("-seed-").unwrap();
        let layout = path.with_file_name(format!("{cell}.rbl"));
        let blueprint = layout.is_file().then(|| {
            assert!(has_footer(&layout).is_ok());
            let file = Stream::read(&layout);
            assert!(file.recording_chunks.is_empty());
            // The viewer applies a blueprint to the recordings of its application only.
            let applications: Vec<&str> =
                file.applications.iter().map(|(_, a)| a.as_str()).collect();
            assert_eq!(applications, [application.as_deref().unwrap()]);
            Blueprint {
                activated: file.activated,
                ..decode_blueprint(&file.blueprint_chunks)
            }
        });
        Self {
            rows,
            blueprint,
            application,
        }
    }

    /// The blueprint, or a failure saying there is none.
    fn blueprint(&self) -> &Blueprint {
        self.blueprint
            .as_ref()
            .expect("the recording carries no blueprint")
    }

    /// The static `SeriesLines` row of `path`.
    fn style(&self, path: &str) -> &Row {
        let styles: Vec<&Row> = self
            .rows(path)
            .iter()
            .filter(|r| r.timelines.is_empty() && !r.colours.is_empty())
            .collect();
        assert_eq!(styles.len(), 1, "{path}");
        styles[0]
    }

    fn rows(&self, path: &str) -> &[Row] {
        self.rows
            .get(path)
            .unwrap_or_else(|| panic!("no entity {path}"))
    }

    fn temporal(&self, path: &str) -> Vec<Row> {
        let mut rows: Vec<Row> = self
            .rows(path)
            .iter()
            .filter(|r| r.step.is_some())
            .cloned()
            .collect();
        rows.sort_by_key(|r| r.step);
        rows
    }

    fn statics(&self, path: &str) -> usize {
        self.rows(path)
            .iter()
            .filter(|r| r.timelines.is_empty())
            .count()
    }

    /// Series `index` of the scalars logged at `path`, in step order.
    fn series(&self, path: &str, index: usize) -> Vec<f64> {
        self.temporal(path)
            .iter()
            .map(|r| r.scalars[index])
            .collect()
    }
}

fn decode_chunk(chunk: &Chunk) -> Vec<Row> {
    let n = chunk.num_rows();
    let mut rows = vec![Row::default(); n];
    for (name, column) in chunk.timelines() {
        let name = name.to_string();
        for (row, time) in rows.iter_mut().zip(column.times_raw()) {
            row.timelines.insert(name.clone());
            match name.as_str() {
                "step" => row.step = Some(*time),
                "time" => row.time = Some(*time),
                _ => {}
            }
        }
    }
    let id = |descriptor: ComponentDescriptor| descriptor.component;
    // A component the chunk lacks yields no rows.
    for (row, v) in rows
        .iter_mut()
        .zip(chunk.iter_slices::<f64>(id(Scalars::descriptor_scalars())))
    {
        row.scalars = v.to_vec();
    }
    for text in [TextDocument::descriptor_text(), TextLog::descriptor_text()] {
        for (row, v) in rows.iter_mut().zip(chunk.iter_slices::<String>(id(text))) {
            row.text = v.iter().map(|s| s.to_string()).collect();
        }
    }
    for (row, v) in rows
        .iter_mut()
        .zip(chunk.iter_slices::<[f32; 2]>(id(Boxes2D::descriptor_centers())))
    {
        row.centers = v.to_vec();
    }
    let strips = chunk.iter_slices::<&[[f32; 2]]>(id(LineStrips2D::descriptor_strips()));
    for (row, v) in rows.iter_mut().zip(strips) {
        row.strips = v.iter().map(|s| s.to_vec()).collect();
    }
    let colours = chunk.iter_slices::<u32>(id(SeriesLines::descriptor_colors()));
    for (row, v) in rows.iter_mut().zip(colours) {
        row.colours = v.to_vec();
    }
    for names in [
        SeriesLines::descriptor_names(),
        RecordingInfo::descriptor_name(),
    ] {
        for (row, v) in rows.iter_mut().zip(chunk.iter_slices::<String>(id(names))) {
            row.names = v.iter().map(|s| s.to_string()).collect();
        }
    }
    rows
}

/// The strings of `component` in every row of `chunk`.
fn strings(chunk: &Chunk, component: ComponentDescriptor) -> Vec<String> {
    chunk
        .iter_slices::<String>(component.component)
        .flat_map(|v| v.iter().map(|s| s.to_string()).collect::<Vec<_>>())
        .collect()
}

/// Views at `/view/<id>` (class, name) and `/view/<id>/ViewContents` (filters), containers at
/// `/container/<id>`, the time panel at `/time_panel`.
fn decode_blueprint(chunks: &[Chunk]) -> Blueprint {
    let mut views: BTreeMap<String, View> = BTreeMap::new();
    let mut blueprint = Blueprint::default();
    for chunk in chunks {
        let path = chunk.entity_path().to_string();
        let parts: Vec<&str> = path.trim_start_matches('/').split('/').collect();
        match parts.as_slice() {
            ["view", id] => {
                let view = views.entry(id.to_string()).or_default();
                view.class
                    .extend(strings(chunk, ViewBlueprint::descriptor_class_identifier()));
                view.name
                    .extend(strings(chunk, ViewBlueprint::descriptor_display_name()));
            }
            ["view", id, "ViewContents"] => {
                let view = views.entry(id.to_string()).or_default();
                view.contents
                    .extend(strings(chunk, ViewContents::descriptor_query()));
            }
            ["view", id, "PlotLegend"] => {
                let visible = PlotLegend::descriptor_visible().component;
                let view = views.entry(id.to_string()).or_default();
                view.legend = chunk
                    .iter_slices::<bool>(visible)
                    .filter_map(|v| v.iter().last())
                    .last();
            }
            ["container", _] => blueprint.containers.extend(strings(
                chunk,
                ContainerBlueprint::descriptor_display_name(),
            )),
            ["time_panel"] => {
                let timeline = strings(chunk, TimePanelBlueprint::descriptor_timeline());
                blueprint.timeline = timeline.into_iter().next().or(blueprint.timeline);
            }
            _ => {}
        }
    }
    blueprint.views = views.into_values().collect();
    blueprint
}

/// Records seed 0 of `text`'s solvers with the library API and returns the file and rollouts.
fn record_seed_zero(
    name: &str,
    text: &str,
) -> (PathBuf, BTreeMap<String, Result<Rollout, String>>) {
    let registry = Registry::builtin();
    let experiment = Experiment::from_toml(text, &registry).unwrap();
    let options = RecordOptions {
        dir: recordings_dir(name),
        seeds: None,
    };
    let warnings = Mutex::new(Vec::new());
    let warn = |w: &str| warnings.lock().unwrap().push(w.to_owned());
    let recorder = Recorder::new(&experiment, &options);
    let path = recorder.path_of(Seed(0));
    let recording = recorder.open(Seed(0), &warn).expect("seed 0 is recorded");
    let mut rollouts = BTreeMap::new();
    for solver in &experiment.solvers {
        let mut observer = recording.solver(solver);
        let done = rollout(
            &experiment.cell,
            registry.get(solver).unwrap(),
            Seed(0),
            &mut observer,
        );
        rollouts.insert(solver.clone(), done.map_err(|e| e.to_string()));
    }
    recording.close(&warn);
    let report = recorder.report();
    assert_eq!(report.files, [path.clone()]);
    assert_eq!(report.stopped, None);
    assert!(warnings.into_inner().unwrap().is_empty());
    (path, rollouts)
}

#[test]
fn recording_reads_back_with_the_rollouts_own_numbers() {
    const STEPS: usize = 5;
    let text = short_experiment("aircraft", "full", &["bilqr", "random+ekf"], 1, STEPS);
    let (path, rollouts) = record_seed_zero("aircraft-readback", &text);
    let recording = Decoded::read(&path);

    // Entity paths: the experiment, and the same subtree per solver; only BiLQR predicts.
    let states: Vec<String> = (0..4).map(|i| format!("x{i}")).collect();
    let thetas: Vec<String> = ["a", "b"]
        .iter()
        .flat_map(|m| (0..4).map(move |i| format!("theta_{m}{i}")))
        .collect();
    let mut expected = BTreeSet::from([entity(&["experiment"]), entity(&["status"])]);
    for solver in ["bilqr", "random+ekf"] {
        for (group, names) in [("state", &states), ("theta", &thetas)] {
            for name in names {
                expected.insert(entity(&[solver, group, name]));
            }
            if solver == "bilqr" {
                expected.insert(entity(&[solver, "plan", "predicted", group]));
            }
        }
        for input in ["a0", "a1"] {
            expected.insert(entity(&[solver, "action", input]));
        }
        for parts in [
            &["theta_trace"][..],
            &["log_p"],
            &["plan", "iterations"],
            &["plan", "termination"],
            &["status"],
        ] {
            expected.insert(entity(&[&[solver][..], parts].concat()));
        }
    }
    expected.insert(entity(&["bilqr", "plan", "predicted", "theta_trace"]));
    // `/__properties` is Rerun's own (the recording's name and start time).
    let found: BTreeSet<String> = recording
        .rows
        .keys()
        .filter(|p| !p.starts_with("/__"))
        .cloned()
        .collect();
    assert_eq!(found, expected);

    // Rows per timeline: times 0..=T for the belief, steps 0..T for inputs and plans, every
    // temporal row on exactly `step` and `time` (no wall clock), `time` = step·δt.
    let timelines = BTreeSet::from(["step".to_owned(), "time".to_owned()]);
    for (path, rows) in &recording.rows {
        for row in rows.iter().filter(|r| !r.timelines.is_empty()) {
            assert_eq!(row.timelines, timelines, "{path}");
            assert_eq!(row.time, Some(row.step.unwrap() * 100_000_000), "{path}");
        }
    }
    let steps = |path: &str| -> Vec<i64> {
        recording
            .temporal(path)
            .iter()
            .map(|r| r.step.unwrap())
            .collect()
    };
    let times: Vec<i64> = (0..=STEPS as i64).collect();
    let actions: Vec<i64> = (0..STEPS as i64).collect();
    for solver in ["bilqr", "random+ekf"] {
        for (group, name) in [("state", &states[0]), ("theta", &thetas[7])] {
            let path = entity(&[solver, group, name]);
            assert_eq!(steps(&path), times);
            // Styling is static, once.
            assert_eq!(recording.statics(&path), 1);
        }
        assert_eq!(steps(&entity(&[solver, "theta_trace"])), times);
        assert_eq!(steps(&entity(&[solver, "action", "a1"])), actions);
        assert_eq!(steps(&entity(&[solver, "plan", "termination"])), actions);
    }
    assert_eq!(
        steps(&entity(&["bilqr", "plan", "predicted", "state"])),
        actions
    );

    // Values against the rollout's own numbers.
    let bilqr = rollouts["bilqr"].as_ref().unwrap();
    assert_eq!(bilqr.steps.len(), STEPS);
    let at = |t: usize| {
        if t == 0 {
            None
        } else {
            Some(&bilqr.steps[t - 1])
        }
    };
    let truth: Vec<f64> = (0..=STEPS).map(|t| bilqr.state_at(t)[2]).collect();
    let series = |parts: &[&str], index| recording.series(&entity(parts), index);
    // The series of a state or parameter: the truth, the mean, mean − 2σ, mean + 2σ.
    assert_eq!(series(&["bilqr", "state", "x2"], 0), truth);
    let theta = ["bilqr", "theta", "theta_b1"];
    assert_eq!(series(&theta, 0), vec![bilqr.initial_theta[5]; STEPS + 1]);
    // θ_B[1] is parameter 5, joint entry 4 + 5.
    let means = series(&theta, 1);
    let uppers = series(&theta, 3);
    for t in 1..=STEPS {
        let step = at(t).unwrap();
        assert_eq!(means[t], step.belief_mean[9]);
        assert_eq!(
            uppers[t],
            step.belief_mean[9] + 2.0 * step.belief_variance[9].sqrt()
        );
    }
    let traces = series(&["bilqr", "theta_trace"], 0);
    assert_eq!(traces[STEPS], bilqr.final_belief.theta_trace());
    assert_eq!(
        traces[1..].to_vec(),
        bilqr
            .steps
            .iter()
            .map(|s| s.theta_trace)
            .collect::<Vec<_>>()
    );
    let actions: Vec<f64> = bilqr.steps.iter().map(|s| s.action[1]).collect();
    assert_eq!(series(&["bilqr", "action", "a1"], 0), actions);
    assert_eq!(series(&["bilqr", "action", "a1"], 1), vec![-5.0; STEPS]);
    assert_eq!(series(&["bilqr", "action", "a1"], 2), vec![5.0; STEPS]);
    let iterations: Vec<f64> = bilqr.steps.iter().map(|s| s.iterations as f64).collect();
    assert_eq!(series(&["bilqr", "plan", "iterations"], 0), iterations);
    let terminations: Vec<String> = recording
        .temporal(&entity(&["bilqr", "plan", "termination"]))
        .iter()
        .map(|r| r.text.concat())
        .collect();
    let expected: Vec<String> = bilqr
        .steps
        .iter()
        .map(|s| harness::experiment::file_name_of(&s.termination))
        .collect();
    assert_eq!(terminations, expected);
    // A predicted horizon starts at the belief it was planned from, at that step.
    // One strip per state; the plan for x[3] starts at x[3]'s mean.
    let x3_means = series(&["bilqr", "state", "x3"], 1);
    assert_eq!(x3_means[1], bilqr.steps[0].belief_mean[3]);
    for (t, row) in recording
        .temporal(&entity(&["bilqr", "plan", "predicted", "state"]))
        .iter()
        .enumerate()
    {
        assert_eq!(row.strips.len(), 4);
        assert!(row.strips[3].len() > 1);
        let first = row.strips[3][0];
        assert_eq!(first, [t as f32, x3_means[t] as f32], "step {t}");
    }

    let document = recording.rows(&entity(&["experiment"]))[0].text.concat();
    assert!(
        document.contains("seed 0") && document.contains(&text),
        "{document}"
    );
    let status = &recording.rows(&entity(&["random+ekf", "status"]))[0].text;
    assert_eq!(status, &[format!("completed {STEPS} steps")]);
}

#[test]
fn cartpole_is_drawn_from_the_true_state_and_the_belief_mean() {
    let text = short_experiment("cartpole", "partial", &["random+ekf", "regression"], 1, 3);
    let (path, rollouts) = record_seed_zero("cartpole-drawing", &text);
    let recording = Decoded::read(&path);
    let random = rollouts["random+ekf"].as_ref().unwrap();
    let cart = recording.temporal(&entity(&["random+ekf", "cartpole", "true", "boxes"]));
    let pole = recording.temporal(&entity(&["random+ekf", "cartpole", "true", "lines"]));
    assert_eq!(cart.len(), 4);
    for t in 0..=3 {
        let (p, psi) = (random.state_at(t)[0], random.state_at(t)[1]);
        assert_eq!(cart[t].centers, [[p as f32, 0.0]]);
        let tip = [(p + psi.sin()) as f32, psi.cos() as f32];
        assert_eq!(pole[t].strips, [vec![[p as f32, 0.0], tip]]);
    }
    let belief = recording.temporal(&entity(&["random+ekf", "cartpole", "belief", "boxes"]));
    let mean = random.final_belief.mean[0];
    assert_eq!(belief[3].centers, [[mean as f32, 0.0]]);
    // A solver that does not apply leaves its status and nothing else.
    assert!(rollouts["regression"].is_err());
    let regression: Vec<&String> = recording
        .rows
        .keys()
        .filter(|p| p.starts_with("/regression"))
        .collect();
    assert_eq!(regression, [&entity(&["regression", "status"])]);
    let status = recording.rows(&entity(&["regression", "status"]))[0]
        .text
        .concat();
    assert!(status.starts_with("not applicable"), "{status}");
}

#[test]
fn mpc_records_its_predicted_mean_but_no_predicted_covariance() {
    const STEPS: usize = 3;
    let text = short_experiment("aircraft", "full", &["mpc+ekf"], 1, STEPS);
    let (path, rollouts) = record_seed_zero("aircraft-mpc", &text);
    let recording = Decoded::read(&path);
    let mpc = rollouts["mpc+ekf"].as_ref().unwrap();
    let predicted = |group| entity(&["mpc+ekf", "plan", "predicted", group]);
    assert!(!recording.rows.contains_key(&predicted("theta_trace")));
    let states = recording.temporal(&predicted("state"));
    let thetas = recording.temporal(&predicted("theta"));
    assert_eq!((states.len(), thetas.len()), (STEPS, STEPS));
    let x0_means = recording.series(&entity(&["mpc+ekf", "state", "x0"]), 1);
    for t in 0..STEPS {
        assert_eq!((states[t].strips.len(), thetas[t].strips.len()), (4, 8));
        let start = [t as f32, x0_means[t] as f32];
        assert_eq!(states[t].strips[0][0], start, "step {t}");
        // Certainty equivalence: θ stays at the mean it was planned with over the horizon.
        let theta = &thetas[t].strips[7];
        assert!(theta.iter().all(|p| p[1] == theta[0][1]), "step {t}");
    }
    assert_eq!(mpc.steps.len(), STEPS);
}

/// `+ /part/…`, a view's filter of one entity.
fn filter(parts: &[&str]) -> String {
    format!("+ {}", entity(parts))
}

/// Every filter of every view names an entity the recording holds, or a subtree (`/**`) with one:
/// no view is empty.
fn assert_no_empty_view(recording: &Decoded) {
    for view in &recording.blueprint().views {
        assert!(!view.contents.is_empty(), "{view:?}");
        for filter in &view.contents {
            let target = filter.strip_prefix("+ ").unwrap();
            let found = match target.strip_suffix("/**") {
                Some(root) => recording
                    .rows
                    .keys()
                    .any(|p| p.starts_with(&format!("{root}/"))),
                None => recording.rows.contains_key(target),
            };
            assert!(found, "{}: {filter} matches nothing", view.name);
        }
    }
}

/// The solver an entity filter belongs to: its first path part.
fn solver_of(filter: &str) -> String {
    let path = filter.strip_prefix("+ /").unwrap();
    let mut part = String::new();
    let mut chars = path.chars();
    while let Some(c) = chars.next() {
        match c {
            '\\' => part.extend(chars.next()),
            '/' => break,
            c => part.push(c),
        }
    }
    part
}

/// plotters' BLUE, RED and GREEN as RGBA: the SVG plots' first three solver colours.
const SVG_COLOURS: [u32; 3] = [0x0000_ffff, 0xff00_00ff, 0x00ff_00ff];

#[test]
fn recording_opens_on_a_blueprint_that_overlays_every_solver_that_applied() {
    const STEPS: usize = 4;
    let solvers = ["bilqr", "random+ekf", "regression"];
    let text = short_experiment("cartpole", "partial", &solvers, 1, STEPS);
    let (path, rollouts) = record_seed_zero("cartpole-blueprint", &text);
    assert!(
        rollouts["regression"].is_err(),
        "regression needs full observation"
    );
    let applied = ["bilqr", "random+ekf"];
    let recording = Decoded::read(&path);
    let blueprint = recording.blueprint();
    assert!(blueprint.activated, "the blueprint is not made active");
    assert_eq!(blueprint.timeline.as_deref(), Some("step"));
    // Seeds of a cell are told apart in the viewer's list, under the cell's name.
    assert_eq!(
        recording.application.as_deref(),
        Some("cartpole-partial-sysid")
    );
    assert_eq!(
        recording.rows(&entity(&["__properties"]))[0].names,
        ["seed 0"]
    );

    // One time-series view per quantity, with every solver that applied and only those.
    for (name, parts) in [
        ("m_p (kg): estimate ± 2σ", &["theta", "m_p"][..]),
        ("tr(Σθθ)", &["theta_trace"]),
        ("log p(θ̂)", &["log_p"]),
        ("input a[0] (N) and its bounds", &["action", "a0"]),
        ("planner iterations", &["plan", "iterations"]),
        ("ψ (rad)", &["state", "psi"]),
    ] {
        let view = blueprint.view(name);
        assert_eq!(view.class, "TimeSeries", "{name}");
        let expected: Vec<String> = applied
            .iter()
            .map(|s| filter(&[&[*s][..], parts].concat()))
            .collect();
        assert_eq!(view.contents, expected, "{name}");
    }
    // SysID records no cost. The plots hide their legends: `/status` is the key to the colours.
    assert!(!blueprint.views.iter().any(|v| v.name == "stage cost"));
    for view in blueprint.of_class("TimeSeries") {
        assert_eq!(view.legend, Some(false), "{view:?}");
    }

    // One cart-pole per 2-D view, one view per solver; the horizons in views of their own, only
    // for the planner that predicts.
    let drawings: BTreeSet<Vec<String>> = blueprint
        .of_class("2D")
        .iter()
        .filter(|v| v.contents.iter().any(|c| c.contains("cartpole")))
        .map(|v| v.contents.clone())
        .collect();
    let drawing = |solver| vec![format!("{}/**", filter(&[solver, "cartpole"]))];
    assert_eq!(
        drawings,
        BTreeSet::from([drawing("bilqr"), drawing("random+ekf")])
    );
    let horizons: BTreeSet<String> = blueprint
        .of_class("2D")
        .iter()
        .filter(|v| !v.contents.iter().any(|c| c.contains("cartpole")))
        .flat_map(|v| v.contents.clone())
        .collect();
    let predicted = |group| filter(&["bilqr", "plan", "predicted", group]);
    assert_eq!(
        horizons,
        BTreeSet::from([
            predicted("state"),
            predicted("theta"),
            predicted("theta_trace")
        ])
    );
    for view in &blueprint.views {
        let owners: BTreeSet<String> = view.contents.iter().map(|c| solver_of(c)).collect();
        if view.class == "2D" {
            assert_eq!(owners.len(), 1, "two solvers in one 2-D view: {view:?}");
        }
        assert!(!owners.contains("regression"), "{view:?}");
    }
    // The key: each solver's colour and status, in one document.
    let key_view = blueprint.view("solvers");
    assert_eq!(key_view.class, "TextDocument");
    assert_eq!(key_view.contents, [filter(&["status"])]);
    let key = recording.rows(&entity(&["status"]))[0].text.concat();
    for row in [
        "| bilqr | blue | completed 4 steps |",
        "| random+ekf | red | completed 4 steps |",
        "| regression | – | not applicable: ",
    ] {
        assert!(key.contains(row), "{key}");
    }
    assert_eq!(
        blueprint.view("experiment").contents,
        [filter(&["experiment"])]
    );
    assert_no_empty_view(&recording);

    // A solver's one colour, the SVG plots' one for its place among the solvers that applied.
    for (solver, colour) in applied.iter().zip(SVG_COLOURS) {
        let theta = recording.style(&entity(&[solver, "theta", "m_p"]));
        assert_eq!(theta.colours[1], colour, "{solver}");
        assert_eq!(theta.names[1], *solver);
        for parts in [
            &["theta_trace"][..],
            &["log_p"],
            &["plan", "iterations"],
            &["action", "a0"],
        ] {
            let style = recording.style(&entity(&[&[*solver][..], parts].concat()));
            assert_eq!(style.colours[0], colour, "{solver} {parts:?}");
        }
    }
    // The truth and the bounds are shared: one name and colour for every solver.
    let shared = |parts: &[&str], series: usize| -> BTreeSet<(u32, String)> {
        applied
            .iter()
            .map(|s| {
                let style = recording.style(&entity(&[&[*s][..], parts].concat()));
                (style.colours[series], style.names[series].clone())
            })
            .collect()
    };
    assert_eq!(shared(&["theta", "m_p"], 0).len(), 1);
    assert_eq!(shared(&["action", "a0"], 2).len(), 1);
}

#[test]
fn miac_recordings_hold_the_scorers_cost_and_success_and_lay_the_aircraft_out_in_grids() {
    const STEPS: usize = 4;
    let solvers = ["bilqr", "mpc+ekf"];
    let text = short_task("aircraft", "full", "miac", &solvers, 1, STEPS);
    let (path, rollouts) = record_seed_zero("aircraft-miac-blueprint", &text);
    let experiment = Experiment::from_toml(&text, &Registry::builtin()).unwrap();
    let recording = Decoded::read(&path);
    for solver in solvers {
        let rollout = rollouts[solver].as_ref().unwrap();
        let SeedOutcome::Completed(metrics) = score_rollout(&experiment.cell, rollout).outcome
        else {
            panic!("{solver} failed");
        };
        let costs = recording.series(&entity(&[solver, "stage_cost"]), 0);
        assert_eq!(costs.len(), STEPS);
        let expected: Vec<f64> = (0..STEPS)
            .map(|t| {
                let action = rollout.steps[t].action.as_slice();
                experiment
                    .cell
                    .cost
                    .stage(rollout.state_at(t).as_slice(), action)
            })
            .collect();
        assert_eq!(costs, expected, "{solver}");
        let mean = costs.iter().sum::<f64>() / STEPS as f64;
        let scored = metrics.cost.unwrap();
        assert!(
            (mean - scored).abs() <= 1e-12 * scored.abs(),
            "{solver}: {mean} ≠ {scored}"
        );
        let success = recording.series(&entity(&[solver, "success"]), 0);
        assert_eq!(success.len(), STEPS);
        assert_eq!(success.last().copied(), metrics.success, "{solver}");
        assert_eq!(
            recording.temporal(&entity(&[solver, "success"]))[0].step,
            Some(1)
        );
    }

    let blueprint = recording.blueprint();
    for group in ["states", "θ_A", "θ_B"] {
        assert!(
            blueprint.containers.contains(group),
            "{:?}",
            blueprint.containers
        );
    }
    for (name, parts) in [
        ("stage cost", &["stage_cost"][..]),
        ("success so far", &["success"]),
        ("x[2]", &["state", "x2"]),
        ("θ_B[3]: estimate ± 2σ", &["theta", "theta_b3"]),
        ("input a[1] and its bounds", &["action", "a1"]),
    ] {
        let expected: Vec<String> = solvers
            .iter()
            .map(|s| filter(&[&[*s][..], parts].concat()))
            .collect();
        assert_eq!(blueprint.view(name).contents, expected, "{name}");
    }
    // No drawing of the aircraft; MPC predicts its mean but no tr(Σθθ).
    assert!(
        !blueprint
            .views
            .iter()
            .any(|v| v.name.ends_with(" aircraft"))
    );
    assert!(
        blueprint
            .views
            .iter()
            .any(|v| v.name == "mpc+ekf: predicted states")
    );
    assert!(
        !blueprint
            .views
            .iter()
            .any(|v| v.name == "mpc+ekf: predicted tr(Σθθ)")
    );
    assert_no_empty_view(&recording);
}

fn miac(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_miac"))
        .args(args)
        .output()
        .unwrap()
}

/// `miac view ARGS` with only `path` on `PATH`.
fn miac_view(path: &Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_miac"))
        .arg("view")
        .args(args)
        .env("PATH", path)
        .output()
        .unwrap()
}

/// A `rerun` on `PATH` that writes its arguments, one a line, to `arguments` and exits with
/// `code`.
#[cfg(unix)]
fn fake_viewer(dir: &Path, arguments: &Path, code: i32) {
    use std::os::unix::fs::PermissionsExt;
    let script = dir.join("rerun");
    let text = format!(
        "#!/bin/sh\nprintf '%s\\n' \"$@\" > '{}'\nexit {code}\n",
        arguments.display()
    );
    std::fs::write(&script, text).unwrap();
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
}

/// Records seeds 0 and 1 of a short cart-pole run and of a short aircraft run into one folder of
/// a scratch folder `name`, which also holds an empty `bin/` for `PATH`: (scratch, recordings,
/// bin).
fn two_cells(name: &str) -> (PathBuf, PathBuf, PathBuf) {
    let dir = scratch_dir(name);
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let recordings = dir.join("recordings");
    for domain in ["cartpole", "aircraft"] {
        let file = dir.join(format!("{domain}.toml"));
        let text = short_experiment(domain, "full", &["random+ekf"], 2, 3);
        std::fs::write(&file, text).unwrap();
        let out = dir.join(domain);
        run_miac(&file, &out, &["--record", recordings.to_str().unwrap()]);
    }
    (dir, recordings, bin)
}

#[cfg(unix)]
#[test]
fn view_opens_files_and_folders_in_the_viewer_on_path_with_their_layout() {
    let (dir, recordings, bin) = two_cells("recording-view");
    let arguments = dir.join("arguments.txt");
    fake_viewer(&bin, &arguments, 0);
    let file = |name: &str| recordings.join(name).display().to_string();
    let (cartpole, aircraft) = ("cartpole-full-sysid", "aircraft-full-sysid");
    let seed = |cell: &str, k: u32| file(&format!("{cell}-seed-{k}.rrd"));
    let layout = |cell: &str| file(&format!("{cell}.rbl"));
    let opened = |args: &[&str]| -> Vec<String> {
        let _ = std::fs::remove_file(&arguments);
        let output = miac_view(&bin, args);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(output.status.success(), "{stderr}");
        assert!(!stderr.contains("warning"), "{stderr}");
        let written = std::fs::read_to_string(&arguments).unwrap();
        written.lines().map(str::to_owned).collect()
    };
    // One file: it and its cell's layout.
    assert_eq!(
        opened(&[&seed(cartpole, 1)]),
        [seed(cartpole, 1), layout(cartpole)]
    );
    // Several files of two cells: each cell's layout once, after the recordings.
    assert_eq!(
        opened(&[&seed(cartpole, 0), &seed(aircraft, 1), &seed(cartpole, 1)]),
        [
            seed(cartpole, 0),
            seed(aircraft, 1),
            seed(cartpole, 1),
            layout(cartpole),
            layout(aircraft)
        ]
    );
    // A folder: every recording in name order, then the layouts.
    assert_eq!(
        opened(&[recordings.to_str().unwrap()]),
        [
            seed(aircraft, 0),
            seed(aircraft, 1),
            seed(cartpole, 0),
            seed(cartpole, 1),
            layout(aircraft),
            layout(cartpole)
        ]
    );

    // The viewer's own failure is the command's.
    fake_viewer(&bin, &arguments, 3);
    let failed = miac_view(&bin, &[&seed(cartpole, 0)]);
    assert_eq!(failed.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert!(
        stderr.starts_with("error: ") && stderr.contains("exit"),
        "{stderr}"
    );

    // A recording without its layout opens, with a warning; a folder without recordings and a
    // file that is no recording are errors.
    fake_viewer(&bin, &arguments, 0);
    std::fs::remove_file(layout(aircraft)).unwrap();
    let output = miac_view(&bin, &[&seed(aircraft, 0)]);
    assert!(output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.starts_with("warning: ") && stderr.contains("no blueprint file"),
        "{stderr}"
    );
    for (path, problem) in [(&bin, "no recordings"), (&arguments, "not a recording")] {
        let output = miac_view(&bin, &[path.to_str().unwrap()]);
        assert_eq!(output.status.code(), Some(2));
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(
            stderr.starts_with("error: ") && stderr.contains(problem),
            "{stderr}"
        );
    }
}

#[test]
fn view_without_a_viewer_on_path_fails_and_says_how_to_install_it() {
    let (_, recordings, empty) = two_cells("recording-view-missing");
    let recording = recordings.join("cartpole-full-sysid-seed-0.rrd");
    let output = miac_view(&empty, &[recording.to_str().unwrap()]);
    assert_eq!(output.status.code(), Some(2));
    assert!(output.stdout.is_empty());
    let stderr = String::from_utf8_lossy(&output.stderr);
    let install = format!("pip install rerun-sdk=={}", harness::record::VIEWER_VERSION);
    assert!(stderr.starts_with("error: "), "{stderr}");
    assert!(stderr.contains(&install), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");

    // --print prints the command, and warns that there is no viewer to run it.
    let output = miac_view(&empty, &["--print", recording.to_str().unwrap()]);
    assert!(output.status.success());
    assert!(String::from_utf8_lossy(&output.stdout).starts_with("rerun "));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.starts_with("warning: ") && stderr.contains(&install),
        "{stderr}"
    );
}

#[test]
fn record_seeds_that_no_run_has_are_named_in_a_warning() {
    let dir = scratch_dir("recording-unmatched-seeds");
    let file = dir.join("experiment.toml");
    std::fs::write(
        &file,
        short_experiment("cartpole", "full", &["random+ekf"], 2, 3),
    )
    .unwrap();
    let recordings = dir.join("recordings");
    let record = ["--record", recordings.to_str().unwrap()];
    let stderr = run_miac(
        &file,
        &dir.join("out"),
        &[&record[..], &["--record-seeds", "5"]].concat(),
    );
    let warnings: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("warning:"))
        .collect();
    assert_eq!(
        warnings,
        [
            "warning: --record-seeds 5: seed 5 is in no run (the runs had seeds 0 to 1), so not recorded"
        ]
    );
    assert!(!recordings.exists() || std::fs::read_dir(&recordings).unwrap().next().is_none());

    // Seeds partly in the run: those in it are recorded, the others named.
    let stderr = run_miac(
        &file,
        &dir.join("out"),
        &[&record[..], &["--record-seeds", "1-4"]].concat(),
    );
    assert!(
        stderr.contains("--record-seeds 1-4: 3 seeds (2 to 4) are in no run"),
        "{stderr}"
    );
    assert!(recordings.join("cartpole-full-sysid-seed-1.rrd").is_file());
    let stderr = run_miac(
        &file,
        &dir.join("out"),
        &[&record[..], &["--record-seeds", "0-1"]].concat(),
    );
    assert!(!stderr.contains("warning"), "{stderr}");
}

/// An outside crate's binary (examples/custom-planner) runs the same CLI under its own name.
#[cfg(unix)]
#[test]
fn the_recordings_line_names_the_binary_that_runs() {
    let dir = scratch_dir("recording-binary-name");
    let file = dir.join("experiment.toml");
    std::fs::write(
        &file,
        short_experiment("cartpole", "full", &["random+ekf"], 1, 3),
    )
    .unwrap();
    let custom = dir.join("custom-planner");
    let _ = std::fs::remove_file(&custom);
    std::os::unix::fs::symlink(env!("CARGO_BIN_EXE_miac"), &custom).unwrap();
    let recordings = dir.join("recordings");
    let output = Command::new(&custom)
        .args(["run", file.to_str().unwrap(), "--out"])
        .arg(dir.join("out"))
        .args(["--record", recordings.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(output.status.success());
    let stdout = String::from_utf8_lossy(&output.stdout);
    let line = stdout
        .lines()
        .find(|l| l.contains(" recordings in "))
        .unwrap();
    assert!(line.contains("`custom-planner view FILE`"), "{line}");
    assert!(!line.contains("`miac "), "{line}");
}

fn run_miac(file: &Path, out: &Path, extra: &[&str]) -> String {
    let mut args = vec![
        "run",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(extra);
    let output = miac(&args);
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(output.status.success(), "{stderr}");
    stderr
}

fn result_files(out: &Path) -> Vec<Vec<u8>> {
    ["seeds.json", "seeds.csv", "summary.md"]
        .iter()
        .map(|f| std::fs::read(out.join(f)).unwrap())
        .collect()
}

#[test]
fn recording_changes_no_result_and_an_unwritable_folder_only_warns() {
    let dir = scratch_dir("recording-results");
    let file = dir.join("experiment.toml");
    std::fs::write(
        &file,
        short_experiment("cartpole", "full", &["bilqr", "random+ekf"], 3, 10),
    )
    .unwrap();
    let plain = dir.join("plain");
    run_miac(&file, &plain, &[]);

    let recorded = dir.join("recorded");
    let recordings = recordings_dir("recording-results-rrd");
    let stderr = run_miac(
        &file,
        &recorded,
        &[
            "--record",
            recordings.to_str().unwrap(),
            "--record-seeds",
            "0,2",
        ],
    );
    assert!(!stderr.contains("warning"), "{stderr}");
    assert_eq!(result_files(&recorded), result_files(&plain));
    let mut written: Vec<String> = std::fs::read_dir(&recordings)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    written.sort();
    let name = "cartpole-full-sysid";
    assert_eq!(
        written,
        [
            format!("{name}-seed-0.rrd"),
            format!("{name}-seed-2.rrd"),
            format!("{name}.rbl")
        ]
    );
    let first = recordings.join(&written[0]);
    let view = miac(&["view", "--print", first.to_str().unwrap()]);
    assert!(view.status.success());
    let command = String::from_utf8_lossy(&view.stdout);
    let layout = recordings.join(&written[2]);
    assert_eq!(
        command.trim(),
        format!("rerun {} {}", first.display(), layout.display())
    );
    let missing = miac(&["view", dir.join("missing.rrd").to_str().unwrap()]);
    assert_eq!(missing.status.code(), Some(2));

    // A folder below a regular file cannot be created, whoever runs the test.
    let blocked = dir.join("experiment.toml").join("recordings");
    let unwritable = dir.join("unwritable");
    let stderr = run_miac(&file, &unwritable, &["--record", blocked.to_str().unwrap()]);
    let warnings: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("warning:"))
        .collect();
    assert_eq!(warnings.len(), 1, "{stderr}");
    assert!(
        warnings[0].contains("recording stopped") && warnings[0].contains("not affected"),
        "{stderr}"
    );
    assert_eq!(result_files(&unwritable), result_files(&plain));
}

#[cfg(target_os = "linux")]
#[test]
fn a_full_disk_stops_recording_with_one_warning_and_the_same_results() {
    let registry = Registry::builtin();
    let text = short_experiment("aircraft", "full", &["random+ekf"], 3, 10);
    let experiment = Experiment::from_toml(&text, &registry).unwrap();
    let record = RecordOptions {
        dir: scratch_dir("recording-full-disk"),
        seeds: None,
    };
    let warnings = Mutex::new(Vec::new());
    let warn = |w: &str| warnings.lock().unwrap().push(w.to_owned());
    let recorder = Recorder::new(&experiment, &record);
    // Every write to /dev/full fails with "no space left on device".
    let partials: Vec<PathBuf> = (0..3)
        .map(|seed| recorder.path_of(Seed(seed)).with_extension("rrd.part"))
        .collect();
    for partial in &partials {
        std::os::unix::fs::symlink("/dev/full", partial).unwrap();
    }
    for seed in 0..3 {
        if let Some(recording) = recorder.open(Seed(seed), &warn) {
            recording.close(&warn);
        }
    }
    let report = recorder.report();
    assert!(report.files.is_empty());
    // The failed seed leaves nothing behind; the others were never opened.
    assert!(std::fs::symlink_metadata(&partials[0]).is_err());
    assert!(std::fs::symlink_metadata(&partials[1]).is_ok());
    let warnings = warnings.into_inner().unwrap();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(
        warnings[0].contains(&report.stopped.unwrap()),
        "{warnings:?}"
    );

    let options = RunOptions {
        threads: Some(1),
        ..RunOptions::default()
    };
    let plain = harness::run(&experiment, &registry, &options).unwrap();
    let recordings = Recordings::new(record.clone());
    let recorded =
        harness::run_observed(&experiment, &registry, &options, &NoStore, &recordings).unwrap();
    assert!(recordings.report().stopped.is_some());
    let scores = |r: &harness::ExperimentResults| {
        r.solvers
            .iter()
            .map(|s| s.outcome.as_ref().map(|o| o.seeds.clone()).ok())
            .collect::<Vec<_>>()
    };
    assert_eq!(scores(&recorded), scores(&plain));
}

/// The threads of this process (Linux).
#[cfg(target_os = "linux")]
fn threads() -> usize {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("Threads:")).unwrap();
    line["Threads:".len()..].trim().parse().unwrap()
}

/// Each stream into memory that rerun 0.36's `Blueprint::send` makes keeps two threads for good;
/// a recorder that made one per recording would leave hundreds here. The other tests of this
/// binary run alongside, so the bound leaves room for their threads.
#[cfg(target_os = "linux")]
#[test]
fn recording_many_seeds_leaves_no_threads_behind() {
    const RECORDINGS: usize = 100;
    let registry = Registry::builtin();
    let text = short_experiment("aircraft", "full", &["random+ekf"], 1, 2);
    let experiment = Experiment::from_toml(&text, &registry).unwrap();
    let options = RecordOptions {
        dir: scratch_dir("recording-threads"),
        seeds: None,
    };
    let recorder = Recorder::new(&experiment, &options);
    let before = threads();
    for _ in 0..RECORDINGS {
        let recording = recorder.open(Seed(0), &|w| panic!("{w}")).unwrap();
        recording.close(&|w| panic!("{w}"));
    }
    let after = threads();
    assert!(
        after < before + 60,
        "{before} threads before {RECORDINGS} recordings, {after} after"
    );
}
