"""Benchmark: LLM-written leaf rewards against the demo rewards, from two finished runs.

Reads a manifest whose reward stage ran the ``transformers`` backend (``--llm``) and,
optionally, one of the same demonstrations and seeds with the ``demo`` reward backend
(``--demo``). Prints the reward stage's LLM figures (leaves in scope, leaves with a
validated LLM reward and no fallback, share of candidates that compile, cut answers, rounds
needed, seconds per leaf) and, when both ran the options train stage, the success of each
option trained on a validated LLM reward next to the same option trained on the demo
reward. Both runs' option success is judged by the demo backend's termination of the leaf
(the transformers backend always takes its termination from the demonstration); the script
checks that the two runs' leaves have the same spans and terminations before comparing.

Usage: ``python -m benchmarks.llm_rewards --llm runs/llm/manifest.json [--demo
runs/stepping/manifest.json] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path
from typing import Any

from stages.types import SegmentNode


def _reference(path: Path) -> tuple[str, SegmentNode, dict[str, Any]]:
    """(reference demo id, its tree, reward metrics) of a finished run."""
    from pipeline.store import load_manifest

    results = load_manifest(path).manifest.results
    if results.segment is None or results.reward is None:
        raise SystemExit(f"{path}: the segment and reward stages have not run")
    metrics = dict(results.reward.metrics)
    demo_id = None
    if results.train is not None and results.train.data is not None:
        demo_id = results.train.data.demo_id
    trees = results.segment.data.demos
    if demo_id is None:  # no training yet: the demo the LLM wrote rewards for
        written = [
            d for d, entry in trees.items()
            if any(n.reward and n.reward.candidates for n in entry.tree.leaves())
        ]  # fmt: skip
        demo_id = written[0] if written else next(iter(trees))
    return demo_id, trees[demo_id].tree, metrics


def _success(node: SegmentNode) -> float | None:
    return None if node.option is None else node.option.success


def compare(llm_path: Path, demo_path: Path | None) -> dict[str, Any]:
    demo_id, tree, metrics = _reference(llm_path)
    keys = [k for k in metrics if k.startswith("llm_")] + ["fallbacks", "model", "mode"]
    report: dict[str, Any] = {"demo_id": demo_id, **{k: metrics.get(k) for k in keys}}
    leaves = tree.leaves()
    rows = []
    other = {}
    if demo_path is not None:
        other_id, other_tree, _ = _reference(demo_path)
        if other_id != demo_id:
            raise SystemExit(f"reference demos differ: {demo_id} and {other_id}")
        other = {n.id: n for n in other_tree.leaves()}
    for leaf in leaves:
        reward = leaf.reward
        if reward is None:
            continue
        row: dict[str, Any] = {
            "node": leaf.id,
            "llm_reward": not reward.fallback and reward.source.backend != "demo",
            "rounds": reward.rounds,
            "seconds": reward.llm_seconds,
            "llm_success": _success(leaf),
        }
        twin = other.get(leaf.id)
        if twin is not None:
            same = (twin.start, twin.end) == (leaf.start, leaf.end) and (
                twin.reward is not None and twin.reward.termination == reward.termination
            )
            row["same_leaf"] = same
            row["demo_success"] = _success(twin) if same else None
        rows.append(row)
    report["leaves"] = rows
    pairs = [
        (r["llm_success"], r["demo_success"])
        for r in rows
        if r["llm_reward"] and r.get("demo_success") is not None and r["llm_success"] is not None
    ]
    if pairs:
        report["options_compared"] = len(pairs)
        report["median_success_llm"] = statistics.median(p[0] for p in pairs)
        report["median_success_demo"] = statistics.median(p[1] for p in pairs)
        report["median_gap"] = round(
            report["median_success_demo"] - report["median_success_llm"], 4
        )
    return report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--llm", type=Path, required=True, help="run with the transformers reward")
    parser.add_argument("--demo", type=Path, help="the same run with the demo reward")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    report = compare(args.llm, args.demo)
    if args.json:
        print(json.dumps(report, indent=2))
        return
    for key, value in report.items():
        if key != "leaves":
            print(f"{key}: {value}")
    print("node   llm_reward rounds seconds llm_success demo_success")
    for r in report["leaves"]:
        print(
            f"{r['node']:<7}{r['llm_reward']!s:<11}{r['rounds']!s:<7}{r['seconds']!s:<8}"
            f"{r['llm_success']!s:<12}{r.get('demo_success')!s}"
        )


if __name__ == "__main__":
    main()
