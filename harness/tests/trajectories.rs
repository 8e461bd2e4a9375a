//! `--trajectories`: a row per solver, seed and time step with the plant's quantities as
//! columns, the same bytes for any thread count and after a resume that reruns only the seeds
//! whose rows are missing.

mod common;

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use common::scratch_dir;

fn experiments() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments")
}

fn miac(args: &[&str], out: &Path) -> String {
    let output = Command::new(env!("CARGO_BIN_EXE_miac"))
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(output.status.success(), "{stderr}");
    stderr
}

#[test]
fn the_table_has_a_row_per_solver_seed_and_step_whatever_the_thread_count() {
    let dir = scratch_dir("trajectories-threads");
    let cell = experiments().join("table1/cartpole-partial.toml");
    let cell = cell.to_str().unwrap();
    let table_on = |threads: &str| {
        let out = dir.join(threads);
        let args = [
            "run",
            cell,
            "--seeds",
            "3",
            "--threads",
            threads,
            "--trajectories",
        ];
        miac(&args, &out);
        fs::read_to_string(out.join("trajectories.csv")).unwrap()
    };
    let table = table_on("1");
    assert_eq!(table, table_on("2"));
    let mut lines = table.lines();
    assert_eq!(
        lines.next().unwrap(),
        "solver,seed,t,action.a0,observation.0,observation.1,state.p,state.psi,state.p_dot,\
         state.psi_dot,theta.m_p,mean.p,mean.psi,mean.p_dot,mean.psi_dot,mean.m_p,variance.m_p"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // Regression does not apply under partial observation: BiLQR and Random + EKF, 3 seeds,
    // steps 0..=30 each.
    assert_eq!(rows.len(), 2 * 3 * 31);
    assert!(rows.iter().all(|r| r.len() == 17));
    assert_eq!(rows[0][..3], ["bilqr", "0", "0"]);
    assert_eq!(
        rows[0][3..6],
        ["", "", ""],
        "row 0 has no input or observation"
    );
    assert_eq!(rows[31][..3], ["bilqr", "1", "0"]);
    assert_eq!(rows[93][..3], ["random+ekf", "0", "0"]);
    // Each step's variance of θ is positive and the input a number.
    for row in rows.iter().filter(|r| r[2] != "0") {
        assert!(row[3].parse::<f64>().is_ok(), "{row:?}");
        assert!(row[16].parse::<f64>().unwrap() > 0.0, "{row:?}");
    }
}

#[test]
fn a_resumed_sweep_writes_the_same_table_and_reruns_only_seeds_without_rows() {
    let dir = scratch_dir("trajectories-resume");
    let sweep = dir.join("horizons.toml");
    fs::write(
        &sweep,
        format!(
            "name = \"horizons\"\nbase = {:?}\nsolvers = [\"random+ekf\", \"mpc+ekf\"]\nseeds = 2\n\n\
             [grid]\n\"mpc.horizon\" = [5, 10]\n",
            experiments().join("table2/cartpole-full.toml").display().to_string()
        ),
    )
    .unwrap();
    let sweep = sweep.to_str().unwrap();
    let (clean, resumed) = (dir.join("clean"), dir.join("resumed"));
    miac(&["sweep", sweep, "--trajectories"], &clean);
    // Without --trajectories first, then with: the seeds rerun for their rows.
    miac(&["sweep", sweep], &resumed);
    let stderr = miac(&["sweep", sweep, "--trajectories"], &resumed);
    assert!(stderr.contains("4 rollouts (0 resumed)"), "{stderr}");
    let point = "table2-cartpole-full.horizon-5";
    let table = |run: &Path| fs::read(run.join(point).join("trajectories.csv")).unwrap();
    assert_eq!(table(&clean), table(&resumed));
    // Rows kept for every seed: a rerun resumes all of them.
    let stderr = miac(&["sweep", sweep, "--trajectories"], &resumed);
    assert!(stderr.contains("4 rollouts (4 resumed)"), "{stderr}");
    assert_eq!(table(&clean), table(&resumed));
}
