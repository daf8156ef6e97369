"""What both annotate backends share: the per-demo map, clips per node, outputs and metrics.

A backend supplies one top-level ``annotate_demo(job) -> DemoAnnotations`` function (so the
runner can pickle it); :func:`run_stage` maps it over the demonstrations, turns the results
into ``node_updates`` for results.segment's trees and scores the leaves' named parts
against the record stage's ground-truth trees.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypedDict

from stages.annotate.clips import ClipRequest, DemoVideo
from stages.annotate.inputs import DemoJob, demo_jobs
from stages.annotate.metrics import compare_leaves, summarize
from stages.base import StageContext, StageError, StageOutput
from stages.types import AnnotateData, AnnotatedDemo, Annotation, Payload, SegmentNode

REPO_ROOT = Path(__file__).resolve().parents[2]


class DemoAnnotations(TypedDict):
    demo_id: str
    annotations: dict[str, Annotation]  # node id -> annotation
    seconds: float  # wall time of the whole demo (setup + annotation + clips)
    setup_seconds: float  # of which reading inputs and loading models
    clip_seconds: float  # of which cutting clips


def resolve_resource(path: str, manifest_dir: str | Path) -> Path:
    """A config path: absolute as given, else next to the manifest, else in the repository."""
    candidate = Path(path)
    if candidate.is_absolute():
        return candidate
    beside = Path(manifest_dir) / candidate
    return beside if beside.exists() else REPO_ROOT / candidate


def described_nodes(tree: SegmentNode) -> list[SegmentNode]:
    """The nodes a backend describes: every node but the child of one kept whole (the same
    phase one layer down, see :attr:`SegmentNode.kept_whole`), which :func:`share_kept_whole`
    gives its parent's annotation, clip included: one model call and one clip per phase."""
    shared = kept_whole_sources(tree)
    return [node for node in tree.walk() if node.id not in shared]


def kept_whole_sources(tree: SegmentNode) -> dict[str, str]:
    """For each child of a node kept whole, the described node whose annotation it takes
    (down a chain of such nodes, the topmost)."""
    source: dict[str, str] = {}
    for node in tree.walk():
        if node.kept_whole:
            source[node.children[0].id] = source.get(node.id, node.id)
    return source


def share_kept_whole(tree: SegmentNode, annotations: dict[str, Annotation]) -> None:
    """Give every child of a node kept whole its described node's annotation, in place."""
    for child_id, source_id in kept_whole_sources(tree).items():
        if source_id in annotations:
            annotations[child_id] = annotations[source_id].model_copy(deep=True)


def demo_clips(
    job: DemoJob, video: DemoVideo, nodes: list[SegmentNode], clips: dict[str, Any]
) -> dict[str, dict[str, Any]]:
    """Each node's video window, and its clip and keyframe where the config asks for them
    (the :class:`Annotation` fields ``clip_window_s``, ``video_speedup``, ``clip``,
    ``keyframe``; see :func:`with_clip`)."""
    out: dict[str, dict[str, Any]] = {}
    requests = []
    for node in nodes:
        window = video.window(node.t_start, node.t_end)
        out[node.id] = {
            "clip_window_s": [round(window.t_start, 3), round(window.t_end, 3)],
            "video_speedup": round(video.speedup, 4),
        }
        if not clips["enabled"] or (
            clips["max_depth"] is not None and node.depth > clips["max_depth"]
        ):
            continue
        request = ClipRequest(
            window,
            Path(job.out_dir) / f"node_{node.id}.mp4",
            Path(job.out_dir) / f"node_{node.id}.png",
        )
        requests.append(request)
        out[node.id].update(clip=job.rel(request.mp4), keyframe=job.rel(request.png))
    if requests:
        video.cut_all(requests, codec=clips["codec"], preset=clips["preset"])
    return out


def with_clip(annotation: Annotation, clip: dict[str, Any]) -> Annotation:
    """``annotation`` with the video fields :func:`demo_clips` found for its node."""
    return Annotation.model_validate({**annotation.model_dump(), **clip})


def add_clips(
    job: DemoJob, video: DemoVideo, annotations: dict[str, Annotation], clips: dict[str, Any]
) -> float:
    """Give every annotated node its video window (and clip, keyframe); the seconds taken."""
    started = time.perf_counter()
    nodes = [node for node in job.tree.walk() if node.id in annotations]
    for node_id, clip in demo_clips(job, video, nodes, clips).items():
        annotations[node_id] = with_clip(annotations[node_id], clip)
    return time.perf_counter() - started


def run_stage(
    ctx: StageContext,
    config: Any,
    annotate_demo: Callable[[DemoJob], DemoAnnotations],
    log_prefix: str,
) -> StageOutput:
    jobs, demos = demo_jobs(ctx, config)
    started = time.perf_counter()
    results = ctx.map(annotate_demo, jobs)
    wall = time.perf_counter() - started

    node_payloads: dict[str, dict[str, Payload]] = {}
    rows: list[dict] = []
    nodes = described = 0
    seconds = clip_seconds = setup_seconds = 0.0
    for job, result in zip(jobs, results, strict=True):
        described += len(result["annotations"])
        share_kept_whole(job.tree, result["annotations"])
        node_payloads[job.demo_id] = dict(result["annotations"])
        nodes += len(result["annotations"])
        seconds += result["seconds"]
        clip_seconds += result["clip_seconds"]
        setup_seconds += result["setup_seconds"]
        truth = demos[job.demo_id].ground_truth
        if truth is not None:
            demo_rows = compare_leaves(
                job.tree, truth, result["annotations"], config.match.max_extra_parts
            )
            rows.extend({"demo": job.demo_id, **r} for r in demo_rows)
        ctx.log(
            f"{log_prefix}: {job.demo_id}: {len(result['annotations'])} nodes "
            f"in {result['seconds']:.2f} s"
        )
    if nodes == 0:
        raise StageError("no segment nodes to annotate")
    metrics = {
        **summarize(rows),
        "nodes": nodes,
        # the nodes described (a kept-whole phase's child shares its parent's annotation)
        "nodes_described": described,
        "demos": len(jobs),
        # Per described node: annotation and clip; setup (reading the log, loading a model)
        # apart.
        "seconds_per_node": round((seconds - setup_seconds) / max(described, 1), 4),
        "seconds_per_node_without_clips": round(
            (seconds - setup_seconds - clip_seconds) / max(described, 1), 4
        ),
        "setup_seconds": round(setup_seconds, 3),
        "seconds": round(wall, 3),
    }
    report = ctx.stage_dir / "parts_match.json"
    report.write_text(json.dumps(rows, indent=1), encoding="utf-8")
    return StageOutput(
        data=AnnotateData(
            demos={
                job.demo_id: AnnotatedDemo(nodes=len(r["annotations"]))
                for job, r in zip(jobs, results, strict=True)
            }
        ),
        metrics=metrics,
        artifacts={"parts_match": ctx.rel(report)},
        node_payloads=node_payloads,
    )
