"""The package against the harness: the CLI's bytes, Python planners scored as Rust ones are,
typed failures, determinism across runs and thread counts, and the Gymnasium environment."""

import filecmp
import os
import pathlib
import subprocess

import numpy as np
import pytest

import miac

ROOT = pathlib.Path(__file__).resolve().parents[2]
CELL = ROOT / "harness/experiments/table1/cartpole-full.toml"
MIAC_CELL = ROOT / "harness/experiments/table2/cartpole-full.toml"


def miac_binary():
    """The CLI built from the same checkout as the module, named by MIAC_BIN (.ci/run sets it)."""
    binary = os.environ.get("MIAC_BIN")
    return binary if binary and pathlib.Path(binary).is_file() else None


def forward(name):
    """A planner that forwards every step to the built-in planner `name` through the bindings."""

    class Forward:
        def __init__(self, context):
            self.planner = miac.BuiltinPlanner(name, context)

        def plan(self, belief, step, rng):
            return self.planner.plan(belief, step, rng)

    return Forward


class Uniform:
    """Uniform inputs inside the bounds from the harness-seeded Generator."""

    def __init__(self, context):
        self.lower, self.upper = context.plant.lower, context.plant.upper

    def plan(self, belief, step, rng):
        return rng.uniform(self.lower, self.upper)


