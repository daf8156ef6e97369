"""Planning the options: one per leaf of the reference demo's tree (or per run of short
leaves), and the run state.

Owns: turning the reference demonstration, its segment tree and the leaves' rewards into
:class:`OptionPlan` s (an option's :class:`~stages.train.option_env.OptionSpec`: reward,
termination, step limit, start states from every aligned demo, the joints it drives; and
its behaviour-cloning pairs; with ``merge_below``, consecutive short leaves make one option:
:func:`merge_groups`), the leaves left out and why (:class:`SkippedLeaf`), the
:class:`OptionsPlan` that holds them, the :class:`OptionsRun` that the backend's steps
(first pass, chain passes, evaluation, report) pass along, and the high level's view of a
trained option (:func:`option_entries`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stages.base import StageContext, StageError
from stages.reference_demo import reference_demo
from stages.train.config import OptionsTrainConfig
from stages.train.demos import (
    DemoArrays,
    aligned_demos,
    load_demo_arrays,
    reference_tree,
)
from stages.train.option_env import OptionSpec, active_joints_mask, posture_targets
from stages.train.option_training import OptionTrainingResult
from stages.train.seeds import OptionsSeeds
from stages.types import DemoRecord, SegmentNode


@dataclass
class OptionPlan:
    """One option: its spec, its cloning data, and what its training passes produced."""

    node: SegmentNode
    spec: OptionSpec
    bc_observations: np.ndarray
    bc_actions: np.ndarray
    index: int  # position among trained options (chain order)
    covers: list[str] = field(default_factory=list)  # the leaves it covers, when several
    history: list[OptionTrainingResult] = field(default_factory=list)
    policy: str | None = None
    env_steps: int = 0
    curve: list[dict[str, float]] = field(default_factory=list)
    kept: int | None = None  # history index of the deployed pass (None: not chosen, the last)

    def record(self, result: OptionTrainingResult) -> None:
        """Take one training pass's result: its policy is now the option's."""
        self.history.append(result)
        self.policy = result.policy
        self.env_steps += result.env_steps
        self.curve.extend(result.curve)
        self.kept = None

    def keep_passes(self, tags: set[str]) -> None:
        """Deploy the policy of the latest pass among ``tags`` (the option set a run keeps);
        later passes stay in the history, and their env steps in the count."""
        self.kept = max(i for i, h in enumerate(self.history) if h.tag in tags)
        self.policy = self.history[self.kept].policy

    @property
    def kept_result(self) -> OptionTrainingResult:
        return self.history[-1 if self.kept is None else self.kept]


@dataclass
class SkippedLeaf:
    """A leaf that gets no option, and why."""

    node_id: str
    reason: str


@dataclass
class OptionsPlan:
    """The reference demo, its tree and arrays, the options to train and the leaves skipped."""

    demo: DemoRecord
    tree: SegmentNode
    arrays: DemoArrays
    options: list[OptionPlan]
    skipped: list[SkippedLeaf]

    @property
    def task_start(self) -> np.ndarray:
        """The full task starts where the reference demo started."""
        return self.arrays.states[:1]


@dataclass
class OptionsRun:
    """The state one options training run passes between its steps."""

    ctx: StageContext
    config: OptionsTrainConfig
    plan: OptionsPlan
    seeds: OptionsSeeds
    started: float = field(default_factory=time.perf_counter)
    wall: dict[str, float] = field(default_factory=dict)  # seconds per step
    chain_passes: list[dict[str, Any]] = field(default_factory=list)  # per pass: link rates
    chain_steps: int = 0  # env steps of the chain rollouts
    chain_selection: dict[str, Any] | None = None  # chain.keep most_completed: what it kept

    @property
    def out_dir(self) -> Path:
        return self.ctx.stage_dir / "options"

    @property
    def env_config(self) -> dict[str, Any]:
        return self.ctx.env_config.model_dump()

    @property
    def option_steps(self) -> int:
        return sum(p.env_steps for p in self.plan.options)


def phase_mask(
    reference: np.ndarray, others: list[np.ndarray], threshold: float, share: float
) -> np.ndarray:
    """The joints an option drives: those the reference commands in its segment, and those at
    least ``share`` of all demos command in their aligned phase.

    The reference's goal drive barely steers (its heading was straight) while other demos'
    experts correct their heading there; a chained option that may not steer drifts off the
    slab's centre line. The share keeps out the commands of a neighbouring phase that one
    demo's alignment (a few steps off at a boundary) spills in.
    """
    mask = active_joints_mask(reference, threshold)
    if others:
        votes = mask + sum(active_joints_mask(a, threshold) for a in others if len(a))
        mask = np.maximum(mask, (votes >= share * (1 + len(others))).astype(np.float64))
    return mask


def with_axle_steering(mask: np.ndarray, joints: list[str]) -> np.ndarray:
    """``mask`` plus the steering joints of every axle whose wheels it drives.

    The expert steers the driving axle in every drive (a correction toward the slab's centre
    line), but slowly: its steering rate commands mostly stay under the command threshold, so
    the command rule alone leaves a drive option unable to steer, and a heading error from the
    start or a handover then carries it sideways off the slab.
    """
    out = mask.copy()
    for axle in ("front", "rear"):
        on_axle = [i for i, j in enumerate(joints) if j.startswith(f"{axle}_")]
        if any(mask[i] > 0 for i in on_axle if joints[i].endswith("_wheel")):
            for i in on_axle:
                if joints[i].endswith("_steering"):
                    out[i] = 1.0
    return out


def demo_pairs(arrays: DemoArrays, lo: int, hi: int, hold: int) -> tuple[np.ndarray, np.ndarray]:
    """Behaviour-cloning pairs of one span, plus ``hold`` copies of (end state, zero command)."""
    obs = np.concatenate(
        [arrays.observations[lo:hi], np.repeat(arrays.observations[hi : hi + 1], hold, 0)]
    )
    act = np.concatenate(
        [arrays.actions[lo:hi], np.zeros((hold, arrays.actions.shape[1]), np.float32)]
    )
    return obs, act


@dataclass
class _PlanInputs:
    """What every leaf's plan reads: the config, the demos and the env's names."""

    cfg: OptionsTrainConfig
    arrays: DemoArrays
    others: list[tuple[DemoArrays, list[tuple[int, int]]]]  # aligned demos with their spans
    env_config: dict[str, Any]
    feature_names: list[str]
    joints: list[str]


def merge_groups(lengths: list[int], min_steps: int) -> list[list[int]]:
    """Consecutive leaves grouped into options: a group grows by the next leaf until it spans
    at least ``min_steps`` steps. A short group at the end stays as it is: joined to the group
    before it, the option would end on the short leaf's termination (the final stop, which
    gates no travel) and stop short of the goal (1 training seed: goal 0.48 against 0.73).

    ``lengths`` are the leaves' steps in the reference demo, in chain order; the result
    lists each group's positions in it. ``min_steps`` 0 or 1 leaves every leaf alone.
    """
    groups: list[list[int]] = []
    span = 0
    for i, length in enumerate(lengths):
        if groups and span < min_steps:
            groups[-1].append(i)
            span += length
        else:
            groups.append([i])
            span = length
    return groups


def _option_plan(inputs: _PlanInputs, ks: list[int], covered: list[SegmentNode]) -> OptionPlan:
    """The option of the consecutive leaves ``covered`` (numbers ``ks`` among the tree's
    leaves; usually one). Several leaves make one option from the first one's start to the
    last one's end, with the last one's reward and termination (it ends where its successor
    starts) and the sum of their step limits."""
    cfg, arrays, others = inputs.cfg, inputs.arrays, inputs.others
    first, leaf = covered[0], covered[-1]
    reward = leaf.reward
    assert reward is not None, f"leaf {leaf.id} was planned without a reward"
    k0, k1 = ks[0], ks[-1]
    if len(covered) > 1:
        leaf = leaf.model_copy(update={"start": first.start, "t_start": first.t_start})
    lo, hi = max(0, leaf.start - cfg.bc.context_steps), leaf.end
    # the reference's start state first: evaluations "from the demo" start there
    starts = [arrays.states[leaf.start]] + [o.states[mapped[k0][0]] for o, mapped in others]
    phase_actions = [o.actions[mapped[k0][0] : mapped[k1][1]] for o, mapped in others]
    mask = (
        phase_mask(arrays.actions[lo:hi], phase_actions, cfg.command_threshold, cfg.mask_share)
        if cfg.hold_idle_joints
        else None
    )
    if mask is not None and cfg.steer_with_wheels:
        mask = with_axle_steering(mask, inputs.joints)
    hold_targets = None
    if mask is not None and cfg.idle_joints == "demo_pose":
        positions = {
            n[2:]: float(arrays.features[leaf.start, i])
            for i, n in enumerate(inputs.feature_names)
            if n.startswith("q_")
        }
        hold_targets = posture_targets(mask, positions, inputs.joints)
    spec = OptionSpec(
        node_id=leaf.id,
        reward=reward.expression,
        termination=reward.termination,
        step_limit=sum(n.reward.step_limit for n in covered if n.reward is not None),
        start_states=np.stack(starts),
        env_config=inputs.env_config,
        position_noise=cfg.start_noise,
        velocity_noise=cfg.velocity_noise,
        success_bonus=cfg.success_bonus,
        failure_penalty=cfg.failure_penalty,
        action_mask=mask,
        termination_latched=reward.termination_latched,
        hold_targets=hold_targets,
        meta={"start": leaf.start, "end": leaf.end, "label": leaf.label},
    )
    pairs = [demo_pairs(arrays, lo, hi, cfg.bc.hold_pairs)]
    pairs += [
        demo_pairs(
            o, max(0, mapped[k0][0] - cfg.bc.context_steps), mapped[k1][1], cfg.bc.hold_pairs
        )
        for o, mapped in others
    ]
    bc_obs = np.concatenate([p[0] for p in pairs])
    bc_act = np.concatenate([p[1] for p in pairs])
    covers = [n.id for n in covered] if len(covered) > 1 else []
    return OptionPlan(leaf, spec, bc_obs, bc_act, index=-1, covers=covers)


def plan_options(ctx: StageContext, cfg: OptionsTrainConfig) -> OptionsPlan:
    """The options to train: one per leaf of the reference demo whose reward validated, or per
    run of such leaves shorter than ``merge_below`` steps together."""
    from stages.train.option_env import make_base_env

    demo = reference_demo(ctx, cfg.demo_id)
    tree = reference_tree(ctx, demo.demo_id)
    env_config = ctx.env_config.model_dump()
    base = make_base_env(env_config)
    arrays = load_demo_arrays(ctx, demo, base)
    n_steps = len(arrays.actions)
    leaves = tree.leaves()
    for leaf in leaves:
        if not 0 <= leaf.start < leaf.end <= n_steps:
            raise StageError(
                f"train: leaf node {leaf.id} spans [{leaf.start}, {leaf.end}) beyond "
                f"the demo's {n_steps} steps"
            )
    others = []
    if cfg.demos == "all":
        spans = [(leaf.start, leaf.end) for leaf in leaves]
        others = aligned_demos(ctx, arrays, spans, base, float(ctx.env_config.obstacle.height))
    inputs = _PlanInputs(
        cfg,
        arrays,
        others,
        env_config,
        list(base.feature_names),
        list(ctx.env_config.controlled_joints),
    )
    base.close()
    skipped: list[SkippedLeaf] = []
    trainable: list[int] = []  # numbers of the leaves whose reward validated, in chain order
    for k, leaf in enumerate(leaves):
        if leaf.reward is None:
            raise StageError(
                f"train: leaf node {leaf.id} of {demo.demo_id} has no reward "
                "(expression and termination); run the reward stage first"
            )
        if not leaf.reward.validation.passed:
            reason = leaf.reward.validation.reason or "not validated"
            skipped.append(SkippedLeaf(leaf.id, f"reward failed validation: {reason}"))
            continue
        trainable.append(k)
    options: list[OptionPlan] = []
    lengths = [leaves[k].end - leaves[k].start for k in trainable]
    for group in merge_groups(lengths, cfg.merge_below):
        ks = [trainable[i] for i in group]
        option = _option_plan(inputs, ks, [leaves[k] for k in ks])
        option.index = len(options)
        options.append(option)
    if not options:
        raise StageError(
            f"train: no leaf of {demo.demo_id} has a validated reward "
            f"({len(skipped)} skipped); nothing to train"
        )
    return OptionsPlan(demo, tree, arrays, options, skipped)


# --------------------------------------------------------------------------- the high level's view


def option_entry(plan: OptionPlan, start_observations: np.ndarray) -> Any:
    """The high level's view of a trained option (policy, termination, joints it drives)."""
    from stages.train.high_level import OptionEntry

    assert plan.policy is not None, f"option {plan.node.id} has not been trained"
    spec = plan.spec
    return OptionEntry(
        plan.node.id,
        plan.policy,
        spec.termination,
        spec.step_limit,
        start_observations,
        spec.action_mask,
        spec.termination_latched,
        spec.hold_targets,
    )


def _observations_of(env_config: dict[str, Any], states: np.ndarray) -> list[np.ndarray]:
    from stages.train.option_env import make_base_env

    base = make_base_env(env_config)
    out = []
    for s in states:
        obs, _ = base.reset(options={"state": s})
        out.append(np.asarray(obs, dtype=np.float32))
    base.close()
    return out


def option_entries(plan: OptionsPlan, env_config: dict[str, Any]) -> list[Any]:
    """Every trained option with the observations of its whole start pool (demo starts and
    chain states): where the learned high level may start it."""
    entries = []
    for p in plan.options:
        starts = [plan.arrays.observations[p.node.start]]
        if len(p.spec.start_states) > 1:
            starts.extend(_observations_of(env_config, p.spec.start_states[1:]))
        if p.spec.chain_states is not None:
            starts.extend(_observations_of(env_config, p.spec.chain_states))
        entries.append(option_entry(p, np.asarray(starts, dtype=np.float32)))
    return entries
