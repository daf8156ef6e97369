"""Baseline rollouts in the real MuJoCo env, started from a demonstration's saved states.

The record stage's NPZ holds ``states`` (one full MuJoCo state per control step, what
``ArterEnv.reset(options={"state": s})`` restores); a rollout resets to ``states[start]``,
applies an action sequence and returns the raw named features (``env.raw_features()``,
the CSV log's columns) of every state visited. A rollout whose simulation diverges stops the
stage with one line naming the physics settings: no reward is validated against it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from env.config import EnvConfig
from stages.base import StageError

STATES_KEY = "states"
ENV_CONFIG_KEY = "env_config"  # JSON of the EnvConfig the demo ran in (per-demo obstacle height)


def load_states(npz_path: str | Path | None) -> tuple[np.ndarray, dict | None]:
    """The demo's MuJoCo states and, when the recorder stored it, the env config it ran in."""
    if npz_path is None:
        raise StageError(
            "demo has no NPZ of MuJoCo states: cannot run the validation baselines "
            "(set validation.use_env: false to skip them)"
        )
    path = Path(npz_path)
    if not path.is_file():
        raise StageError(f"demo states {path} do not exist")
    with np.load(path, allow_pickle=False) as data:
        if STATES_KEY not in data.files:
            raise StageError(
                f"{path.name} has no {STATES_KEY!r} array (has: {', '.join(data.files)})"
            )
        states = np.asarray(data[STATES_KEY], dtype=np.float64)
        env_config = json.loads(str(data[ENV_CONFIG_KEY])) if ENV_CONFIG_KEY in data.files else None
    return states, env_config


class EnvRollouts:
    """A :class:`stages.reward.validation.RolloutSource` over one ArterEnv and one demo."""

    def __init__(self, env_config: EnvConfig, states: np.ndarray) -> None:
        # the submodule, not `from env import`: under pytest tests/env/ can shadow the env
        # package as a namespace package, and the submodule import works either way
        from env.arter_env import ArterEnv

        self.env = ArterEnv(config=env_config)
        self.states = states
        self.action_dim = int(self.env.action_space.shape[0])

    @classmethod
    def from_npz(cls, env_config: EnvConfig, npz_path: str | Path | None) -> EnvRollouts:
        """Rollouts in the demo's own scene: its stored env config wins over the manifest's
        (the record stage varies the obstacle height per demo)."""
        states, recorded = load_states(npz_path)
        if recorded is not None:
            env_config = EnvConfig.model_validate(recorded)
        return cls(env_config, states)

    def rollout(self, start: int, actions: np.ndarray) -> np.ndarray:
        if not 0 <= start < len(self.states):
            raise StageError(f"segment start {start} outside the demo's {len(self.states)} states")
        self.env.reset(options={"state": self.states[start]})
        frames = [np.asarray(self.env.raw_features(), dtype=np.float64).copy()]
        for action in actions:
            _, _, terminated, truncated, info = self.env.step(action)
            if info.get("diverged"):
                from env.physics import divergence_message

                config = self.env.config
                raise StageError(
                    divergence_message(
                        f"reward: validation rollout from step {start}",
                        config.physics_dt,
                        config.physics,
                    )
                )
            frames.append(np.asarray(self.env.raw_features(), dtype=np.float64).copy())
            if terminated or truncated:
                break
        return np.stack(frames)

    def close(self) -> None:
        self.env.close()
