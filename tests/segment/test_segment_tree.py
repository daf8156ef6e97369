"""The hierarchy on synthetic Table A.5 demonstrations: exact partitions, scores, bad input."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from pydantic import ValidationError

from stages.segment import evaluation as ev
from stages.segment.backends import baseline_tree, segment_log
from stages.segment.config import BocpdSegmentConfig, RupturesSegmentConfig
from stages.segment.hierarchy import check_partition
from stages.segment.synthetic import synthetic_demo

from .synthetic_logs import SYNTHETIC_BOCPD, SYNTHETIC_RUPTURES

SEEDS = range(6)


@pytest.fixture(scope="module")
def demos() -> list[tuple[pd.DataFrame, object]]:
    return [synthetic_demo(seed) for seed in SEEDS]


def mean_f1(config, demos) -> list[float]:
    scores = [
        ev.score_tree(segment_log(frame, config, 0.2), truth, margin=5) for frame, truth in demos
    ]
    return [round(layer["f1"], 3) for layer in ev.average_layers(scores)]


def test_ruptures_hierarchy_scores_every_layer(demos) -> None:
    config = RupturesSegmentConfig.model_validate(SYNTHETIC_RUPTURES)
    f1 = mean_f1(config, demos)
    assert len(f1) == 3 and min(f1) >= 0.8, f1
    # the one-shot baseline is flat: the same change points at every layer, poor at layers 1-2
    flat = [
        ev.score_tree(baseline_tree(frame, config.baseline, config.min_size, 0.2), truth, 5)
        for frame, truth in demos
    ]
    base = [layer["f1"] for layer in ev.average_layers(flat)]
    # (synthetic leaves are cleanly separable, so the flat tree does well at layer 3 only)
    assert base[0] < 0.3 and base[1] + 0.1 < f1[1] and base[2] < f1[2], (base, f1)


def test_bocpd_hierarchy_scores_every_layer(demos) -> None:
    config = BocpdSegmentConfig.model_validate(SYNTHETIC_BOCPD)
    f1 = mean_f1(config, demos[:4])
    assert min(f1) >= 0.75, f1


@pytest.mark.parametrize("raw", [SYNTHETIC_RUPTURES, SYNTHETIC_BOCPD])
def test_children_partition_parents_with_hierarchical_ids(raw, demos) -> None:
    config = (
        RupturesSegmentConfig if raw["backend"] == "ruptures" else BocpdSegmentConfig
    ).model_validate(raw)
    frame, _ = demos[0]
    tree = segment_log(frame, config, 0.2)
    check_partition(tree, min_size=config.min_size)
    assert (tree.id, tree.start, tree.end) == ("0", 0, len(frame))
    for parent in tree.walk():
        for index, child in enumerate(parent.children, start=1):
            assert child.id == (str(index) if parent.id == "0" else f"{parent.id}.{index}")
            assert child.t_start == pytest.approx(child.start * 0.2)
            assert child.t_end == pytest.approx(child.end * 0.2)
    assert ev.tree_depth(tree) == 3
    assert len(tree.children) == 3 and all(len(c.children) == 3 for c in tree.children)


def test_deterministic_and_depth_is_respected(demos) -> None:
    frame, _ = demos[1]
    config = RupturesSegmentConfig.model_validate(SYNTHETIC_RUPTURES)
    assert segment_log(frame, config, 0.2) == segment_log(frame, config, 0.2)
    one = segment_log(frame, config.model_copy(update={"depth": 1}), 0.2)
    assert ev.tree_depth(one) == 1 and len(one.children) == 3


def test_min_size_is_honoured_everywhere(demos) -> None:
    raw = {**SYNTHETIC_RUPTURES, "min_size": 12}
    config = RupturesSegmentConfig.model_validate(raw)
    for frame, _ in demos[:3]:
        tree = segment_log(frame, config, 0.2)
        check_partition(tree, min_size=12)
        assert min(n.end - n.start for n in tree.walk()) >= 12


def test_constant_and_too_short_logs_give_a_single_node(demos) -> None:
    frame, _ = demos[0]
    constant = frame.copy()
    signal_columns = [c for c in frame.columns if c not in ("step", "time")]
    constant[signal_columns] = 0.5
    for raw, cls in (
        (SYNTHETIC_RUPTURES, RupturesSegmentConfig),
        (SYNTHETIC_BOCPD, BocpdSegmentConfig),
    ):
        config = cls.model_validate(raw)
        tree = segment_log(constant, config, 0.2)
        assert tree.children == [] and (tree.start, tree.end) == (0, len(frame))
        short = segment_log(frame.iloc[:5].reset_index(drop=True), config, 0.2)
        assert short.children == [] and short.end == 5


@pytest.mark.parametrize("depth", [0, 10, -1])
def test_depth_out_of_range_is_refused(depth: int) -> None:
    with pytest.raises(ValidationError, match=f"depth must be between 1 and 6, got {depth}"):
        RupturesSegmentConfig(depth=depth)


def test_config_contradictions_are_refused() -> None:
    with pytest.raises(ValidationError, match="depth 5 needs 5 entries in levels, got 4"):
        RupturesSegmentConfig(depth=5)
    with pytest.raises(ValidationError, match="dynp needs n_bkps"):
        RupturesSegmentConfig(preset="count_given", algorithm="dynp")
    with pytest.raises(ValidationError, match="criterion bic needs algorithm kernelcpd"):
        RupturesSegmentConfig(algorithm="dynp")
    with pytest.raises(ValidationError, match="criterion bic needs .* not kernelcpd with rbf"):
        RupturesSegmentConfig(cost="rbf")
    with pytest.raises(ValidationError, match="exactly one of threshold and n_bkps"):
        BocpdSegmentConfig(levels=[{"features": ["*"]}], depth=1)
    with pytest.raises(ValidationError, match="unknown part group 'arm'"):
        RupturesSegmentConfig(levels=[{"features": ["part:arm"], "n_bkps": 2}], depth=1)
    assert RupturesSegmentConfig.model_validate({"backend": "ruptures"}).jump == 1


@pytest.mark.parametrize("algorithm", ["pelt", "binseg", "bottomup", "window", "dynp", "kernelcpd"])
def test_every_ruptures_algorithm_builds_a_valid_tree(algorithm: str, demos) -> None:
    frame, truth = demos[2]
    levels = [dict(level) for level in SYNTHETIC_RUPTURES["levels"]]
    if algorithm == "dynp":
        levels[2] = {**levels[2], "penalty": None, "n_bkps": 4}
    if algorithm == "pelt":
        levels = [
            {k: v for k, v in lv.items() if k != "n_bkps"} | {"penalty": lv.get("penalty") or 20.0}
            for lv in levels
        ]
    # dynp is ruptures' pure-Python exact search, O(n^2) per level: a coarser grid keeps it quick
    config = RupturesSegmentConfig.model_validate(
        {
            **SYNTHETIC_RUPTURES,
            "algorithm": algorithm,
            "cost": "l2",
            "levels": levels,
            "jump": 3 if algorithm == "dynp" else 1,
        }
    )
    tree = segment_log(frame, config, 0.2)
    check_partition(tree, min_size=config.min_size)
    layers = ev.score_tree(tree, truth, margin=5)
    assert ev.tree_depth(tree) >= 2
    assert layers[2]["f1"] > 0.4, (algorithm, layers)


def test_rbf_kernel_and_other_costs_run(demos) -> None:
    frame, truth = demos[3]
    for algorithm, cost in (("kernelcpd", "rbf"), ("binseg", "l1"), ("bottomup", "l2")):
        config = RupturesSegmentConfig.model_validate(
            {**SYNTHETIC_RUPTURES, "algorithm": algorithm, "cost": cost}
        )
        tree = segment_log(frame, config, 0.2)
        check_partition(tree, min_size=config.min_size)
        assert ev.score_tree(tree, truth, 5)[0]["f1"] >= 0.5, (algorithm, cost)


def test_noise_columns_do_not_create_change_points() -> None:
    rng = np.random.default_rng(0)
    frame = pd.DataFrame(
        {
            "step": range(300),
            "time": np.arange(300) * 0.2,
            **{f"dq_noise_{i}": rng.normal(size=300) for i in range(6)},
        }
    )
    config = RupturesSegmentConfig(levels=[{"features": ["dq_*"], "penalty": 100.0}], depth=1)
    assert segment_log(frame, config, 0.2).children == []


def test_snap_keeps_the_count_and_prefers_the_best_fitting_candidates() -> None:
    from stages.segment.hierarchy import snap_to

    signal = np.r_[np.zeros(40), np.ones(40), np.zeros(40)][:, None]
    # raw breakpoints 36 and 85 (a coarse channel's timing), fine candidates around them
    assert snap_to(signal, [36, 85], [33, 40, 79, 90, 110], radius=6, min_size=3) == [40, 79]
    # no candidate near 85: it stays; far candidates are ignored
    assert snap_to(signal, [36, 85], [40, 110], radius=6, min_size=3) == [40, 85]


def test_a_level_whose_channels_are_flat_in_a_segment_does_not_cut_it() -> None:
    from stages.segment.detectors import ruptures_breakpoints

    flat = np.zeros((60, 3))
    for algorithm in ("kernelcpd", "dynp", "binseg"):
        assert (
            ruptures_breakpoints(
                flat, algorithm=algorithm, cost="l2", jump=1, min_size=3, penalty=None, n_bkps=2
            )
            == []
        )
    # activity that never crosses its threshold is a flat channel, not a reason to split
    frame = pd.DataFrame(
        {
            "step": range(100),
            "time": np.arange(100) * 0.2,
            "a_boom": np.random.default_rng(0).normal(0, 0.02, 100),
        }
    )
    config = RupturesSegmentConfig(
        levels=[
            {
                "features": ["a_boom"],
                "transform": "abs",
                "scale": "none",
                "active_above": 0.15,
                "n_bkps": 2,
            }
        ],
        depth=1,
    )
    assert segment_log(frame, config, 0.2).children == []
