//! Result files are byte-identical when the same experiment runs twice, and with 1 or 2 rayon
//! threads (docs/spec.md §5: seed k fixes everything; wall times live apart in timings.json).

mod common;

use std::path::Path;
use std::process::Command;

use common::{experiment_toml, scratch_dir};

fn run_miac(file: &Path, out: &Path, threads: &str) {
    let status = Command::new(env!("CARGO_BIN_EXE_miac"))
        .args([
            "run",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(["--threads", threads])
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
}

#[test]
fn result_files_are_byte_identical_across_runs_and_thread_counts() {
    let dir = scratch_dir("determinism");
    // Aircraft MIAC: diverged seeds, cost and success columns, and many distinct numbers.
    let file = dir.join("experiment.toml");
    std::fs::write(
        &file,
        experiment_toml("aircraft", "full", "miac", &["random+ekf"], 60),
    )
    .unwrap();
    let runs = [("one", "1"), ("two", "2"), ("two-again", "2")];
    for (name, threads) in runs {
        run_miac(&file, &dir.join(name), threads);
    }
    for result in ["seeds.json", "seeds.csv", "summary.md"] {
        let read = |run: &str| std::fs::read(dir.join(run).join(result)).unwrap();
        let reference = read("one");
        assert!(
            reference.len() > 1000 || result == "summary.md",
            "{result} is too short"
        );
        for (name, _) in &runs[1..] {
            assert!(read(name) == reference, "{result} of run {name} differs");
        }
    }
    assert!(dir.join("one").join("timings.json").exists());
}
