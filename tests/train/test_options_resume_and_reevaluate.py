"""An interrupted options training resumes where it stopped; saved agents re-evaluate."""

from __future__ import annotations

from io import StringIO
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rich.console import Console
from rich.tree import Tree

from pipeline.show import node_tree
from stages.base import StageContext, StageError, UpstreamResult, serial_map
from stages.protocol import protocol_named
from stages.train.config import OptionsTrainConfig
from stages.train.options_backend import OptionsBackend
from stages.train.options_saved import load_option_controllers
from stages.train.reevaluation import ReevaluationSettings, evaluation_env, reevaluate
from stages.train.toy_demo import make_demo_context
from stages.types import SegmentData, TrainData

TINY = {
    "ppo_steps": 64,
    "eval_episodes": 2,
    "hyperparams": {"n_steps": 32, "batch_size": 16, "n_epochs": 1, "log_std_init": -2.0},
    "bc": {"epochs": 50, "value_warmup_episodes": 1},
    "chain": {"rounds": 2, "rollouts": 2, "ppo_steps": 32},
    "high_level": {"decisions": 8, "n_steps": 4, "batch_size": 4, "n_epochs": 1},
    "baseline": {"n_envs": 1, "hyperparams": {"n_steps": 32, "batch_size": 16, "n_epochs": 1}},
    "evaluation": {"episodes": 2, "video": False},
}

#: What must not differ between an uninterrupted and a resumed run.
COMPARED = ("option_success", "task_success", "crossed_obstacle", "chain_passes", "env_steps")


class Interrupted(Exception):
    pass


def interrupting_map(stop_at: int):
    """A serial ``ctx.map`` that stops the run at its ``stop_at``-th call (0-based)."""
    calls = {"n": 0}

    def map_fn(fn, items, on_result=None):
        if calls["n"] == stop_at:
            raise Interrupted
        calls["n"] += 1
        return serial_map(fn, items, on_result=on_result)

    return map_fn


def finished_context(tmp_path: Path) -> tuple[StageContext, OptionsBackend, Any]:
    config = OptionsTrainConfig.model_validate(TINY)
    ctx = make_demo_context(tmp_path, config)
    backend = OptionsBackend(config)
    out = backend.run(ctx)
    tree = ctx.upstream(SegmentData).demos["demo_000"].tree
    for node_id, payload in out.node_payloads["demo_000"].items():
        tree.find(node_id).option = payload
    assert isinstance(out.data, TrainData)
    ctx.results["train"] = UpstreamResult(out.data, artifacts=dict(out.artifacts))
    return ctx, backend, out


@pytest.mark.slow
def test_an_interrupted_run_resumes_after_its_last_finished_work(tmp_path: Path) -> None:
    config = OptionsTrainConfig.model_validate(TINY)
    straight = OptionsBackend(config).run(make_demo_context(tmp_path / "straight", config))

    ctx = make_demo_context(tmp_path / "resumed", config)
    # maps: 0 first pass, 1 rollouts of pass 0, 2 its fine-tuning, 3 rollouts of pass 1
    ctx.map = interrupting_map(stop_at=3)
    with pytest.raises(Interrupted):
        OptionsBackend(config).run(ctx)
    progress = tmp_path / "resumed" / "run" / "train" / "options" / "progress"
    assert (
        len(list((progress / "first").glob("*.json"))) == 4 and (progress / "chain0.json").exists()
    )
    messages: list[str] = []
    ctx.map, ctx.log = serial_map, messages.append
    resumed = OptionsBackend(config).run(ctx)
    assert any("resumed: 4 options of the first pass were done" in m for m in messages)
    assert any("resumed: chain pass 0 was done" in m for m in messages)
    for key in COMPARED:
        assert resumed.metrics[key] == straight.metrics[key], key
    assert resumed.data.episode_seeds == straight.data.episode_seeds
    assert set(resumed.data.episode_seeds) >= set(
        OptionsBackend(config).seeds(ctx).task_evaluation()
    )
    # a finished training leaves no progress behind: running it again trains anew
    assert not progress.exists()
    messages.clear()
    OptionsBackend(config).run(ctx)
    assert not any("resumed" in m for m in messages)


