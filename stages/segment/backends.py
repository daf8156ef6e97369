"""The segment stage's backends: ``ruptures`` and ``bocpd``, one shared pipeline.

Per demonstration (mapped through ``ctx.map``): read and check the log, build each level's
signal and the alignment columns. Then, over all demos at once (:mod:`stages.segment.trees`):
each level's detector from the config, the consensus (or per-demo) trees. Per demonstration
again: score the tree and the one-shot PELT baseline against the record stage's ground
truth, draw the PNG. The backend collects the trees and the consensus into ``data``, the
averaged scores, the consensus summary and any warnings into ``metrics`` and the PNGs into
``artifacts``.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd

from stages.base import StageContext, StageError, StageOutput
from stages.segment import evaluation
from stages.segment.config import (
    BaselineConfig,
    BocpdSegmentConfig,
    RupturesLevel,
    RupturesSegmentConfig,
)
from stages.segment.detectors import bocpd_detector, ruptures_breakpoints, ruptures_detector
from stages.segment.hierarchy import LevelPlan, build_tree, check_partition, make_node
from stages.segment.signals import level_signal, load_log, resolve_columns
from stages.segment.trees import GrownTrees, PreparedDemo, grow_trees
from stages.types import RecordData, SegmentData, SegmentedDemo, SegmentNode

SegmentConfig = RupturesSegmentConfig | BocpdSegmentConfig


def level_plan(signal: np.ndarray, config: SegmentConfig, level: Any) -> LevelPlan:
    """One level's signal with the detector and shortest segment its settings give."""
    if isinstance(config, RupturesSegmentConfig):
        detector = ruptures_detector(config, level)
    else:
        detector = bocpd_detector(config, level)
    return LevelPlan(
        signal=signal,
        detector=detector,
        min_size=level.min_size or config.min_size,
        snap=level.snap,
        unsplit_leaves=level.within == "unsplit_leaves",
    )


def level_plans(frame: pd.DataFrame, config: SegmentConfig, dt: float) -> list[LevelPlan]:
    return [
        level_plan(level_signal(frame, level, dt)[0], config, level)
        for level in config.levels[: config.depth]
    ]


def segment_log(frame: pd.DataFrame, config: SegmentConfig, dt: float) -> SegmentNode:
    """The predicted segment tree of one checked log on its own (root "0" over every row;
    no consensus)."""
    tree = build_tree(len(frame), dt, level_plans(frame, config, dt))
    check_partition(tree, min_size=1)
    return tree


def baseline_tree(
    frame: pd.DataFrame, baseline: BaselineConfig, min_size: int, dt: float
) -> SegmentNode:
    """The source report's method: PELT once over the chosen columns, a flat tree."""
    level = RupturesLevel(features=baseline.features, penalty=baseline.penalty)
    signal, _ = level_signal(frame, level, dt)
    bkps = ruptures_breakpoints(
        signal,
        algorithm="pelt",
        cost=baseline.cost,
        jump=baseline.jump,
        min_size=min_size,
        penalty=baseline.penalty,
        n_bkps=None,
    )
    root = make_node("0", 0, len(frame), dt)
    bounds = [0, *bkps, len(frame)]
    if bkps:
        root.children = [
            make_node(str(i), s, e, dt) for i, (s, e) in enumerate(itertools.pairwise(bounds), 1)
        ]
    return root


def prepare_demo(job: dict[str, Any]) -> dict[str, Any]:
    """One demo's level signals and alignment columns (top level: ctx.map pickles it)."""
    config: SegmentConfig = job["config"]
    frame = load_log(Path(job["csv"]), job["demo_id"])
    signals = [
        level_signal(frame, lv, job["control_dt"])[0] for lv in config.levels[: config.depth]
    ]
    out: dict[str, Any] = {"steps": len(frame), "signals": signals, "align": None}
    try:
        columns = resolve_columns(config.consensus.align_features, list(frame.columns))
    except StageError as exc:
        out["align_problem"] = str(exc)
        return out
    out["align_columns"] = columns
    out["align"] = frame[columns].to_numpy(dtype=float)
    return out


def prepared_demo(
    job: dict[str, Any], prepared: dict[str, Any], config: SegmentConfig, columns: list[str]
) -> PreparedDemo:
    """The trees' view of one demo: its plans (detectors from the config) and alignment."""
    problem = prepared.get("align_problem")
    if problem is None and prepared.get("align_columns") != columns:
        problem = "its log has other alignment columns than the other demos'"
    plans = [
        level_plan(signal, config, level)
        for signal, level in zip(prepared["signals"], config.levels, strict=False)
    ]
    return PreparedDemo(
        demo_id=job["demo_id"],
        steps=prepared["steps"],
        dt=job["control_dt"],
        plans=plans,
        success=job["success"],
        reason=job["reason"],
        align=None if problem else prepared["align"],
        align_problem=problem,
    )


