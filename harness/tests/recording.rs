//! Rerun recordings (issue 5): read back with the rerun crate's own decoder they hold the
//! rollouts' own numbers on the `step` and `time` timelines and end with a footer; recording never
//! changes a result, and a recording that cannot be written stops with one warning.
//!
//! `MIAC_RECORDINGS_DIR` keeps the recordings for `rerun rrd verify` (see `.ci/run`).

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

use common::{experiment_toml, scratch_dir};
use harness::record::has_footer;
use harness::{
    Experiment, NoStore, RecordOptions, Recorder, Recordings, Registry, Rollout, RunOptions, Seed,
    rollout,
};
use rerun::archetypes::{Boxes2D, LineStrips2D, Scalars, TextDocument, TextLog};
use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};
use rerun::{ComponentDescriptor, EntityPath, EntityPathPart};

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

/// `experiment_toml` with an episode of `steps` steps.
fn short_experiment(
    domain: &str,
    observability: &str,
    solvers: &[&str],
    seeds: u32,
    steps: usize,
) -> String {
    experiment_toml(domain, observability, "sysid", solvers, seeds).replacen(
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
}

/// Every row of a recording by entity path, and whether the stream ended with its footer.
struct Decoded {
    rows: BTreeMap<String, Vec<Row>>,
    has_manifest: bool,
}

impl Decoded {
    fn read(path: &Path) -> Self {
        let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
        let mut decoder = DecoderApp::decode_eager(file).unwrap();
        let mut rows: BTreeMap<String, Vec<Row>> = BTreeMap::new();
        for message in decoder.by_ref() {
            if let LogMsg::ArrowMsg(_, arrow) = message.unwrap() {
                let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
                rows.entry(chunk.entity_path().to_string())
                    .or_default()
                    .extend(decode_chunk(&chunk));
            }
        }
        // The decoder reads RRD manifests from the footer only.
        let has_manifest = !decoder.rrd_manifests().unwrap().is_empty();
        Self { rows, has_manifest }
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
    rows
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
    assert!(has_footer(&path).is_ok());
    let recording = Decoded::read(&path);
    assert!(recording.has_manifest, "the stream ends without its footer");

    // Entity paths: the experiment, and the same subtree per solver; only BiLQR predicts.
    let states: Vec<String> = (0..4).map(|i| format!("x{i}")).collect();
    let thetas: Vec<String> = ["a", "b"]
        .iter()
        .flat_map(|m| (0..4).map(move |i| format!("theta_{m}{i}")))
        .collect();
    let mut expected = BTreeSet::from([entity(&["experiment"])]);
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
    // A predicted horizon starts at the belief it was planned from, at that step's time.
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
        assert_eq!(
            first,
            [(t as f64 * 0.1) as f32, x3_means[t] as f32],
            "step {t}"
        );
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
    let cart = recording.temporal(&entity(&["random+ekf", "cartpole", "true", "cart"]));
    let pole = recording.temporal(&entity(&["random+ekf", "cartpole", "true", "pole"]));
    assert_eq!(cart.len(), 4);
    for t in 0..=3 {
        let (p, psi) = (random.state_at(t)[0], random.state_at(t)[1]);
        assert_eq!(cart[t].centers, [[p as f32, 0.0]]);
        let tip = [(p + psi.sin()) as f32, psi.cos() as f32];
        assert_eq!(pole[t].strips, [vec![[p as f32, 0.0], tip]]);
    }
    let belief = recording.temporal(&entity(&["random+ekf", "cartpole", "belief", "cart"]));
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
        let start = [(t as f64 * 0.1) as f32, x0_means[t] as f32];
        assert_eq!(states[t].strips[0][0], start, "step {t}");
        // Certainty equivalence: θ stays at the mean it was planned with over the horizon.
        let theta = &thetas[t].strips[7];
        assert!(theta.iter().all(|p| p[1] == theta[0][1]), "step {t}");
    }
    assert_eq!(mpc.steps.len(), STEPS);
}

fn miac(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_miac"))
        .args(args)
        .output()
        .unwrap()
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
        [format!("{name}-seed-0.rrd"), format!("{name}-seed-2.rrd")]
    );
    let first = recordings.join(&written[0]);
    let view = miac(&["view", first.to_str().unwrap()]);
    assert!(view.status.success());
    let command = String::from_utf8_lossy(&view.stdout);
    assert_eq!(command.trim(), format!("rerun {}", first.display()));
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
