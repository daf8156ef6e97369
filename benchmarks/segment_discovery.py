"""Benchmark: per-layer F1 of the segment presets on scripted-expert demos over record seeds.

For each condition and record seed it records the demonstrations once (the record stage's
scripted backend, no video) and segments them with each preset of the segment stage's
ruptures backend: ``discovery`` (the default: no counts, consensus across demos),
``count_given`` (the earlier default: two change points per parent at levels 1-2),
``pelt_one_shot`` (the source report's flat PELT) and ``discovery_gated`` (level 3 gated by
where the machine is, 5-step shortest segment; its fourth level, below the ground truth's
three layers, is not scored). Scores are the stage's own: per-layer F1
against the expert's phase tree with the stage's margin (5 steps), averaged over a seed's
demos; then the mean over seeds and a 95 % bootstrap interval (scipy.stats.bootstrap,
percentile method, 10,000 resamples of the seeds).

Conditions, fixed before any score was seen:

- ``default``: the record settings of ``manifests/stepping.json`` (10 demos, start y
  +-0.4 m, yaw +-8 deg, the env's 0.8 m box, timing noise 0.1); record seed 0 is that
  manifest's own demonstrations (the record stage's seed is the manifest seed).
- ``heldout``: the same with box heights 0.7 and 1.0 m (cycled) and the timing noise doubled
  to 0.2: heights and timing the segment defaults were not developed on.
- ``unseen``: box heights 0.6 and 0.9 m (cycled), timing noise 0.15. Fixed on 2026-12-25
  before any score of it was seen, after ``heldout`` had been looked at while the level-3
  gates and discovery's 5-step shortest segment were chosen; run it on record seeds never
  used before (``--seeds 10 11 12 13 14``).

Usage: ``python -m benchmarks.segment_discovery [--seeds 0 1 2 3 4] [--demos 10]
[--conditions default heldout] [--json] [--keep DIR]``. About a minute and a half per
condition and seed on two cores, nearly all of it recording; with ``--keep DIR`` a second run
segments the demos kept there (seconds). The text output ends with where layer 3's errors
lie: per demo, the splits inside each true phase and the true boundaries missed.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import bootstrap

from env.config import EnvConfig
from stages.offline import offline_context
from stages.record.config import ScriptedRecordConfig
from stages.record.scripted import ScriptedRecordBackend
from stages.seeding import stream_seed
from stages.segment import evaluation
from stages.segment.backends import RupturesSegmentBackend
from stages.segment.config import RupturesSegmentConfig
from stages.types import RecordData, SegmentData

MANIFEST = Path(__file__).resolve().parent.parent / "manifests" / "stepping.json"
PRESETS = ("discovery", "count_given", "pelt_one_shot", "discovery_gated")
HELDOUT = {"obstacle_heights": [0.7, 1.0], "timing_noise": 0.2}
UNSEEN = {"obstacle_heights": [0.6, 0.9], "timing_noise": 0.15}
CONDITIONS = {"default": {}, "heldout": HELDOUT, "unseen": UNSEEN}


def manifest_settings() -> tuple[dict[str, Any], EnvConfig]:
    manifest = json.loads(MANIFEST.read_text())
    return manifest["stages"]["record"], EnvConfig.model_validate(manifest.get("env", {}))


def record(folder: Path, condition: str, seed: int, demos: int) -> RecordData:
    settings, env = manifest_settings()
    settings = {**settings, "demos": demos, "video": {"enabled": False, "sheet_frames": 0}}
    settings.update(CONDITIONS[condition])
    config = ScriptedRecordConfig.model_validate(settings)
    out = ScriptedRecordBackend(config).run(
        offline_context("record", folder, config, env, seed=seed)
    )
    assert isinstance(out.data, RecordData)
    return out.data


def recorded(folder: Path, condition: str, seed: int, demos: int, reuse: bool) -> RecordData:
    """The condition's demos: read back from a kept folder that has them, else recorded."""
    saved = folder / "record_data.json"
    if reuse and saved.exists():
        data = RecordData.model_validate_json(saved.read_text())
        if len(data.demos) == demos:
            return data
    data = record(folder, condition, seed, demos)
    if reuse:
        saved.write_text(data.model_dump_json())
    return data


def segment_f1(folder: Path, data: RecordData, preset: str) -> dict[str, Any]:
    config = RupturesSegmentConfig(preset=preset, plot=False, baseline={"enabled": False})
    started = time.perf_counter()
    out = RupturesSegmentBackend(config).run(
        offline_context("segment", folder, config, upstream=[data])
    )
    consensus = out.metrics.get("consensus")
    assert isinstance(out.data, SegmentData)
    return {
        "f1": [layer["f1"] for layer in out.metrics["layers"]],
        "errors": layer_errors(data, out.data, config.margin),
        "seconds": round(time.perf_counter() - started, 2),
        "scored_demos": out.metrics["scored_demos"],
        "consensus_demos": consensus["demos"] if consensus else None,
        "warnings": out.metrics["warnings"],
    }


