"""Fixtures of the reward tests: the fake env behind the reward backends."""

from __future__ import annotations

import numpy as np
import pytest

from stages.reward import leaf_rewards

from .fakes import FakeRollouts


@pytest.fixture()
def fake_env(monkeypatch):
    def open_fake(env_config, npz_path, settings):
        if not settings.use_env:
            return None
        with np.load(npz_path) as data:
            return FakeRollouts(data["states"])

    monkeypatch.setattr(leaf_rewards, "open_rollouts", open_fake)
