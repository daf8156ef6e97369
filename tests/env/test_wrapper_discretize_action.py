"""DiscretizeAction: the Option-Critic action encoding of report §6.1.1, on the real env."""

from __future__ import annotations

import numpy as np
import pytest

from env.arter_env import ArterEnv
from env.config import EnvConfig
from env.joints import WHEEL_JOINTS
from env.wrappers import DiscretizeAction


@pytest.fixture(scope="module")
def base_env():
    env = ArterEnv(EnvConfig(max_steps=50))
    yield env
    env.close()


def test_discrete_space_has_three_choices_per_joint_plus_three_wheel_actions(base_env):
    env = DiscretizeAction(base_env)
    n = len(base_env.config.controlled_joints)
    assert n == 23
    assert env.action_space.n == 3 * n + 3 == 72


def test_each_index_commands_one_joint_or_all_wheels(base_env):
    env = DiscretizeAction(base_env)
    joints = base_env.config.controlled_joints
    boom = joints.index("boom")
    up = env.action(env.action_index("boom", +1))
    assert up[boom] == 1.0 and np.count_nonzero(up) == 1
    down = env.action(env.action_index("boom", -1))
    assert down[boom] == -1.0 and np.count_nonzero(down) == 1
    assert np.count_nonzero(env.action(env.action_index("boom", 0))) == 0
    wheels = [joints.index(w) for w in WHEEL_JOINTS]
    forward = env.action(env.action_index("wheels", +1))
    assert np.all(forward[wheels] == 1.0) and np.count_nonzero(forward) == 4
    backward = env.action(env.action_index("wheels", -1))
    assert np.all(backward[wheels] == -1.0)
    # the whole table is a bijection onto (joint, value) pairs plus the three wheel actions
    decoded = {tuple(env.action(k)) for k in range(env.action_space.n)}
    assert len(decoded) == 2 * 23 + 1 + 2  # duplicates are exactly the "x: 0" no-ops
    assert env.describe(env.action_index("dipper", -1)) == "dipper -1"
    assert env.describe(env.action_space.n - 1) == "wheels +1"


def test_hold_keeps_previous_commands_until_reset(base_env):
    env = DiscretizeAction(base_env, hold=True, magnitude=0.5)
    joints = base_env.config.controlled_joints
    env.reset(seed=0)
    env.step(env.action_index("boom", +1))
    command = env.action(env.action_index("dipper", -1))
    assert command[joints.index("boom")] == 0.5 and command[joints.index("dipper")] == -0.5
    command = env.action(env.action_index("boom", 0))
    assert command[joints.index("boom")] == 0.0 and command[joints.index("dipper")] == -0.5
    env.reset(seed=0)
    assert np.count_nonzero(env.action(env.action_index("shovel", 0))) == 0


def test_multi_discrete_mode_sets_every_joint_and_overrides_wheels(base_env):
    env = DiscretizeAction(base_env, mode="multi")
    n = len(base_env.config.controlled_joints)
    assert list(env.action_space.nvec) == [3] * n + [4]
    choice = np.ones(n + 1, dtype=np.int64)  # every joint 0 ...
    choice[-1] = 0  # ... and no wheel override
    choice[0] = 2  # cabin +1
    command = env.action(choice)
    assert command[0] == 1.0 and np.count_nonzero(command) == 1
    choice[-1] = 1  # all wheels -1
    wheels = [base_env.config.controlled_joints.index(w) for w in WHEEL_JOINTS]
    assert np.all(env.action(choice)[wheels] == -1.0)


def test_discrete_boom_command_moves_the_boom_joint(base_env):
    env = DiscretizeAction(base_env)
    env.reset(seed=0)
    start = float(base_env.data.joint("boom").qpos[0])
    for _ in range(5):
        env.step(env.action_index("boom", -1))
    lowered = float(base_env.data.joint("boom").qpos[0])
    assert lowered < start - 0.02  # a real joint motion in the commanded direction


def test_bad_actions_and_settings_are_refused(base_env):
    env = DiscretizeAction(base_env)
    with pytest.raises(ValueError, match="outside"):
        env.action(72)
    with pytest.raises(ValueError, match="not a controlled joint"):
        env.action_index("tilt", 1)  # frozen by default
    with pytest.raises(ValueError, match="mode"):
        DiscretizeAction(base_env, mode="binary")
    with pytest.raises(ValueError, match="magnitude"):
        DiscretizeAction(base_env, magnitude=2.0)


def test_explicit_joint_list_for_envs_without_an_arter_config():
    import gymnasium as gym

    class TwoJointEnv(gym.Env):
        action_space = gym.spaces.Box(-1, 1, (2,))
        observation_space = gym.spaces.Box(-1, 1, (1,))

    env = DiscretizeAction(TwoJointEnv(), joints=["boom", "front_left_wheel"])
    assert env.action_space.n == 9
    assert env.action(env.action_index("wheels", -1)).tolist() == [0.0, -1.0]
    assert env.action(env.action_index("boom", 1)).tolist() == [1.0, 0.0]
    with pytest.raises(ValueError, match="does not match"):
        DiscretizeAction(TwoJointEnv(), joints=["boom"])
