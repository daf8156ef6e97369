"""The ``kinematic`` annotate backend (default): every node described from the CSV log.

Deterministic and fast (a demo's tree in well under a second without clips): what moved
and in which direction, base motion, tilt, wheel lift-off and touch-down, position relative
to the obstacle and shovel contact, as a structured summary plus one or two sentences.
"""

from __future__ import annotations

import time

import pandas as pd

from stages.annotate.clips import DemoVideo
from stages.annotate.config import KinematicAnnotateConfig, Thresholds
from stages.annotate.inputs import DemoJob, load_log
from stages.annotate.kinematics import JointLimit, describe_rows, segment_rows
from stages.annotate.robot_description import read_joint_limits
from stages.annotate.sentences import describe
from stages.annotate.stage import (
    DemoAnnotations,
    add_clips,
    described_nodes,
    resolve_resource,
    run_stage,
)
from stages.base import StageContext, StageOutput
from stages.types import Annotation, SegmentNode


def kinematic_annotation(
    log: pd.DataFrame,
    node: SegmentNode,
    limits: dict[str, JointLimit],
    thresholds: Thresholds,
    obstacle_depth: float,
) -> Annotation:
    """The kinematic annotation of one node of a demo whose log is ``log``."""
    record = describe_rows(
        segment_rows(log, node.start, node.end), limits, thresholds, obstacle_depth
    )
    return Annotation(
        backend=KinematicBackend.name,
        version=KinematicBackend.version,
        kinematics=record,
        parts=[entry.part for entry in record.moved_parts],
        text=describe(record),
    )


def annotate_demo(job: DemoJob) -> DemoAnnotations:
    """All nodes of one demo (top-level so the task runner can pickle it)."""
    started = time.perf_counter()
    config = KinematicAnnotateConfig.model_validate(job.config)
    log = load_log(job.csv)
    limits = read_joint_limits(resolve_resource(config.robot_description, job.manifest_dir))
    tree = job.tree
    setup_seconds = time.perf_counter() - started
    clips = config.clips.model_dump()
    want_clips = config.clips.enabled and job.video is not None
    annotations: dict[str, Annotation] = {}
    clip_seconds = 0.0
    for node in described_nodes(tree):
        annotations[node.id] = kinematic_annotation(
            log, node, limits, config.thresholds, job.obstacle_depth
        )
    if want_clips:
        with DemoVideo(job.video, job.sim_seconds) as video:
            clip_seconds = add_clips(job, video, annotations, clips)
    return DemoAnnotations(
        demo_id=job.demo_id,
        annotations=annotations,
        seconds=time.perf_counter() - started,
        setup_seconds=setup_seconds,
        clip_seconds=clip_seconds,
    )


class KinematicBackend:
    """Describe each segment node from the demonstration's log."""

    name = "kinematic"
    version = "1"

    def __init__(self, config: KinematicAnnotateConfig) -> None:
        self.config = config

    def run(self, ctx: StageContext) -> StageOutput:
        return run_stage(ctx, self.config, annotate_demo, "annotate/kinematic")
