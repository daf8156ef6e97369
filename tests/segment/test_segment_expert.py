"""The presets on real scripted-expert demonstrations (record stage output)."""

from __future__ import annotations

from pathlib import Path

import pytest

from stages.base import load_backend
from stages.offline import offline_context
from stages.record.scripted import record_expert_demos
from stages.segment import BACKENDS
from stages.segment.config import RupturesSegmentConfig
from stages.segment.evaluation import layer_change_points
from stages.types import RecordData, SegmentData, SegmentNode


@pytest.fixture(scope="module")
def expert_record(tmp_path_factory) -> tuple[Path, RecordData]:
    folder = tmp_path_factory.mktemp("expert")
    return folder, record_expert_demos(folder, demos=3)


def run_preset(folder: Path, record: RecordData, preset: str) -> tuple[SegmentData, dict]:
    config = RupturesSegmentConfig(preset=preset)
    ctx = offline_context("segment", folder, config, upstream=[record])
    out = load_backend(BACKENDS, "ruptures")(config).run(ctx)
    assert isinstance(out.data, SegmentData)
    for rel in out.artifacts.values():
        assert ctx.abs(rel).stat().st_size > 10_000
    return out.data, out.metrics


MARGIN = 5  # the stage's scoring margin (steps)


def finds(tree: SegmentNode, layer: int, step: int) -> bool:
    """Does the tree's layer have a change point within the margin of ``step``?"""
    return any(abs(p - step) <= MARGIN for p in layer_change_points(tree, layer))


@pytest.mark.slow
def test_discovery_finds_the_phases_without_counts(expert_record) -> None:
    folder, record = expert_record
    assert all(d.success for d in record.demos)
    data, metrics = run_preset(folder, record, "discovery")
    assert data.consensus is not None and len(data.consensus.demos) == 3
    shapes = {tuple(n.id for n in entry.tree.walk()) for entry in data.demos.values()}
    assert len(shapes) == 1, "node ids must mean the same phase in every demo"
    tree = data.demos["demo_000"].tree
    assert [c.id for c in tree.children] == ["1", "2", "3"]
    assert [c.support for c in tree.children] == [None, 3, 3]
    f1 = [layer["f1"] for layer in metrics["layers"]]
    baseline = [layer["f1"] for layer in metrics["baseline"]["layers"]]
    # measured on these three demos: 1.00 / 0.93 / 0.77; baseline 0.11 / 0.34 / 0.61
    assert f1[0] == 1.0 and f1[1] >= 0.85 and f1[2] >= 0.7, f1
    assert all(ours > base for ours, base in zip(f1, baseline, strict=True)), (f1, baseline)


@pytest.mark.slow
def test_gated_discovery_keeps_the_preparations_whole_and_finds_the_pass_moves(
    expert_record,
) -> None:
    folder, record = expert_record
    gated, metrics = run_preset(folder, record, "discovery_gated")
    plain, plain_metrics = run_preset(folder, record, "discovery")
    truth = record.demos[0].ground_truth
    assert truth is not None
    spans = {node.id: (node.start, node.end) for node in truth.walk()}

    def inside(tree, node_id: str) -> list[int]:  # layer-3 points strictly inside a true phase
        start, end = spans[node_id]
        return [p for p in layer_change_points(tree, 3) if start + MARGIN < p < end - MARGIN]

    def found(tree, node_id: str) -> bool:
        return finds(tree, 3, spans[node_id][0])

    g, d = gated.demos["demo_000"].tree, plain.demos["demo_000"].tree
    # the stance changes before and after the pass stay whole; the roll under the belly
    # keeps its arm lift apart but is not cut into its speed profile
    for node_id in ("1.1", "3.1"):
        assert inside(d, node_id) and not inside(g, node_id), (node_id, inside(d, node_id))
    assert len(inside(g, "2.2.1")) < len(inside(d, "2.2.1")), (
        inside(g, "2.2.1"),
        inside(d, "2.2.1"),
    )
    # and the pass's part moves are still found: the speed profile, silent there, does not
    # set the penalty (noise_from: measured_channels)
    assert all(found(g, n) for n in ("2.1.2", "2.1.3", "2.1.4", "2.3.2", "2.3.3", "2.3.4"))
    f1, plain_f1 = (m["layers"][2]["f1"] for m in (metrics, plain_metrics))
    # measured on these three demos: 0.82 against 0.76
    assert f1 >= 0.8 and f1 > plain_f1, (f1, plain_f1)


@pytest.mark.slow
def test_count_given_preset_keeps_the_earlier_default(expert_record) -> None:
    folder, record = expert_record
    data, metrics = run_preset(folder, record, "count_given")
    assert data.consensus is None and metrics["preset"] == "count_given"
    tree = data.demos["demo_000"].tree
    assert [c.id for c in tree.children] == ["1", "2", "3"]
    f1 = [layer["f1"] for layer in metrics["layers"]]
    # measured on these three demos: 1.00 / 0.79 / 0.86
    assert f1[0] == 1.0 and f1[1] >= 0.7 and f1[2] >= 0.8, f1
    truth = record.demos[0].ground_truth
    assert truth is not None
    starts = {node.id: node.start for node in truth.walk()}

    def found(layer: int, node_id: str) -> bool:
        return finds(tree, layer, starts[node_id])

    # the shovel-travel channel times the rear pass (the arm stops travelling, before the lift)
    assert found(2, "2.3"), (layer_change_points(tree, 2), starts["2.3"])
    # the wheel-command-rate channel finds where both drives start to decelerate
    assert found(3, "1.2.3") and found(3, "3.2.3"), layer_change_points(tree, 3)
