"""Judging leaf rewards against the demonstration, and the per-demo worker of both backends.

For each leaf: the demo-grounded reward (:mod:`stages.reward.derive`) gives the termination,
the step limit and the fallback reward; the baseline rollouts are made once
(:class:`LeafJudge`); every LLM candidate (if any) is compiled and validated against the same
baselines, with each additive term's returns recorded for reflection; the best passing
candidate wins, else the demo reward is used and the node says so. :func:`reward_demo` does
this for one demo's leaves in a ``ctx.map`` worker; the LLM backend's rounds use
:class:`LeafJudge` directly (:mod:`stages.reward.llm_rounds`).
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from typing import Any

import numpy as np

from env.config import EnvConfig
from env.features import feature_groups, feature_names
from stages.reward.config import DemoRewardConfig, TransformersRewardConfig, ValidationSettings
from stages.reward.derive import DerivedReward, derive_reward, segment_frames
from stages.reward.expression import (
    CompiledExpression,
    ExpressionError,
    compile_expression,
    parse_expression,
)
from stages.reward.tasks import (
    DemoTask,
    LeafTask,
    check_leaf_spans,
    load_commands,
    load_feature_log,
)
from stages.reward.termination import Termination
from stages.reward.validation import (
    Baselines,
    RolloutSource,
    episode_return,
    make_baselines,
    validate_reward,
)
from stages.seeding import stream_seed
from stages.types import (
    NodeReward,
    RewardCandidate,
    RewardSource,
    RewardValidation,
    TermReturns,
)


def open_rollouts(
    env_config: EnvConfig, npz_path: str | None, settings: ValidationSettings
) -> RolloutSource | None:
    """The env-backed rollout source for one demo (None when baselines are switched off)."""
    if not settings.use_env:
        return None
    from stages.reward.env_rollouts import EnvRollouts

    return EnvRollouts.from_npz(env_config, npz_path)


def settings_of(
    config: DemoRewardConfig | TransformersRewardConfig,
) -> tuple[DemoRewardConfig, ValidationSettings]:
    if isinstance(config, TransformersRewardConfig):
        return config.fallback, config.validation
    return config, config.validation


def parse_config(dump: dict[str, Any]) -> DemoRewardConfig | TransformersRewardConfig:
    if dump.get("backend") == "transformers":
        return TransformersRewardConfig.model_validate(dump)
    return DemoRewardConfig.model_validate(dump)


def advantage(validation: RewardValidation) -> float:
    """How clearly the demo's return beats the best baseline, scale-free in [-1, 1]."""
    returns = validation.returns
    baselines = [b for b in (returns.hold, *returns.random) if b is not None]
    if returns.demo is None or not baselines:
        return 0.0
    best = max(baselines)
    return float((returns.demo - best) / (abs(returns.demo) + abs(best) + 1e-9))


def additive_terms(text: str) -> list[str]:
    """The top-level additive terms of an expression, as texts (``a - 2*b`` -> ``a``,
    ``-2*b``); parsed with :mod:`ast`, never evaluated."""
    try:
        body = parse_expression(text).body
    except ExpressionError:
        return []
    terms: list[str] = []

    def walk(node: ast.expr, sign: str) -> None:
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add | ast.Sub):
            walk(node.left, sign)
            flip = "-" if sign == "" else ""
            walk(node.right, sign if isinstance(node.op, ast.Add) else flip)
        else:
            terms.append(f"{sign}({ast.unparse(node)})" if sign else ast.unparse(node))

    walk(body, "")
    return terms


