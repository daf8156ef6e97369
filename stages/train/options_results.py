"""The ``options`` backend's results: metrics, files and each leaf's ``node.option``.

Owns: what the stage writes once everything is trained and evaluated: the curves (PNG per
kind, JSON per option), ``evaluation.json`` with every episode, the metrics that
``arter evaluate`` prints (option success, task success per controller, crossing,
progress, falls, per-link chain success, env steps, wall time) and the
:class:`~stages.types.OptionResult` of every leaf.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import asdict
from typing import Any

import numpy as np

from stages.base import StageOutput
from stages.train.option_plan import OptionPlan, OptionsRun
from stages.train.option_training import safe_name
from stages.train.options_evaluation import ControllerResults
from stages.types import OptionResult, Payload, TrainData


def driven_joints(plan: OptionPlan, joints: list[str]) -> list[str]:
    """The controlled joints an option commands (its action mask), in action order."""
    mask = plan.spec.action_mask
    if mask is None:
        return list(joints)
    return [j for j, m in zip(joints, mask, strict=True) if m]


def hold_targets(plan: OptionPlan, joints: list[str]) -> dict[str, float] | None:
    """The positions its idle joints are servoed to, if it servoes them."""
    targets = plan.spec.hold_targets
    if targets is None:
        return None
    return {j: float(t) for j, t in zip(joints, targets, strict=True) if np.isfinite(t)}


def option_summary(plan: OptionPlan) -> dict[str, Any]:
    """One option's results over its training passes (the fields of its OptionResult)."""
    first, last = plan.history[0], plan.kept_result
    summary = {
        "trained": True,
        "success": last.final.success,
        "bc_success": first.bc.success if first.bc else None,
        "ppo_success": first.ppo.success if first.ppo else None,
        "first_pass_success": first.final.success,
        "selected": [h.selected for h in plan.history],
        "kept_pass": None if plan.kept is None else plan.kept_result.tag,
        "env_steps": plan.env_steps,
        "step_limit": plan.spec.step_limit,
        "start": plan.node.start,
        "end": plan.node.end,
        "leaves": plan.covers or None,
        "bc_loss": first.bc_loss,
        "eval_episodes": last.final.episodes,
    }
    if last.final_chain is not None:
        summary["chain_start_success"] = last.final_chain.success
        summary["selection_success"] = [h.selection_success for h in plan.history]
    return summary


def _median(values: list[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.median(kept)) if kept else None


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, float) and math.isnan(value):
        return None
    return str(value)


def _plots(run: OptionsRun, results: ControllerResults) -> dict[str, str]:
    """The curve PNGs (and each option's curve as JSON); artifact name -> relative path."""
    from stages.train.sb3_utils import plot_curves

    ctx, out_dir, plans = run.ctx, run.out_dir, run.plan.options
    curves = {p.node.id: p.curve for p in plans}
    artifacts = {
        "option_curves": ctx.rel(
            plot_curves(
                curves, out_dir / "option_curves.png", "options: PPO training episode return"
            )
        ),
        "option_success_curves": ctx.rel(
            plot_curves(
                curves,
                out_dir / "option_success.png",
                "options: termination reached (training episodes)",
                key="success",
            )
        ),
    }
    # curve artifact, policy artifact, curve, policy, legend, title, what its steps count
    controllers = (
        ("high_level_curve", "high_level", results.high_level_curve, results.high_level_policy,
         "high level", "learned high level: task return per episode",
         "high-level decisions (one option run each)"),
        ("ppo_curve", "ppo_policy", results.ppo_curve, results.ppo_policy,
         "flat PPO", "flat PPO: task return per episode", "env steps"),
    )  # fmt: skip
    for curve_key, policy_key, curve, policy, legend, title, x_label in controllers:
        if curve:
            png = plot_curves({legend: curve}, out_dir / f"{curve_key}.png", title, x_label=x_label)
            assert policy is not None
            artifacts[curve_key], artifacts[policy_key] = ctx.rel(png), ctx.rel(policy)
    for p in plans:
        (out_dir / f"{safe_name(p.node.id)}_curve.json").write_text(json.dumps(p.curve))
    return artifacts


