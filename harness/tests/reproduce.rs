//! `miac reproduce` (issue 6): its results folder is byte-identical across runs and thread counts
//! (timings.json excepted), and a run resumed after a kill, or from truncated, garbled, stale or
//! missing per-seed files, ends with the bytes of a clean run; recordings change nothing.

mod common;

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use common::{assert_same_results, scratch_dir, tree};

const SEEDS: &str = "3";

fn experiments() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments")
}

fn command(experiments: &Path, out: &Path, threads: &str) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_miac"));
    command
        .args(["reproduce", "--seeds", SEEDS, "--threads", threads])
        .arg("--experiments")
        .arg(experiments)
        .arg("--out")
        .arg(out);
    command
}

/// Runs `miac reproduce` to the end; returns its stderr.
fn reproduce(experiments: &Path, out: &Path, threads: &str) -> String {
    let Output { status, stderr, .. } = command(experiments, out, threads).output().unwrap();
    let stderr = String::from_utf8_lossy(&stderr).into_owned();
    assert!(status.success(), "{stderr}");
    stderr
}

#[test]
fn results_are_byte_identical_across_runs_and_thread_counts() {
    let dir = scratch_dir("reproduce-determinism");
    let runs = [("one", "1"), ("two", "2"), ("two-again", "2")];
    for (name, threads) in runs {
        reproduce(&experiments(), &dir.join(name), threads);
    }
    let files = tree(&dir.join("one"));
    for expected in [
        "table1.md",
        "table1.tex",
        "table2.md",
        "table2.tex",
        "time_varying.md",
        "time_varying.svg",
        "log_p_over_time_table1-aircraft-partial.svg",
        "table2-cartpole-upright-full/summary.md",
        "time-varying/seeds/bilqr/2.json",
    ] {
        assert!(
            files.contains_key(Path::new(expected)),
            "{expected} is missing"
        );
    }
    for (name, _) in &runs[1..] {
        assert_same_results(&dir.join("one"), &dir.join(name));
    }
}

/// Replaces the first digit after `"theta_trace":` with another digit.
fn garble(path: &Path) {
    let mut text = fs::read_to_string(path).unwrap();
    let at = text.find("\"theta_trace\":").unwrap();
    let digit = at + text[at..].find(|c: char| c.is_ascii_digit()).unwrap();
    let new = if &text[digit..=digit] == "7" {
        "3"
    } else {
        "7"
    };
    text.replace_range(digit..=digit, new);
    fs::write(path, text).unwrap();
}