def layer_errors(
    data: RecordData, segmented: SegmentData, margin: int
) -> list[dict[str, dict[str, int]]]:
    """Per layer, summed over the demos: false positives per true phase they fall in, and
    missed boundaries per true phase they start (:func:`evaluation.layer_errors`)."""
    totals: list[dict[str, dict[str, int]]] = []
    for layer in range(1, 4):
        summed = {"false_positives": Counter[str](), "missed": Counter[str]()}
        for demo in data.demos:
            if demo.ground_truth is not None:
                tree = segmented.demos[demo.demo_id].tree
                errors = evaluation.layer_errors(tree, demo.ground_truth, layer, margin)
                for kind, counts in errors.items():
                    summed[kind].update(counts)
        totals.append({kind: dict(counts) for kind, counts in summed.items()})
    return totals


def breakdown_lines(runs: list[dict[str, Any]], layer: int) -> list[str]:
    """Layer ``layer``'s errors per demo, by true phase, per condition and preset."""
    lines = [f"\nlayer {layer} errors per demo, by true phase (mean over seeds' demos)"]
    for condition in dict.fromkeys(r["condition"] for r in runs):
        for preset in PRESETS:
            mine = [r for r in runs if r["condition"] == condition and r["preset"] == preset]
            demos = sum(r["scored_demos"] for r in mine)
            for kind in ("false_positives", "missed"):
                counts = Counter[str]()
                for r in mine:
                    counts.update(r["errors"][layer - 1][kind])
                shown = ", ".join(
                    f"{node_id} {n / demos:.1f}"
                    for node_id, n in counts.most_common()
                    if n / demos >= 0.1
                )
                label = "split inside" if kind == "false_positives" else "missed start of"
                total = sum(counts.values()) / demos
                lines.append(f"{condition:10s} {preset:15s} {label:16s} {total:4.1f}: {shown}")
    return lines


def interval(values: list[float], seed: int) -> tuple[float, float]:
    if len(set(values)) == 1:
        return values[0], values[0]
    result = bootstrap(
        (np.asarray(values),),
        np.mean,
        n_resamples=10_000,
        confidence_level=0.95,
        method="percentile",
        random_state=np.random.default_rng(seed),
    )
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def summarize(runs: list[dict[str, Any]], bootstrap_seed: int) -> list[dict[str, Any]]:
    rows = []
    for condition in dict.fromkeys(r["condition"] for r in runs):
        for preset in PRESETS:
            mine = [r for r in runs if r["condition"] == condition and r["preset"] == preset]
            for layer in range(3):
                values = [r["f1"][layer] for r in mine]
                low, high = interval(values, stream_seed(bootstrap_seed, condition, layer))
                rows.append(
                    {
                        "condition": condition,
                        "preset": preset,
                        "layer": layer + 1,
                        "mean": float(np.mean(values)),
                        "ci95": [low, high],
                        "per_seed": values,
                    }
                )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--demos", type=int, default=10)
    parser.add_argument(
        "--conditions", nargs="+", choices=list(CONDITIONS), default=["default", "heldout"]
    )
    parser.add_argument("--bootstrap-seed", type=int, default=0)
    parser.add_argument(
        "--keep",
        help="record into this folder (kept) instead of a temporary one; a later run with "
        "the same folder segments the demos recorded there instead of recording again",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()

    runs: list[dict[str, Any]] = []
    records: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(args.keep) if args.keep else Path(scratch)
        for condition in args.conditions:
            for seed in args.seeds:
                folder = root / f"{condition}_seed{seed}"
                data = recorded(folder, condition, seed, args.demos, reuse=bool(args.keep))
                records.append(
                    {
                        "condition": condition,
                        "seed": seed,
                        "demos": len(data.demos),
                        "failed": [d.demo_id for d in data.demos if not d.success],
                        "heights": sorted({d.obstacle_height for d in data.demos}),
                    }
                )
                for preset in PRESETS:
                    result = segment_f1(folder, data, preset)
                    runs.append({"condition": condition, "seed": seed, "preset": preset, **result})
                    if not args.json:
                        f1 = " / ".join(f"{v:.2f}" for v in result["f1"])
                        print(f"{condition} seed {seed} {preset:14s} {f1}  ({result['seconds']} s)")
    rows = summarize(runs, args.bootstrap_seed)
    result = {
        "margin_steps": 5,
        "seeds": args.seeds,
        "conditions": {name: CONDITIONS[name] for name in args.conditions},
        "records": records,
        "runs": runs,
        "summary": rows,
    }
    if args.json:
        print(json.dumps(result))
        return
    print("\ncondition  preset          layer  mean   95% bootstrap interval over seeds")
    for row in rows:
        low, high = row["ci95"]
        print(
            f"{row['condition']:10s} {row['preset']:15s} {row['layer']:5d}  {row['mean']:.3f}"
            f"  [{low:.3f}, {high:.3f}]"
        )
    for line in breakdown_lines(runs, layer=3):
        print(line)
    failed = sum(len(r["failed"]) for r in records)
    print(f"\n{sum(r['demos'] for r in records)} demos recorded, {failed} failed")


if __name__ == "__main__":
    main()
