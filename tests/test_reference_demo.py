"""The reference demonstration both the reward and the train stage use."""

from __future__ import annotations

from pathlib import Path

import pytest

from env.config import EnvConfig
from stages.base import StageError
from stages.offline import offline_context
from stages.reference_demo import reference_demo
from stages.types import DemoRecord, RecordData


def _demo(demo_id: str, height: float, success: bool) -> DemoRecord:
    return DemoRecord(
        demo_id=demo_id,
        seed=0,
        csv=f"{demo_id}.csv",
        npz=f"{demo_id}.npz",
        steps=10,
        duration_s=2.0,
        control_dt=0.2,
        obstacle_height=height,
        success=success,
        reason="goal" if success else "fell",
    )


DEMOS = [_demo("demo_000", 0.8, False), _demo("demo_001", 1.2, True), _demo("demo_002", 0.8, True)]


def _ctx(stage: str, tmp_path: Path):
    upstream = [RecordData(demos=DEMOS)]
    return offline_context(stage, tmp_path, None, env=EnvConfig(), upstream=upstream)


def test_the_default_is_the_first_success_at_the_envs_box(tmp_path: Path) -> None:
    assert reference_demo(_ctx("train", tmp_path), None).demo_id == "demo_002"
    assert reference_demo(_ctx("reward", tmp_path), "demo_000").demo_id == "demo_000"


@pytest.mark.parametrize(
    ("demo_id", "message"),
    [
        ("demo_001", r"^reward: demo demo_001 was recorded at obstacle height 1.2 m, the env's"),
        ("demo_009", r"^reward: demo_id 'demo_009' is not among the recorded demos \(demo_000, "),
    ],
)
def test_a_bad_choice_names_the_stage_that_asked(
    tmp_path: Path, demo_id: str, message: str
) -> None:
    with pytest.raises(StageError, match=message):
        reference_demo(_ctx("reward", tmp_path), demo_id)


def test_no_success_at_the_envs_box_is_an_error(tmp_path: Path) -> None:
    ctx = offline_context(
        "train", tmp_path, None, env=EnvConfig(), upstream=[RecordData(demos=DEMOS[:2])]
    )
    with pytest.raises(StageError, match=r"^train: no successful demonstration at the env's"):
        reference_demo(ctx, None)
