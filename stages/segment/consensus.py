"""Consensus segmentation: one tree shape for every demonstration, from change points that recur.

Owns: voting on change points that were carried onto one reference time axis (a candidate
boundary is kept when at least a share of the demonstrations found one within ``radius``
steps of it, as transition-state clustering keeps the transitions most demonstrations
share), placing each kept boundary in every demo (its own change point when it found one,
else the reference position carried back by the alignment), and growing all trees level by
level from those boundaries, so that node "2.1" is the same phase in every demo.

Each node that starts at a consensus boundary records how many demos found that boundary
themselves (``support``) and whether this demo's boundary was placed by the alignment
(``aligned``). Pure numpy on signals and alignment paths; reading demos and choosing who
takes part is :mod:`stages.segment.backends`' job.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from stages.alignment import map_index
from stages.segment.hierarchy import (
    LevelPlan,
    child_id,
    level_breakpoints,
    make_node,
    split_unsplit_leaves,
)
from stages.types import SegmentNode


@dataclass(frozen=True)
class DemoAxis:
    """One demo's alignment to the reference: DTW pairs (reference step, this demo's step)."""

    path: np.ndarray
    steps: int

    @classmethod
    def identity(cls, steps: int) -> DemoAxis:
        index = np.arange(steps, dtype=np.int64)
        return cls(path=np.stack([index, index], axis=1), steps=steps)

    def to_reference(self, step: int) -> int:
        return map_index(self.path, step, to_reference=True)

    def from_reference(self, step: int) -> int:
        return map_index(self.path, step)


@dataclass(frozen=True)
class Candidate:
    """One demo's change point: its own step and where it lands on the reference axis."""

    demo: int
    step: int
    position: int


@dataclass
class Boundary:
    """A kept boundary: its reference position and each supporting demo's own step."""

    position: int
    members: dict[int, int] = field(default_factory=dict)

    @property
    def support(self) -> int:
        return len(self.members)


@dataclass(frozen=True)
class ConsensusSettings:
    """How strict the vote is: the share of demos that must find a boundary, and how near."""

    min_share: float
    radius: int
    min_size: int

    def min_support(self, demos: int) -> int:
        # "recurs" means at least two demonstrations, whatever the share says
        return max(2, math.ceil(self.min_share * demos - 1e-9))


def _nearest_per_demo(
    candidates: list[Candidate], position: int, radius: int
) -> dict[int, Candidate]:
    near: dict[int, Candidate] = {}
    for c in candidates:
        if abs(c.position - position) <= radius:
            best = near.get(c.demo)
            if best is None or abs(c.position - position) < abs(best.position - position):
                near[c.demo] = c
    return near


def vote(candidates: list[Candidate], demos: int, settings: ConsensusSettings) -> list[Boundary]:
    """Boundaries found by at least ``settings.min_support(demos)`` demos, in time order.

    Greedy: the candidate with the most demos within ``radius`` (ties: the tightest group)
    founds a boundary at its group's median position; the group's candidates, and any other
    candidate of those demos within ``radius`` of it, leave the pool; repeat. A boundary
    closer than ``min_size`` to a stronger one is dropped.
    """
    pool = list(candidates)
    kept: list[Boundary] = []
    need = settings.min_support(demos)
    while pool:
        best_key, best_group = None, None
        for c in pool:
            group = _nearest_per_demo(pool, c.position, settings.radius)
            spread = sum(abs(g.position - c.position) for g in group.values())
            key = (len(group), -spread, -c.position)
            if best_key is None or key > best_key:
                best_key, best_group = key, group
        assert best_group is not None
        if len(best_group) < need:
            break
        position = int(round(float(np.median([g.position for g in best_group.values()]))))
        members = {d: g.step for d, g in best_group.items()}
        pool = [
            c
            for c in pool
            if c not in best_group.values()
            and not (c.demo in members and abs(c.position - position) <= settings.radius)
        ]
        if all(abs(position - b.position) >= settings.min_size for b in kept):
            kept.append(Boundary(position=position, members=members))
    return sorted(kept, key=lambda b: b.position)


def place(boundaries: list[Boundary], demo: int, axis: DemoAxis, start: int, end: int) -> list[int]:
    """This demo's steps for the kept boundaries inside its segment ``[start, end)``.

    Its own change point where it found one, else the reference position carried back;
    then nudged so the steps increase strictly and stay inside the segment. Empty when the
    segment is too short to hold them all.
    """
    if end - start <= len(boundaries):
        return []
    steps = [b.members.get(demo, axis.from_reference(b.position)) for b in boundaries]
    placed: list[int] = []
    for k, step in enumerate(steps):
        low = (placed[-1] if placed else start) + 1
        high = end - (len(steps) - k)
        placed.append(min(max(step, low), high))
    return placed


def consensus_trees(
    plans: list[list[LevelPlan]],
    axes: list[DemoAxis],
    dt: list[float],
    settings: ConsensusSettings,
) -> list[SegmentNode]:
    """Every demo's tree, grown level by level from the boundaries the demos agree on.

    ``plans[d]`` are demo ``d``'s levels (its own signals, the shared detectors), ``axes[d]``
    its alignment to the reference. The demos' nodes with the same id are split together:
    each demo proposes change points inside its own copy of the node, the vote keeps the
    recurring ones, and every demo gets the same children.
    """
    roots = [make_node("0", 0, axis.steps, step_dt) for axis, step_dt in zip(axes, dt, strict=True)]
    groups = [roots]
    depth_count = min(len(p) for p in plans)
    unsplit_leaves = plans[0][depth_count - 1].unsplit_leaves
    for depth in range(1, depth_count + (0 if unsplit_leaves else 1)):
        next_groups: list[list[SegmentNode]] = []
        for group in groups:
            next_groups.extend(_split_group(group, plans, axes, dt, depth, settings))
        groups = next_groups
    if unsplit_leaves:
        split_unsplit_leaves(
            roots,
            depth_count,
            lambda group: bool(_split_group(group, plans, axes, dt, depth_count, settings)),
        )
    return roots


def _split_group(
    group: list[SegmentNode],
    plans: list[list[LevelPlan]],
    axes: list[DemoAxis],
    dt: list[float],
    depth: int,
    settings: ConsensusSettings,
) -> list[list[SegmentNode]]:
    """Split the demos' copies of one node together; the groups of their new children."""
    candidates = [
        Candidate(demo=d, step=step, position=axes[d].to_reference(step))
        for d, node in enumerate(group)
        for step in level_breakpoints(node, plans[d], depth)
    ]
    boundaries = vote(candidates, len(group), settings)
    if not boundaries:
        return []
    placed = [place(boundaries, d, axes[d], n.start, n.end) for d, n in enumerate(group)]
    if any(not steps for steps in placed):
        return []  # some demo's copy is too short for the agreed children: keep it a leaf
    children: list[list[SegmentNode]] = []
    for d, node in enumerate(group):
        bounds = [node.start, *placed[d], node.end]
        for index, (start, end) in enumerate(itertools.pairwise(bounds), start=1):
            child = make_node(child_id(node.id, index), start, end, dt[d])
            if index > 1:
                boundary = boundaries[index - 2]
                child.support = boundary.support
                child.aligned = d not in boundary.members
            node.children.append(child)
    for index in range(len(boundaries) + 1):
        children.append([node.children[index] for node in group])
    return children
