"""A segment tree as the report's outline: per node its span, media and stage payloads.

Each :class:`NodeView` carries what the outline shows of one node: its time span and steps,
the ground-truth phase it overlaps most (same depth), the annotation (text, moved parts,
keyframe, clip), the leaf's reward (expression, termination, step limit, validation) and
its option's training result. Keyframes and clips are the run's own files, linked.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pipeline.report.media import Media, MediaResolver
from stages.types import OptionResult, SegmentNode


@dataclass
class RewardView:
    expression: str
    termination: str
    latched: bool
    step_limit: int
    passed: bool
    reason: str | None
    source: str


@dataclass
class OptionView:
    trained: bool
    skipped: str | None
    success: float | None
    bc_success: float | None
    ppo_success: float | None
    chain_start_success: float | None
    env_steps: int
    selected: list[str]


@dataclass
class NodeView:
    id: str
    depth: int
    start: int
    end: int
    t_start: float
    t_end: float
    label: str | None
    truth: str | None  # "2.1 step the front wheels onto the box"
    text: str | None
    parts: list[str]
    keyframe: Media | None
    clip: Media | None
    reward: RewardView | None
    option: OptionView | None
    children: list[NodeView] = field(default_factory=list)
    # the ids one layer down (and further) that are this same phase, kept whole at this
    # node's layer (SegmentNode.kept_whole): the outline shows them on this node's line
    same_as: list[str] = field(default_factory=list)

    @property
    def leaf(self) -> bool:
        return not self.children

    def count(self) -> int:
        return 1 + sum(child.count() for child in self.children)


def _nodes_at_depth(tree: SegmentNode, depth: int) -> list[SegmentNode]:
    return [node for node in tree.walk() if node.depth == depth]


def best_truth(node: SegmentNode, truth: SegmentNode | None) -> SegmentNode | None:
    """The ground-truth node at the same depth that overlaps ``node`` the most."""
    if truth is None:
        return None
    best, overlap = None, 0
    for candidate in _nodes_at_depth(truth, node.depth):
        shared = min(node.end, candidate.end) - max(node.start, candidate.start)
        if shared > overlap:
            best, overlap = candidate, shared
    return best


def _option(option: OptionResult) -> OptionView:
    return OptionView(
        trained=option.trained,
        skipped=option.skipped,
        success=option.success,
        bc_success=option.bc_success,
        ppo_success=option.ppo_success,
        chain_start_success=option.chain_start_success,
        env_steps=option.env_steps,
        selected=list(option.selected),
    )


def node_view(
    node: SegmentNode, truth: SegmentNode | None, media: MediaResolver, demo_id: str
) -> NodeView:
    """The outline of ``node`` and its descendants; a node kept whole and its child (the
    same phase) are one entry, with the payloads of the deepest of them."""
    matched = best_truth(node, truth)
    shown, same_as = node, []
    while shown.kept_whole:
        shown = shown.children[0]
        same_as.append(shown.id)
    annotation, reward = shown.annotation, shown.reward
    where = f"{demo_id} node {shown.id}"
    return NodeView(
        id=node.id,
        depth=node.depth,
        start=node.start,
        end=node.end,
        t_start=node.t_start,
        t_end=node.t_end,
        label=node.label,
        truth=None if matched is None else f"{matched.id} {matched.label or ''}".strip(),
        text=annotation.text if annotation else None,
        parts=list(annotation.parts) if annotation else [],
        keyframe=media.media(
            annotation.keyframe if annotation else None, "image", "keyframe", f"{where} keyframe"
        ),
        clip=media.media(annotation.clip if annotation else None, "link", "clip", f"{where} clip"),
        reward=None
        if reward is None
        else RewardView(
            expression=reward.expression,
            termination=reward.termination,
            latched=reward.termination_latched,
            step_limit=reward.step_limit,
            passed=reward.validation.passed,
            reason=reward.validation.reason,
            source=reward.source.backend + (" (fallback)" if reward.fallback else ""),
        ),
        option=None if shown.option is None else _option(shown.option),
        children=[node_view(child, truth, media, demo_id) for child in shown.children],
        same_as=same_as,
    )
