"""What the report page shows, as typed data built from the manifest (the templates' input).

:func:`report_view` reads a loaded manifest into a :class:`ReportView`: the settings, one
:class:`StageView` per stage (state, backend, fingerprint, timings, metrics), one
:class:`DemoView` per demonstration (video, contact sheet, segmentation figure, per-layer
scores, segment tree), the :class:`TrainView` (curves, tables, each controller's best
episode) and the sweep :class:`Comparison` when one is given. Whatever is missing (a stage
never run, a file deleted) becomes a note in ``missing``, never an exception.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pipeline.fingerprint import stage_states
from pipeline.report import tables
from pipeline.report.figures import segmentation_figure
from pipeline.report.media import Media, MediaResolver
from pipeline.report.tables import Table
from pipeline.report.tree import NodeView, node_view
from pipeline.store import LoadedManifest
from stages import STAGE_ORDER
from stages.types import DemoRecord, SegmentNode


@dataclass
class StageView:
    stage: str
    state: str
    reasons: list[str]
    backend: str | None
    backend_version: str | None
    fingerprint: str | None
    started: str | None
    finished: str | None
    seconds: float | None
    error: str | None
    scalars: Table | None
    metrics_json: str | None


@dataclass
class DemoView:
    demo_id: str
    record: DemoRecord | None
    video: Media | None
    sheet: Media | None
    segmentation: Media | None
    layers: Table | None
    tree: NodeView | None
    reference: bool  # the demo the options were trained on


@dataclass
class ComparisonRow:
    """One configuration's values of one metric over a sweep's seeds (the fields of
    :class:`pipeline.compare.Row`, whose rows can be passed as they are)."""

    configuration: str
    metric: str
    n: int
    mean: float | None
    ci_low: float | None  # 95 % interval of the mean (percentile bootstrap)
    ci_high: float | None
    iqm: float | None
    min: float | None
    max: float | None


@dataclass
class Comparison:
    """The sweep comparison section: rows with ComparisonRow's fields, and its plot."""

    rows: Sequence[Any]  # ComparisonRow or pipeline.compare.Row
    plot: Media | None = None
    note: str | None = None  # e.g. the evaluation protocol


@dataclass
class TrainView:
    backend: str | None
    curves: list[Media] = field(default_factory=list)
    videos: list[Media] = field(default_factory=list)  # one best episode per controller
    task: Table | None = None
    options: Table | None = None
    links: Table | None = None
    evaluations: Table | None = None  # the re-evaluations, per controller
    failed: Table | None = None  # the latest re-evaluation's failed episodes
    tensorboard: str | None = None  # the logdir, relative to the manifest's folder


@dataclass
class ReportView:
    name: str
    manifest_path: str
    manifest_dir: str
    generated: str
    settings_json: str
    stages: list[StageView]
    tables: list[Table]
    demos: list[DemoView]
    train: TrainView
    comparison: Comparison | None
    missing: list[str]


def _iso(value: datetime | None) -> str | None:
    return None if value is None else value.isoformat(timespec="seconds")


def stage_views(loaded: LoadedManifest) -> list[StageView]:
    manifest = loaded.manifest
    views = []
    for state in stage_states(manifest, loaded.manifest_dir):
        result = manifest.results.get(state.stage)
        seconds = None
        if result is not None and result.started and result.finished:
            seconds = (result.finished - result.started).total_seconds()
        views.append(
            StageView(
                stage=state.stage,
                state=state.state,
                reasons=list(state.reasons),
                backend=state.backend,
                backend_version=result.backend_version if result else None,
                fingerprint=result.fingerprint if result else None,
                started=_iso(result.started) if result else None,
                finished=_iso(result.finished) if result else None,
                seconds=seconds,
                error=result.error if result else None,
                scalars=tables.stage_scalars(manifest, state.stage),
                metrics_json=json.dumps(result.metrics, indent=1) if result else None,
            )
        )
    return views


def _segmentation(
    loaded: LoadedManifest,
    media: MediaResolver,
    demo_id: str,
    tree: SegmentNode,
    record: DemoRecord | None,
) -> Media | None:
    """The segment stage's figure of the demo, or the report's own drawing from the trees."""
    segment = loaded.manifest.results.segment
    assert segment is not None
    caption = f"{demo_id} segmentation"
    stored = segment.artifacts.get(f"plot_{demo_id}")
    found = media.media(stored, "image", "segmentation", caption)
    if found is not None and not found.missing:
        return found
    truth = record.ground_truth if record else None
    dt = record.control_dt if record else loaded.manifest.env.control_dt
    margin = segment.metrics.get("margin", 5)
    path = segmentation_figure(
        media.out_dir / "figures" / f"segmentation_{demo_id}.png",
        tree,
        truth,
        dt,
        margin if isinstance(margin, int) else 5,
        f"{demo_id}: predicted boundaries per layer (solid) against the ground truth (dashed)",
    )
    media.note(
        f"{caption}: drawn by the report from the trees (the segment stage's figure is absent)"
    )
    return media.own(path, "image", "segmentation", caption)


