"""Data shared between stages through the manifest's results: demonstrations and segment trees.

A stage never talks to another stage directly; these models are what one writes into
``results.<stage>.data`` and the next reads back. Node ids follow the source report's
Table A.5 ("1", "1.2", "1.2.3"); ``start``/``end`` are control steps, ``end`` exclusive,
so children partition their parent exactly when child[0].start == parent.start, each
child's end is the next child's start and child[-1].end == parent.end.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class SegmentNode(BaseModel):
    """One node of a segment tree (ground truth or predicted)."""

    model_config = ConfigDict(extra="forbid")

    id: str = Field(description='Hierarchical id, "1", "1.2", "1.2.3"; the root is "0".')
    start: int = Field(ge=0, description="First control step, inclusive.")
    end: int = Field(ge=0, description="Last control step, exclusive.")
    t_start: float = Field(ge=0, description="Start time in seconds.")
    t_end: float = Field(ge=0, description="End time in seconds.")
    label: str | None = Field(None, description="Phase name (ground truth) or a short title.")
    parts: list[str] | None = Field(
        None, description="Part groups this phase moves (env.joints.PART_NAMES); ground truth."
    )
    children: list[SegmentNode] = Field(default_factory=list)
    annotation: dict[str, Any] | None = Field(None, description="Filled by the annotate stage.")
    reward: dict[str, Any] | None = Field(None, description="Filled by the reward stage.")
    option: dict[str, Any] | None = Field(None, description="Filled by the train stage.")

    @property
    def depth(self) -> int:
        return 0 if self.id == "0" else self.id.count(".") + 1

    def walk(self) -> Iterator[SegmentNode]:
        """Pre-order traversal (parents before children, children in time order)."""
        yield self
        for child in self.children:
            yield from child.walk()

    def leaves(self) -> list[SegmentNode]:
        return [n for n in self.walk() if not n.children]

    def find(self, node_id: str) -> SegmentNode:
        for n in self.walk():
            if n.id == node_id:
                return n
        raise KeyError(node_id)


class DemoRecord(BaseModel):
    """One recorded demonstration, as the record stage writes it into the manifest."""

    model_config = ConfigDict(extra="forbid")

    demo_id: str = Field(description='"demo_000", ...')
    seed: int
    csv: str = Field(description="CSV log path, relative to the manifest file.")
    npz: str = Field(description="NPZ of full MuJoCo states per step, relative to the manifest.")
    video: str | None = None
    sheet: str | None = None
    steps: int = Field(ge=0)
    duration_s: float = Field(ge=0)
    control_dt: float = Field(gt=0)
    obstacle_height: float
    success: bool
    reason: str = Field(description='Why the episode ended: "goal", "fell", "collision", ...')
    ground_truth: SegmentNode | None = None