@dataclass
class LeafJudge:
    """What every candidate reward of one leaf is checked against: the demo's derivation
    (termination, step limit, fallback reward), the demonstrated segment and the baseline
    rollouts, made once per leaf and reused for every candidate of every round."""

    derived: DerivedReward
    seg: np.ndarray
    baselines: Baselines
    termination: Termination
    demo_reward: CompiledExpression
    demo_validation: RewardValidation
    settings: ValidationSettings
    names: list[str]
    groups: dict[str, list[str]]

    @classmethod
    def build(
        cls,
        leaf: LeafTask,
        frames: np.ndarray,
        names: list[str],
        groups: dict[str, list[str]],
        demo_config: DemoRewardConfig,
        settings: ValidationSettings,
        source: RolloutSource | None,
        seed: int,
        commands: dict[str, np.ndarray] | None = None,
    ) -> LeafJudge:
        derived = derive_reward(frames, names, leaf.start, leaf.end, demo_config, commands)
        seg = segment_frames(frames, leaf.start, leaf.end)
        baselines = make_baselines(source, leaf.start, len(seg) - 1, settings, seed)
        termination = Termination(derived.termination, names, groups, latched=derived.latched)
        demo_reward = compile_expression(derived.expression, names, groups)
        demo_validation = validate_reward(demo_reward, termination, seg, baselines, settings)
        return cls(
            derived,
            seg,
            baselines,
            termination,
            demo_reward,
            demo_validation,
            settings,
            names,
            groups,
        )

    def judge(self, candidate: RewardCandidate) -> RewardCandidate:
        """The candidate as stored in the manifest: compile error or validation, per-term
        returns; the generated text is only ever compiled by the expression language."""
        judged = RewardCandidate.model_validate(
            candidate.model_dump(
                include={
                    "round",
                    "mode",
                    "cut",
                    "tokens",
                    "answer",
                    "expression",
                    "extraction_error",
                }
            )
        )
        if not candidate.expression:
            return judged
        try:
            reward = compile_expression(candidate.expression, self.names, self.groups)
        except ExpressionError as error:
            judged.compile_error = str(error)
            return judged
        validation = validate_reward(
            reward, self.termination, self.seg, self.baselines, self.settings
        )
        judged.compiled = True
        judged.features_used = reward.features_used
        judged.validation = validation
        judged.passed = validation.passed and not candidate.cut
        judged.advantage = round(advantage(validation), 4)
        judged.terms = self.term_returns(candidate.expression)
        return judged

    def term_returns(self, text: str) -> list[TermReturns]:
        """Each additive term's return on the segment, holding still and random actions."""
        seg = self.seg[: self.settings.max_steps + 1]
        out = []
        for term in additive_terms(text):
            try:
                part = compile_expression(term, self.names, self.groups)
            except ExpressionError:
                continue
            hold = self.baselines.hold
            randoms = [episode_return(part, frames) for frames in self.baselines.random]
            out.append(
                TermReturns(
                    expression=term,
                    demo=_finite(episode_return(part, seg)),
                    hold=None if hold is None else _finite(episode_return(part, hold)),
                    random=_finite(float(np.mean(randoms))) if randoms else None,
                )
            )
        return out

    def common(self) -> dict[str, Any]:
        return {
            "termination": self.derived.termination,
            "termination_latched": self.derived.latched,
            "step_limit": self.derived.step_limit,
            "derived": self.derived.record(),
        }

    def demo_choice(self) -> dict[str, Any]:
        return {
            "expression": self.derived.expression,
            "features": self.derived.features,
            "features_used": self.demo_reward.features_used,
            "validation": self.demo_validation,
        }

    def choose(
        self, candidates: list[RewardCandidate], origin: RewardSource, **extra: Any
    ) -> NodeReward:
        """The best passing candidate's reward, else the demo reward marked as a fallback."""
        passing = [c for c in candidates if c.passed and c.validation is not None]
        if passing:
            best = max(passing, key=lambda c: c.advantage or 0.0)
            assert best.expression is not None and best.validation is not None
            return NodeReward(
                **self.common(),
                expression=best.expression,
                features=best.features_used,
                features_used=best.features_used,
                validation=best.validation,
                fallback=False,
                source=origin,
                candidates=candidates,
                chosen=candidates.index(best),
                **extra,
            )
        fallback = RewardSource(backend="demo", fallback_from=origin)
        return NodeReward(
            **self.common(),
            **self.demo_choice(),
            fallback=True,
            source=fallback,
            candidates=candidates,
            **extra,
        )


def _finite(value: float) -> float | None:
    return round(float(value), 6) if np.isfinite(value) else None


def reward_leaf(
    leaf: LeafTask,
    frames: np.ndarray,
    names: list[str],
    groups: dict[str, list[str]],
    demo_config: DemoRewardConfig,
    settings: ValidationSettings,
    source: RolloutSource | None,
    seed: int,
    origin: RewardSource,
    commands: dict[str, np.ndarray] | None = None,
) -> NodeReward:
    """The ``node.reward`` of one leaf (its LLM candidates, if any, already sampled)."""
    judge = LeafJudge.build(
        leaf, frames, names, groups, demo_config, settings, source, seed, commands
    )
    if origin.backend == "demo":
        return NodeReward(**judge.common(), **judge.demo_choice(), fallback=False, source=origin)
    if leaf.prompt_hash:
        origin = origin.model_copy(update={"prompt_hash": leaf.prompt_hash})
    return judge.choose([judge.judge(c) for c in leaf.candidates], origin)


@dataclass
class DemoRewards:
    """One demo's leaf rewards (what a :func:`reward_demo` worker returns)."""

    demo_id: str
    rewards: dict[str, NodeReward]  # node id -> node.reward


def reward_demo(task: DemoTask) -> DemoRewards:
    """Top-level (picklable) worker for ``ctx.map``: node rewards of one demo."""
    env_config = EnvConfig.model_validate(task.env_config)
    names = feature_names(env_config)
    groups = feature_groups(env_config)
    demo_config, settings = settings_of(parse_config(task.config))
    frames = load_feature_log(task.csv_path, names)
    commands = load_commands(task.csv_path) or None
    check_leaf_spans(task, len(frames))
    source = open_rollouts(env_config, task.npz_path, settings) if task.leaves else None
    try:
        rewards = {
            leaf.node_id: reward_leaf(
                leaf,
                frames,
                names,
                groups,
                demo_config,
                settings,
                source,
                seed=stream_seed(task.seed, "baseline_rollouts", i),
                origin=task.source,
                commands=commands,
            )
            for i, leaf in enumerate(task.leaves)
        }
    finally:
        close = getattr(source, "close", None)
        if close is not None:
            close()
    return DemoRewards(task.demo_id, rewards)


def summarize(results: list[DemoRewards]) -> dict[str, Any]:
    """The stage metrics over all demos' node rewards."""
    rewards = [reward for r in results for reward in r.rewards.values()]
    leaves = len(rewards)
    validated = sum(1 for r in rewards if r.validation.passed)
    metrics: dict[str, Any] = {
        "demos": len(results),
        "leaves": leaves,
        "validated": validated,
        "validated_fraction": round(validated / leaves, 4) if leaves else 0.0,
        "fallbacks": sum(1 for r in rewards if r.fallback),
    }
    failed: dict[str, int] = {}
    for r in rewards:
        for check in r.validation.failed:
            failed[check] = failed.get(check, 0) + 1
    metrics["failed_checks"] = failed
    candidates = [c for r in rewards for c in r.candidates]
    if any(r.fallback or r.source.backend != "demo" for r in rewards):  # an LLM wrote them
        metrics.update(
            candidates=len(candidates),
            candidates_extracted=sum(1 for c in candidates if c.expression),
            candidates_compiled=sum(1 for c in candidates if c.compiled),
            candidates_validated=sum(1 for c in candidates if c.passed),
        )
    return metrics
