"""Top-down construction of a segment tree from per-level signals and detectors.

Level 1 splits the whole demonstration, level ``l`` splits each segment of level ``l - 1``
with its own columns, scaling and stopping rule (coarse-to-fine). A segment the level does
not split stays a leaf, which the evaluation carries down to deeper layers. A level may
``snap`` its change points onto change points the finest level finds in the same parent
segment (coarse channels choose the change, fine channels time it). The deepest level may
instead split only the leaves the levels above kept whole (``unsplit_leaves``), reached
through one-child nodes so that every layer keeps its meaning (:func:`split_unsplit_leaves`).
Children partition their parent exactly by construction: their bounds are the parent's
bounds plus the detector's inner change points, each at least ``min_size`` apart.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from stages.segment.detectors import Detector, best_subset, clean_breakpoints
from stages.types import SegmentNode


@dataclass(frozen=True)
class LevelPlan:
    """One level: its signal over the whole demonstration, detector and shortest segment."""

    signal: np.ndarray
    detector: Detector
    min_size: int
    snap: int = 0
    unsplit_leaves: bool = False  # splits only the leaves the levels above kept whole


def child_id(parent_id: str, index: int) -> str:
    return str(index) if parent_id == "0" else f"{parent_id}.{index}"


def make_node(node_id: str, start: int, end: int, dt: float) -> SegmentNode:
    return SegmentNode(
        id=node_id, start=start, end=end, t_start=round(start * dt, 6), t_end=round(end * dt, 6)
    )


def build_tree(n_steps: int, dt: float, plans: list[LevelPlan]) -> SegmentNode:
    """The segment tree of one demonstration: root "0" over [0, n_steps), len(plans) levels deep."""
    root = make_node("0", 0, n_steps, dt)
    if plans and plans[-1].unsplit_leaves:
        _split(root, plans[:-1], depth=1, dt=dt)
        split_unsplit_leaves([root], len(plans), lambda nodes: _split_leaf(nodes[0], plans, dt))
    else:
        _split(root, plans, depth=1, dt=dt)
    return root


def pass_through(node: SegmentNode, depth: int) -> SegmentNode:
    """Give ``node`` one child spanning it, and that child one, down to ``depth``; the deepest."""
    while node.depth < depth:
        child = SegmentNode(
            id=child_id(node.id, 1),
            start=node.start,
            end=node.end,
            t_start=node.t_start,
            t_end=node.t_end,
        )
        node.children = [child]
        node = child
    return node


def split_unsplit_leaves(
    roots: list[SegmentNode], depth: int, split: Callable[[list[SegmentNode]], bool]
) -> None:
    """Level ``depth`` on the leaves shallower than ``depth - 1`` (phases the levels above
    kept whole): each leaf's copies (one per tree in ``roots``, trees of one shape) are
    reached through one-child nodes down to ``depth - 1`` and split there by ``split``; where
    it finds no change point (returns False), the leaves stay as they were."""
    leaves = zip(*(root.leaves() for root in roots), strict=True)
    for group in [g for g in leaves if g[0].depth < depth - 1]:
        if not split([pass_through(leaf, depth - 1) for leaf in group]):
            for leaf in group:
                leaf.children = []


def _split_leaf(node: SegmentNode, plans: list[LevelPlan], dt: float) -> bool:
    breakpoints = level_breakpoints(node, plans, len(plans))
    _add_children(node, breakpoints, dt)
    return bool(breakpoints)


def level_breakpoints(node: SegmentNode, plans: list[LevelPlan], depth: int) -> list[int]:
    """Level ``depth``'s change points inside ``node`` (absolute steps, sorted, inner)."""
    plan = plans[depth - 1]
    segment = plan.signal[node.start : node.end]
    breakpoints = plan.detector(segment, plan.min_size)
    if breakpoints and plan.snap > 0 and depth < len(plans):
        finest = plans[-1]
        candidates = finest.detector(finest.signal[node.start : node.end], finest.min_size)
        breakpoints = snap_to(segment, breakpoints, candidates, plan.snap, plan.min_size)
    return [node.start + b for b in breakpoints]


def _split(node: SegmentNode, plans: list[LevelPlan], depth: int, dt: float) -> None:
    if depth > len(plans):
        return
    for child in _add_children(node, level_breakpoints(node, plans, depth), dt):
        _split(child, plans, depth + 1, dt)


def _add_children(node: SegmentNode, breakpoints: list[int], dt: float) -> list[SegmentNode]:
    """``node``'s children at its inner change points ``breakpoints`` (none: it stays a leaf)."""
    if not breakpoints:
        return []
    bounds = [node.start, *breakpoints, node.end]
    node.children = [
        make_node(child_id(node.id, index), start, end, dt)
        for index, (start, end) in enumerate(itertools.pairwise(bounds), start=1)
    ]
    return node.children


def snap_to(
    signal: np.ndarray, breakpoints: list[int], candidates: list[int], radius: int, min_size: int
) -> list[int]:
    """Re-time a level's breakpoints on the finest level's candidates.

    Coarse channels say *which* changes a level wants, the finest level's channels say
    precisely *when* things changed. The candidates within ``radius`` of some breakpoint
    (plus any breakpoint with no candidate near it) are the choices; the same number of
    them is kept, the subset with the least squared error of this level's own signal.
    """
    near = [c for c in candidates if any(abs(c - b) <= radius for b in breakpoints)]
    lonely = [b for b in breakpoints if not any(abs(c - b) <= radius for c in candidates)]
    choices = clean_breakpoints(sorted(set(near) | set(lonely)), len(signal), min_size)
    return best_subset(signal, choices, len(breakpoints))


def check_partition(node: SegmentNode, min_size: int = 1) -> None:
    """Raise ValueError if any node's children do not partition it into long enough parts."""
    for parent in node.walk():
        if not parent.children:
            continue
        kids = parent.children
        if kids[0].start != parent.start or kids[-1].end != parent.end:
            raise ValueError(f"children of node {parent.id} do not span it")
        for a, b in itertools.pairwise(kids):
            if a.end != b.start:
                raise ValueError(f"nodes {a.id} and {b.id} are not contiguous")
        for kid in kids:
            if kid.end - kid.start < min_size:
                raise ValueError(f"node {kid.id} is shorter than {min_size} steps")
