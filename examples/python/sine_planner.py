"""A planner written in Python, scored by the harness beside BiLQR on Table I's cart-pole.

    pip install ./python
    python examples/python/sine_planner.py --seeds 20 --out results/sine

It runs `sine+ekf` (a full-amplitude sine on every input, with the harness's EKF) and BiLQR on the
same seeds, prints the summary with the paired sign test against BiLQR, and reads the per-seed rows
into pandas when it is installed. The files in --out are those `miac run` writes.
"""

import argparse
import pathlib

import numpy as np

import miac

ROOT = pathlib.Path(__file__).resolve().parents[2]


class Sine:
    """Each input at full amplitude, a sine of period `period` steps."""

    version = "1"

    def __init__(self, context, period=20):
        self.upper, self.period = context.plant.upper, period

    def plan(self, belief, step, rng):
        return self.upper * np.sin(2.0 * np.pi * step / self.period)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--out", default=None)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    results = miac.run(
        ROOT / "harness/experiments/table1/cartpole-full.toml",
        seeds=args.seeds,
        solvers=["bilqr", "sine+ekf"],
        planners={"sine+ekf": Sine},
        out=args.out,
        threads=args.threads,
    )
    print(results.summary_markdown)
    for p in results.paired:
        print(f"{p['solver']} vs {p['reference']} on {p['metric']}: "
              f"{p['better']} better, {p['worse']} worse of {p['common']}, p = {p['p_value']}")
    try:
        rows = results.to_pandas()
    except ImportError:
        return
    print(rows.groupby("solver")[results.metrics].median())


if __name__ == "__main__":
    main()