#[test]
fn resumed_runs_end_with_the_bytes_of_a_clean_run() {
    let dir = scratch_dir("reproduce-resume");
    let experiments = dir.join("experiments");
    for table in ["table1", "table2"] {
        fs::create_dir_all(experiments.join(table)).unwrap();
        for entry in fs::read_dir(self::experiments().join(table)).unwrap() {
            let path = entry.unwrap().path();
            fs::copy(
                &path,
                experiments.join(table).join(path.file_name().unwrap()),
            )
            .unwrap();
        }
    }
    fs::copy(
        self::experiments().join("time-varying.toml"),
        experiments.join("time-varying.toml"),
    )
    .unwrap();
    let (clean, resumed) = (dir.join("clean"), dir.join("resumed"));
    reproduce(&experiments, &clean, "2");

    // Killed part-way: once the fourth cell has begun to write its seeds.
    let mut child = command(&experiments, &resumed, "2")
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let fourth = resumed.join("table1-aircraft-partial").join("seeds");
    while !fourth.exists() && started.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let stderr = reproduce(&experiments, &resumed, "2");
    assert!(
        stderr.contains("table1-cartpole-full: 9 rollouts (9 resumed)"),
        "{stderr}"
    );
    assert_same_results(&clean, &resumed);

    // Truncated, garbled, from another cell, missing, and a temporary file of a killed write.
    let seed_file = |cell: &str, solver: &str, seed: u32| {
        resumed
            .join(cell)
            .join("seeds")
            .join(solver)
            .join(format!("{seed}.json"))
    };
    let truncated = seed_file("table1-cartpole-full", "bilqr", 0);
    let text = fs::read(&truncated).unwrap();
    fs::write(&truncated, &text[..text.len() / 2]).unwrap();
    garble(&seed_file("table2-aircraft-full", "mpc+ekf", 1));
    fs::copy(
        seed_file("table1-cartpole-full", "random+ekf", 2),
        seed_file("table2-cartpole-full", "random+ekf", 2),
    )
    .unwrap();
    fs::remove_file(seed_file("time-varying", "bilqr", 1)).unwrap();
    let temporary = seed_file("table1-cartpole-full", "bilqr", 1).with_file_name(".1.json.1.tmp");
    fs::write(&temporary, "{").unwrap();
    let stderr = reproduce(&experiments, &resumed, "2");
    for line in [
        "table1-cartpole-full: 9 rollouts (8 resumed) in",
        "recomputed 0 stale and 1 corrupt",
        // Five solvers (the oracle among them) on three seeds.
        "table2-cartpole-full: 15 rollouts (14 resumed) in",
        "recomputed 1 stale and 0 corrupt",
        "time-varying: 6 rollouts (5 resumed) in",
    ] {
        assert!(stderr.contains(line), "{line:?} not in {stderr}");
    }
    // Each damaged file is said once, by name, with what is wrong with it.
    let empty = seed_file("table1-aircraft-full", "bilqr", 2);
    for (file, why) in [
        (&truncated, "is truncated"),
        (
            &seed_file("table2-aircraft-full", "mpc+ekf", 1),
            "does not match its checksum",
        ),
    ] {
        let warning = format!("warning: {} {why}; its seed runs again", file.display());
        let said = stderr.lines().filter(|l| *l == warning).count();
        assert_eq!(said, 1, "{warning:?} in {stderr}");
    }
    assert!(!temporary.exists());
    assert_same_results(&clean, &resumed);
    fs::write(&empty, "").unwrap();
    let stderr = reproduce(&experiments, &resumed, "2");
    let warning = format!("warning: {} is empty; its seed runs again", empty.display());
    assert!(
        stderr.lines().any(|l| l == warning),
        "{warning:?} not in {stderr}"
    );
    assert_same_results(&clean, &resumed);

    // A changed experiment makes its cell's files stale: they are recomputed, not trusted.
    let file = experiments.join("table1").join("cartpole-full.toml");
    let text = fs::read_to_string(&file).unwrap() + "\n[bilqr]\ntolerance = 0.01\n";
    fs::write(&file, text).unwrap();
    let stderr = reproduce(&experiments, &resumed, "2");
    assert!(
        stderr.contains("table1-cartpole-full: 9 rollouts (0 resumed)")
            && stderr.contains("recomputed 9 stale"),
        "{stderr}"
    );
    let changed = dir.join("changed");
    reproduce(&experiments, &changed, "2");
    assert_same_results(&changed, &resumed);
    let seeds_json = |run: &Path| fs::read(run.join("table1-cartpole-full").join("seeds.json"));
    assert_ne!(seeds_json(&clean).unwrap(), seeds_json(&changed).unwrap());
}

