"""Per-demonstration work items of the reward stage, read from the manifest's results.

One :class:`DemoTask` per demo holds everything a worker needs (absolute log paths, the
leaves to reward with their annotations, the env and backend settings) as plain data, so
``ctx.map`` can ship it to a thread, a process or a Dask worker.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stages.base import StageContext, StageError
from stages.types import RecordData, RewardCandidate, RewardSource, SegmentData, SegmentNode


@dataclass
class LeafTask:
    """One leaf node to reward, with the annotations the LLM prompt uses."""

    node_id: str
    start: int
    end: int
    annotation: str | None = None
    parent_annotation: str | None = None
    sibling_annotations: list[tuple[str, str]] = field(default_factory=list)  # (id, text)
    label: str | None = None
    candidates: list[RewardCandidate] = field(default_factory=list)  # LLM answers, not yet judged
    prompt_hash: str | None = None  # of the rendered prompt the LLM saw for this leaf
    observed: str | None = None  # what changed in the demo over this segment, for the prompt


@dataclass
class DemoTask:
    demo_id: str
    csv_path: str
    npz_path: str | None
    leaves: list[LeafTask]
    env_config: dict[str, Any]
    config: dict[str, Any]  # the backend's config, model_dump()
    seed: int
    source: RewardSource = field(default_factory=lambda: RewardSource(backend="demo"))


def annotation_text(node: SegmentNode | None) -> str | None:
    """The annotate stage's sentence for a node (``annotation.text``), if it has one."""
    if node is None or node.annotation is None:
        return None
    return node.annotation.text.strip() or None


def leaf_tasks(tree: SegmentNode) -> list[LeafTask]:
    """The tree's leaves in time order, each with its parent's and siblings' annotations."""
    parents: dict[str, SegmentNode] = {}
    for node in tree.walk():
        for child in node.children:
            parents[child.id] = node
    tasks = []
    for leaf in tree.leaves():
        parent = parents.get(leaf.id)
        siblings = [c for c in parent.children if c.id != leaf.id] if parent else []
        tasks.append(
            LeafTask(
                node_id=leaf.id,
                start=leaf.start,
                end=leaf.end,
                annotation=annotation_text(leaf),
                parent_annotation=annotation_text(parent),
                sibling_annotations=[(s.id, t) for s in siblings if (t := annotation_text(s))],
                label=leaf.label,
            )
        )
    return tasks


def demo_tasks(ctx: StageContext, config_dump: dict[str, Any]) -> list[DemoTask]:
    """One task per demo that has both a recorded log and a segment tree."""
    trees = ctx.upstream(SegmentData).demos
    if not trees:
        raise StageError("results.segment has no segment trees (data.demos is empty)")
    records = {d.demo_id: d for d in ctx.upstream(RecordData).demos}
    env_config = ctx.env_config.model_dump() if hasattr(ctx.env_config, "model_dump") else {}
    tasks = []
    for demo_id, entry in trees.items():
        if demo_id not in records:
            raise StageError(f"results.segment names demo {demo_id!r}, which results.record lacks")
        rec = records[demo_id]
        tasks.append(
            DemoTask(
                demo_id=demo_id,
                csv_path=str(ctx.abs(rec.csv)),
                npz_path=str(ctx.abs(rec.npz)),
                leaves=leaf_tasks(entry.tree),
                env_config=env_config,
                config=config_dump,
                seed=rec.seed,
            )
        )
    return tasks


def load_commands(csv_path: str | Path) -> dict[str, np.ndarray]:
    """The log's action columns (``a_<joint>`` -> commands in [-1, 1], NaN-free), if any."""
    import pandas as pd

    table = pd.read_csv(csv_path)
    return {
        c[2:]: np.nan_to_num(table[c].to_numpy(dtype=np.float64))
        for c in table.columns
        if c.startswith("a_")
    }


def load_feature_log(csv_path: str | Path, names: list[str]) -> np.ndarray:
    """The CSV log's feature columns in ``names`` order, float64 ``[steps, n_features]``."""
    import pandas as pd

    path = Path(csv_path)
    if not path.is_file():
        raise StageError(f"demo log {path} does not exist")
    table = pd.read_csv(path)
    missing = [n for n in names if n not in table.columns]
    if missing:
        raise StageError(
            f"demo log {path.name} lacks feature columns: {', '.join(missing[:5])}"
            + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        )
    frames = table[names].to_numpy(dtype=np.float64)
    if not np.isfinite(frames).all():
        raise StageError(f"demo log {path.name} holds non-finite feature values")
    return frames


def check_leaf_spans(task: DemoTask, rows: int) -> None:
    """Every leaf of ``task`` lies inside its demo log of ``rows`` rows (else a StageError
    naming the node): a tree edited by hand can point past the recording."""
    for leaf in task.leaves:
        if not 0 <= leaf.start < leaf.end <= rows:
            raise StageError(
                f"{task.demo_id} node {leaf.node_id}: segment [{leaf.start}, "
                f"{leaf.end}) lies outside the demo log's {rows} rows"
            )
