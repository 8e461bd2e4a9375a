//! The `miac` binary on bad input: each mistake gets one line `error: …` on stderr that names the
//! field (and the known names where there are some), exit code 2, and never a panic.

mod common;

use std::path::PathBuf;
use std::process::{Command, Output};

use common::{experiment_toml, scratch_dir};

fn miac(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_miac"))
        .args(args)
        .output()
        .unwrap()
}

fn write(name: &str, text: &str) -> PathBuf {
    let file = scratch_dir(&format!("bad-input-{name}")).join("experiment.toml");
    std::fs::write(&file, text).unwrap();
    file
}

fn quickstart() -> String {
    experiment_toml("cartpole", "full", "sysid", &["random+ekf"], 3)
}

/// `text` with `from` replaced by `to`, which must be there: a test whose edit missed would run a
/// valid file and test nothing.
fn replaced(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "{from:?} is not in {text}");
    text.replace(from, to)
}

/// Runs `miac run` on `text` and checks for a one-line error containing every piece of `expected`.
fn assert_refused(name: &str, text: &str, expected: &[&str]) {
    assert_refused_with(name, text, &[], expected);
}

/// [`assert_refused`] with more arguments after the file.
fn assert_refused_with(name: &str, text: &str, args: &[&str], expected: &[&str]) {
    let file = write(name, text);
    let mut all = vec![
        "run",
        file.to_str().unwrap(),
        "--out",
        "/nonexistent/never-written",
    ];
    all.extend(args);
    let out = miac(&all);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
    assert_eq!(stderr.lines().count(), 1, "{name}: not one line: {stderr}");
    assert!(stderr.starts_with("error: "), "{name}: {stderr}");
    assert!(!stderr.contains("panicked"), "{name}: {stderr}");
    for piece in expected {
        assert!(stderr.contains(piece), "{name}: {stderr:?} lacks {piece:?}");
    }
    assert!(out.stdout.is_empty(), "{name}: printed results");
}

#[test]
fn malformed_toml_names_the_line() {
    let text = quickstart().replace("seeds = 3", "seeds = ");
    assert_refused("malformed", &text, &["line 6", "seeds ="]);
}

#[test]
fn unknown_field_is_named() {
    let text = quickstart().replace("seeds = 3", "seeds = 3\ncolour = \"red\"");
    assert_refused("unknown-field", &text, &["unknown field `colour`"]);
    let text = quickstart() + "\n[bilqr]\nhorizn = 3\n";
    assert_refused(
        "unknown-setting",
        &text,
        &["unknown field `horizn`", "horizon"],
    );
}

#[test]
fn unknown_domain_lists_the_known_ones() {
    let text = replaced(
        &quickstart(),
        "domain = \"cartpole\"",
        "domain = \"pendulum\"",
    );
    let expected = [
        "domain: \"pendulum\" is not available",
        "known: cartpole, cartpole-upright, aircraft",
    ];
    assert_refused("unknown-domain", &text, &expected);
    let text = quickstart()
        .replace("domain = \"cartpole\"", "domain = \"cartpole-upright\"")
        .replace("\"full\"", "\"partial\"");
    assert_refused(
        "upright-partial",
        &text,
        &["observability", "partial", "full"],
    );
}

#[test]
fn unknown_solver_lists_the_known_ones() {
    let text = replaced(
        &quickstart(),
        "[\"random+ekf\"]",
        "[\"random+ekf\", \"magic\"]",
    );
    assert_refused(
        "unknown-solver",
        &text,
        &[
            "solvers",
            "\"magic\"",
            "known: bilqr, random+ekf, regression, mpc+ekf, mpc+regression",
        ],
    );
}

#[test]
fn negative_and_nan_noise_are_refused() {
    let text = quickstart() + "\n[plant]\nw_x = [0.5, -0.1, 0.5, 0.1]\n";
    assert_refused("negative", &text, &["plant.w_x", "-0.1", "≥ 0"]);
    let text = quickstart() + "\n[plant]\nv = [nan, 0.01, 0.01, 0.01]\n";
    assert_refused("nan", &text, &["plant.v", "NaN", "> 0"]);
    let text = quickstart() + "\n[plant]\nw_theta = [inf]\n";
    assert_refused("inf", &text, &["plant.w_theta", "inf"]);
}

