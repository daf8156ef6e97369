"""Scripted stand-ins for an option library and a task env, for the high level's tests:
options that reach their termination at once, an env whose goal is standing still.

Shared by ``test_high_level_recovery.py`` and ``test_high_level_dagger.py``, so that the
semi-MDP's and the controllers' counts are known exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np


@dataclass
class Entry:
    node_id: str


class Library:
    """What the controllers read of an option library here: the options' ids."""

    def __init__(self, ids: list[str]) -> None:
        self.entries = [Entry(i) for i in ids]

    def __len__(self) -> int:
        return len(self.entries)


class OneStepLibrary(Library):
    """Options that reach their termination on their first step, commanding all ones."""

    def __init__(self, ids: list[str]) -> None:
        super().__init__(ids)
        for entry in self.entries:
            entry.step_limit = 5  # type: ignore[attr-defined]

    def start_run(self, k: int) -> None:
        pass

    def action(self, k: int, obs: np.ndarray, raw: np.ndarray | None = None) -> np.ndarray:
        return np.ones(2, dtype=np.float32)

    def run_reached(self, k: int, raw: np.ndarray, prev_raw: np.ndarray) -> bool:
        return True

    def run_stalled(self, k: int) -> bool:
        return False


class StillEnv:
    """What a controller reads of the task env: raw features and the action space."""

    action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)

    class base:  # noqa: N801  (the env's attribute name)
        @staticmethod
        def raw_features() -> np.ndarray:
            return np.zeros(1)


class StandStillGoalEnv(gym.Env):
    """A task env whose goal is standing still for two steps in a row (every step earns 1)."""

    observation_space = gym.spaces.Box(0.0, 1.0, (1,), dtype=np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
    base = StillEnv.base

    def __init__(self, goal: bool = True) -> None:
        self.goal, self.still, self.steps = goal, 0, 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self.still = self.steps = 0
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action: np.ndarray):
        self.steps += 1
        self.still = self.still + 1 if not np.any(action) else 0
        done = self.goal and self.still >= 2
        return np.zeros(1, dtype=np.float32), 1.0, done, False, {"reason": "goal"} if done else {}
