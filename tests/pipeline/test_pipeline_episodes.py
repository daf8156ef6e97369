"""``arter episodes`` and the report's re-evaluation tables: one row per episode, read from
``results.train.evaluations``; choosing the evaluation; one-line errors.

The episodes are a fixed evaluation (as in test_pipeline_reevaluate) written into a run of
the fast test backends; that real runs record which options missed is tested in
tests/train (test_high_level, test_options_resume_and_reevaluate).
"""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime
from pathlib import Path

import pytest

from pipeline.execute import run_stage
from pipeline.reevaluate import reevaluate_manifest
from pipeline.store import load_manifest
from stages.evaluations import (
    ControllerEvaluation,
    EpisodeOutcome,
    EpisodeSummary,
    Evaluation,
    MissedTermination,
)

from .arter_test_helpers import arter

STAGES = ("record", "segment", "annotate", "reward", "train")
GOAL_X = 20.0  # the test manifest's env (EnvConfig's default)


def _episode(seed: int) -> EpisodeOutcome:
    """Even seeds win; odd ones stop short at (18.5, 0.8) after two misses (seed 1: the
    misses were not recorded, as in evaluations made before they were)."""
    won = seed % 2 == 0
    missed = [
        MissedTermination(option="3.2.2", position=4, steps=140, short_of={"base_x > 19.13": 0.95}),
        MissedTermination(option="3.2.3", position=5, steps=12, stalled=True,
                          short_of={"base_x > 19.95": 0.83, "q_boom > 0.1 or q_arm < 0": None}),
    ]  # fmt: skip
    return EpisodeOutcome(
        seed=seed, success=won, reason="goal" if won else "controller_done", steps=700,
        progress=1.0 if won else 0.9, crossed_obstacle=True, fell=False,
        missed_terminations=0 if won else 2, missed=[] if won or seed % 4 == 1 else missed,
        end_x=GOAL_X if won else 18.5, end_y=0.0 if won else 0.8,
        last_option="3.3", lateral_offset_max=0.9,
    )  # fmt: skip


def fixed_reevaluate(ctx, backend, settings, evaluation_id, video_dir=None) -> Evaluation:
    outcomes = [_episode(s) for s in settings.seeds]
    wins = sum(o.success for o in outcomes) / len(outcomes)
    lost = sum(not o.success for o in outcomes)
    summary = EpisodeSummary(
        episodes=len(outcomes), success_rate=wins, crossed_rate=1.0, fall_rate=0.0,
        collision_rate=0.0, progress_mean=0.95, max_progress_mean=0.95, return_mean=0.0,
        steps_mean=700.0, reasons={"goal": 1}, goal_rate_after_miss=0.0,
        failures_by_last_option={"3.3": {"controller_done": lost}},
    )  # fmt: skip
    now = datetime.now(UTC)
    controllers = {
        name: ControllerEvaluation(summary=summary, episodes=outcomes)
        for name in ("chain", "learned")
    }
    return Evaluation(
        id=evaluation_id, started=now, finished=now, protocol=settings.protocol.name,
        protocol_digest=settings.protocol.digest(), episodes=settings.episodes,
        seed_offset=settings.seed_offset, obstacle_height=settings.obstacle_height or 0.8,
        controllers=controllers,
    )  # fmt: skip


@pytest.fixture
def evaluated(write_manifest, monkeypatch) -> Path:
    """A finished test run with two re-evaluations: eval-1 from 9000 (4 episodes), eval-2
    from 9100 at 0.7 m (2 episodes)."""
    monkeypatch.setattr("stages.train.reevaluation.reevaluate", fixed_reevaluate)
    path = write_manifest()
    for stage in STAGES:
        run_stage(path, stage, log=lambda _: None)
    reevaluate_manifest(path, 4, 9000, log=lambda _: None)
    reevaluate_manifest(path, 2, 9100, obstacle_height=0.7, log=lambda _: None)
    return path


