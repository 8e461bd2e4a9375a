"""miac-bench from Python.

Run the harness's experiments and sweeps (the CLI's files, byte for byte), score a planner written
in Python beside the built-in solvers with the same random streams, EKF, metrics and paired sign
tests, and step any plant as a Gymnasium environment (:mod:`miac.env`).

A planner is any object with ``plan(belief, step, rng)`` returning the action (a numpy array of
the plant's ``na`` inputs, or a :class:`Plan`); it is built once per rollout by a factory (a class
or a function) called with a :class:`Context`, and registered under a solver name
``PLANNER+ESTIMATOR`` with an estimator of ``ekf``, ``regression``, ``oracle``::

    import numpy as np, miac

    class Sine:
        def __init__(self, context):
            self.upper, self.dt = context.plant.upper, context.plant.time_step
        def plan(self, belief, step, rng):
            return self.upper * np.sin(2.0 * np.pi * step * self.dt)

    results = miac.run("harness/experiments/table1/cartpole-full.toml", seeds=20,
                       solvers=["bilqr", "sine+ekf"], planners={"sine+ekf": Sine})
    print(results.summary_markdown)
"""

from __future__ import annotations

import json
import os
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

from . import _miac
from ._miac import (
    Belief,
    BuiltinPlanner,
    Context,
    Cost,
    MiacError,
    NotApplicable,
    Plan,
    Plant,
)

__all__ = [
    "Belief",
    "BuiltinPlanner",
    "Context",
    "Cost",
    "MiacError",
    "NotApplicable",
    "Plan",
    "Plant",
    "Results",
    "SweepResults",
    "run",
    "sweep",
]

ExperimentLike = Union[str, "os.PathLike[str]", Mapping[str, Any]]
"""A path to an experiment file, the TOML text of one, or a dict of its fields."""


def _experiment_argument(experiment: ExperimentLike) -> Tuple[str, str]:
    if isinstance(experiment, Mapping):
        return "json", json.dumps(dict(experiment))
    if isinstance(experiment, os.PathLike):
        return "path", os.fspath(experiment)
    if isinstance(experiment, str):
        if "\n" in experiment or "=" in experiment:
            return "text", experiment
        return "path", experiment
    raise TypeError(
        f"experiment: a path, TOML text or a dict is needed, not {type(experiment).__name__}"
    )


def _identity(name: str, factory: Callable[..., Any]) -> str:
    """What names a Python planner in the fingerprint of per-seed files."""
    module = getattr(factory, "__module__", "?")
    qualname = getattr(factory, "__qualname__", type(factory).__qualname__)
    version = getattr(factory, "version", getattr(factory, "__version__", ""))
    return f"{name}: {module}.{qualname} version {version}"


class Results:
    """The results of one experiment.

    Attributes:
        name: the experiment's name.
        reference: the solver the paired tests compare with.
        task: ``sysid`` or ``miac``.
        metrics: the metric keys the task scores (``theta_trace``, ``log_density``, ``cost``,
            ``success``).
        rows: one dict per (solver, seed), the rows of ``seeds.json`` and ``seeds.csv``.
        not_applicable: ``{"solver": …, "reason": …}`` for each solver that does not apply.
        summary: one dict per solver: mean and ``<metric>_se`` of each metric over the seeds that
            did not fail, and the failed, diverged and repaired counts.
        paired: one dict per (solver, metric) against the reference: ``common``, ``better``,
            ``worse`` seeds and the exact sign test's ``p_value``.
        summary_markdown: ``summary.md`` as the CLI writes it.
        planning_seconds_per_step: wall time in ``plan`` per step, by solver (it differs from run
            to run, so it is kept apart from the results, as in ``timings.json``).
        out: the folder the files were written to, or ``None``.
    """

    def __init__(self, raw: Dict[str, Any]):
        seeds = json.loads(raw["seeds_json"])
        self.name: str = raw["name"]
        self.reference: str = raw["reference"]
        self.task: str = raw["task"]
        self.metrics: List[str] = list(raw["metrics"])
        self.rows: List[Dict[str, Any]] = seeds["results"]
        self.not_applicable: List[Dict[str, str]] = seeds["not_applicable"]
        self.summary: List[Dict[str, Any]] = raw["summary"]
        self.paired: List[Dict[str, Any]] = raw["paired"]
        self.summary_markdown: str = raw["summary_markdown"]
        self.timing_markdown: str = raw["timing_markdown"]
        self.wall_seconds: float = raw["wall_seconds"]
        self.planning_seconds_per_step: Dict[str, Optional[float]] = raw[
            "planning_seconds_per_step"
        ]
        out = raw.get("out")
        self.out: Optional[str] = None if out is None else os.fspath(out)

    def to_pandas(self):
        """The per-seed rows as a ``pandas.DataFrame`` (pandas must be installed)."""
        import pandas

        return pandas.DataFrame(self.rows)

    def summary_to_pandas(self):
        """The summary, one row per solver, as a ``pandas.DataFrame``."""
        import pandas

        return pandas.DataFrame(self.summary)

    def paired_to_pandas(self):
        """The paired comparisons as a ``pandas.DataFrame``."""
        import pandas

        return pandas.DataFrame(self.paired)

    def __repr__(self) -> str:
        solvers = ", ".join(s["solver"] for s in self.summary)
        return f"Results({self.name!r}, solvers=[{solvers}], rows={len(self.rows)})"


