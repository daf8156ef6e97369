"""One PNG per demonstration: the main signals, each layer's predicted and true change points.

Top panel: the configured plot columns (z-scored so they share an axis). One strip per
layer below it: the predicted segments as alternating bands with solid boundary lines, the
ground truth's boundaries as dashed lines, the layer's F1 in the strip title. In a
consensus tree each boundary the level drew is labelled with how many of the consensus
demos found it ("8/10"), and a boundary this demo did not find itself (the alignment placed
it) is drawn dotted.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from stages.base import StageError
from stages.segment import evaluation
from stages.segment.signals import resolve_columns
from stages.types import SegmentNode

MAX_PLOTTED_COLUMNS = 12


def draw_layer(
    ax: Any,
    tree: SegmentNode,
    truth: SegmentNode | None,
    layer: int,
    dt: float,
    margin: int,
    voters: int | None = None,
) -> None:
    """One layer's strip on ``ax``: the predicted segments as alternating bands with solid
    boundaries (dotted where the alignment placed them; with ``voters``, each boundary the
    layer drew labelled "k/voters"), the ground truth's boundaries dashed, the layer's F1 in
    the title ("not scored" below the ground truth's layers). The segment stage's PNGs and
    the report's own figure both draw their strips with it."""
    segments = evaluation.layer_partition(tree, layer)
    for i, node in enumerate(segments):
        ax.axvspan(node.t_start, node.t_end, color="tab:blue" if i % 2 else "tab:cyan", alpha=0.25)
    for node in segments[1:]:
        ax.axvline(node.t_start, color="tab:blue", lw=1.2, ls=":" if node.aligned else "-")
        if voters and node.support is not None and node.depth == layer:
            ax.text(
                node.t_start,
                0.98,
                f"{node.support}/{voters}",
                transform=ax.get_xaxis_transform(),
                fontsize=6,
                color="tab:blue",
                ha="center",
                va="top",
                rotation=90,
                bbox={"facecolor": "white", "edgecolor": "none", "pad": 0.5},
            )
    title = f"layer {layer}: {len(segments) - 1} predicted"
    if voters:
        title += f" (k/{voters}: demos of the consensus that found it; dotted: placed by alignment)"
    if truth is not None and layer > evaluation.tree_depth(truth):
        title += ", below the ground truth's layers: not scored"
    elif truth is not None:
        true_points = evaluation.layer_change_points(truth, layer)
        for point in true_points:
            ax.axvline(point * dt, color="black", ls="--", lw=1.0)
        score = evaluation.score_points(
            evaluation.layer_change_points(tree, layer), true_points, margin
        )
        title += f", {len(true_points)} true (dashed), F1 {score['f1']:.2f}"
    ax.set_yticks([])
    ax.set_title(title, fontsize=8, loc="left")


def plot_demo(
    path: Path,
    frame: pd.DataFrame,
    tree: SegmentNode,
    truth: SegmentNode | None,
    config: Any,
    dt: float,
    demo_id: str,
    voters: int | None = None,
) -> None:
    try:
        columns = resolve_columns(config.plot_features, list(frame.columns))
    except StageError:
        columns = [c for c in frame.columns if c not in ("step", "time")]
    columns = columns[:MAX_PLOTTED_COLUMNS]
    time = np.arange(len(frame)) * dt
    layers = max(config.depth, evaluation.tree_depth(truth) if truth is not None else 0)
    fig, axes = plt.subplots(
        1 + layers,
        1,
        figsize=(12, 2.6 + 0.9 * layers),
        sharex=True,
        gridspec_kw={"height_ratios": [3] + [1] * layers},
    )
    ax = axes[0]
    for column in columns:
        values = frame[column].to_numpy(dtype=float)
        spread = values.std()
        ax.plot(
            time,
            (values - values.mean()) / spread if spread > 0 else values - values.mean(),
            lw=0.8,
            label=column,
        )
    ax.set_title(f"{demo_id}: signals (z-scored) and change points per layer")
    ax.legend(loc="upper right", fontsize=6, ncol=3)
    for layer, ax in enumerate(axes[1:], start=1):
        draw_layer(ax, tree, truth, layer, dt, config.margin, voters)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