def test_run_writes_the_cli_bytes(tmp_path):
    binary = miac_binary()
    if binary is None:
        pytest.skip("no miac binary built (cargo build -p harness --bin miac)")
    cli, py = tmp_path / "cli", tmp_path / "py"
    subprocess.run(
        [binary, "run", str(CELL), "--seeds", "3", "--out", str(cli)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    results = miac.run(CELL, seeds=3, out=py)
    for name in ["seeds.json", "seeds.csv", "summary.md"]:
        assert filecmp.cmp(cli / name, py / name, shallow=False), name
    assert results.summary_markdown == (py / "summary.md").read_text()


def test_experiment_as_path_text_or_dict_gives_the_same_rows():
    text = CELL.read_text()
    import tomllib

    as_dict = tomllib.loads(text)
    rows = [miac.run(e, seeds=2, solvers=["random+ekf"]).rows for e in [CELL, str(CELL), text, as_dict]]
    assert all(r == rows[0] for r in rows)


def test_a_python_planner_forwarding_to_a_builtin_gives_its_rows():
    solvers = ["mpc+ekf", "fwd+ekf"]
    results = miac.run(MIAC_CELL, seeds=2, solvers=solvers, planners={"fwd+ekf": forward("mpc")})
    by_solver = {s: [dict(r, solver=None) for r in results.rows if r["solver"] == s] for s in solvers}
    assert by_solver["mpc+ekf"] == by_solver["fwd+ekf"]
    assert len(by_solver["mpc+ekf"]) == 2


def test_the_python_planner_row_is_beside_the_reference_with_a_paired_test():
    results = miac.run(CELL, seeds=3, solvers=["random+ekf", "uniform+ekf"], planners={"uniform+ekf": Uniform})
    assert [s["solver"] for s in results.summary] == ["random+ekf", "uniform+ekf"]
    assert "| uniform+ekf | " in results.summary_markdown
    assert "## Paired against random+ekf" in results.summary_markdown
    metrics = {p["metric"] for p in results.paired if p["solver"] == "uniform+ekf"}
    assert metrics == {"theta_trace", "log_density"}


def test_a_seeded_python_planner_is_reproducible_across_runs_and_thread_counts():
    def rows(threads):
        return miac.run(CELL, seeds=4, solvers=["uniform+ekf"], planners={"uniform+ekf": Uniform}, threads=threads).rows

    one = rows(1)
    assert rows(1) == one
    assert rows(3) == one
    # Seeds differ from each other: the Generator follows the seed.
    assert one[0]["theta_trace"] != one[1]["theta_trace"]


class Answer:
    """Answers `value` at step 2, a fine action before."""

    def __init__(self, value):
        self.value = value

    def __call__(self, context):
        self.na = context.plant.na
        return self

    def plan(self, belief, step, rng):
        if step < 2:
            return np.zeros(self.na)
        if isinstance(self.value, Exception):
            raise self.value
        return self.value


@pytest.mark.parametrize(
    "answer, failure",
    [
        (np.array([1e9]), "step 2: the action [1000000000.0] is outside the bounds"),
        (np.array([0.0, 0.0]), "step 2: the action has 2 entries, the plant takes 1"),
        (np.array([np.nan]), "step 2: the action [NaN] is not finite"),
        (ValueError("boom"), "step 2: planner: ValueError: boom"),
        (None, "step 2: planner: plan returned None"),
        ("left", "step 2: planner: the action plan returned: not an array of numbers"),
    ],
)
def test_each_bad_action_is_that_seeds_typed_failure(answer, failure):
    results = miac.run(CELL, seeds=2, solvers=["bad+ekf", "random+ekf"], planners={"bad+ekf": Answer(answer)})
    bad = [r for r in results.rows if r["solver"] == "bad+ekf"]
    assert [r["status"] for r in bad] == ["failed", "failed"]
    assert all(r["failure_step"] == 2 for r in bad)
    assert f"step {bad[0]['failure_step']}: {bad[0]['failure']}".startswith(failure)
    # The run went on: the other solver completed.
    assert all(r["status"] == "completed" for r in results.rows if r["solver"] == "random+ekf")


def test_bad_input_is_a_miac_error_with_the_cli_message():
    with pytest.raises(miac.MiacError, match=r'^solvers: "nope" is not available; known: bilqr, '):
        miac.run(CELL, seeds=1, solvers=["nope"])
    with pytest.raises(miac.MiacError, match=r"seeds: 0 is out of range"):
        miac.run(CELL, seeds=0)
    with pytest.raises(miac.MiacError, match=r"^cannot read /nonexistent.toml"):
        miac.run("/nonexistent.toml")
    with pytest.raises(ValueError, match=r"PLANNER\+ESTIMATOR"):
        miac.run(CELL, planners={"mine+kalman": Uniform})
    with pytest.raises(miac.MiacError, match=r"^experiment: top level: missing field `domain`"):
        miac.run({"name": "x"})


def test_recordings_need_the_record_feature(tmp_path):
    try:
        miac.run(CELL, seeds=1, solvers=["random+ekf"], record=tmp_path)
    except miac.MiacError as e:
        assert str(e).startswith("record: this build of miac has no recordings")
    else:
        assert any(p.suffix == ".rrd" for p in tmp_path.iterdir())


def test_ctrl_c_stops_a_run_cleanly(tmp_path):
    """SIGINT raises KeyboardInterrupt once the running seeds end; no result file is written."""
    import signal
    import sys
    import textwrap

    script = textwrap.dedent(
        f"""
        import sys, miac, numpy as np
        class Slow:
            def __init__(self, context):
                self.na = context.plant.na
            def plan(self, belief, step, rng):
                return np.zeros(self.na)
        print("started", flush=True)
        miac.run({str(MIAC_CELL)!r}, seeds=100000, solvers=["bilqr", "slow+ekf"],
                 planners={{"slow+ekf": Slow}}, out={str(tmp_path / "out")!r}, threads=2)
        """
    )
    child = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert child.stdout.readline().strip() == "started"
    import time

    time.sleep(3)
    child.send_signal(signal.SIGINT)
    _, stderr = child.communicate(timeout=120)
    assert child.returncode != 0
    assert "KeyboardInterrupt" in stderr
    assert not (tmp_path / "out" / "seeds.json").exists()


def test_a_factory_may_say_not_applicable():
    def factory(context):
        raise miac.NotApplicable("needs full observation")

    results = miac.run(CELL, seeds=1, solvers=["random+ekf", "na+ekf"], planners={"na+ekf": factory})
    assert {"solver": "na+ekf", "reason": "needs full observation"} in results.not_applicable


def test_the_plant_model_matches_finite_differences():
    captured = {}

    def factory(context):
        captured["plant"] = context.plant
        return Uniform(context)

    miac.run(CELL, seeds=1, solvers=["uniform+ekf"], planners={"uniform+ekf": factory})
    plant = captured["plant"]
    prior = plant.prior
    x, theta = prior.state_mean, prior.theta_mean
    a = 0.5 * plant.upper
    fx, ftheta, fa = plant.dynamics_jacobians(x, theta, a)
    assert fx.shape == (plant.nx, plant.nx) and ftheta.shape == (plant.nx, plant.ntheta)
    h = 1e-6
    for i in range(plant.nx):
        e = np.zeros(plant.nx)
        e[i] = h
        column = (plant.step(x + e, theta, a) - plant.step(x - e, theta, a)) / (2 * h)
        np.testing.assert_allclose(fx[:, i], column, rtol=1e-5, atol=1e-7)
    gx = plant.observation_jacobian(x)
    assert gx.shape == (plant.ny, plant.nx)
    with pytest.raises(ValueError, match="x: 2 entries given, 4 needed"):
        plant.step([0.0, 0.0], theta, a)


def small_sweep(folder, solvers):
    """Two points of λθ on Table I's cart-pole."""
    path = folder / "sweep.toml"
    path.write_text(
        f'name = "small"\nbase = "{CELL}"\nsolvers = {solvers!r}\nseeds = 2\n\n'
        '[grid]\n"cost.lambda_theta" = [0.5, 1.0]\n'.replace("'", '"')
    )
    return path


def test_sweep_resumes_and_reads_into_pandas(tmp_path):
    pandas = pytest.importorskip("pandas")
    sweep = small_sweep(tmp_path, ["random+ekf", "regression"])
    first = miac.sweep(sweep, out=tmp_path / "out")
    again = miac.sweep(sweep, out=tmp_path / "out")
    assert (first.resumed, again.resumed) == (0, 8)
    assert [p.rows for p in again.points] == [p.rows for p in first.points]
    table = again.to_pandas()
    assert isinstance(table, pandas.DataFrame)
    assert len(table) == 8 and set(table["cost.lambda_theta"]) == {0.5, 1.0}


def test_a_changed_python_planner_is_never_resumed(tmp_path):
    sweep = small_sweep(tmp_path, ["random+ekf", "uniform+ekf"])

    class V1(Uniform):
        version = "1"

    class V2(Uniform):
        version = "2"

    out = tmp_path / "out"
    assert miac.sweep(sweep, planners={"uniform+ekf": V1}, out=out).resumed == 0
    assert miac.sweep(sweep, planners={"uniform+ekf": V1}, out=out).resumed == 8
    # Another version of the planner recomputes every seed, the built-in solver's too: the
    # fingerprint is the program's.
    assert miac.sweep(sweep, planners={"uniform+ekf": V2}, out=out).resumed == 0


gymnasium = pytest.importorskip("gymnasium")


def test_check_env_passes_for_every_registered_environment():
    from gymnasium.utils.env_checker import check_env

    ids = [i for i in gymnasium.registry if i.startswith("miac/")]
    assert "miac/cartpole-full-sysid-v0" in ids and "miac/aircraft-partial-miac-v0" in ids
    suite = [
        f"miac/{plant}-{observability}-{task}-v0"
        for plant in ("mass-spring-damper", "quadrotor", "two-link-arm", "diff-drive")
        for observability in ("full", "partial")
        for task in ("sysid", "miac")
    ]
    assert set(suite) <= set(ids), sorted(set(suite) - set(ids))
    for env_id in ids:
        env = gymnasium.make(env_id)
        check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("cell", [CELL, MIAC_CELL])
def test_the_envs_final_metrics_are_the_harness_score_of_its_actions(cell):
    """The env driven by the actions random+ekf took on seed 1 ends with random+ekf's metrics."""
    seed = 1

    class Record(Uniform):
        actions = []

        def plan(self, belief, step, rng):
            action = np.array(rng.uniform(self.lower, self.upper))
            Record.actions.append(action)
            return action

    results = miac.run(cell, seeds=seed + 1, solvers=["rec+ekf"], planners={"rec+ekf": Record}, threads=1)
    row = [r for r in results.rows if r["seed"] == seed][0]
    steps = row["steps_completed"]
    actions = Record.actions[steps:]  # seed 1 ran after seed 0 with one thread
    env = miac.env.MiacEnv(cell)
    observation, info = env.reset(seed=seed)
    np.testing.assert_allclose(info["belief_mean"], env.plant.prior.mean)
    for t, action in enumerate(actions):
        observation, reward, terminated, truncated, info = env.step(action)
        assert not terminated
    assert truncated
    for metric in results.metrics:
        assert info["metrics"][metric] == row[metric], metric


def test_env_failure_terminates_with_the_harness_message():
    env = gymnasium.make("miac/cartpole-full-sysid-v0")
    env.reset(seed=0)
    _, _, terminated, truncated, info = env.step(np.array([1e9]))
    assert terminated and not truncated
    assert info["failure"].startswith("step 0: the action [1000000000.0] is outside the bounds")


def test_the_readmes_planner_runs_beside_bilqr_with_a_paired_test(tmp_path, monkeypatch, capsys):
    readme = (ROOT / "README.md").read_text()
    section = readme[readme.index("## From Python"):]
    block = section[section.index("```python\n") + len("```python\n"):]
    block = block[: block.index("```")]
    assert 'out="results/sine"' in block
    monkeypatch.chdir(ROOT)
    exec(block.replace('out="results/sine"', f"out={str(tmp_path)!r}"), {})
    summary = (tmp_path / "summary.md").read_text()
    assert "| sine+ekf | " in summary and "| bilqr | " in summary
    assert "## Paired against bilqr" in summary
    assert summary in capsys.readouterr().out
