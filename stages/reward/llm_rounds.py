"""The reflection loop of the ``transformers`` reward backend for the leaves of one demo.

Per leaf: render the prompt (annotations, glossary, segment statistics, and from the second
round the previous round's feedback), sample ``candidates`` answers (a filled template in
constrained mode, free text otherwise), turn each into a :class:`RewardCandidate`, judge it
against the demonstration (:class:`~stages.reward.leaf_rewards.LeafJudge`), and stop at the
first round with a passing candidate or after ``rounds``; the leaf's ``node.reward`` is the
best passing candidate or the demo fallback. Owns :class:`LeafRewardWriter` (the settings and
model shared by every leaf) and :func:`reward_llm_demo`. It runs in the stage's process: the
model is loaded once, and each round needs the previous one's validation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from env.features import feature_groups, feature_names
from stages.base import StageContext
from stages.reward import leaf_rewards
from stages.reward.config import TransformersRewardConfig
from stages.reward.leaf_rewards import DemoRewards, LeafJudge
from stages.reward.llm_model import Generation, SamplingSettings, TextGenerator
from stages.reward.prompting import (
    ROBOT_SUMMARY,
    build_prompt,
    feature_statistics,
    glossary,
    observed_changes,
    pick_expression,
    template_hash,
)
from stages.reward.reflection import feedback_text
from stages.reward.reward_template import TemplateGrammar, parse_template, template_expression
from stages.reward.tasks import (
    DemoTask,
    LeafTask,
    check_leaf_spans,
    load_commands,
    load_feature_log,
)
from stages.seeding import stream_seed
from stages.types import NodeReward, RewardCandidate, RewardSource


@dataclass
class LeafRewardWriter:
    """What every leaf's rounds share: config, model, grammar, prompt template."""

    config: TransformersRewardConfig
    generator: TextGenerator
    template: str
    names: list[str]
    groups: dict[str, list[str]]
    control_dt: float
    stage_seed: int
    origin: RewardSource

    @classmethod
    def create(
        cls,
        ctx: StageContext,
        config: TransformersRewardConfig,
        generator: TextGenerator,
        template: str,
        origin: RewardSource,
    ) -> LeafRewardWriter:
        names = feature_names(ctx.env_config)
        return cls(
            config, generator, template, names, feature_groups(ctx.env_config),
            ctx.env_config.control_dt, ctx.seed, origin,
        )  # fmt: skip

    @property
    def constrained(self) -> bool:
        return self.config.mode == "constrained"

    def grammar(self) -> TemplateGrammar:
        return TemplateGrammar(self.names, self.config.max_terms)

    def settings(self) -> SamplingSettings:
        c = self.config
        return SamplingSettings(c.max_new_tokens, c.temperature, c.top_p)

    def prompt(self, leaf: LeafTask, statistics: str, feedback: str) -> str:
        # Constrained answers cannot use groups: the glossary leaves them out there.
        text = glossary(self.names, {} if self.constrained else self.groups)
        extra = {
            "statistics": statistics,
            "feedback": feedback,
            "max_terms": str(self.config.max_terms),
        }
        return build_prompt(self.template, leaf, ROBOT_SUMMARY, text, self.control_dt, extra)

    def answers(self, prompt: str, seed: int) -> list[Generation]:
        k = self.config.candidates
        if self.constrained:
            return self.generator.fill_template(prompt, k, seed, self.settings(), self.grammar())
        return self.generator.sample(prompt, k, seed, self.settings())

    def candidate(self, answer: Generation, round_index: int) -> RewardCandidate:
        """An answer as a candidate (not judged yet); a cut answer is a failed one."""
        common: dict[str, Any] = {
            "round": round_index,
            "mode": self.config.mode,
            "cut": answer.cut,
            "tokens": answer.tokens,
            "answer": answer.text[:2000],
        }
        cut_error = f"cut at the token limit ({self.config.max_new_tokens} new tokens)"
        if self.constrained:
            parsed = parse_template(answer.text, self.grammar())
            if answer.cut or not parsed.complete or not parsed.terms:
                why = cut_error if answer.cut else "the answer is not a complete reward template"
                return RewardCandidate(**common, extraction_error=why)
            return RewardCandidate(**common, expression=template_expression(parsed.terms))
        expression, error = pick_expression(answer.text, self.names, self.groups)
        if answer.cut:
            error = cut_error
        return RewardCandidate(**common, expression=expression, extraction_error=error)

    def reward_leaf(
        self, leaf: LeafTask, judge: LeafJudge, statistics: str, leaf_index: int
    ) -> NodeReward:
        """Rounds of sampling, judging and feedback for one leaf; its ``node.reward``."""
        began = time.perf_counter()
        candidates: list[RewardCandidate] = []
        feedback = ""
        first_prompt = ""
        rounds = 0
        for round_index in range(self.config.rounds):
            prompt = self.prompt(leaf, statistics, feedback)
            first_prompt = first_prompt or prompt
            seed = stream_seed(self.stage_seed, "llm_sampling", leaf_index, round_index)
            judged = [
                judge.judge(self.candidate(answer, round_index))
                for answer in self.answers(prompt, seed)
            ]
            candidates.extend(judged)
            rounds = round_index + 1
            if any(c.passed for c in judged):
                break
            feedback = feedback_text(judged, round_index, self.config.feedback_candidates)
        origin = self.origin.model_copy(update={"prompt_hash": template_hash(first_prompt)})
        seconds = round(time.perf_counter() - began, 3)
        return judge.choose(candidates, origin, rounds=rounds, llm_seconds=seconds)


