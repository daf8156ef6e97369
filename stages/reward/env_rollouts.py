"""Baseline rollouts in the real MuJoCo env, started from a demonstration's saved states.

The record stage's NPZ holds ``states`` (one full MuJoCo state per control step, what
``ArterEnv.reset(options={"state": s})`` restores); a rollout resets to ``states[start]``,
applies an action sequence and returns the raw named features (``env.raw_features()``,
the CSV log's columns) of every state visited.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from env.config import EnvConfig
from stages.base import StageError

STATES_KEY = "states"


def load_states(npz_path: str | Path | None) -> np.ndarray:
    if npz_path is None:
        raise StageError("demo has no NPZ of MuJoCo states: cannot run the validation baselines "
                         "(set validation.use_env: false to skip them)")
    path = Path(npz_path)
    if not path.is_file():
        raise StageError(f"demo states {path} do not exist")
    with np.load(path, allow_pickle=False) as data:
        if STATES_KEY not in data.files:
            raise StageError(f"{path.name} has no {STATES_KEY!r} array (has: {', '.join(data.files)})")
        return np.asarray(data[STATES_KEY], dtype=np.float64)


class EnvRollouts:
    """A :class:`stages.reward.validation.RolloutSource` over one ArterEnv and one demo."""

    def __init__(self, env_config: EnvConfig, states: np.ndarray) -> None:
        from env import ArterEnv

        self.env = ArterEnv(config=env_config)
        self.states = states
        self.action_dim = int(self.env.action_space.shape[0])

    @classmethod
    def from_npz(cls, env_config: EnvConfig, npz_path: str | Path | None) -> "EnvRollouts":
        return cls(env_config, load_states(npz_path))

    def rollout(self, start: int, actions: np.ndarray) -> np.ndarray:
        if not 0 <= start < len(self.states):
            raise StageError(f"segment start {start} outside the demo's {len(self.states)} states")
        self.env.reset(options={"state": self.states[start]})
        frames = [np.asarray(self.env.raw_features(), dtype=np.float64).copy()]
        for action in actions:
            _, _, terminated, truncated, _ = self.env.step(action)
            frames.append(np.asarray(self.env.raw_features(), dtype=np.float64).copy())
            if terminated or truncated:
                break
        return np.stack(frames)

    def close(self) -> None:
        self.env.close()