def test_rows_say_where_each_episode_ended_and_which_options_missed(evaluated: Path) -> None:
    from pipeline.episodes import choose_evaluation, episode_rows, missed_text

    loaded = load_manifest(evaluated)
    assert loaded.manifest.env.goal_x == GOAL_X
    first = choose_evaluation(loaded)  # the latest at the manifest's own box: eval-1
    assert first.id == "eval-1" and first.seed_offset == 9000
    rows = episode_rows(first, GOAL_X)
    assert [(r.controller, r.episode.seed) for r in rows][:5] == [
        ("chain", 9000), ("chain", 9001), ("chain", 9002), ("chain", 9003), ("learned", 9000),
    ]  # fmt: skip
    failed = episode_rows(first, GOAL_X, controllers=["chain"], failed_only=True)
    assert [r.episode.seed for r in failed] == [9001, 9003]
    short = failed[1]
    assert short.to_goal == pytest.approx(math.hypot(1.5, 0.8))
    assert missed_text(short) == (
        "3.2.2 (base_x > 19.13: 0.95 short); "
        "3.2.3 stalled (base_x > 19.95: 0.83 short, q_boom > 0.1 or q_arm < 0: ? short)"
    )
    assert missed_text(failed[0]) == "2 (options not recorded)"  # seed 9001 recorded no list
    assert missed_text(rows[0]) == "-"
    assert choose_evaluation(loaded, obstacle_height=0.7).id == "eval-2"
    assert choose_evaluation(loaded, "eval-2").seed_offset == 9100


def test_the_cli_prints_the_tables_and_json_and_bad_choices_are_one_line(
    evaluated: Path,
) -> None:
    raw = evaluated.read_bytes()
    shown = arter("episodes", str(evaluated), "--failed", "--controller", "chain")
    assert shown.returncode == 0, shown.stderr
    out = shown.stdout
    assert "eval-1: 4 episodes from seed 9000 at 0.8 m" in out
    assert "9001" in out and "9003" in out and "9000" not in out.replace("seed 9000", "")
    assert "learned" not in out
    assert "chain: goal 2/4, after a missed termination 0/2; failed: 3.3 controller_done 2" in out
    as_json = arter("episodes", str(evaluated), "--seed-offset", "9100", "--obstacle-height",
                    "0.7", "--json")  # fmt: skip
    assert as_json.returncode == 0, as_json.stderr
    payload = json.loads(as_json.stdout)
    assert payload["evaluation"]["id"] == "eval-2"
    assert [(e["controller"], e["seed"]) for e in payload["episodes"]] == [
        ("chain", 9100), ("chain", 9101), ("learned", 9100), ("learned", 9101),
    ]  # fmt: skip
    assert payload["episodes"][1]["to_goal"] == pytest.approx(math.hypot(1.5, 0.8))
    for args, message in (
        (["-e", "eval-7"], "no re-evaluation 'eval-7' (there are eval-1, eval-2)"),
        (["--seed-offset", "5"], "no re-evaluation at 0.8 m from seed 5; there are eval-1"),
        (["-c", "ppo"], "--controller 'ppo': eval-1 evaluated chain, learned"),
    ):
        bad = arter("episodes", str(evaluated), *args)
        assert bad.returncode == 2 and bad.stdout == ""
        assert message in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    assert evaluated.read_bytes() == raw  # reading never writes


def test_a_run_without_reevaluations_is_told_how_to_make_one(write_manifest) -> None:
    path = write_manifest()
    for stage in STAGES:
        run_stage(path, stage, log=lambda _: None)
    result = arter("episodes", str(path))
    assert result.returncode == 2
    assert "results.train has no re-evaluation: run `arter evaluate" in result.stderr


def test_the_report_shows_every_reevaluation_and_the_latest_ones_failures(
    evaluated: Path, tmp_path: Path
) -> None:
    from pipeline.report import tables
    from pipeline.report.build import build_report

    manifest = load_manifest(evaluated).manifest
    runs = tables.reevaluations(manifest)
    assert runs is not None
    assert [row[:4] for row in runs.rows] == [
        ["eval-1", "4 from 9000", 0.8, "chain"], ["eval-1", "4 from 9000", 0.8, "learned"],
        ["eval-2", "2 from 9100", 0.7, "chain"], ["eval-2", "2 from 9100", 0.7, "learned"],
    ]  # fmt: skip
    assert runs.rows[0][-1] == "3.3 controller_done 2"
    failed = tables.failed_episodes(manifest)
    assert failed is not None and "eval-1" in (failed.note or "")
    assert [(row[0], row[1]) for row in failed.rows] == [
        ("chain", 9001), ("chain", 9003), ("learned", 9001), ("learned", 9003),
    ]  # fmt: skip
    page = build_report(evaluated, tmp_path / "report").index.read_text()
    assert "Re-evaluations of the saved agents" in page and "Failed episodes" in page
    assert "3.2.3 stalled (base_x &gt; 19.95: 0.83 short" in page
