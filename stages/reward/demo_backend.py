"""The ``demo`` reward backend: rewards derived from each segment of the demonstration."""

from __future__ import annotations

from typing import Any, ClassVar

from stages.base import StageContext, StageOutput
from stages.reward.config import DemoRewardConfig
from stages.reward.leaf_rewards import reward_demo, summarize
from stages.reward.tasks import demo_tasks


def collect_updates(results: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    return {r["demo_id"]: r["updates"] for r in results}


class DemoRewardBackend:
    """Per leaf: progress toward the segment's end values, validated against the demo."""

    name: ClassVar[str] = "demo"
    version: ClassVar[str] = DemoRewardConfig.backend_version

    def __init__(self, config: DemoRewardConfig) -> None:
        self.config = config

    def run(self, ctx: StageContext) -> StageOutput:
        tasks = demo_tasks(ctx, self.config.model_dump())
        origin = {"backend": self.name, "model": None, "prompt_hash": None}
        for task in tasks:
            task.source = origin
        n_leaves = sum(len(t.leaves) for t in tasks)
        ctx.log(f"reward[demo]: {n_leaves} leaves in {len(tasks)} demos")
        results = ctx.map(reward_demo, tasks)
        metrics = summarize(results)
        ctx.log(f"reward[demo]: {metrics['validated']}/{metrics['leaves']} leaves validated")
        return StageOutput(metrics=metrics, node_updates=collect_updates(results))
