"""``arter show``: the manifest as a rich tree (config summary, stages, segment trees)."""

from __future__ import annotations

from typing import Any

from rich.markup import escape
from rich.tree import Tree

from pipeline.fingerprint import stage_states
from pipeline.store import LoadedManifest
from stages.types import NodeReward, OptionResult, SegmentNode

TEXT_LIMIT = 90


def _clip(text: Any, limit: int = TEXT_LIMIT) -> str:
    value = " ".join(str(text).split())
    return escape(value if len(value) <= limit else value[: limit - 1] + "…")


def _reward_text(reward: NodeReward) -> str:
    text = reward.expression + f"  | done: {reward.termination}"
    if not reward.validation.passed:
        text += f"  | not validated: {reward.validation.reason}"
    return text


def _option_text(option: OptionResult) -> str:
    if not option.trained:
        return f"not trained: {option.skipped}"
    text = f"success {option.success}" + (
        f" (from chain states {option.chain_start_success})"
        if option.chain_start_success is not None
        else ""
    )
    if option.kept_pass is not None:
        text += f", policy of pass {option.kept_pass}"
    return text + (f", one option over leaves {', '.join(option.leaves)}" if option.leaves else "")


def node_tree(node: SegmentNode, branch: Tree, voters: int | None = None) -> None:
    """One node line (and its payloads and children); ``voters``: demos in the consensus."""
    label = (
        f"[bold]{node.id}[/bold] [{node.t_start:.1f}-{node.t_end:.1f} s, "
        f"steps {node.start}-{node.end}]"
    )
    if node.label:
        label += f" {_clip(node.label, 40)}"
    if node.support is not None:
        found = f"{node.support}/{voters}" if voters else str(node.support)
        placed = "; placed here by the alignment" if node.aligned else ""
        label += f" [magenta](consensus boundary, found in {found} demos{placed})[/magenta]"
    if node.kept_whole:
        # a phase kept whole at this layer and split one layer down: one line for both
        label += f" = [bold]{node.children[0].id}[/bold] (kept whole at layer {node.depth + 1})"
        node = node.children[0]
    child = branch.add(label)
    if node.annotation:
        child.add(f"[cyan]annotation[/cyan] {_clip(node.annotation.text)}")
    if node.reward:
        child.add(f"[yellow]reward[/yellow] {_clip(_reward_text(node.reward))}")
    if node.option:
        child.add(f"[green]option[/green] {_clip(_option_text(node.option))}")
    for sub in node.children:
        node_tree(sub, child, voters)


def manifest_tree(loaded: LoadedManifest) -> Tree:
    manifest = loaded.manifest
    root = Tree(f"[bold]{escape(manifest.name)}[/bold]  ({escape(str(loaded.path))})")
    config = root.add("config")
    env = manifest.env
    config.add(f"seed {manifest.seed}, run_dir {escape(manifest.run_dir_rel)}")
    config.add(
        f"runner {manifest.runner.kind} x{manifest.runner.workers}"
        + (f" at {escape(manifest.runner.address)}" if manifest.runner.address else "")
    )
    config.add(
        f"env: obstacle {env.obstacle.height} m at x={env.obstacle.x}, goal x={env.goal_x},"
        f" control_dt {env.control_dt} s, {len(env.controlled_joints)} joints controlled"
    )
    stages = root.add("stages")
    for state in stage_states(manifest, loaded.manifest_dir):
        text = f"{state.stage}: [bold]{state.state}[/bold]"
        if state.backend:
            preset = getattr(manifest.stage_config(state.stage), "preset", None)
            named = f", preset {preset}" if isinstance(preset, str) else ""
            text += f" ({escape(state.backend)}{escape(named)})"
        if state.reasons:
            text += f" - {_clip('; '.join(state.reasons))}"
        branch = stages.add(text)
        result = manifest.results.get(state.stage)
        if result is not None and result.metrics:
            shown = ", ".join(
                f"{k}={v}"
                for k, v in list(result.metrics.items())[:6]
                if isinstance(v, (int, float, str, bool))
            )
            if shown:
                branch.add(f"metrics: {_clip(shown)}")
    segment = manifest.results.segment
    demos = segment.data.demos if segment is not None else {}
    if demos:
        consensus = segment.data.consensus if segment is not None else None
        heading = "segment trees"
        if consensus is not None:
            heading += (
                f" (consensus of {len(consensus.demos)} demos on {escape(consensus.reference)}'s"
                " time axis"
                + (f"; {len(consensus.left_out)} left out" if consensus.left_out else "")
                + ")"
            )
        trees = root.add(heading)
        for demo_id, entry in demos.items():
            voters = len(consensus.demos) if consensus and demo_id in consensus.demos else None
            node_tree(entry.tree, trees.add(f"[bold]{escape(demo_id)}[/bold]"), voters)
    root.add(f"history: {len(manifest.history)} stage runs")
    return root
