"""Validation baselines in the real MuJoCo ArterEnv, from saved demonstration states."""

from __future__ import annotations

import json

import numpy as np
import pytest

from env.arter_env import ArterEnv
from env.config import EnvConfig
from stages.base import StageError
from stages.reward.config import DemoRewardConfig, ValidationSettings
from stages.reward.derive import derive_reward, segment_frames
from stages.reward.env_rollouts import EnvRollouts, load_states
from stages.reward.expression import compile_expression
from stages.reward.validation import make_baselines, validate_reward


@pytest.fixture(scope="module")
def drive_demo(tmp_path_factory):
    """A 14-step demo: settle 4 steps, then all wheels forward at full speed for 10."""
    env = ArterEnv(EnvConfig(obstacle={"height": 0.7}))
    env.reset(seed=0)
    wheels = [i for i, j in enumerate(env.controlled_joints) if j.endswith("_wheel")]
    features, states = [env.raw_features().copy()], [env.get_state().copy()]
    for t in range(14):
        action = np.zeros(env.action_space.shape, dtype=np.float32)
        if t >= 4:
            action[wheels] = 1.0
        env.step(action)
        features.append(env.raw_features().copy())
        states.append(env.get_state().copy())
    path = tmp_path_factory.mktemp("demo") / "demo_000.npz"
    np.savez_compressed(
        path, states=np.stack(states), env_config=np.array(json.dumps(env.config.model_dump()))
    )
    env.close()
    return np.stack(features), path, env.feature_names


def test_rollouts_start_from_the_saved_state_in_the_demos_own_scene(drive_demo):
    frames, npz, _ = drive_demo
    states, recorded = load_states(npz)
    assert len(states) == len(frames)
    assert recorded["obstacle"]["height"] == 0.7
    source = EnvRollouts.from_npz(EnvConfig(), npz)  # the manifest's 0.8 m box is overridden
    try:
        assert source.env.config.obstacle.height == 0.7
        hold = source.rollout(4, np.zeros((5, source.action_dim), dtype=np.float32))
        # positions of bodies and sites (shovel tip, wheel clearances) are those of the last
        # substep's kinematics after env.step but of the state itself after a restore: at
        # rest that is the motion of one 10 ms substep, ~1e-8 m
        np.testing.assert_allclose(hold[0], frames[4], atol=1e-7)
        assert hold.shape == (6, frames.shape[1])
    finally:
        source.close()


def test_a_diverged_rollout_stops_the_stage_naming_the_physics_settings(drive_demo, monkeypatch):
    _, npz, _ = drive_demo
    source = EnvRollouts.from_npz(EnvConfig(), npz)
    try:
        zeros = np.zeros((3, source.action_dim), dtype=np.float32)
        assert len(source.rollout(4, zeros)) == 4  # a sound rollout passes
        monkeypatch.setattr(ArterEnv, "_diverged", lambda self: True)
        with pytest.raises(StageError, match=r"^reward: validation rollout from step 4: the "):
            source.rollout(4, zeros)
    finally:
        source.close()


def test_drive_segment_reward_validates_against_real_baselines(drive_demo):
    frames, npz, names = drive_demo
    config = DemoRewardConfig()
    derived = derive_reward(frames, names, 4, 14, config)
    assert derived.features[0] == "base_x"
    seg = segment_frames(frames, 4, 14)
    source = EnvRollouts.from_npz(EnvConfig(), npz)
    try:
        baselines = make_baselines(source, 4, len(seg) - 1, ValidationSettings(), seed=0)
    finally:
        source.close()
    result = validate_reward(
        compile_expression(derived.expression),
        compile_expression(derived.termination),
        seg,
        baselines,
        config.validation,
    )
    assert result.passed, result
    assert result.returns.demo > 5 * max(abs(result.returns.hold), 0.1)
    backwards = validate_reward(
        compile_expression("prev_base_x - base_x"),
        compile_expression(derived.termination),
        seg,
        baselines,
        config.validation,
    )
    assert not backwards.passed and "beats_hold" in backwards.failed