class SweepResults:
    """The results of a sweep: ``points``, a :class:`Results` per point, in the sweep's order;
    ``markdown``, its summary as the CLI prints it; ``out``, the folder of ``sweep.csv``."""

    def __init__(self, raw: Dict[str, Any]):
        self.points: List[Results] = [Results(dict(cell, out=None)) for cell in raw["cells"]]
        self.markdown: str = raw["markdown"]
        self.out: str = os.fspath(raw["out"])
        self.wall_seconds: float = raw["wall_seconds"]
        self.resumed: int = sum(cell["resumed"] for cell in raw["cells"])

    def to_pandas(self):
        """``sweep.csv``, the tidy table of every point, solver and metric, as a DataFrame."""
        import pandas

        return pandas.read_csv(os.path.join(self.out, "sweep.csv"))

    def __repr__(self) -> str:
        return f"SweepResults({len(self.points)} points, out={self.out!r})"


def run(
    experiment: ExperimentLike,
    seeds: Optional[int] = None,
    solvers: Optional[Sequence[str]] = None,
    planners: Optional[Mapping[str, Callable[[Context], Any]]] = None,
    reference: Optional[str] = None,
    out: Union[None, str, "os.PathLike[str]"] = None,
    threads: Optional[int] = None,
    progress: bool = False,
    record: Union[None, str, "os.PathLike[str]"] = None,
) -> Results:
    """Runs every solver of an experiment on its seeds, as ``miac run`` does.

    Args:
        experiment: a path to an experiment file, its TOML text, or a dict of its fields.
        seeds: runs seeds ``0..seeds`` instead of the file's count.
        solvers: runs these solvers instead of the file's list, e.g. ``["bilqr", "mine+ekf"]``.
        planners: Python planners by solver name ``PLANNER+ESTIMATOR`` (estimator ``ekf``,
            ``regression`` or ``oracle``), each a factory called with a :class:`Context` once
            per rollout that returns an object with ``plan(belief, step, rng)``.
        reference: the solver the paired sign tests compare with (default: the file's).
        out: writes ``seeds.json``, ``seeds.csv``, ``summary.md`` and ``timings.json`` there,
            the CLI's files byte for byte (``timings.json`` holds wall times); ``None`` writes
            nothing.
        threads: threads of a local pool (default: one per core). The results do not depend on
            it; Python planners take turns on the GIL, built-in solvers run in parallel.
        progress: shows the CLI's progress bar on stderr.
        record: streams each seed's rollouts to ``<record>/<name>-seed-<k>.rrd`` (Rerun), as
            ``--record``; only in a wheel built with the ``record`` feature (docs/python.md).

    Raises:
        MiacError: with the CLI's one-line message, for any bad input.
        KeyboardInterrupt: on Ctrl-C, once the seeds running have finished; nothing is written.
    """
    kind, value = _experiment_argument(experiment)
    raw = _miac.run(
        kind,
        value,
        seeds=seeds,
        solvers=None if solvers is None else list(solvers),
        planners=None if planners is None else dict(planners),
        reference=reference,
        out=None if out is None else os.fspath(out),
        threads=threads,
        progress=progress,
        record=None if record is None else os.fspath(record),
    )
    return Results(raw)


def sweep(
    file: Union[str, "os.PathLike[str]"],
    seeds: Optional[int] = None,
    planners: Optional[Mapping[str, Callable[[Context], Any]]] = None,
    out: Union[None, str, "os.PathLike[str]"] = None,
    threads: Optional[int] = None,
    shard: Optional[str] = None,
    merge: bool = False,
    progress: bool = False,
    record: Union[None, str, "os.PathLike[str]"] = None,
) -> SweepResults:
    """Runs every point of a sweep file, as ``miac sweep`` does, resuming from per-seed files.

    Per-seed files are trusted only if they were written by this build of the extension module
    and the same Python planners: each is named by its solver name, qualified name and the
    ``version`` (or ``__version__``) attribute its factory may declare; bump it when the
    planner's results change.

    Args:
        file: the sweep file (TOML).
        seeds: runs seeds ``0..seeds`` of every point instead of the file's count.
        planners: Python planners by solver name, as for :func:`run`; the base experiment names
            them among its solvers.
        out: the output folder (default ``results/sweeps/<name>``).
        threads: threads of a local pool (default: one per core).
        shard: ``"I/N"``: runs only that shard's (point, seed) units.
        merge: runs nothing; writes the tables from the shards' per-seed files.
        progress: shows the CLI's progress bar on stderr.
        record: Rerun recordings, as for :func:`run`.

    Raises:
        MiacError: with the CLI's one-line message.
        KeyboardInterrupt: on Ctrl-C; the per-seed files written so far are kept for resuming.
    """
    planners = None if planners is None else dict(planners)
    identities = [] if planners is None else [_identity(n, f) for n, f in sorted(planners.items())]
    raw = _miac.sweep(
        os.fspath(file),
        seeds=seeds,
        planners=planners,
        identities=identities,
        out=None if out is None else os.fspath(out),
        threads=threads,
        shard=shard,
        merge=merge,
        progress=progress,
        record=None if record is None else os.fspath(record),
    )
    return SweepResults(raw)


def _register_environments() -> None:
    """Registers the Gymnasium ids (``miac/<domain>-<observability>-<task>-v0``) if gymnasium
    is installed."""
    import importlib.util

    if importlib.util.find_spec("gymnasium") is not None:
        from .env import register_all

        register_all()


_register_environments()
