"""The key tables of a run, read from its typed manifest: what the report and Prefect show.

Each builder takes the validated manifest (or one stage's stored result) and returns a
:class:`Table` (a title, column names, rows of plain values), or None when that stage has no
result or its metrics lack the numbers. Metrics are free dicts written by the backends
(``results.<stage>.metrics``), so every builder reads them defensively: a backend that
stores another shape gets no table, never an exception. Nothing here imports Prefect,
matplotlib, torch or MuJoCo.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from pipeline.manifest import ManifestBase
from stages.evaluations import latest_evaluation
from stages.types import SegmentNode

Cell = str | int | float | bool | None


@dataclass
class Table:
    """A titled table of plain values (the report renders it, Prefect stores it)."""

    title: str
    columns: list[str]
    rows: list[list[Cell]] = field(default_factory=list)
    note: str | None = None

    def records(self) -> list[dict[str, Cell]]:
        """One dict per row (Prefect's table artifact format)."""
        return [dict(zip(self.columns, row, strict=True)) for row in self.rows]


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value)


def _layer_rows(layers: Any, label: str | None = None) -> list[list[Cell]]:
    rows: list[list[Cell]] = []
    for layer in layers if isinstance(layers, list) else []:
        if not isinstance(layer, Mapping) or "layer" not in layer:
            continue
        row: list[Cell] = [label] if label is not None else []
        row += [layer.get("layer")]
        row += [_number(layer.get(k)) for k in ("precision", "recall", "f1")]
        row += [layer.get(k) for k in ("tp", "n_pred", "n_true")]
        rows.append(row)
    return rows


LAYER_COLUMNS = ["layer", "precision", "recall", "f1", "tp", "predicted", "true"]


def segment_layers(manifest: ManifestBase) -> Table | None:
    """Per-layer precision / recall / F1 over all demos, with the one-shot baseline."""
    result = manifest.results.segment
    if result is None:
        return None
    metrics = result.metrics
    rows = _layer_rows(metrics.get("layers"), "hierarchy")
    baseline = metrics.get("baseline")
    if isinstance(baseline, Mapping):
        rows += _layer_rows(baseline.get("layers"), str(baseline.get("name", "baseline")))
    if not rows:
        return None
    margin = metrics.get("margin")
    note = f"a prediction within {margin} steps of a true change point counts" if margin else None
    return Table("Segmentation per layer", ["method", *LAYER_COLUMNS], rows, note)


def segment_demo_layers(manifest: ManifestBase, demo_id: str) -> Table | None:
    """One demo's per-layer scores (``metrics.per_demo``)."""
    result = manifest.results.segment
    if result is None:
        return None
    for entry in result.metrics.get("per_demo") or []:
        if isinstance(entry, Mapping) and entry.get("demo_id") == demo_id:
            rows = _layer_rows(entry.get("layers"))
            return Table(f"{demo_id}: per layer", LAYER_COLUMNS, rows) if rows else None
    return None


def record_demos(manifest: ManifestBase) -> Table | None:
    result = manifest.results.record
    if result is None or not result.data.demos:
        return None
    rows: list[list[Cell]] = [
        [d.demo_id, d.seed, d.obstacle_height, d.steps, round(d.duration_s, 1), d.success, d.reason]
        for d in result.data.demos
    ]
    columns = ["demo", "seed", "obstacle (m)", "steps", "duration (s)", "success", "reason"]
    return Table("Demonstrations", columns, rows)


def _scalars(metrics: Mapping[str, Any]) -> list[list[Cell]]:
    return [
        [key, value]
        for key, value in metrics.items()
        if isinstance(value, str | int | float | bool) or value is None
    ]


def stage_scalars(manifest: ManifestBase, stage: str) -> Table | None:
    """A stage's scalar metrics (numbers, strings, flags), one row each."""
    result = manifest.results.get(stage)
    if result is None:
        return None
    rows = _scalars(result.metrics)
    return Table(f"{stage} metrics", ["metric", "value"], rows) if rows else None