fn reproduce_recording(out: &Path, recordings: &Path) -> String {
    let Output { status, stderr, .. } = command(&experiments(), out, "2")
        .arg("--record")
        .arg(recordings)
        .args(["--record-seeds", "1"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&stderr).into_owned();
    assert!(status.success(), "{stderr}");
    stderr
}

fn modified(path: &Path) -> std::time::SystemTime {
    fs::metadata(path).unwrap().modified().unwrap()
}

#[test]
fn recording_changes_no_result_and_a_resumed_run_records_only_what_is_missing() {
    let dir = scratch_dir("reproduce-recording");
    let (plain, recorded, recordings) = (
        dir.join("plain"),
        dir.join("recorded"),
        dir.join("recordings"),
    );
    reproduce(&experiments(), &plain, "2");
    let stderr = reproduce_recording(&recorded, &recordings);
    assert!(!stderr.contains("warning"), "{stderr}");
    assert_same_results(&plain, &recorded);
    let (files, layouts): (Vec<PathBuf>, Vec<PathBuf>) = fs::read_dir(&recordings)
        .unwrap()
        .map(|e| e.unwrap().path())
        .partition(|p| p.extension().is_some_and(|e| e == "rrd"));
    // One recording of seed 1 per cell, and each cell's layout.
    assert_eq!(files.len(), harness::paper::CELLS.len(), "{files:?}");
    assert_eq!(layouts.len(), harness::paper::CELLS.len(), "{layouts:?}");
    for file in &files {
        assert!(file.to_str().unwrap().ends_with("-seed-1.rrd"), "{file:?}");
        harness::record::is_complete(file).unwrap();
        let layout = file.to_str().unwrap().replace("-seed-1.rrd", ".rbl");
        harness::record::has_footer(Path::new(&layout)).unwrap();
    }

    // Everything is stored and recorded: nothing runs again, no recording is rewritten.
    let aircraft = recordings.join("table1-aircraft-full-seed-1.rrd");
    let before = modified(&aircraft);
    let stderr = reproduce_recording(&recorded, &recordings);
    assert!(
        stderr.contains("table1-aircraft-full: 9 rollouts (9 resumed)"),
        "{stderr}"
    );
    assert_eq!(modified(&aircraft), before);

    // A missing recording runs its seed's solvers again, and only those.
    fs::remove_file(&aircraft).unwrap();
    let stderr = reproduce_recording(&recorded, &recordings);
    assert!(
        stderr.contains("table1-aircraft-full: 9 rollouts (6 resumed)")
            && stderr.contains("table1-cartpole-full: 9 rollouts (9 resumed)"),
        "{stderr}"
    );
    harness::record::is_complete(&aircraft).unwrap();
    assert_same_results(&plain, &recorded);
}

/// Every path below `dir` whose name ends with `suffix`.
fn files_ending(dir: &Path, suffix: &str) -> Vec<PathBuf> {
    let mut found = Vec::new();
    for entry in fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            found.extend(files_ending(&path, suffix));
        } else if path.to_string_lossy().ends_with(suffix) {
            found.push(path);
        }
    }
    found
}

#[test]
fn a_second_writer_is_refused_and_a_killed_one_is_taken_over() {
    let dir = scratch_dir("reproduce-writers");
    let clean = dir.join("clean");
    reproduce(&experiments(), &clean, "1");

    // Two runs started together on one folder: one runs, the other is refused before it writes.
    let shared = dir.join("shared");
    let spawn = |out: &Path| {
        command(&experiments(), out, "1")
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (first, second) = (spawn(&shared), spawn(&shared));
    let outputs = [first.wait_with_output(), second.wait_with_output()].map(Result::unwrap);
    let refused: Vec<String> = outputs
        .iter()
        .filter(|o| !o.status.success())
        .map(|o| {
            assert_eq!(o.status.code(), Some(2));
            String::from_utf8_lossy(&o.stderr).into_owned()
        })
        .collect();
    assert_eq!(refused.len(), 1, "{refused:?}");
    let error = &refused[0];
    assert_eq!(error.lines().count(), 1, "{error}");
    let expected = format!(
        "error: {} is being written by another run, `",
        shared.display()
    );
    assert!(
        error.starts_with(&expected) && error.contains(" (pid "),
        "{error}"
    );
    assert_same_results(&clean, &shared);

    // A run killed part-way leaves its registration and maybe a temporary file; the next run
    // takes over with one warning and ends with the bytes of a clean run.
    let killed = dir.join("killed");
    let mut child = command(&experiments(), &killed, "1")
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let seeds = killed.join("table1-aircraft-full").join("seeds");
    while !seeds.exists() && started.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(files_ending(&killed.join(".writers"), ".json").len(), 1);
    let stderr = reproduce(&experiments(), &killed, "1");
    let warnings: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("warning:"))
        .collect();
    assert_eq!(warnings.len(), 1, "{stderr}");
    assert!(warnings[0].contains("taking over from `"), "{stderr}");
    assert!(!stderr.contains("error:"), "{stderr}");
    assert_same_results(&clean, &killed);
    assert!(files_ending(&killed, ".tmp").is_empty());
    assert!(files_ending(&killed.join(".writers"), ".json").is_empty());
}

