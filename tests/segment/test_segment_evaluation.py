"""Per-layer change points, one-to-one matching and precision/recall/F1 of segment trees."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching

from stages.segment import evaluation as ev
from stages.segment.synthetic import ground_truth_tree
from stages.types import SegmentNode


def node(node_id: str, start: int, end: int, *children: SegmentNode) -> SegmentNode:
    return SegmentNode(
        id=node_id,
        start=start,
        end=end,
        t_start=start * 0.2,
        t_end=end * 0.2,
        children=list(children),
    )


def sample_tree() -> SegmentNode:
    # "1" is a leaf at depth 1; "2" splits at depth 2, "2.1" at depth 3, "2.2" stays a leaf.
    return node(
        "0",
        0,
        100,
        node("1", 0, 30),
        node(
            "2",
            30,
            100,
            node("2.1", 30, 60, node("2.1.1", 30, 45), node("2.1.2", 45, 60)),
            node("2.2", 60, 100),
        ),
    )


def test_layer_change_points_carry_shallow_leaves_down() -> None:
    tree = sample_tree()
    assert ev.layer_change_points(tree, 0) == []
    assert ev.layer_change_points(tree, 1) == [30]
    assert ev.layer_change_points(tree, 2) == [30, 60]
    assert ev.layer_change_points(tree, 3) == [30, 45, 60]
    assert ev.layer_change_points(tree, 7) == [30, 45, 60]
    assert [n.id for n in ev.layer_partition(tree, 3)] == ["1", "2.1.1", "2.1.2", "2.2"]
    assert ev.tree_depth(tree) == 3


def test_ground_truth_layers_match_table_a5() -> None:
    truth = ground_truth_tree([10] * 21, dt=0.2)
    assert [len(ev.layer_change_points(truth, layer)) for layer in (1, 2, 3)] == [2, 8, 20]
    assert ev.layer_change_points(truth, 1) == [50, 160]
    assert truth.find("2.2.3").t_end == pytest.approx(12 * 10 * 0.2)  # the 12th leaf


def test_matching_is_one_to_one_and_within_margin() -> None:
    assert ev.match_count([10, 11, 12], [11], margin=5) == 1
    assert ev.match_count([10], [16], margin=5) == 0
    assert ev.match_count([10], [15], margin=5) == 1
    # Greedy nearest would pair 12 with 14 and leave 8 and 18 unpaired; the maximum is 2.
    assert ev.match_count([12, 18], [8, 14], margin=5) == 2


def test_matching_equals_maximum_bipartite_matching() -> None:
    rng = np.random.default_rng(7)
    for _ in range(300):
        pred = sorted(rng.choice(200, size=rng.integers(0, 12), replace=False).tolist())
        true = sorted(rng.choice(200, size=rng.integers(0, 12), replace=False).tolist())
        margin = int(rng.integers(0, 12))
        adjacency = np.array([[abs(p - t) <= margin for t in true] for p in pred], dtype=float)
        if pred and true:
            assignment = maximum_bipartite_matching(csr_matrix(adjacency), perm_type="column")
            expected = int((assignment >= 0).sum())
        else:
            expected = 0
        assert ev.match_count(pred, true, margin) == expected


def test_scores_and_vacuous_cases() -> None:
    s = ev.score_points([10, 50, 90], [12, 88], margin=5)
    assert (s["tp"], s["precision"], s["recall"]) == (2, pytest.approx(2 / 3), 1.0)
    assert s["f1"] == pytest.approx(0.8)
    assert ev.score_points([], [], 5)["f1"] == 1.0
    nothing_found = ev.score_points([], [40], 5)
    assert (nothing_found["precision"], nothing_found["recall"], nothing_found["f1"]) == (
        1.0,
        0.0,
        0.0,
    )
    assert ev.score_points([40], [], 5)["f1"] == 0.0


def test_score_tree_and_average() -> None:
    truth = sample_tree()
    flat = node("0", 0, 100, node("1", 0, 32), node("2", 32, 44), node("3", 44, 100))
    layers = ev.score_tree(flat, truth, margin=5)
    assert [round(x["precision"], 3) for x in layers] == [0.5, 0.5, 1.0]
    assert [round(x["recall"], 3) for x in layers] == [1.0, 0.5, 0.667]
    mean = ev.average_layers([layers, ev.score_tree(truth, truth, margin=0)])
    assert [round(x["f1"], 3) for x in mean] == [round((2 / 3 + 1) / 2, 3), 0.75, 0.9]
    assert ev.average_layers([]) == []


def test_layer_errors_name_the_true_phase_each_error_lies_in() -> None:
    truth = sample_tree()  # layer-3 boundaries 30, 45, 60
    predicted = node(
        "0",
        0,
        100,
        node("1", 0, 12),  # a split inside truth "1": a false positive there
        node("2", 12, 32),  # 12 unmatched; 32 matches 30
        node("3", 32, 80),  # 80: inside "2.2"; 45 and 60 are missed
        node("4", 80, 100),
    )
    errors = ev.layer_errors(predicted, truth, layer=3, margin=5)
    assert errors == {"false_positives": {"1": 1, "2.2": 1}, "missed": {"2.1.2": 1, "2.2": 1}}
    scores = ev.score_tree(predicted, truth, margin=5)[2]
    assert scores["n_pred"] - scores["tp"] == sum(errors["false_positives"].values())
    assert scores["n_true"] - scores["tp"] == sum(errors["missed"].values())
    assert ev.layer_errors(truth, truth, layer=3, margin=0) == {"false_positives": {}, "missed": {}}
