"""Figures the report draws itself (matplotlib, into the report folder).

The segment stage draws each demo's segmentation with its signals (``run_dir/segment/
<demo>.png``), which the report links. When that file is missing (``"plot": false``, or
deleted), :func:`segmentation_figure` draws the same comparison from the stored trees
alone: one strip per layer, drawn as the segment stage draws its strips
(:func:`stages.segment.plotting.draw_layer`), without the signals panel.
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

    from stages.segment.plotting import draw_layer

    layers = max(evaluation.tree_depth(tree), evaluation.tree_depth(truth) if truth else 0, 1)
    fig, axes = plt.subplots(layers, 1, figsize=(11, 0.4 + 0.9 * layers), sharex=True)
    axes = list(axes) if layers > 1 else [axes]
    for layer, ax in enumerate(axes, start=1):
        draw_layer(ax, tree, truth, layer, dt, margin)
        ax.set_xlim(tree.t_start, tree.t_end)
    axes[0].figure.suptitle(title, fontsize=9)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