@pytest.mark.slow
def test_saved_agents_reevaluate_on_fresh_seeded_episodes(tmp_path: Path) -> None:
    ctx, backend, out = finished_context(tmp_path)
    protocol = protocol_named("stepping-v1")
    settings = ReevaluationSettings(protocol, episodes=3, seed_offset=9000)
    first = reevaluate(ctx, backend, settings, "eval-1")
    assert set(first.controllers) == {"chain", "learned", "ppo"}
    for result in first.controllers.values():
        assert [e.seed for e in result.episodes] == [9000, 9001, 9002]
        assert result.summary.episodes == 3
    chain = first.controllers["chain"]
    assert chain.summary.links and set(chain.summary.links) <= {"1", "2", "3", "4"}
    assert all(e.missed_terminations <= e.missed_links <= 4 for e in chain.episodes)
    assert all(len(e.missed) == e.missed_terminations for e in chain.episodes)
    missed = [e for e in chain.episodes if e.missed_terminations]
    assert chain.summary.missed_episode_rate == len(missed) / 3
    assert chain.summary.goal_rate_after_miss == (
        sum(e.success for e in missed) / len(missed) if missed else None
    )
    assert all(e.last_option in chain.summary.links and e.end_x is not None for e in chain.episodes)
    lost = sum(sum(by.values()) for by in chain.summary.failures_by_last_option.values())
    assert lost == sum(not e.success for e in chain.episodes)
    assert all(e.last_option is None for e in first.controllers["ppo"].episodes)
    assert first.protocol == "stepping-v1" and first.protocol_digest == protocol.digest()
    again = reevaluate(ctx, backend, settings, "eval-2")  # the same seeds: the same episodes
    assert again.controllers["chain"].episodes == chain.episodes
    lower = reevaluate(
        ctx, backend, ReevaluationSettings(protocol, 2, 9000, obstacle_height=0.7), "eval-3"
    )
    assert lower.obstacle_height == 0.7
    metrics = first.as_metrics()
    assert metrics["task_success"].keys() == {"chain", "learned", "ppo"}
    assert metrics["goal_after_miss"]["ppo"] is None  # a flat policy has no options to miss
    assert metrics["settings"]["seed_offset"] == 9000
    env_config = evaluation_env(ctx, settings)
    learned = backend.load_controllers(ctx, env_config)["learned"]
    assert learned.after_last == "hold"  # high_level.after_last's default


@pytest.mark.slow
def test_a_missing_or_misfit_option_policy_is_one_line_naming_the_option(tmp_path: Path) -> None:
    ctx, backend, out = finished_context(tmp_path)
    settings = ReevaluationSettings(protocol_named("stepping-v1"), 1, 9000)
    tree = ctx.upstream(SegmentData).demos["demo_000"].tree
    policy = ctx.abs(tree.find("2").option.policy)
    policy.rename(policy.with_suffix(".bak"))
    with pytest.raises(StageError, match=r"option 2: policy file .* is missing"):
        reevaluate(ctx, backend, settings, "eval-1")
    policy.with_suffix(".bak").rename(policy)
    ctx.manifest.env = ctx.manifest.env.model_copy(update={"frozen_joints": ["tilt"]})
    with pytest.raises(StageError, match=r"option 1: its policy maps"):
        reevaluate(ctx, backend, settings, "eval-1")
    assert np.isfinite(out.metrics["option_success_median"])