def _leaves(manifest: ManifestBase) -> list[tuple[str, SegmentNode]]:
    segment = manifest.results.segment
    if segment is None:
        return []
    demos = segment.data.demos
    return [(demo_id, node) for demo_id, entry in demos.items() for node in entry.tree.leaves()]


def reward_validation(manifest: ManifestBase) -> Table | None:
    """Every leaf's reward validation: passed, the first failed check, the returns."""
    rows: list[list[Cell]] = []
    for demo_id, node in _leaves(manifest):
        reward = node.reward
        if reward is None:
            continue
        returns = reward.validation.returns
        randoms = [r for r in returns.random if r is not None]
        rows.append(
            [
                demo_id,
                node.id,
                reward.validation.passed,
                reward.validation.reason,
                returns.demo,
                returns.hold,
                max(randoms) if randoms else None,
                reward.source.backend,
            ]
        )
    if not rows:
        return None
    columns = ["demo", "node", "passed", "reason", "demo return", "hold", "best random", "source"]
    passed = sum(bool(r[2]) for r in rows)
    return Table("Reward validation", columns, rows, f"{passed}/{len(rows)} leaves passed")


def _truths(manifest: ManifestBase) -> dict[str, SegmentNode]:
    record = manifest.results.record
    demos = record.data.demos if record is not None else []
    return {d.demo_id: d.ground_truth for d in demos if d.ground_truth is not None}


def option_success(manifest: ManifestBase) -> Table | None:
    """Every leaf's option: cloned, fine-tuned, first pass, final, from chain states."""
    from pipeline.report.tree import best_truth

    truths = _truths(manifest)
    rows: list[list[Cell]] = []
    for demo_id, node in _leaves(manifest):
        option = node.option
        if option is None:
            continue
        phase = best_truth(node, truths.get(demo_id))
        rows.append(
            [
                demo_id,
                node.id,
                node.label or (f"{phase.id} {phase.label or ''}".strip() if phase else None),
                option.trained,
                option.bc_success,
                option.ppo_success,
                option.first_pass_success,
                option.success,
                option.chain_start_success,
                option.env_steps,
                option.skipped,
            ]
        )
    if not rows:
        return None
    columns = ["demo", "option", "phase", "trained", "cloned", "PPO", "first pass", "final"]
    columns += ["from chain states", "env steps", "skipped"]
    return Table("Option success from the options' start states", columns, rows)


def _per_controller(value: Any, backend: str | None) -> dict[str, Any]:
    """``{"chain": 0.5, ...}`` as it is, a single number as ``{backend: number}``."""
    if isinstance(value, Mapping):
        return dict(value)
    if _number(value) is not None:
        return {backend or "policy": value}
    return {}


TASK_COLUMNS = ("task_success", "crossed_obstacle", "progress", "falls", "goal_after_miss")


def task_success(manifest: ManifestBase) -> Table | None:
    """Per controller: reached the goal, crossed the obstacle, progress, falls, and the goal
    rate of the episodes in which some option missed its termination (recovery)."""
    result = manifest.results.train
    if result is None:
        return None
    by_metric = {k: _per_controller(result.metrics.get(k), result.backend) for k in TASK_COLUMNS}
    controllers = list(by_metric["task_success"])
    if not controllers:
        return None
    rows: list[list[Cell]] = [
        [name, *(_number(by_metric[k].get(name)) for k in TASK_COLUMNS)] for name in controllers
    ]
    columns = [
        "controller",
        "goal reached",
        "crossed obstacle",
        "progress",
        "falls",
        "goal after a missed termination",
    ]
    return Table("Task success per controller", columns, rows)


def chain_links(manifest: ManifestBase) -> Table | None:
    """Per link of the chain: episodes that started it, share that reached its termination."""
    result = manifest.results.train
    if result is None:
        return None
    links = result.metrics.get("chain_links")
    if not isinstance(links, Mapping) or not links:
        return None
    lost = result.metrics.get("chain_failures")
    lost = lost if isinstance(lost, Mapping) else {}
    rows: list[list[Cell]] = [
        [
            name,
            link.get("started"),
            _number(link.get("reached")),
            _missed_gates(link),
            _lost_here(lost.get(name)),
        ]
        for name, link in links.items()
        if isinstance(link, Mapping)
    ]
    columns = [
        "option",
        "started",
        "reached",
        "gates missed (runs, median shortfall)",
        "episodes lost while it ran",
    ]
    return Table("Per-link success along the chain", columns, rows)


