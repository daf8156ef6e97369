"""The demonstrations as the train stage sees them: the reference demo's tree and the arrays
of its NPZ (which demo is the reference: :mod:`stages.reference_demo`, shared with the
reward stage).

Owns: the reference demonstration's predicted segment tree (:func:`reference_tree`),
loading a demo's full MuJoCo states, commands and features (:func:`load_demo_arrays`,
:func:`load_demo_states`) with one-line errors when the file does not fit the manifest's
env, and the other successful demos with the reference's spans carried onto them by time
warping (:func:`aligned_demos`). Every train backend that starts episodes from a
demonstration reads it through here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from stages.base import StageContext, StageError
from stages.reference_demo import same_height
from stages.types import DemoRecord, RecordData, SegmentData, SegmentNode


@dataclass
class DemoArrays:
    """One demonstration's per-step arrays (``T`` control steps)."""

    states: np.ndarray  # (T+1, state) full MuJoCo states
    actions: np.ndarray  # (T, actions) commands in [-1, 1]
    observations: np.ndarray  # (T+1, obs) normalized features
    features: np.ndarray  # (T+1, obs) raw features
    demo_id: str = ""


def reference_tree(ctx: StageContext, demo_id: str) -> SegmentNode:
    """The predicted segment tree of ``demo_id`` (with its nodes' rewards)."""
    trees = ctx.upstream(SegmentData).demos
    if demo_id not in trees:
        raise StageError(f"train: results.segment has no tree for demo {demo_id!r}")
    return trees[demo_id].tree


def load_demo_states(ctx: StageContext, demo: DemoRecord) -> np.ndarray:
    """Full MuJoCo states per control step from the demo's NPZ."""
    path = ctx.abs(demo.npz)
    if not path.exists():
        raise StageError(f"train: demo NPZ {demo.npz} is missing")
    with np.load(path, allow_pickle=False) as npz:
        if "states" not in npz:
            raise StageError(
                f"train: demo NPZ {demo.npz} has no 'states' array (keys: {', '.join(npz.files)})"
            )
        return np.asarray(npz["states"], dtype=np.float64)


def load_demo_arrays(ctx: StageContext, demo: DemoRecord, base_env: Any) -> DemoArrays:
    """States, commands and features of a demo, checked against the env ``base_env``."""
    path = ctx.abs(demo.npz)
    if not path.exists():
        raise StageError(f"train: demo NPZ {demo.npz} is missing")
    with np.load(path, allow_pickle=False) as npz:
        missing = [k for k in ("states", "actions", "features") if k not in npz.files]
        if missing:
            raise StageError(f"train: demo NPZ {demo.npz} lacks {', '.join(missing)}")
        states = np.asarray(npz["states"], dtype=np.float64)
        actions = np.asarray(npz["actions"], dtype=np.float32)
        features = np.asarray(npz["features"], dtype=np.float64)
        names = [str(n) for n in npz["feature_names"]] if "feature_names" in npz.files else None
    if names is not None and names != list(base_env.feature_names):
        raise StageError(
            f"train: demo {demo.demo_id} was recorded with other features than this "
            f"manifest's env ({len(names)} vs {len(base_env.feature_names)}); record again"
        )
    if actions.shape[1] != base_env.action_space.shape[0]:
        raise StageError(
            f"train: demo {demo.demo_id} has {actions.shape[1]} action columns, the env "
            f"controls {base_env.action_space.shape[0]} joints; record again"
        )
    observations = np.asarray(base_env.normalize(features), dtype=np.float32)
    return DemoArrays(states, actions, observations, features, demo.demo_id)


def aligned_demos(
    ctx: StageContext,
    reference: DemoArrays,
    spans: list[tuple[int, int]],
    base_env: Any,
    height: float,
) -> list[tuple[DemoArrays, list[tuple[int, int]]]]:
    """The other successful demos at the env's obstacle height, each with the reference spans
    carried onto it by :func:`stages.train.demo_alignment.align_demo`."""
    from stages.train.demo_alignment import align_demo

    out = []
    for demo in ctx.upstream(RecordData).demos:
        if demo.demo_id == reference.demo_id or not demo.success:
            continue
        if not same_height(demo, height):
            continue
        arrays = load_demo_arrays(ctx, demo, base_env)
        spans_there = align_demo(reference.features, arrays.features, base_env.feature_names, spans)
        out.append((arrays, spans_there))
    return out