def finish_demo(job: dict[str, Any]) -> dict[str, Any]:
    """Score one demo's tree and the one-shot baseline, draw its PNG (top level: picklable)."""
    config: SegmentConfig = job["config"]
    demo_id, dt = job["demo_id"], job["control_dt"]
    frame = load_log(Path(job["csv"]), demo_id)
    tree = SegmentNode.model_validate(job["tree"])
    notes: list[str] = []
    if len(frame) < 2 * config.min_size:
        notes.append(
            f"{demo_id}: {len(frame)} steps is under two minimum segments "
            f"({config.min_size} steps each): a single-node tree"
        )
    elif not tree.children:
        notes.append(
            f"{demo_id}: no change point found (constant or featureless signals): "
            "a single-node tree"
        )
    out: dict[str, Any] = {"demo_id": demo_id, "tree": tree, "notes": notes}
    truth = SegmentNode.model_validate(job["ground_truth"]) if job.get("ground_truth") else None
    if truth is not None:
        if truth.end > len(frame):
            raise StageError(
                f"{demo_id}: ground truth spans {truth.end} steps but the log has {len(frame)} rows"
            )
        if truth.end < len(frame):
            notes.append(
                f"{demo_id}: ground truth covers steps 0-{truth.end} of {len(frame)}: scored there"
            )
        out["scores"] = evaluation.score_tree(tree, truth, config.margin)
        if config.baseline.enabled:
            baseline = baseline_tree(frame, config.baseline, config.min_size, dt)
            out["baseline_scores"] = evaluation.score_tree(baseline, truth, config.margin)
    if config.plot and job.get("plot_path"):
        from stages.segment.plotting import plot_demo  # matplotlib only when drawing

        plot_demo(Path(job["plot_path"]), frame, tree, truth, config, dt, demo_id, job["voters"])
        out["plot"] = job["plot_path"]
    return out


def metrics_of(
    results: list[dict[str, Any]], config: SegmentConfig, grown: GrownTrees
) -> dict[str, Any]:
    scored = [r for r in results if "scores" in r]
    metrics: dict[str, Any] = {
        "margin": config.margin,
        "demos": len(results),
        "scored_demos": len(scored),
        "layers": evaluation.average_layers([r["scores"] for r in scored]),
        "per_demo": [{"demo_id": r["demo_id"], "layers": r["scores"]} for r in scored],
        "leaves": sum(len(r["tree"].leaves()) for r in results),
        "consensus": consensus_metrics(grown),
        "warnings": grown.warnings,
    }
    if isinstance(config, RupturesSegmentConfig):
        metrics["preset"] = config.preset
    if config.baseline.enabled and scored:
        metrics["baseline"] = {
            "name": "pelt_one_shot",
            "cost": config.baseline.cost,
            "penalty": config.baseline.penalty,
            "layers": evaluation.average_layers([r["baseline_scores"] for r in scored]),
        }
    return metrics


def consensus_metrics(grown: GrownTrees) -> dict[str, Any] | None:
    """How many demos voted, the boundaries they kept and how widely each was found."""
    summary = grown.consensus
    if summary is None:
        return None
    tree = grown.trees[summary.reference]
    supports = [n.support for n in tree.walk() if n.support is not None]
    voters = len(summary.demos)
    return {
        "reference": summary.reference,
        "demos": voters,
        "left_out": summary.left_out,
        "boundaries": len(supports),
        "mean_support": sum(supports) / (voters * len(supports)) if supports else None,
        "placed_by_alignment": sum(1 for t in grown.trees.values() for n in t.walk() if n.aligned),
    }


class _SegmentBackend:
    name: ClassVar[str]
    version: ClassVar[str] = "2"  # 2: consensus trees, data-driven criteria, presets
    config_type: ClassVar[type]

    def __init__(self, config: SegmentConfig) -> None:
        if not isinstance(config, self.config_type):
            config = self.config_type.model_validate(config)
        self.config = config

    def run(self, ctx: StageContext) -> StageOutput:
        demos = ctx.upstream(RecordData).demos
        if not demos:
            raise StageError("results.record has no demonstrations to segment")
        jobs: list[dict[str, Any]] = [
            {
                "config": self.config,
                "demo_id": demo.demo_id,
                "csv": str(ctx.abs(demo.csv)),
                "control_dt": demo.control_dt,
                "success": demo.success,
                "reason": demo.reason,
                "ground_truth": demo.ground_truth.model_dump() if demo.ground_truth else None,
                "plot_path": str(ctx.stage_dir / f"{demo.demo_id}.png")
                if self.config.plot
                else None,
            }
            for demo in demos
        ]
        grown = self.grow(jobs, ctx.map(prepare_demo, jobs))
        for note in grown.notes:
            ctx.log(note)
        for warning in grown.warnings:
            ctx.log(f"warning: {warning}")
        voters = set(grown.consensus.demos) if grown.consensus else set()
        for job in jobs:
            job["tree"] = grown.trees[job["demo_id"]].model_dump()
            job["voters"] = len(voters) if job["demo_id"] in voters else None
        results = ctx.map(finish_demo, jobs)
        for result in results:
            for note in result["notes"]:
                ctx.log(note)
        artifacts = {f"plot_{r['demo_id']}": ctx.rel(r["plot"]) for r in results if "plot" in r}
        return StageOutput(
            data=SegmentData(
                demos={r["demo_id"]: SegmentedDemo(tree=r["tree"]) for r in results},
                consensus=grown.consensus,
            ),
            metrics=metrics_of(results, self.config, grown),
            artifacts=artifacts,
        )

    def grow(self, jobs: list[dict[str, Any]], prepared: list[dict[str, Any]]) -> GrownTrees:
        """Every demo's tree from its prepared signals (consensus or per demo)."""
        reference_columns: list[str] = next(
            (p["align_columns"] for p in prepared if p.get("align_columns")), []
        )
        demos = [
            prepared_demo(job, prep, self.config, reference_columns)
            for job, prep in zip(jobs, prepared, strict=True)
        ]
        return grow_trees(demos, self.config.consensus, self.config.min_size)


class RupturesSegmentBackend(_SegmentBackend):
    """Top-down recursive segmentation with a ruptures algorithm per level."""

    name = "ruptures"
    config_type = RupturesSegmentConfig


class BocpdSegmentBackend(_SegmentBackend):
    """Top-down recursive segmentation with Bayesian online change-point detection per level."""

    name = "bocpd"
    config_type = BocpdSegmentConfig