def _lost_here(by_reason: Any) -> str:
    """``fell 3, collision 1``: the evaluation episodes that ended without the goal while this
    option ran (runs recorded before this was kept: empty)."""
    if not isinstance(by_reason, Mapping):
        return ""
    return ", ".join(f"{reason} {n}" for reason, n in sorted(by_reason.items()))


def _missed_gates(link: Mapping[str, Any]) -> str:
    """``q_boom > 0.41 (12x, 0.03 short); ...``: the gates runs of a link missed, most often
    missed first (runs recorded before gates were tracked: empty)."""
    gates = link.get("missed_gates")
    if not isinstance(gates, Mapping):
        return ""
    parts = []
    for gate, miss in gates.items():
        if isinstance(miss, Mapping):
            parts.append(f"{gate} ({miss.get('runs')}x, {miss.get('shortfall_median')} short)")
    return "; ".join(parts)


def reevaluations(manifest: ManifestBase) -> Table | None:
    """Per re-evaluation (``arter evaluate --episodes``) and controller: goal, crossed,
    falls, the goal rate after a missed termination and where the failed episodes ended."""
    result = manifest.results.train
    if result is None or not result.evaluations:
        return None
    rows: list[list[Cell]] = []
    for evaluation in result.evaluations:
        for name, controller in evaluation.controllers.items():
            s = controller.summary
            rows.append(
                [
                    evaluation.id,
                    f"{evaluation.episodes} from {evaluation.seed_offset}",
                    evaluation.obstacle_height,
                    name,
                    s.success_rate,
                    s.crossed_rate,
                    s.fall_rate,
                    s.goal_rate_after_miss,
                    s.failure_line(),
                ]
            )
    columns = [
        "evaluation",
        "episodes (seeds from)",
        "box (m)",
        "controller",
        "goal reached",
        "crossed obstacle",
        "falls",
        "goal after a missed termination",
        "failed: option running at the end, why",
    ]
    protocols = sorted({f"{e.protocol}@{e.protocol_digest}" for e in result.evaluations})
    return Table(
        "Re-evaluations of the saved agents", columns, rows, "protocol " + ", ".join(protocols)
    )


def failed_episodes(manifest: ManifestBase) -> Table | None:
    """The latest re-evaluation at the manifest's box: its failed episodes, as ``arter
    episodes --failed`` lists them."""
    from pipeline.episodes import episode_rows, missed_text

    result = manifest.results.train
    box = manifest.env.obstacle.height
    evaluation = latest_evaluation(result.evaluations if result else [], box)
    if evaluation is None:
        return None
    rows: list[list[Cell]] = [
        [
            r.controller,
            r.episode.seed,
            r.episode.reason,
            r.episode.steps,
            *(
                None if v is None else round(v, 2)
                for v in (r.episode.end_x, r.episode.end_y, r.to_goal)
            ),
            r.episode.last_option,
            ", ".join(r.episode.struck_parts),
            missed_text(r),
        ]
        for r in episode_rows(evaluation, manifest.env.goal_x, failed_only=True)
    ]
    if not rows:  # the re-evaluations' table already says that none failed
        return None
    columns = [
        "controller",
        "seed",
        "outcome",
        "steps",
        "end x (m)",
        "end y (m)",
        "to goal (m)",
        "last option",
        "struck",
        "missed terminations (gate: shortfall at best)",
    ]
    note = (
        f"{evaluation.id}, {evaluation.episodes} episodes from seed {evaluation.seed_offset}; "
        f"the goal counts within {manifest.env.goal_radius:g} m"
    )
    return Table("Failed episodes", columns, rows, note)