#[test]
fn zero_seeds_are_refused() {
    let text = quickstart().replace("seeds = 3", "seeds = 0");
    assert_refused("zero-seeds", &text, &["seeds", "from 1 to"]);
    let text = quickstart().replace("seeds = 3", "seeds = -2");
    assert_refused("negative-seeds", &text, &["seeds = -2"]);
}

#[test]
fn dimension_mismatch_names_the_field_and_the_sizes() {
    let text = quickstart() + "\n[plant]\nw_x = [0.5, 0.1, 0.5]\n";
    assert_refused(
        "w_x-size",
        &text,
        &["plant.w_x: has 3 entries, cartpole-full needs 4"],
    );
    let text = replaced(&quickstart(), "q = [0.0, 0.0, 0.0, 0.0]", "q = [0, 0]");
    assert_refused("q-size", &text, &["cost.q", "2 entries", "needs 4"]);
    let text = experiment_toml("aircraft", "partial", "sysid", &["random+ekf"], 3)
        + "\n[plant]\nv = [1, 1, 1, 1]\n";
    assert_refused(
        "v-size",
        &text,
        &["plant.v: has 4 entries, aircraft-partial needs 3"],
    );
}

#[test]
fn bad_settings_and_arguments_are_refused() {
    let text = quickstart() + "\n[bilqr]\nhorizon = 0\n";
    assert_refused("horizon", &text, &["bilqr.horizon", "0"]);
    let out = miac(&["run", "/nonexistent/experiment.toml"]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.starts_with("error: cannot read /nonexistent/experiment.toml"),
        "{stderr}"
    );
    let file = write("seeds-flag", &quickstart());
    let out = miac(&["run", file.to_str().unwrap(), "--seeds", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(String::from_utf8_lossy(&out.stderr).lines().count(), 1);
}

#[test]
fn solvers_and_reference_flags_are_checked_like_the_file() {
    let text = experiment_toml("cartpole", "full", "sysid", &["random+ekf", "bilqr"], 3);
    let known = ["known: bilqr, random+ekf"];
    assert_refused_with(
        "solvers-unknown",
        &text,
        &["--solvers", "bilqr,chirp"],
        &known,
    );
    assert_refused_with(
        "solvers-twice",
        &text,
        &["--solvers", "bilqr,random+ekf,bilqr"],
        &["solvers: \"bilqr\" is listed twice"],
    );
    assert_refused_with(
        "reference-absent",
        &text,
        &["--solvers", "bilqr", "--reference", "random+ekf"],
        &["reference: \"random+ekf\" is not among the solvers; choose one of: bilqr"],
    );
    let text = text.replace("seeds = 3", "seeds = 3\nreference = \"mpc+ekf\"");
    assert_refused("reference-field", &text, &["reference: \"mpc+ekf\""]);
}

#[test]
fn a_good_experiment_writes_its_four_result_files() {
    let file = write("good", &quickstart());
    let out_dir = file.parent().unwrap().join("results");
    let out = miac(&[
        "run",
        file.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("| random+ekf | "), "{stdout}");
    for name in ["seeds.json", "seeds.csv", "summary.md", "timings.json"] {
        assert!(out_dir.join(name).is_file(), "{name} missing");
    }
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("seeds.json")).unwrap()).unwrap();
    assert_eq!(json["results"].as_array().unwrap().len(), 3);
    let names = |dir: &std::path::Path| -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    };
    let files = names(&out_dir);
    assert_eq!(files.len(), 5, "temporary files left behind: {files:?}");
    // The run's registration as the folder's writer ends with it; the lock file stays.
    assert_eq!(names(&out_dir.join(".writers")), [".lock"]);
}
