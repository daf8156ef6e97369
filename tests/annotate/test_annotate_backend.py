"""The kinematic backend end to end through a StageContext, its registry, configs and errors."""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

import stages.annotate as annotate_stage
from stages.annotate.config import KinematicAnnotateConfig, Thresholds, TransformersAnnotateConfig
from stages.annotate.metrics import compare_leaves, parts_match
from stages.base import StageError, load_backend
from stages.types import Annotation, SegmentData, SegmentNode

from .synthetic import make_context


def kinematic(description, **overrides) -> KinematicAnnotateConfig:
    return KinematicAnnotateConfig(robot_description=str(description), **overrides)


def annotation(parts: list[str]) -> Annotation:
    """An annotation naming ``parts`` (all compare_leaves reads of it)."""
    return Annotation(backend="test", version="0", text="", parts=parts)


def test_registry_and_default_configs() -> None:
    assert annotate_stage.DEFAULT_BACKEND == "kinematic"
    for config_cls in annotate_stage.CONFIGS:
        name = config_cls.model_fields["backend"].default
        assert config_cls.model_validate({"backend": name}).backend == name
        assert load_backend(annotate_stage.BACKENDS, name).name == name
    with pytest.raises(ValidationError):
        KinematicAnnotateConfig.model_validate({"backend": "kinematic", "colour": "red"})
    with pytest.raises(ValidationError, match="wheel_lifted"):
        Thresholds(wheel_contact=0.1, wheel_lifted=0.05)
    with pytest.raises(ValidationError):
        TransformersAnnotateConfig(num_frames=0)


def test_run_annotates_every_node_and_scores_the_leaves(tmp_path, synthetic_description) -> None:
    config = kinematic(synthetic_description)
    ctx = make_context(tmp_path, config, demos=2)
    backend_cls = load_backend(annotate_stage.BACKENDS, "kinematic")
    out = backend_cls(config).run(ctx)

    assert set(out.node_payloads) == {"demo_000", "demo_001"}
    tree = ctx.upstream(SegmentData).demos["demo_000"].tree
    payloads = out.node_payloads["demo_000"]
    assert set(payloads) == {n.id for n in tree.walk()}  # every level, the root included
    approach = payloads["1.2"]
    assert isinstance(approach, Annotation)
    assert approach.backend == "kinematic" and approach.parts == ["wheels"]
    assert approach.kinematics is not None and approach.kinematics.base.motion == "advance"
    # clips and keyframes under run/annotate/<demo>/, stored relative to the manifest
    assert approach.clip == "run/annotate/demo_000/node_1.2.mp4"
    assert approach.keyframe is not None
    assert (tmp_path / approach.clip).stat().st_size > 0
    assert (tmp_path / approach.keyframe).is_file()
    assert approach.clip_window_s == pytest.approx((2.0, 8.0))

    m = out.metrics
    assert m["leaves"] == 14 and m["parts_match"] == 14 and m["parts_match_rate"] == 1.0
    assert m["nodes"] == 20 and m["demos"] == 2 and m["seconds_per_node"] > 0
    rows = json.loads((tmp_path / out.artifacts["parts_match"]).read_text())
    assert len(rows) == 14 and {r["truth_label"] for r in rows} >= {"approach", "reach", "rotate"}


def test_clips_can_be_switched_off_or_limited(tmp_path, synthetic_description) -> None:
    from stages.annotate.kinematic import KinematicBackend

    config = kinematic(synthetic_description, clips={"max_depth": 1})
    out = KinematicBackend(config).run(make_context(tmp_path, config))
    payloads = out.node_payloads["demo_000"]
    assert payloads["1"].clip is not None and payloads["1.2"].clip is None
    off = kinematic(synthetic_description, clips={"enabled": False})
    out = KinematicBackend(off).run(make_context(tmp_path / "off", off, video=False))
    assert all(a.clip is None for a in out.node_payloads["demo_000"].values())
    assert not (tmp_path / "off" / "run" / "annotate" / "demo_000").exists()


def test_a_coarser_predicted_tree_is_scored_against_the_ground_truth(
    tmp_path, synthetic_description
) -> None:
    from stages.annotate.kinematic import KinematicBackend

    # The predicted tree has only the three top nodes as leaves: each covers several phases,
    # so its named parts exceed the best-overlapping true leaf's by more than one part.
    config = kinematic(synthetic_description, clips={"enabled": False})
    out = KinematicBackend(config).run(make_context(tmp_path, config, tree_from_truth=False))
    assert out.metrics["leaves"] == 1 and out.metrics["parts_match"] == 0


