"""Scoring a predicted segment tree against the ground truth, layer by layer (pure functions).

Layer ``l``'s change points are the inner boundaries of the partition formed by the tree's
nodes at depth ``l``, a leaf shallower than ``l`` standing in for its missing descendants
(it "carries down"). A predicted point is a true positive when it lies within ``margin``
steps of a ground-truth point that no other prediction has matched (one-to-one). The
matching is a maximum matching: both lists sorted, a two-pointer sweep that gives each
prediction the earliest unmatched ground-truth point within reach; with one common margin
the windows are ordered intervals, for which this greedy sweep is optimal (the tests check
it against a general bipartite matching).

Empty cases are scored as vacuous truths: no prediction has precision 1, no ground-truth
point recall 1, and F1 is the harmonic mean (0 when either is 0).
"""

from __future__ import annotations

from statistics import fmean
from typing import Any

from stages.types import SegmentNode


def layer_partition(tree: SegmentNode, layer: int) -> list[SegmentNode]:
    """The nodes that tile the root at depth ``layer`` (shallower leaves carry down)."""
    if layer < 0:
        raise ValueError(f"layer must be >= 0, got {layer}")

    def collect(node: SegmentNode, depth: int) -> list[SegmentNode]:
        if depth == layer or not node.children:
            return [node]
        return [n for child in node.children for n in collect(child, depth + 1)]

    return collect(tree, 0)


def layer_change_points(tree: SegmentNode, layer: int) -> list[int]:
    """Inner boundaries (start steps of all but the first segment) of layer ``layer``."""
    return [node.start for node in layer_partition(tree, layer)[1:]]


def tree_depth(tree: SegmentNode) -> int:
    return max(node.depth for node in tree.walk())


def matched_pairs(predicted: list[int], truth: list[int], margin: int) -> list[tuple[int, int]]:
    """A maximum one-to-one matching with |p - t| <= margin, as (prediction, truth) pairs."""
    preds, truths = sorted(predicted), sorted(truth)
    j = 0
    pairs: list[tuple[int, int]] = []
    for p in preds:
        while j < len(truths) and truths[j] < p - margin:
            j += 1  # too early for this and every later prediction
        if j < len(truths) and truths[j] <= p + margin:
            pairs.append((p, truths[j]))
            j += 1
    return pairs


def match_count(predicted: list[int], truth: list[int], margin: int) -> int:
    """Size of a maximum one-to-one matching with |p - t| <= margin."""
    return len(matched_pairs(predicted, truth, margin))


def score_points(predicted: list[int], truth: list[int], margin: int) -> dict[str, float]:
    tp = match_count(predicted, truth, margin)
    precision = tp / len(predicted) if predicted else 1.0
    recall = tp / len(truth) if truth else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    return {
        "precision": precision,
        "recall": recall,
        "f1": f1,
        "tp": tp,
        "n_pred": len(predicted),
        "n_true": len(truth),
    }


def score_tree(
    predicted: SegmentNode, truth: SegmentNode, margin: int, layers: int | None = None
) -> list[dict[str, float]]:
    """Per-layer scores, layer 1 first; ``layers`` defaults to the ground truth's depth.

    Only the span the ground truth covers is judged: predicted points at or after its end
    (the log of a failed demonstration can run past its last phase) are left out.
    """
    layers = tree_depth(truth) if layers is None else layers
    rows = []
    for layer in range(1, layers + 1):
        predicted_points = [p for p in layer_change_points(predicted, layer) if p < truth.end]
        true_points = layer_change_points(truth, layer)
        rows.append({"layer": layer, **score_points(predicted_points, true_points, margin)})
    return rows


def average_layers(per_demo: list[list[dict[str, float]]]) -> list[dict[str, float]]:
    """Mean precision, recall and F1 per layer over demonstrations (macro average)."""
    if not per_demo:
        return []
    layers = min(len(scores) for scores in per_demo)
    out: list[dict[str, Any]] = []
    for i in range(layers):
        rows = [scores[i] for scores in per_demo]
        out.append(
            {
                "layer": i + 1,
                "precision": fmean(r["precision"] for r in rows),
                "recall": fmean(r["recall"] for r in rows),
                "f1": fmean(r["f1"] for r in rows),
                "tp": sum(r["tp"] for r in rows),
                "n_pred": sum(r["n_pred"] for r in rows),
                "n_true": sum(r["n_true"] for r in rows),
            }
        )
    return out


def layer_errors(
    predicted: SegmentNode, truth: SegmentNode, layer: int, margin: int
) -> dict[str, dict[str, int]]:
    """Where one layer's errors lie, in the ground truth's terms.

    ``false_positives``: per ground-truth node of the layer, the unmatched predictions inside
    it (a phase split that the truth keeps whole); ``missed``: per ground-truth node, 1 when
    no prediction matched the boundary it starts at. Matched as :func:`score_tree` does.
    """
    nodes = layer_partition(truth, layer)
    predicted_points = [p for p in layer_change_points(predicted, layer) if p < truth.end]
    pairs = matched_pairs(predicted_points, [n.start for n in nodes[1:]], margin)
    hit_predictions = {p for p, _ in pairs}  # a partition's boundaries are distinct
    hit_truths = {t for _, t in pairs}
    false_positives: dict[str, int] = {}
    for point in predicted_points:
        if point in hit_predictions:
            continue
        inside = next(n for n in nodes if n.start <= point < n.end)
        false_positives[inside.id] = false_positives.get(inside.id, 0) + 1
    missed = {n.id: 1 for n in nodes[1:] if n.start not in hit_truths}
    return {"false_positives": false_positives, "missed": missed}
