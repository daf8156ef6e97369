"""A finished ``options`` run loaded for replay benchmarks: its saved options, its seeds and
the evaluation episodes asked for, under the manifest's pinned protocol.

Shared by :mod:`benchmarks.high_level_variants` and :mod:`benchmarks.chain_pass_selection`,
which evaluate other controllers or other option sets of the same run without retraining.
"""

from __future__ import annotations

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
