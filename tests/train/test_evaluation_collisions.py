"""What struck the box: a collision's parts, from the env's contacts to the summary."""

from __future__ import annotations

import mujoco
import numpy as np

from env.arter_env import ArterEnv
from env.config import EnvConfig
from stages.evaluations import EpisodeSummary
from stages.train.evaluation import summarize


def step_with_front_legs_in_the_box(config: EnvConfig) -> tuple[bool, dict]:
    env = ArterEnv(config)
    env.reset(seed=0)
    env.data.qpos[0] = env.config.obstacle.x - 1.1  # the front legs inside the box's near face
    mujoco.mj_forward(env.model, env.data)
    _, _, terminated, _, info = env.step(np.zeros(env.action_space.shape))
    env.close()
    return terminated, info


def test_a_collision_names_the_parts_that_struck_the_box() -> None:
    terminated, info = step_with_front_legs_in_the_box(EnvConfig())
    assert terminated and info["reason"] == "collision"
    assert info["obstacle_contact"]["legs"] and info["struck_parts"] == ["legs"]
    # a part the config allows to touch the box is neither a collision nor named
    allowed = EnvConfig(collision_allowed=["wheels", "shovel", "legs"])
    terminated, info = step_with_front_legs_in_the_box(allowed)
    assert info["obstacle_contact"]["legs"] and not terminated and "struck_parts" not in info


def test_the_summary_counts_the_struck_parts_over_episodes() -> None:
    base = {
        "success": False,
        "crossed_obstacle": False,
        "fell": False,
        "progress": 0.4,
        "max_progress": 0.4,
        "return": 1.0,
        "steps": 10,
        "lateral_offset_max": 0.1,
        "lateral_offset_end": 0.1,
        "last_option": "2.1.4",
        "links": [],
    }
    episodes = [
        {**base, "reason": "collision", "collision": True, "struck_parts": ["legs"]},
        {**base, "reason": "collision", "collision": True, "struck_parts": ["chassis", "legs"]},
        {**base, "reason": "fell", "collision": False, "struck_parts": []},
    ]
    summary = summarize(episodes)
    assert summary["collision_parts"] == {"legs": 2, "chassis": 1}
    assert EpisodeSummary.model_validate(summary).collision_parts == {"legs": 2, "chassis": 1}
