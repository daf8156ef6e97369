"""A deepest level that splits only the leaves the levels above kept whole (``unsplit_leaves``):
the phases it splits are reached through one-child nodes, so the scored layers do not move."""

from __future__ import annotations

import dataclasses
from io import StringIO
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError
from rich.console import Console
from rich.tree import Tree

from pipeline.show import manifest_tree, node_tree
from pipeline.store import load_manifest
from stages.alignment import dtw
from stages.segment import evaluation as ev
from stages.segment.config import RupturesSegmentConfig
from stages.segment.consensus import DemoAxis, consensus_trees
from stages.segment.hierarchy import LevelPlan, build_tree, check_partition

from .test_segment_consensus import SETTINGS


def steps_of(segment: np.ndarray, min_size: int) -> list[int]:
    """A detector that sees every jump of a noise-free step signal (the levels' logic, not the
    criteria, is under test here)."""
    jumps = np.flatnonzero(np.abs(np.diff(segment[:, 0])) > 0.5) + 1
    return [int(j) for j in jumps if min_size <= j <= len(segment) - min_size]


def piecewise(durations: list[int], values: list[float]) -> np.ndarray:
    return np.concatenate([np.full(d, v) for d, v in zip(durations, values, strict=True)])[:, None]


def signals(stretch: float) -> list[np.ndarray]:
    """Level 1 changes at 60; level 2 at 30 (inside phase 1 only); level 3 at 15 (inside 1.1,
    which level 2 made) and at 80 and 100 (inside phase 2, which level 2 kept whole)."""

    def at(*steps: int) -> list[int]:
        return [int(s * stretch) for s in steps]

    n = int(120 * stretch)
    first = piecewise(np.diff([0, *at(60), n]).tolist(), [0.0, 2.0])
    second = piecewise(np.diff([0, *at(30), n]).tolist(), [0.0, 2.0])
    third = piecewise(np.diff([0, *at(15, 80, 100), n]).tolist(), [0.0, 2.0, 0.0, 2.0])
    return [first, second, third]


def plans(levels: list[np.ndarray], unsplit: bool = True) -> list:
    out = [LevelPlan(signal=s, detector=steps_of, min_size=3) for s in levels]
    out[-1] = dataclasses.replace(out[-1], unsplit_leaves=unsplit)
    return out


def test_the_deepest_level_splits_only_the_phase_kept_whole_below_a_one_child_node() -> None:
    levels = signals(1.0)
    tree = build_tree(120, 0.2, plans(levels))
    check_partition(tree)
    assert [(n.id, n.start, n.end) for n in tree.walk()] == [
        ("0", 0, 120),
        ("1", 0, 60),
        ("1.1", 0, 30),  # made by level 2: level 3 leaves it alone (its change at 15 too)
        ("1.2", 30, 60),
        ("2", 60, 120),
        ("2.1", 60, 120),  # the one-child node: phase 2 kept whole at layer 2
        ("2.1.1", 60, 80),
        ("2.1.2", 80, 100),
        ("2.1.3", 100, 120),
    ]
    # the layers above the new level score as before: the one-child node carries them down
    shallow = build_tree(120, 0.2, plans(levels[:2], unsplit=False))
    for layer in (1, 2):
        assert ev.layer_change_points(tree, layer) == ev.layer_change_points(shallow, layer)
    # every level on every segment (the default) splits 1.1 at 15 instead
    everywhere = build_tree(120, 0.2, plans(levels, unsplit=False))
    assert [n.id for n in everywhere.leaves()] == ["1.1.1", "1.1.2", "1.2", "2"]


def test_a_whole_phase_the_level_finds_nothing_in_stays_a_plain_leaf() -> None:
    levels = signals(1.0)
    levels[2] = np.zeros((120, 1))  # nothing to find at level 3
    tree = build_tree(120, 0.2, plans(levels))
    assert [n.id for n in tree.walk()] == ["0", "1", "1.1", "1.2", "2"]


def test_consensus_trees_split_the_whole_phase_together_with_support() -> None:
    demos = [signals(stretch) for stretch in (1.0, 1.2, 0.9)]
    axes = [
        DemoAxis(path=dtw(np.hstack(demos[0]), np.hstack(d))[0], steps=len(d[0])) for d in demos
    ]
    trees = consensus_trees([plans(d) for d in demos], axes, [0.2] * 3, SETTINGS)
    for tree, stretch in zip(trees, (1.0, 1.2, 0.9), strict=True):
        assert [n.id for n in tree.leaves()] == ["1.1", "1.2", "2.1.1", "2.1.2", "2.1.3"]
        whole = next(n for n in tree.walk() if n.id == "2.1")
        assert (whole.start, whole.end, whole.support) == (tree.children[1].start, tree.end, None)
        starts = [n.start for n in whole.children[1:]]
        assert np.abs(np.array(starts) - np.array([80, 100]) * stretch).max() <= 2, starts
        assert [n.support for n in whole.children] == [None, 3, 3]


@pytest.mark.parametrize(
    ("depth", "level"),
    [(3, 2), (1, 1)],  # not the deepest level; a tree of one level
)
def test_unsplit_leaves_is_refused_off_the_deepest_level(depth: int, level: int) -> None:
    levels = [{"features": ["dq_*"], "criterion": "bic"} for _ in range(3)]
    levels[level - 1]["within"] = "unsplit_leaves"
    with pytest.raises(ValidationError, match=f"level {level}: within 'unsplit_leaves'"):
        RupturesSegmentConfig(depth=depth, levels=levels)


def test_show_puts_a_one_child_node_and_its_child_on_one_line() -> None:
    tree = build_tree(120, 0.2, plans(signals(1.0)))
    text = StringIO()
    shown = Tree("trees")
    node_tree(tree, shown)
    Console(file=text, width=200).print(shown)
    lines = text.getvalue().splitlines()
    assert sum("2.1 (kept whole at layer 2)" in line for line in lines) == 1
    assert not any("── 2.1 [" in line for line in lines)  # no line of its own
    assert any("2.1.3 [20.0-24.0 s, steps 100-120]" in line for line in lines)


def test_show_names_the_segment_preset_of_the_shipped_manifests() -> None:
    folder = Path(__file__).parents[2] / "manifests"
    named = (("stepping.json", "discovery_gated"), ("experiments/rl_vs_hrl.json", "discovery"))
    for name, preset in named:
        text = StringIO()
        Console(file=text, width=200).print(manifest_tree(load_manifest(folder / name)))
        assert f"segment: missing (ruptures, preset {preset})" in text.getvalue(), name


def test_the_report_outline_shows_a_phase_kept_whole_as_one_entry(tmp_path: Path) -> None:
    from pipeline.report.build import template_environment
    from pipeline.report.media import MediaResolver
    from pipeline.report.tree import node_view

    tree = build_tree(120, 0.2, plans(signals(1.0)))
    whole = next(n for n in tree.walk() if n.id == "2")
    assert whole.kept_whole and not tree.kept_whole
    view = node_view(tree, None, MediaResolver(tmp_path, tmp_path), "demo_000")
    second = view.children[1]
    assert second.id == "2" and second.same_as == ["2.1"]
    assert [c.id for c in second.children] == ["2.1.1", "2.1.2", "2.1.3"]  # 2.1's children
    html = str(template_environment().get_template("macros.html.j2").module.node(view))
    assert 'data-node="2.1"' not in html and "2 = 2.1" in html
    assert "kept whole at layer 2" in html and 'data-node="2.1.3"' in html