def demo_views(loaded: LoadedManifest, media: MediaResolver) -> list[DemoView]:
    manifest = loaded.manifest
    record, segment, train = (
        manifest.results.record,
        manifest.results.segment,
        manifest.results.train,
    )
    records = {d.demo_id: d for d in record.data.demos} if record else {}
    trees = {k: v.tree for k, v in segment.data.demos.items()} if segment else {}
    reference = train.data.demo_id if train else None
    views = []
    for demo_id in list(records) + [d for d in trees if d not in records]:
        demo = records.get(demo_id)
        tree = trees.get(demo_id)
        if demo is None:
            media.note(f"{demo_id}: in the segment trees but not among the recorded demos")
        truth = demo.ground_truth if demo else None
        views.append(
            DemoView(
                demo_id=demo_id,
                record=demo,
                video=media.media(
                    demo.video if demo else None, "video", "demo-video", f"{demo_id} video"
                ),
                sheet=media.media(
                    demo.sheet if demo else None, "image", "sheet", f"{demo_id} contact sheet"
                ),
                segmentation=_segmentation(loaded, media, demo_id, tree, demo) if tree else None,
                layers=tables.segment_demo_layers(manifest, demo_id),
                tree=node_view(tree, truth, media, demo_id) if tree else None,
                reference=demo_id == reference,
            )
        )
    return views


def _caption(key: str) -> str:
    return key.replace("_", " ")


def train_view(loaded: LoadedManifest, media: MediaResolver) -> TrainView:
    manifest = loaded.manifest
    result = manifest.results.train
    if result is None:
        return TrainView(backend=None)
    view = TrainView(
        backend=result.backend,
        task=tables.task_success(manifest),
        options=tables.option_success(manifest),
        links=tables.chain_links(manifest),
        evaluations=tables.reevaluations(manifest),
        failed=tables.failed_episodes(manifest),
    )
    board = loaded.run_dir / "train"
    if board.is_dir() and next(board.rglob("tensorboard"), None) is not None:
        view.tensorboard = os.path.relpath(board, loaded.manifest_dir)
    artifacts = result.artifacts
    for key, stored in artifacts.items():
        if stored.endswith(".png"):
            found = media.media(stored, "image", "curve", _caption(key))
            if found is not None:
                view.curves.append(found)
    per_controller = {
        k.removeprefix("best_episode_"): v
        for k, v in artifacts.items()
        if k.startswith("best_episode_")
    }
    if not per_controller and "best_episode" in artifacts:
        name = result.metrics.get("best_episode_controller") or result.backend or "policy"
        per_controller = {str(name): artifacts["best_episode"]}
    for controller, stored in per_controller.items():
        found = media.media(stored, "video", "best-video", f"{controller}: best episode")
        if found is not None:
            view.videos.append(found)
    return view


def _settings(loaded: LoadedManifest) -> str:
    config = {k: v for k, v in loaded.raw.items() if k not in ("results", "history")}
    return json.dumps(config, indent=2)


def report_view(
    loaded: LoadedManifest, out_dir: Path, comparison: Comparison | None = None
) -> ReportView:
    """The whole page's data; files it draws go into ``out_dir``."""
    manifest = loaded.manifest
    media = MediaResolver(loaded.manifest_dir, out_dir)
    for stage in STAGE_ORDER:
        if manifest.stage_config(stage) is not None and manifest.results.get(stage) is None:
            media.note(
                f"stage {stage}: no result yet (run `arter run {loaded.path} --stage {stage}`)"
            )
    overview = [
        t
        for t in (
            tables.record_demos(manifest),
            tables.segment_layers(manifest),
            tables.reward_validation(manifest),
        )
        if t is not None
    ]
    view = ReportView(
        name=manifest.name,
        manifest_path=str(loaded.path),
        manifest_dir=str(loaded.manifest_dir),
        generated=datetime.now(UTC).isoformat(timespec="seconds"),
        settings_json=_settings(loaded),
        stages=stage_views(loaded),
        tables=overview,
        demos=demo_views(loaded, media),
        train=train_view(loaded, media),
        comparison=comparison,
        missing=media.missing,
    )
    return view
