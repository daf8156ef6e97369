"""Figures the report draws itself (matplotlib, into the report folder).

The segment stage draws each demo's segmentation with its signals (``run_dir/segment/
<demo>.png``), which the report links. When that file is missing (``"plot": false``, or
deleted), :func:`segmentation_figure` draws the same comparison from the stored trees
alone: one strip per layer, the predicted segments as bands with solid boundaries, the
ground truth's boundaries dashed, the layer's F1 in the strip's title.
"""

from __future__ import annotations

from pathlib import Path

from stages.segment import evaluation
from stages.types import SegmentNode


def segmentation_figure(
    path: Path,
    tree: SegmentNode,
    truth: SegmentNode | None,
    dt: float,
    margin: int,
    title: str,
) -> Path:
    """Predicted boundaries of every layer against the ground truth, as a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    layers = max(evaluation.tree_depth(tree), evaluation.tree_depth(truth) if truth else 0, 1)
    fig, axes = plt.subplots(layers, 1, figsize=(11, 0.4 + 0.9 * layers), sharex=True)
    axes = list(axes) if layers > 1 else [axes]
    for layer, ax in enumerate(axes, start=1):
        segments = evaluation.layer_partition(tree, layer)
        for i, node in enumerate(segments):
            ax.axvspan(
                node.t_start, node.t_end, color="tab:blue" if i % 2 else "tab:cyan", alpha=0.3
            )
        for node in segments[1:]:
            ax.axvline(node.t_start, color="tab:blue", lw=1.2)
        text = f"layer {layer}: {len(segments) - 1} predicted"
        if truth is not None and layer > evaluation.tree_depth(truth):
            text += ", below the ground truth's layers: not scored"
        elif truth is not None:
            true_points = evaluation.layer_change_points(truth, layer)
            for point in true_points:
                ax.axvline(point * dt, color="black", ls="--", lw=1.0)
            score = evaluation.score_points(
                evaluation.layer_change_points(tree, layer), true_points, margin
            )
            text += f", {len(true_points)} true (dashed), F1 {score['f1']:.2f}"
        ax.set_yticks([])
        ax.set_xlim(tree.t_start, tree.t_end)
        ax.set_title(text, fontsize=8, loc="left")
    axes[0].figure.suptitle(title, fontsize=9)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
