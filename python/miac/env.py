"""A Gymnasium environment of every registered plant and task.

``MiacEnv(experiment)`` steps the cell of an experiment (a path, TOML text or a dict, as
:func:`miac.run` takes it); ``gymnasium.make("miac/<domain>-<observability>-<task>-v0")`` builds
the cell of Table I (SysID) or Table II (MIAC), e.g. ``miac/cartpole-full-sysid-v0``, or for a
plant without a shipped SysID file, the plant with Table I's SysID cost.

- ``reset(seed=k)`` starts seed ``k`` of the cell: its true θ, initial state and every noise draw
  come from the streams the harness gives every solver's seed ``k``. The first observation is
  ``g`` of the prior's mean state, since the harness observes nothing before the first action.
  Without a seed, ``k`` is drawn from the environment's ``np_random``.
- Observations are the plant's noisy outputs ``o = g(x) + v``; the action space is the input box.
- The reward is minus the stage cost of the true state and the action (MIAC), or the reduction of
  the experiment's uncertainty measure of Σθθ in the step (SysID).
- ``info`` carries the harness's EKF belief (``belief_mean``, ``belief_cov``) and the step ``t``;
  the last step's ``info["metrics"]`` holds the final metrics the harness scores for that action
  sequence (``theta_trace``, ``log_density`` and for MIAC ``cost``, ``success``).
- An action the harness refuses (outside the box, of the wrong length, not finite) or a filter
  that breaks terminates the episode, with ``info["failure"]``; the cell's last step truncates it.
"""

from __future__ import annotations

from typing import Any, Dict, Optional, Tuple

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _miac
from . import _experiment_argument, ExperimentLike


class MiacEnv(gymnasium.Env):
    """One cell of miac-bench as a Gymnasium environment; see :mod:`miac.env`."""

    metadata = {"render_modes": []}

    def __init__(self, experiment: ExperimentLike):
        kind, value = _experiment_argument(experiment)
        self.core = _miac.EpisodeCore(kind, value)
        self.plant = self.core.plant
        self.cost = self.core.cost
        self.task: str = self.core.task
        self.steps: int = self.core.steps
        self.action_space = spaces.Box(
            low=self.plant.lower, high=self.plant.upper, dtype=np.float64
        )
        self.observation_space = spaces.Box(
            low=-np.inf, high=np.inf, shape=(self.plant.ny,), dtype=np.float64
        )

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None
    ) -> Tuple[np.ndarray, Dict[str, Any]]:
        """Starts seed ``seed`` of the cell (a whole number from 0 to 2³² − 1)."""
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**32))
        elif not 0 <= seed < 2**32:
            raise ValueError(f"seed: {seed} is out of range: a whole number from 0 to 2^32 - 1")
        return self.core.reset(seed)

    def step(self, action):
        """``(observation, reward, terminated, truncated, info)``; see :mod:`miac.env`."""
        return self.core.step(np.asarray(action, dtype=np.float64).reshape(-1))


def register_all() -> None:
    """Registers ``miac/<domain>-<observability>-<task>-v0`` for every plant and task."""
    for env_id, text in _miac.environments():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="miac.env:MiacEnv",
                kwargs={"experiment": text},
                max_episode_steps=None,
            )