fn miac_in(out: &Path, args: &[&str]) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_miac"));
    command
        .args(args)
        .args(["--seeds", SEEDS])
        .arg("--experiments")
        .arg(experiments())
        .arg("--out")
        .arg(out);
    command
}

/// Runs shards `indices` of `count` at once on `out`, each on one thread; all must succeed.
fn run_shards(out: &Path, indices: impl Iterator<Item = u32>, count: u32) {
    let children: Vec<_> = indices
        .map(|i| {
            miac_in(out, &["reproduce", "--threads", "1"])
                .args(["--shard", &format!("{i}/{count}")])
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    for child in children {
        let output = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(output.status.success(), "{stderr}");
        assert!(!stderr.contains("warning:"), "{stderr}");
    }
}

fn merge(out: &Path) -> Output {
    miac_in(out, &["merge"]).output().unwrap()
}

#[test]
fn shards_on_one_folder_merge_to_the_bytes_of_one_run() {
    let dir = scratch_dir("reproduce-shards");
    let clean = dir.join("clean");
    reproduce(&experiments(), &clean, "2");
    for count in [1, 3, 8] {
        let out = dir.join(format!("{count}-shards"));
        run_shards(&out, 1..=count, count);
        // A shard writes per-seed files only.
        assert!(!out.join("table1.md").exists());
        let merged = merge(&out);
        assert!(
            merged.status.success(),
            "{}",
            String::from_utf8_lossy(&merged.stderr)
        );
        assert_same_results(&clean, &out);
    }

    // A shard killed part-way and run again completes to the same bytes.
    let out = dir.join("killed-shard");
    run_shards(&out, [1, 3].into_iter(), 3);
    let mut child = miac_in(&out, &["reproduce", "--threads", "1", "--shard", "2/3"])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let seeds = out.join("table1-cartpole-partial").join("seeds");
    while !seeds.exists() && started.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let incomplete = merge(&out);
    assert_eq!(incomplete.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&incomplete.stderr);
    assert!(
        stderr.lines().any(|l| l.starts_with("missing: ")),
        "{stderr}"
    );
    assert!(
        stderr.lines().last().unwrap().starts_with("error: "),
        "{stderr}"
    );
    assert!(
        !out.join("table1.md").exists(),
        "an incomplete merge wrote tables"
    );
    let again = miac_in(&out, &["reproduce", "--threads", "1", "--shard", "2/3"])
        .output()
        .unwrap();
    assert!(again.status.success());
    assert!(merge(&out).status.success());
    assert_same_results(&clean, &out);

    // A missing unit is named, and the merge fails.
    let removed = Path::new("table2-aircraft-full/seeds/mpc+ekf/1.json");
    fs::remove_file(out.join(removed)).unwrap();
    let incomplete = merge(&out);
    assert_eq!(incomplete.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&incomplete.stderr);
    let missing: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("missing: "))
        .collect();
    assert_eq!(
        missing,
        ["missing: table2-aircraft-full · mpc+ekf · seed 1"],
        "{stderr}"
    );
}

/// A Slurm task requeued while its first copy still runs (issue 34): two copies of one shard at
/// once are let through, the later one says so with one warning, and as both write the same
/// per-seed files, byte for byte, the merge still holds the bytes of one run.
#[test]
fn a_shard_running_twice_at_once_is_harmless() {
    let dir = scratch_dir("reproduce-twins");
    let clean = dir.join("clean");
    reproduce(&experiments(), &clean, "1");
    let out = dir.join("twins");
    let copies: Vec<_> = ["1/2", "1/2", "2/2"]
        .iter()
        .map(|shard| {
            miac_in(&out, &["reproduce", "--threads", "1", "--shard", shard])
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let mut warnings = Vec::new();
    for child in copies {
        let output = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
        assert!(output.status.success(), "{stderr}");
        warnings.extend(
            stderr
                .lines()
                .filter(|l| l.starts_with("warning:"))
                .map(str::to_owned),
        );
    }
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(
        warnings[0].contains("shard 1/2 of this run is running twice, here and as pid "),
        "{warnings:?}"
    );
    assert!(merge(&out).status.success());
    assert_same_results(&clean, &out);
    assert!(files_ending(&out, ".tmp").is_empty());
}
