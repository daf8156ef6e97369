"""``arter evaluate --episodes N --seed-offset K``: the pipeline side (checks, lock, append).

The episodes themselves (stages.train.reevaluation) are tested on a real options run in
tests/train; here they are replaced by a fixed evaluation, so that what the pipeline does
around them is checked on the fast test backends.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import pytest

from pipeline.execute import run_stage
from pipeline.reevaluate import reevaluate_manifest
from pipeline.store import load_manifest
from stages.base import StageError
from stages.evaluations import ControllerEvaluation, EpisodeOutcome, EpisodeSummary, Evaluation

STAGES = ("record", "segment", "annotate", "reward", "train")


def fake_reevaluate(ctx, backend, settings, evaluation_id, video_dir=None) -> Evaluation:
    outcomes = [
        EpisodeOutcome(seed=s, success=s % 2 == 0, reason="goal" if s % 2 == 0 else "tipped",
                       steps=10, progress=1.0, crossed_obstacle=True, fell=s % 2 == 1)
        for s in settings.seeds
    ]  # fmt: skip
    wins = sum(o.success for o in outcomes) / len(outcomes)
    summary = EpisodeSummary(
        episodes=len(outcomes), success_rate=wins, crossed_rate=1.0, fall_rate=1 - wins,
        collision_rate=0.0, progress_mean=1.0, max_progress_mean=1.0, return_mean=0.0,
        steps_mean=10.0, reasons={"goal": 1},
    )  # fmt: skip
    now = datetime.now(UTC)
    return Evaluation(
        id=evaluation_id, started=now, finished=now, protocol=settings.protocol.name,
        protocol_digest=settings.protocol.digest(), episodes=settings.episodes,
        seed_offset=settings.seed_offset, obstacle_height=settings.obstacle_height or 0.8,
        controllers={"chain": ControllerEvaluation(summary=summary, episodes=outcomes)},
    )  # fmt: skip


@pytest.fixture
def finished(write_manifest, monkeypatch) -> Path:
    monkeypatch.setattr("stages.train.reevaluation.reevaluate", fake_reevaluate)
    path = write_manifest()
    for stage in STAGES:
        run_stage(path, stage, log=lambda _: None)
    return path


def test_evaluations_are_appended_and_the_stage_metrics_stay(finished: Path) -> None:
    before = load_manifest(finished).manifest.results.train
    first = reevaluate_manifest(finished, 4, 9000, log=lambda _: None)
    second = reevaluate_manifest(finished, 2, 9100, obstacle_height=0.7, log=lambda _: None)
    after = load_manifest(finished).manifest.results.train
    assert [e.id for e in after.evaluations] == ["eval-1", "eval-2"] == [first.id, second.id]
    assert after.metrics == before.metrics and after.fingerprint == before.fingerprint
    assert after.evaluations[0].controllers["chain"].summary.success_rate == 0.5
    assert after.evaluations[1].obstacle_height == 0.7
    assert first.as_metrics()["task_success"] == {"chain": 0.5}
    assert first.as_metrics()["settings"]["seed_offset"] == 9000


def test_seeds_the_training_used_are_refused(finished: Path) -> None:
    raw = finished.read_bytes()
    with pytest.raises(StageError, match=r"--seed-offset 99: seeds 99..100 include 1 .*first: 100"):
        reevaluate_manifest(finished, 2, 99, log=lambda _: None)
    assert finished.read_bytes() == raw


def test_a_stage_rerun_takes_its_evaluations_with_it(finished: Path) -> None:
    reevaluate_manifest(finished, 2, 9000, log=lambda _: None)
    run_stage(finished, "train", force=True, log=lambda _: None)
    assert load_manifest(finished).manifest.results.train.evaluations == []


def test_no_train_result_or_no_loader_is_one_line(write_manifest, monkeypatch) -> None:
    path = write_manifest()
    with pytest.raises(StageError, match="results.train is missing"):
        reevaluate_manifest(path, 2, 9000, log=lambda _: None)
    for stage in STAGES:
        run_stage(path, stage, log=lambda _: None)
    from tests.pipeline.arter_test_backends import TrainTestBackend

    monkeypatch.delattr(TrainTestBackend, "load_controllers")
    with pytest.raises(StageError, match="cannot load its trained agents"):
        reevaluate_manifest(path, 2, 9000, log=lambda _: None)
    assert json.loads(path.read_text())["results"]["train"].get("evaluations", []) == []


def test_a_sweep_evaluates_each_child_once_per_request(finished: Path) -> None:
    from pipeline.sweep import EvaluationRequest
    from pipeline.sweep_flow import _evaluate

    request = EvaluationRequest(episodes=2, seed_offset=9000, obstacle_heights=[None, 0.7])
    _evaluate(finished, request, lambda _: None)
    _evaluate(finished, request, lambda _: None)  # a resumed sweep: nothing new to do
    evaluations = load_manifest(finished).manifest.results.train.evaluations
    assert [(e.id, e.obstacle_height) for e in evaluations] == [("eval-1", 0.8), ("eval-2", 0.7)]


def test_compare_reads_the_evaluation_of_the_seed_set_it_is_asked_for(finished: Path) -> None:
    from pipeline.compare import compare_sources

    reevaluate_manifest(finished, 4, 9000, log=lambda _: None)  # seeds 9000-9003: 2 of 4 win
    reevaluate_manifest(finished, 3, 9101, log=lambda _: None)  # seeds 9101-9103: 1 of 3 win
    rows = {
        offset: compare_sources([finished], ["task_success.chain"], seed_offset=offset).rows[0]
        for offset in (None, 9000, 9101, 5)
    }

    def value(offset: int | None) -> float:
        (only,) = rows[offset].values.values()
        return only

    assert value(None) == value(9101) == pytest.approx(1 / 3)  # by default the latest
    assert value(9000) == 0.5
    assert rows[5].n == 0 and rows[5].missing  # no such evaluation: missing, never zero
