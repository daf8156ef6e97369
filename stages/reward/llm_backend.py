"""The ``transformers`` reward backend: a local text LLM writes the leaves' rewards.

For the leaves in scope (by default the reference demo's, the ones the options train on)
the model answers in rounds (:mod:`stages.reward.llm_rounds`): ``candidates`` samples per
round, each compiled by the expression language and validated against the demonstration,
and the failed checks and per-term returns of a round fed back into the next round's prompt
(:mod:`stages.reward.reflection`). In the default constrained mode the model fills a reward
template under a token mask (:mod:`stages.reward.reward_template`,
:mod:`stages.reward.constrained_decoding`), so every answer that ends compiles. The best
passing candidate is kept; a leaf where none passes falls back to the ``demo`` backend's
reward (``fallback: true``). Termination and step limit always come from the demonstration.
Demos out of scope get the ``demo`` reward directly, mapped through ``ctx.map``.
"""

from __future__ import annotations

import statistics
from typing import Any, ClassVar

from stages.base import StageContext, StageOutput
from stages.reward.config import TransformersRewardConfig
from stages.reward.demo_backend import collect_payloads
from stages.reward.leaf_rewards import DemoRewards, reward_demo, summarize
from stages.reward.llm_model import SMOLLM2, SMOLLM2_PACKAGE, TextGenerator, resolve_model
from stages.reward.llm_rounds import LeafRewardWriter, reward_llm_demo
from stages.reward.prompting import load_template, template_hash
from stages.reward.tasks import DemoTask, demo_tasks
from stages.types import NodeReward, RewardSource

__all__ = ["SMOLLM2", "SMOLLM2_PACKAGE", "TextGenerator", "TransformersRewardBackend"]


def split_scope(
    ctx: StageContext, tasks: list[DemoTask], config: TransformersRewardConfig
) -> tuple[list[DemoTask], list[DemoTask]]:
    """(demos whose leaves the LLM rewards, the others)."""
    if config.scope == "all":
        return tasks, []
    from stages.reference_demo import reference_demo  # the train stage's own choice

    reference = reference_demo(ctx, config.demo_id).demo_id
    return [t for t in tasks if t.demo_id == reference], [
        t for t in tasks if t.demo_id != reference
    ]


def llm_metrics(results: list[DemoRewards], elapsed: float) -> dict[str, Any]:
    """What the LLM achieved on the leaves in scope (the issue's measured figures)."""
    rewards: list[NodeReward] = [r for d in results for r in d.rewards.values()]
    candidates = [c for r in rewards for c in r.candidates]
    written = [r for r in rewards if not r.fallback]
    # a leaf stops at its first round with a passing candidate: the chosen one's round
    needed = [1 + r.candidates[r.chosen].round for r in written if r.chosen is not None]
    return {
        "llm_leaves": len(rewards),
        "llm_validated": len(written),
        "llm_validated_fraction": round(len(written) / len(rewards), 4) if rewards else 0.0,
        "llm_candidates": len(candidates),
        "llm_candidates_compiled_fraction": (
            round(sum(c.compiled for c in candidates) / len(candidates), 4) if candidates else 0.0
        ),
        "llm_candidates_cut": sum(1 for c in candidates if c.cut),
        "llm_rounds_needed_median": statistics.median(needed) if needed else None,
        "llm_rounds_run": sum(r.rounds or 0 for r in rewards),
        "llm_seconds_per_leaf": round(elapsed / len(rewards), 2) if rewards else 0.0,
    }


class TransformersRewardBackend:
    """Rewards written by a local LLM in reflection rounds, validated, with demo fallback."""

    name: ClassVar[str] = "transformers"
    version: ClassVar[str] = TransformersRewardConfig.backend_version

    def __init__(self, config: TransformersRewardConfig) -> None:
        self.config = config

    def run(self, ctx: StageContext) -> StageOutput:
        import time

        config = self.config
        tasks = demo_tasks(ctx, config.model_dump())
        scoped, others = split_scope(ctx, tasks, config)
        assert config.prompt is not None  # filled by the config's validator
        template = load_template(config.prompt)
        folder, gguf_file, label = resolve_model(config.model, config.gguf_file, ctx.manifest_dir)
        ctx.log(f"reward[transformers]: loading {label} ({config.mode} mode)")
        generator = TextGenerator(folder, gguf_file, threads=config.threads, device=config.device)
        origin = RewardSource(backend=self.name, model=label, template_hash=template_hash(template))
        writer = LeafRewardWriter.create(ctx, config, generator, template, origin)
        began = time.perf_counter()
        llm_results: list[DemoRewards] = []
        first_leaf = 0
        for task in scoped:
            task.source = origin
            llm_results.append(reward_llm_demo(writer, task, first_leaf, ctx.log))
            first_leaf += len(task.leaves)
        elapsed = time.perf_counter() - began
        for task in others:
            task.source = RewardSource(backend="demo")
        results = llm_results + (ctx.map(reward_demo, others) if others else [])
        metrics = summarize(results)
        metrics.update(llm_metrics(llm_results, elapsed), model=label, mode=config.mode)
        ctx.log(
            f"reward[transformers]: {metrics['llm_validated']}/{metrics['llm_leaves']} leaves "
            f"have a validated LLM reward, {metrics['fallbacks']} fall back to demo; "
            f"{metrics['llm_candidates_compiled_fraction']:.0%} of "
            f"{metrics['llm_candidates']} candidates compile"
        )
        return StageOutput(metrics=metrics, node_payloads=collect_payloads(results))
