//! `miac sweep` (issue 19): a bad axis is one `error:` line naming it before any work; a sweep's
//! tidy table has a row per point × solver × seed with the axes as columns; common random numbers
//! hold across points; a second run resumes every unit to the same bytes, and shards run at once
//! merge to the bytes of one run.

mod common;

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::{assert_same_results, scratch_dir};

fn base() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/table2/cartpole-upright-full.toml")
}

/// A sweep of the upright cart-pole over `grid` (TOML lines), BiLQR against MPC + EKF on 3 seeds.
fn sweep_file(dir: &Path, name: &str, grid: &str) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    let text = format!(
        "name = \"{name}\"\nbase = {:?}\nsolvers = [\"bilqr\", \"mpc+ekf\"]\n\
         reference = \"mpc+ekf\"\nseeds = 3\n\n{grid}\n",
        base().display().to_string()
    );
    fs::write(&path, text).unwrap();
    path
}

fn miac_sweep(sweep: &Path, out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_miac"))
        .arg("sweep")
        .arg(sweep)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

fn succeeded(output: &Output) -> String {
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(output.status.success(), "{stderr}");
    stderr
}

const GRID: &str =
    "[grid]\n\"cost.lambda_theta\" = [0, 10]\n\"cost.measure\" = [\"quadratic\", \"logdet\"]";

#[test]
fn a_bad_axis_is_one_error_naming_it_before_any_work() {
    let dir = scratch_dir("sweep-bad-axes");
    let cases = [
        (
            "unknown-path",
            "[grid]\n\"cost.lamda_theta\" = [1]",
            "cost.lamda_theta",
        ),
        (
            "wrong-type",
            "[grid]\n\"cost.lambda_theta\" = [\"big\"]",
            "cost.lambda_theta",
        ),
        (
            "rejected-value",
            "[grid]\n\"cost.lambda_theta\" = [1, -1]",
            "cost.lambda_theta = -1",
        ),
        (
            "through-a-value",
            "[grid]\n\"domain.name\" = [1]",
            "domain is a value",
        ),
        (
            "set-by-the-sweep",
            "[grid]\nseeds = [1, 2]",
            "the sweep sets",
        ),
        (
            "not-an-array",
            "[grid]\n\"cost.r\" = 0.5",
            "must be an array",
        ),
        (
            "zip-lengths",
            "[zip]\n\"cost.lambda_theta\" = [1, 2]\n\"cost.measure\" = [\"trace\"]",
            "as many values",
        ),
        (
            "unknown-measure",
            "[grid]\n\"cost.measure\" = [\"quadratic\", \"entropy\"]",
            "cost.measure = \"entropy\"",
        ),
        (
            "unknown-solver",
            "solvers = [\"bilqr\", \"nope\"]\n[grid]\n\"cost.lambda_theta\" = [1]",
            "nope",
        ),
    ];
    for (name, grid, named) in cases {
        let sweep = sweep_file(&dir, name, grid);
        if name == "unknown-solver" {
            // The sweep's own `solvers` line, replaced.
            let text = fs::read_to_string(&sweep).unwrap();
            let text = text.replacen("solvers = [\"bilqr\", \"mpc+ekf\"]\n", "", 1);
            fs::write(&sweep, text).unwrap();
        }
        let out = dir.join(format!("{name}-out"));
        let output = miac_sweep(&sweep, &out, &[]);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{name}: {stderr}");
        let lines: Vec<&str> = stderr.lines().collect();
        assert_eq!(lines.len(), 1, "{name}: {stderr}");
        assert!(lines[0].starts_with("error: "), "{name}: {stderr}");
        assert!(
            lines[0].contains(named),
            "{name}: {stderr} should name {named}"
        );
        assert!(!out.exists(), "{name}: work was done before the error");
    }
}

#[test]
fn the_tidy_table_has_a_row_per_point_solver_and_seed_and_shards_merge_to_one_run() {
    let dir = scratch_dir("sweep-runs");
    let sweep = sweep_file(&dir, "grid", GRID);
    let whole = dir.join("whole");
    let stderr = succeeded(&miac_sweep(&sweep, &whole, &["--threads", "2"]));
    // Its size first, before any point is built.
    assert_eq!(
        stderr.lines().next(),
        Some("sweep grid: 4 points × 2 solvers × 3 seeds = 24 rollouts"),
        "{stderr}"
    );

    let csv = fs::read_to_string(whole.join("sweep.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        &header[..5],
        [
            "point",
            "cost.lambda_theta",
            "cost.measure",
            "solver",
            "seed"
        ]
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 4 * 2 * 3, "4 points × 2 solvers × 3 seeds");
    assert!(rows.iter().all(|r| r.len() == header.len()));
    let point = "table2-cartpole-upright-full.lambda_theta-10.measure-logdet";
    assert!(whole.join(point).join("seeds.json").is_file());
    assert!(
        rows.iter()
            .any(|r| r[0] == point && r[1] == "10" && r[2] == "logdet")
    );
    // MPC + EKF ignores λθ and the measure, and every point draws the same truth and noise.
    let cost = header.iter().position(|c| *c == "cost").unwrap();
    let mpc_costs = |lambda: &str, measure: &str| -> Vec<String> {
        rows.iter()
            .filter(|r| r[1] == lambda && r[2] == measure && r[3] == "mpc+ekf")
            .map(|r| r[cost].to_owned())
            .collect()
    };
    assert_eq!(mpc_costs("0", "quadratic"), mpc_costs("10", "logdet"));
    assert_ne!(
        rows.iter()
            .filter(|r| r[1] == "0" && r[2] == "quadratic" && r[3] == "bilqr")
            .map(|r| r[cost])
            .collect::<Vec<_>>(),
        rows.iter()
            .filter(|r| r[1] == "10" && r[2] == "logdet" && r[3] == "bilqr")
            .map(|r| r[cost])
            .collect::<Vec<_>>(),
        "BiLQR's cost should move with λθ and the measure"
    );
    let summary = fs::read_to_string(whole.join("summary.md")).unwrap();
    assert!(summary.contains("| bilqr vs mpc+ekf |"), "{summary}");
    // The measure's values are names: no figure is drawn against it, and the summary says so.
    assert!(
        summary.ends_with("\n## Not plotted\n\n- cost.measure: its values are not all numbers\n"),
        "{summary}"
    );
    assert!(!whole.join("cost-vs-measure.svg").exists());
    assert_eq!(
        summary.matches("\n| 10 | logdet |").count(),
        4,
        "a row per metric: {summary}"
    );
    for plot in [
        "cost-vs-lambda_theta.svg",
        "success-vs-lambda_theta.svg",
        "tradeoff.svg",
    ] {
        assert!(
            fs::read_to_string(whole.join(plot))
                .unwrap()
                .contains("<svg"),
            "{plot}"
        );
    }

    // A second run resumes every unit and rewrites the same bytes.
    let again = succeeded(&miac_sweep(&sweep, &whole, &["--threads", "1"]));
    // A line per point: 2 solvers × 3 seeds, all resumed.
    assert_eq!(again.matches("(6 resumed)").count(), 4, "{again}");
    let copy = dir.join("copy");
    succeeded(&miac_sweep(&sweep, &copy, &["--threads", "1"]));
    assert_same_results(&whole, &copy);

    // Three shards at once, then the merge: the bytes of one run.
    let sharded = dir.join("sharded");
    let children: Vec<_> = (1..=3)
        .map(|i| {
            Command::new(env!("CARGO_BIN_EXE_miac"))
                .arg("sweep")
                .arg(&sweep)
                .arg("--out")
                .arg(&sharded)
                .args(["--threads", "1", "--shard", &format!("{i}/3")])
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    for child in children {
        let output = child.wait_with_output().unwrap();
        succeeded(&output);
    }
    assert!(
        !sharded.join("sweep.csv").exists(),
        "a shard writes per-seed files only"
    );
    succeeded(&miac_sweep(&sweep, &sharded, &["--merge"]));
    assert_same_results(&whole, &sharded);

    // A merge with a unit missing lists it and fails.
    let seeds = sharded.join(point).join("seeds");
    let removed = fs::read_dir(&seeds)
        .unwrap()
        .flatten()
        .next()
        .unwrap()
        .path();
    fs::remove_dir_all(&removed)
        .or_else(|_| fs::remove_file(&removed))
        .unwrap();
    let incomplete = miac_sweep(&sweep, &sharded, &["--merge"]);
    assert_eq!(incomplete.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&incomplete.stderr);
    assert!(
        stderr
            .lines()
            .any(|l| l.starts_with("missing: ") && l.contains(point)),
        "{stderr}"
    );
}