def reward_llm_demo(
    writer: LeafRewardWriter, task: DemoTask, first_leaf: int, log: Any
) -> DemoRewards:
    """Every leaf of one demo through the rounds; ``first_leaf`` numbers its sampling seeds."""
    config = writer.config
    frames = load_feature_log(task.csv_path, writer.names)
    commands = load_commands(task.csv_path) or None
    check_leaf_spans(task, len(frames))
    source = leaf_rewards.open_rollouts(_env_config(task), task.npz_path, config.validation)
    rewards: dict[str, NodeReward] = {}
    try:
        for i, leaf in enumerate(task.leaves):
            judge = LeafJudge.build(
                leaf, frames, writer.names, writer.groups, config.fallback, config.validation,
                source, stream_seed(task.seed, "baseline_rollouts", i), commands,
            )  # fmt: skip
            statistics = _statistics(writer, leaf, frames, commands)
            reward = writer.reward_leaf(leaf, judge, statistics, first_leaf + i)
            rewards[leaf.node_id] = reward
            log(_leaf_line(task.demo_id, leaf.node_id, reward))
    finally:
        close = getattr(source, "close", None)
        if close is not None:
            close()
    return DemoRewards(task.demo_id, rewards)


def _env_config(task: DemoTask) -> Any:
    from env.config import EnvConfig

    return EnvConfig.model_validate(task.env_config)


def _statistics(
    writer: LeafRewardWriter,
    leaf: LeafTask,
    frames: np.ndarray,
    commands: dict[str, np.ndarray] | None,
) -> str:
    config = writer.config
    if not writer.constrained and config.observed_changes:
        leaf.observed = observed_changes(frames, writer.names, leaf.start, leaf.end, commands)
    if config.stats_features == 0:
        return ""
    return feature_statistics(
        frames, writer.names, leaf.start, leaf.end, commands, top=config.stats_features
    )


def _leaf_line(demo_id: str, node_id: str, reward: NodeReward) -> str:
    compiled = sum(1 for c in reward.candidates if c.compiled)
    passed = sum(1 for c in reward.candidates if c.passed)
    verdict = "falls back to demo" if reward.fallback else "LLM reward"
    return (
        f"reward[transformers]: {demo_id} node {node_id}: {compiled}/{len(reward.candidates)} "
        f"compile, {passed} pass, {reward.rounds} round(s), {reward.llm_seconds:.1f} s: {verdict}"
    )