def test_parts_match_rule() -> None:
    assert parts_match({"wheels", "steering"}, {"wheels"}, max_extra=1)
    assert not parts_match({"wheels", "steering", "legs"}, {"wheels"}, max_extra=1)
    assert not parts_match({"boom"}, {"boom", "dipper"}, max_extra=3)
    assert parts_match(set(), set(), max_extra=0)
    truth = SegmentNode(
        id="0",
        start=0,
        end=10,
        t_start=0,
        t_end=2,
        children=[
            SegmentNode(id="1", start=0, end=4, t_start=0, t_end=0.8, parts=["wheels"]),
            SegmentNode(id="2", start=4, end=10, t_start=0.8, t_end=2, parts=["boom"]),
        ],
    )
    predicted = SegmentNode(
        id="0",
        start=0,
        end=10,
        t_start=0,
        t_end=2,
        children=[
            SegmentNode(id="1", start=0, end=7, t_start=0, t_end=1.4),  # overlaps 1 by 4, 2 by 3
            SegmentNode(id="2", start=7, end=10, t_start=1.4, t_end=2),
        ],
    )
    named = {"1": annotation(["wheels"]), "2": annotation([])}
    rows = compare_leaves(predicted, truth, named, 1)
    assert [(r["truth_node"], r["match"], r["missing"]) for r in rows] == [
        ("1", True, []),
        ("2", False, ["boom"]),
    ]


def test_bad_inputs_are_one_line_stage_errors(tmp_path, synthetic_description) -> None:
    from stages.annotate.kinematic import KinematicBackend

    config = kinematic(synthetic_description, clips={"enabled": False})
    ctx = make_context(tmp_path, config, video=False)
    ctx.results.pop("segment")
    with pytest.raises(StageError, match="needs results.segment"):
        KinematicBackend(config).run(ctx)

    ctx = make_context(tmp_path, config, video=False)
    (tmp_path / "run" / "record" / "demo_000.csv").unlink()
    with pytest.raises(StageError, match="demonstration log not found: .*demo_000.csv"):
        KinematicBackend(config).run(ctx)

    ctx = make_context(tmp_path, config, video=False)
    trees = ctx.upstream(SegmentData).demos
    trees["demo_999"] = trees["demo_000"]
    with pytest.raises(StageError, match="demo 'demo_999', which results.record lacks"):
        KinematicBackend(config).run(ctx)

    ctx = make_context(tmp_path, config, video=False)
    missing = kinematic(tmp_path / "nowhere.urdf", clips={"enabled": False})
    with pytest.raises(StageError, match="robot description not found: .*nowhere.urdf"):
        KinematicBackend(missing).run(ctx)

    ctx = make_context(tmp_path, config, video=False)
    log = tmp_path / "run" / "record" / "demo_000.csv"
    log.write_text(log.read_text().replace("base_vx", "base_speed"))
    with pytest.raises(StageError, match="log has no column 'base_vx'"):
        KinematicBackend(config).run(ctx)


def test_demos_are_annotated_in_worker_processes(tmp_path, synthetic_description) -> None:
    """The per-demo job and its function pickle, as the process and Dask runners need."""
    import pickle
    from concurrent.futures import ProcessPoolExecutor

    from stages.annotate import kinematic, vlm
    from stages.annotate.inputs import demo_jobs

    config = KinematicAnnotateConfig(
        robot_description=str(synthetic_description), clips={"enabled": False}
    )
    ctx = make_context(tmp_path, config, demos=2, video=False)
    job = demo_jobs(ctx, config)[0][0]
    assert pickle.loads(pickle.dumps(job)) == job
    assert pickle.loads(pickle.dumps(vlm.annotate_demo)) is vlm.annotate_demo

    with ProcessPoolExecutor(max_workers=2) as pool:
        ctx.map = lambda fn, items: list(pool.map(fn, items))
        out = kinematic.KinematicBackend(config).run(ctx)
    assert out.metrics["demos"] == 2 and out.metrics["parts_match"] == 14
    serial = kinematic.KinematicBackend(config).run(
        make_context(tmp_path / "s", config, video=False)
    )
    assert out.node_payloads["demo_000"] == serial.node_payloads["demo_000"]


def test_a_phase_kept_whole_is_described_once_and_its_child_shares_it(
    tmp_path, synthetic_description
) -> None:
    from stages.annotate.kinematic import KinematicBackend
    from stages.annotate.stage import described_nodes

    from .synthetic import demo_frame

    frame, truth = demo_frame()
    approach = next(n for n in truth.walk() if n.id == "1.2")
    assert not approach.children  # a leaf of the synthetic tree: give it one child spanning it
    approach.children = [
        SegmentNode(
            id="1.2.1",
            start=approach.start,
            end=approach.end,
            t_start=approach.t_start,
            t_end=approach.t_end,
        )
    ]
    assert approach.kept_whole and not truth.kept_whole
    assert "1.2.1" not in {n.id for n in described_nodes(truth)}
    config = kinematic(synthetic_description)
    out = KinematicBackend(config).run(make_context(tmp_path, config, logs=[(frame, truth)]))
    payloads = out.node_payloads["demo_000"]
    whole, child = payloads["1.2"], payloads["1.2.1"]
    assert child.text == whole.text and child.parts == whole.parts == ["wheels"]
    assert child.clip == whole.clip == "run/annotate/demo_000/node_1.2.mp4"  # one clip
    assert not (tmp_path / "run" / "annotate" / "demo_000" / "node_1.2.1.mp4").exists()
    m = out.metrics
    assert m["nodes"] == len(list(truth.walk())) and m["nodes_described"] == m["nodes"] - 1
