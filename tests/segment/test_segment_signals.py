"""Reading and checking logs, resolving feature selectors, building a level's signal."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from stages.base import StageError
from stages.segment.config import LevelFeatures
from stages.segment.signals import centred_moving_average, level_signal, load_log, resolve_columns
from stages.segment.synthetic import synthetic_demo


@pytest.fixture(scope="module")
def frame() -> pd.DataFrame:
    return synthetic_demo(0)[0]


def test_selectors_resolve_names_globs_groups_and_parts(frame: pd.DataFrame) -> None:
    columns = list(frame.columns)
    assert resolve_columns(["dq_boom"], columns) == ["dq_boom"]
    assert resolve_columns(["part:boom", "part_q:cabin", "part_a:boom"], columns) == [
        "q_cabin",
        "dq_boom",
        "a_boom",
    ]
    wheels = resolve_columns(["group:wheel_speeds"], columns)
    assert (
        wheels == [c for c in columns if c.startswith("dq_") and c.endswith("_wheel")]
        and len(wheels) == 4
    )
    assert resolve_columns(["*"], columns) == [c for c in columns if c not in ("step", "time")]
    # the frozen wrist joints are not in the log: their part group matches nothing
    with pytest.raises(StageError, match="'part:wrist' matches no column"):
        resolve_columns(["part:wrist"], columns)
    with pytest.raises(StageError, match="matches no column"):
        resolve_columns(["dq_nonexistent"], columns)


def test_non_finite_values_are_named(tmp_path, frame: pd.DataFrame) -> None:
    bad = frame.copy()
    bad.loc[17, "dq_boom"] = np.nan
    bad.loc[30, "base_vx"] = np.inf
    path = tmp_path / "bad.csv"
    bad.to_csv(path, index=False)
    with pytest.raises(
        StageError, match=r"demo_x: NaN in column 'dq_boom' at row 17 \(2 non-finite"
    ):
        load_log(path, "demo_x")
    with pytest.raises(StageError, match="does not exist"):
        load_log(tmp_path / "missing.csv", "demo_x")
    (tmp_path / "empty.csv").write_text("step,time,dq_boom\n")
    with pytest.raises(StageError, match="no rows"):
        load_log(tmp_path / "empty.csv", "demo_x")


def test_activity_signal_marks_moving_parts(frame: pd.DataFrame) -> None:
    level = LevelFeatures(
        features=["part:cabin"], transform="abs", scale="range", active_above=0.1, combine="max"
    )
    signal, used = level_signal(frame, level, dt=0.2)
    assert used == ["dq_cabin"] and signal.shape == (len(frame), 1)
    moving = signal[:, 0] > signal[:, 0].min()
    truth = synthetic_demo(0)[1].find("2.2.2")  # the only leaf that rotates the cabin
    inside = moving[truth.start : truth.end].mean()
    outside = np.r_[moving[: truth.start], moving[truth.end :]].mean()
    assert inside > 0.7 and outside < 0.02


def test_constant_columns_are_dropped_and_smoothing_is_centred() -> None:
    frame = pd.DataFrame(
        {
            "step": range(40),
            "time": np.arange(40) * 0.2,
            "a": np.ones(40),
            "b": np.r_[np.zeros(20), np.ones(20)],
        }
    )
    signal, used = level_signal(frame, LevelFeatures(features=["*"]), dt=0.2)
    assert used == ["b"] and signal.shape == (40, 1)
    none, used_none = level_signal(frame, LevelFeatures(features=["a"]), dt=0.2)
    assert used_none == [] and none.shape == (40, 0)
    smoothed = centred_moving_average(np.r_[np.zeros(20), np.ones(20)][:, None], 5)[:, 0]
    assert smoothed[19] == pytest.approx(0.4) and smoothed[20] == pytest.approx(0.6)
    assert smoothed[0] == 0.0 and smoothed[-1] == 1.0


def test_diff_transform_turns_ramps_into_steps() -> None:
    ramp = np.r_[np.zeros(10), np.linspace(0, 1, 11)[1:], np.ones(10)]
    frame = pd.DataFrame({"step": range(30), "time": np.arange(30) * 0.2, "v": ramp})
    signal, _ = level_signal(
        frame, LevelFeatures(features=["v"], transform="diff", scale="none"), dt=0.2
    )
    accel = signal[:, 0]  # scale "none" leaves the values as they are
    assert accel[12:18] == pytest.approx(np.full(6, 0.5))
    assert accel[:9] == pytest.approx(np.zeros(9))


def test_part_max_weight_presmooth_and_more_channels(frame: pd.DataFrame) -> None:
    level = LevelFeatures(
        features=["part:legs", "part:boom"],
        transform="abs",
        scale="range",
        active_above=0.1,
        combine="part_max",
        more_channels=[
            {
                "features": ["base_vx"],
                "presmooth": 5,
                "transform": "abs_diff",
                "scale": "none",
                "weight": 3.0,
            }
        ],
    )
    signal, used = level_signal(frame, level, dt=0.2)
    assert signal.shape == (len(frame), 3)  # boom, legs (one channel per part), wheel acceleration
    assert "dq_boom" in used and "base_vx" in used and any(c.endswith("_stabilizer") for c in used)
    assert set(np.unique(signal[:, 0] - signal[:, 0].min()).round(6)) <= {0.0, 1.0}
    plain = LevelFeatures(features=["base_vx"], presmooth=5, transform="abs_diff", scale="none")
    single, _ = level_signal(frame, plain, dt=0.2)
    np.testing.assert_allclose(signal[:, 2], 3.0 * single[:, 0])
    rough = level_signal(frame, plain.model_copy(update={"presmooth": 1}), dt=0.2)[0]
    assert np.abs(np.diff(single[:, 0])).mean() < 0.5 * np.abs(np.diff(rough[:, 0])).mean()