@pytest.mark.slow
def test_a_merged_option_is_recorded_on_its_leaves_and_reevaluates(tmp_path: Path) -> None:
    config = OptionsTrainConfig.model_validate({**TINY, "merge_below": 9})
    ctx = make_demo_context(tmp_path, config)
    backend = OptionsBackend(config)
    out = backend.run(ctx)
    assert isinstance(out.data, TrainData) and out.data.options == ["1", "3", "4"]
    payloads = out.node_payloads["demo_000"]
    assert payloads["3"].leaves == ["2", "3"] and payloads["3"].trained
    assert not payloads["2"].trained and payloads["2"].merged_into == "3"
    assert "covered by option 3" in (payloads["2"].skipped or "")
    assert payloads["4"].leaves is None and payloads["4"].trained
    assert out.metrics["options_merged"] == {"3": ["2", "3"]}
    tree = ctx.upstream(SegmentData).demos["demo_000"].tree
    for node_id, payload in payloads.items():
        tree.find(node_id).option = payload
    ctx.results["train"] = UpstreamResult(out.data, artifacts=dict(out.artifacts))
    # the saved option keeps the merged step limit, not its last leaf's own
    chain = load_option_controllers(ctx, config, ctx.env_config.model_dump())["chain"]
    library = chain.runner.library
    limits = {e.node_id: e.step_limit for e in library.entries}
    assert limits["3"] == payloads["3"].step_limit
    assert limits["3"] == sum(tree.find(i).reward.step_limit for i in ("2", "3"))
    settings = ReevaluationSettings(protocol_named("stepping-v1"), 2, 9000)
    evaluated = reevaluate(ctx, backend, settings, "eval-1").controllers["chain"]
    assert set(evaluated.summary.links) <= {"1", "3", "4"}
    # arter show names the merge on both sides
    text, shown = StringIO(), Tree("trees")
    node_tree(tree, shown)
    Console(file=text, width=300).print(shown)
    assert "one option over leaves 2, 3" in text.getvalue()
    assert "not trained: covered by option 3" in text.getvalue()


def test_the_option_set_that_completed_most_training_rollouts_is_kept() -> None:
    from stages.train.chain_passes import most_completed, pass_tag

    # training seed 2 of the stall sweep: its last pass broke the chain the one before had
    assert most_completed([0.5, 0.75, 0.0, 0.375]) == 1 and pass_tag(1) == "chain0"
    assert most_completed([1.0, 1.0, 1.0]) == 2 and pass_tag(0) == "first"  # ties: later


@pytest.mark.slow
def test_keeping_the_most_completed_set_deploys_that_passs_policies(tmp_path: Path) -> None:
    chain = {**TINY["chain"], "keep": "most_completed"}
    config = OptionsTrainConfig.model_validate({**TINY, "chain": chain})
    ctx = make_demo_context(tmp_path, config)
    out = OptionsBackend(config).run(ctx)
    selection = out.metrics["chain_selection"]
    passes = out.metrics["chain_passes"]
    assert selection["completed"][:2] == [p["completed"] for p in passes]
    assert len(selection["completed"]) == 3  # the last set got its own rollouts
    completed = selection["completed"]
    kept = max(range(3), key=lambda k: (completed[k], k))
    assert selection["kept"] == ("first", "chain0", "chain1")[kept]
    options = ctx.stage_dir / "options"
    for node_id, payload in out.node_payloads["demo_000"].items():
        assert payload.kept_pass is not None
        stem = "option_" + node_id
        deployed = (options / f"{stem}.zip").read_bytes()
        assert deployed == (options / f"{stem}_{payload.kept_pass}.zip").read_bytes()
        # an option is never deployed from a pass after the kept one
        assert ("first", "chain0", "chain1").index(payload.kept_pass) <= kept
    tree = ctx.upstream(SegmentData).demos["demo_000"].tree
    for node_id, payload in out.node_payloads["demo_000"].items():
        tree.find(node_id).option = payload
    text, shown = StringIO(), Tree("trees")
    node_tree(tree, shown)
    Console(file=text, width=300).print(shown)
    assert f"policy of pass {out.node_payloads['demo_000']['4'].kept_pass}" in text.getvalue()