def _metrics(
    run: OptionsRun, results: ControllerResults, summaries: dict[str, dict[str, Any]]
) -> dict[str, Any]:
    evaluation = results.by_controller()

    def each(key: str) -> dict[str, Any]:
        return {k: None if v is None else v["summary"].get(key) for k, v in evaluation.items()}

    budget = run.option_steps + run.chain_steps + results.high_level_steps
    return {
        "option_success_median": float(np.median([r["success"] for r in summaries.values()])),
        "option_success_bc_median": _median([r.get("bc_success") for r in summaries.values()]),
        "option_success_first_pass_median": _median(
            [r.get("first_pass_success") for r in summaries.values()]
        ),
        "options_trained": len(run.plan.options),
        "options_skipped": [asdict(s) for s in run.plan.skipped],
        "options_merged": {p.node.id: p.covers for p in run.plan.options if p.covers},
        "option_success": {k: v["success"] for k, v in summaries.items()},
        "task_success": each("success_rate"),
        "crossed_obstacle": each("crossed_rate"),
        "progress": each("progress_mean"),
        "falls": each("fall_rate"),
        "goal_after_miss": each("goal_rate_after_miss"),
        "chain_links": results.chain["summary"].get("links", {}),
        "chain_failures": results.chain["summary"].get("failures_by_last_option", {}),
        "chain_passes": run.chain_passes,
        "chain_selection": run.chain_selection,
        "env_steps": {
            "options": run.option_steps,
            "chain_rollouts": run.chain_steps,
            "high_level": results.high_level_steps,
            "total": budget,
            "ppo": budget if results.ppo is not None else 0,
        },
        "summaries": {k: None if v is None else v["summary"] for k, v in evaluation.items()},
        "wall_s": {k: round(v, 1) for k, v in run.wall.items()},
        "best_episode_controller": results.best_controller,
    }


def options_output(run: OptionsRun, results: ControllerResults) -> StageOutput:
    """The stage's output: metrics, artifact paths and every leaf's ``node.option``."""
    ctx, out_dir, plans = run.ctx, run.out_dir, run.plan.options
    artifacts: dict[str, str] = {}  # paths only: the pipeline checks each one
    if results.best_episode_video is not None:
        artifacts["best_episode"] = ctx.rel(results.best_episode_video)
    for controller, video in results.videos.items():
        artifacts[f"best_episode_{controller}"] = ctx.rel(video)
    artifacts.update(_plots(run, results))
    (out_dir / "evaluation.json").write_text(
        json.dumps(results.by_controller(), indent=1, default=_json_default)
    )
    artifacts["evaluation"] = ctx.rel(out_dir / "evaluation.json")
    run.wall["total"] = time.perf_counter() - run.started
    summaries = {p.node.id: option_summary(p) for p in plans}
    assert all(p.policy for p in plans), "every planned option has been trained"
    joints = list(ctx.env_config.controlled_joints)
    pools = {e.node_id: e.start_observations for e in results.entries}
    payloads: dict[str, Payload] = {}
    for p in plans:
        pool = out_dir / f"{safe_name(p.node.id)}_starts.npz"
        np.savez_compressed(pool, observations=pools[p.node.id])
        final = out_dir / f"{safe_name(p.node.id)}.zip"  # the kept pass's policy, by name
        shutil.copyfile(str(p.policy), final)
        payloads[p.node.id] = OptionResult.model_validate(
            {
                **summaries[p.node.id],
                "policy": ctx.rel(final),
                "curve": ctx.rel(out_dir / f"{safe_name(p.node.id)}_curve.json"),
                "joints": driven_joints(p, joints),
                "hold_targets": hold_targets(p, joints),
                "start_pool": ctx.rel(pool),
            }
        )
        for leaf_id in p.covers[:-1]:
            payloads[leaf_id] = OptionResult(
                trained=False,
                skipped=f"covered by option {p.node.id}, which trains leaves "
                f"{', '.join(p.covers)} as one (merge_below = {run.config.merge_below} steps)",
                merged_into=p.node.id,
            )
    for skipped in run.plan.skipped:
        payloads[skipped.node_id] = OptionResult(trained=False, skipped=skipped.reason)
    demo_id = run.plan.demo.demo_id
    return StageOutput(
        data=TrainData(
            demo_id=demo_id,
            options=[p.node.id for p in plans],
            episode_seeds=run.seeds.handed_out(),
        ),
        metrics=_metrics(run, results, summaries),
        artifacts=artifacts,
        node_payloads={demo_id: payloads},
    )
