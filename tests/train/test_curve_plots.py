"""The training-curve PNGs: what the x axis counts is said on it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib.axes
import pytest

from stages.train.sb3_utils import plot_curves

ROWS = [{"steps": float(s), "return": float(s % 7), "success": 1.0} for s in range(1, 41)]


def drawn_labels(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    labels: list[str] = []
    original = matplotlib.axes.Axes.set_xlabel

    def record(self: matplotlib.axes.Axes, label: str, *args: Any, **kwargs: Any) -> Any:
        labels.append(label)
        return original(self, label, *args, **kwargs)

    monkeypatch.setattr(matplotlib.axes.Axes, "set_xlabel", record)
    return labels


def test_a_curve_is_plotted_against_env_steps_unless_told_what_its_steps_are(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    labels = drawn_labels(monkeypatch)
    flat = plot_curves({"flat PPO": ROWS}, tmp_path / "ppo.png", "flat PPO")
    semi = plot_curves(
        {"high level": ROWS},
        tmp_path / "high.png",
        "high level",
        x_label="high-level decisions (one option run each)",
    )
    assert labels == ["env steps", "high-level decisions (one option run each)"]
    assert flat.stat().st_size > 1000 and semi.stat().st_size > 1000
