"""LogSteps and LogEpisodes: per-step and per-episode CSV logs of the env."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from env.arter_env import ArterEnv
from env.config import EnvConfig
from env.wrappers import LogEpisodes, LogSteps


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_step_log_has_reward_terms_and_weights_of_every_step(tmp_path):
    env = LogSteps(ArterEnv(EnvConfig(max_steps=3)), tmp_path / "steps.csv")
    rewards, infos = [], []
    for _ in range(2):
        env.reset(seed=0)
        done = False
        while not done:
            _, r, term, trunc, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
            rewards.append(r)
            infos.append(info)
            done = term or trunc
    env.close()
    rows = _rows(tmp_path / "steps.csv")
    assert len(rows) == 6
    assert [int(r["episode"]) for r in rows] == [0, 0, 0, 1, 1, 1]
    assert [int(r["step"]) for r in rows] == [1, 2, 3] * 2
    assert [int(r["truncated"]) for r in rows] == [0, 0, 1] * 2
    np.testing.assert_allclose([float(r["reward"]) for r in rows], rewards, rtol=1e-7)
    terms = infos[0]["reward_terms"]
    assert terms, "the env reports its reward terms"
    for key, value in terms.items():
        assert float(rows[0][f"reward_terms.{key}"]) == pytest.approx(float(value), rel=1e-7)
    for key in infos[0]["reward_weights"]:
        assert f"reward_weights.{key}" in rows[0]
    assert float(rows[0]["tilt_deg"]) == pytest.approx(infos[0]["tilt_deg"], rel=1e-6)


def test_episode_log_sums_returns_and_names_the_reason(tmp_path):
    path = tmp_path / "episodes.csv"
    env = LogEpisodes(ArterEnv(EnvConfig(max_steps=4)), path)
    returns = []
    for _ in range(2):
        env.reset(seed=0)
        total, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
            total += r
            done = term or trunc
        returns.append(total)
    rows = _rows(path)
    assert len(rows) == 2 == len(env.episodes)
    np.testing.assert_allclose([float(r["return"]) for r in rows], returns, rtol=1e-7)
    assert [r["reason"] for r in rows] == ["time_limit", "time_limit"]
    assert [int(r["steps"]) for r in rows] == [4, 4]
    base_x = env.unwrapped.raw_features()[env.unwrapped.features["base_x"]]
    assert float(rows[-1]["base_x"]) == pytest.approx(base_x, abs=1e-9)


def test_episode_log_reports_divergence(tmp_path):
    env = LogEpisodes(ArterEnv(EnvConfig(max_steps=10)), tmp_path / "e.csv")
    env.reset(seed=0)
    env.unwrapped.data.qvel[:] = np.nan
    _, _, terminated, _, _ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert terminated and env.episodes[-1]["reason"] == "diverged"


def test_unknown_final_feature_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown features"):
        LogEpisodes(ArterEnv(EnvConfig()), tmp_path / "e.csv", final_features=["height"])
