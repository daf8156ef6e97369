"""A finished ``options`` run loaded for replay benchmarks: its saved options, its seeds and
the evaluation episodes asked for, under the manifest's pinned protocol.

Shared by :mod:`benchmarks.high_level_variants`, :mod:`benchmarks.chain_pass_selection` and
:mod:`benchmarks.recovery_headroom`, which evaluate other controllers, other option sets or
other decisions on the same run without retraining; also their command lines (the runs
named, the episodes asked for) and their summary over runs.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass
class SavedRun:
    """What a replay of one finished run needs."""

    loaded: Any  # pipeline.store.LoadedManifest
    config: Any  # stages.train.config.OptionsTrainConfig
    ctx: Any  # the train stage's StageContext
    protocol: Any  # stages.protocol.EvaluationProtocol
    settings: Any  # stages.train.reevaluation.ReevaluationSettings
    env_config: dict[str, Any]  # the evaluation env
    task_start: Any  # the reference demo's first state
    library: Any  # stages.train.high_level.OptionLibrary of the saved options
    hold: int  # steps to stand still after the last option
    seeds: Any  # stages.train.seeds.OptionsSeeds of the run


def load_saved_run(manifest: Path, episodes: int, offset: int) -> SavedRun:
    """Load ``manifest``'s finished train stage; the episode seeds ``offset`` ..
    ``offset + episodes - 1`` are refused when the training used any of them."""
    from env.config import EnvConfig
    from pipeline.reevaluate import _context, check_seeds, train_result_ready
    from pipeline.store import load_manifest
    from stages.protocol import protocol_named
    from stages.train.high_level import hold_after_steps
    from stages.train.options_backend import OptionsBackend
    from stages.train.options_saved import load_option_controllers
    from stages.train.reevaluation import ReevaluationSettings, evaluation_env, task_start

    loaded = load_manifest(manifest)
    train_result_ready(loaded)
    check_seeds(loaded, offset, episodes)
    config = loaded.manifest.stage_config("train")
    ctx = _context(loaded, lambda _message: None)
    protocol = protocol_named(loaded.manifest.protocol)
    settings = ReevaluationSettings(protocol=protocol, episodes=episodes, seed_offset=offset)
    env_config = evaluation_env(ctx, settings)
    library = load_option_controllers(ctx, config, env_config)["chain"].runner.library
    return SavedRun(
        loaded=loaded,
        config=config,
        ctx=ctx,
        protocol=protocol,
        settings=settings,
        env_config=env_config,
        task_start=task_start(ctx),
        library=library,
        hold=hold_after_steps(EnvConfig.model_validate(env_config)),
        seeds=OptionsBackend(config).seeds(ctx),
    )


def replay_arguments(description: str) -> argparse.ArgumentParser:
    """The command line every replay benchmark shares: runs, episodes, seed offset, --json."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("paths", nargs="+", help="sweep folders or finished child manifests")
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--seed-offset", type=int, default=9000)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def manifests_named(paths: list[str]) -> list[Path]:
    """Manifests named one by one, and a sweep folder's children as its sweep.json lists them
    (other JSON files kept beside them, such as saved evaluations, are not manifests)."""
    from pipeline.sweep import load_spec

    out: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            spec = load_spec(path)
            if spec is None:
                raise SystemExit(f"error: {path}: a folder without sweep.json")
            out.extend(path / c.manifest for c in spec.children)
        else:
            out.append(path)
    return out


def over_runs(values_by_key: dict[str, list[float]]) -> dict[str, dict[str, Any]]:
    """Per key: the mean with its 95 % bootstrap interval over runs, and each run's value."""
    from pipeline.compare import statistics

    return {key: {**statistics(v), "per_run": v} for key, v in values_by_key.items() if v}


def print_over_runs(summary: dict[str, dict[str, Any]], heading: str, width: int = 32) -> None:
    print(f"\n{heading}")
    for name, row in summary.items():
        interval = "" if row["ci_low"] is None else f" [{row['ci_low']}, {row['ci_high']}]"
        print(
            f"{name:{width}s} {row['mean']:.3f}{interval}  "
            + ", ".join(f"{v:.3f}" for v in row["per_run"])
        )
