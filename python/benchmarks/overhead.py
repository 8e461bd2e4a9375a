"""What a Python planner costs against the same planner in Rust, and the environment's speed.

    python python/benchmarks/overhead.py --seeds 40

On Table I's cart-pole (30 steps, joint EKF), one thread: planning time per step of Rust's
`random+ekf` against a Python planner drawing the same kind of uniform input from its Generator
(`uniform+ekf`) and one returning a stored array (`constant+ekf`); rollouts per second of each run
alone; and steps per second of the Gymnasium environment (EKF update included). Wall times move
with the machine's load: take the median of a few runs (docs/benchmarks.md).
"""

import argparse
import pathlib
import statistics
import time

import numpy as np

import miac

ROOT = pathlib.Path(__file__).resolve().parents[2]
CELL = ROOT / "harness/experiments/table1/cartpole-full.toml"


class Uniform:
    def __init__(self, context):
        self.lower, self.upper = context.plant.lower, context.plant.upper

    def plan(self, belief, step, rng):
        return rng.uniform(self.lower, self.upper)


class Constant:
    def __init__(self, context):
        self.action = 0.5 * context.plant.upper

    def plan(self, belief, step, rng):
        return self.action


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--env-steps", type=int, default=30000)
    args = parser.parse_args()
    planners = {"uniform+ekf": Uniform, "constant+ekf": Constant}
    per_step = {s: [] for s in ["random+ekf", *planners]}
    rollouts_per_second = {s: [] for s in per_step}
    for _ in range(args.repeats):
        for solver in per_step:
            r = miac.run(CELL, seeds=args.seeds, solvers=[solver], planners=planners, threads=1)
            per_step[solver].append(r.planning_seconds_per_step[solver])
            rollouts_per_second[solver].append(args.seeds / r.wall_seconds)
    rust = statistics.median(per_step["random+ekf"])
    print(f"median of {args.repeats} runs of {args.seeds} seeds, one thread")
    for solver in per_step:
        plan = statistics.median(per_step[solver])
        print(
            f"{solver:>13}: plan {plan * 1e6:7.2f} µs/step (+{(plan - rust) * 1e6:6.2f} µs over Rust), "
            f"{statistics.median(rollouts_per_second[solver]):7.1f} rollouts/s"
        )
    import gymnasium

    env = gymnasium.make("miac/cartpole-full-sysid-v0").unwrapped
    action = np.array([0.5 * env.plant.upper[0]])
    rates = []
    for _ in range(args.repeats):
        done, seed = 0, 0
        started = time.perf_counter()
        env.reset(seed=seed)
        while done < args.env_steps:
            _, _, terminated, truncated, _ = env.step(action)
            done += 1
            if terminated or truncated:
                seed += 1
                env.reset(seed=seed)
        rates.append(done / (time.perf_counter() - started))
    print(f"environment: {statistics.median(rates):,.0f} steps/s (reset included)")


if __name__ == "__main__":
    main()
