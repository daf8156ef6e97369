"""The ARTER task for the HRL train backends (``hiro``, ``option_critic``).

Owns what both backends do around their agent: the start states and the task env from the
manifest, training under the stage folder with a clear error for a checkpoint of other
settings, and the shared full-task evaluation, curve files, model file and StageOutput.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from stages.seeding import stream_seeds
from stages.train.hrl_training import save_curve, short_curve


def task_start_states(ctx: Any, config: Any) -> np.ndarray | None:
    """None (the env's own reset) or the reference demo's first state, as the ppo backend."""
    if config.start == "env":
        return None
    from stages.reference_demo import reference_demo
    from stages.train.demos import load_demo_states

    return load_demo_states(ctx, reference_demo(ctx, config.demo_id))[:1]


def make_task_env(ctx: Any, config: Any, start_states: np.ndarray | None) -> Any:
    """The full ARTER task from the manifest's env section (shared StartStateEnv)."""
    from stages.train.option_env import StartStateEnv

    noise = config.evaluation.start_noise
    return StartStateEnv(ctx.env_config.model_dump(), start_states, noise, noise)


def learn_resumable(ctx: Any, name: str, agent: Any, config: Any, out_dir: Path) -> float:
    """Train ``agent`` for ``config.total_steps`` under ``out_dir``, resuming its checkpoint.

    A checkpoint from other settings is a one-line StageError naming what to delete; returns
    the training wall time in seconds.
    """
    from stages.base import StageError

    checkpoints = out_dir / "checkpoints"
    resumed = (checkpoints / "last.pt").exists() and config.resume
    started = time.perf_counter()
    try:
        agent.learn(config.total_steps, out_dir)
    except ValueError as exc:  # a checkpoint from other settings
        raise StageError(
            f"train ({name}): {exc}; delete {ctx.rel(checkpoints)} or set resume to false"
        ) from None
    if resumed:
        ctx.log(f"{name}: resumed from the checkpoint in {ctx.rel(checkpoints)}")
    return time.perf_counter() - started


def evaluate_and_report(
    ctx: Any,
    config: Any,
    name: str,
    agent: Any,
    controller: Any,
    out_dir: Path,
    start_states: np.ndarray | None,
    extra_metrics: dict[str, Any] | None = None,
) -> Any:
    """Shared full-task evaluation, curve PNG/JSON, model file and the StageOutput."""
    from stages.base import StageOutput
    from stages.train.evaluation import evaluate_controller
    from stages.types import TrainData

    model_path = out_dir / f"{name}.pt"
    agent.save(model_path)
    curve_png, curve_json = out_dir / "curves.png", out_dir / "curve.json"
    save_curve(agent.curve, curve_png, curve_json, f"{name}: episode return on the ARTER task")
    seeds = stream_seeds(ctx.seed, "task_evaluation", config.evaluation.episodes)
    result = evaluate_controller(
        ctx.env_config.model_dump(),
        start_states,
        controller,
        config.evaluation,
        seeds,
        out_dir / "best_episode.mp4",
    )
    summary = result["summary"]
    extra = dict(extra_metrics or {})
    (out_dir / "evaluation.json").write_text(
        json.dumps({**result, **extra}, indent=1, default=float)
    )
    metrics: dict[str, Any] = {
        "backend": name,
        "task_reward": summary["return_mean"],
        "progress": summary["progress_mean"],
        "max_progress": summary["max_progress_mean"],
        "task_success": summary["success_rate"],
        "crossed_obstacle": summary["crossed_rate"],
        "falls": summary["fall_rate"],
        "collisions": summary["collision_rate"],
        "steps": int(agent.step),
        "episodes": int(agent.episodes),
        "curve": short_curve(agent.curve),
        "evaluation": summary,
        **extra,
    }
    artifacts = {
        "model": ctx.rel(model_path),
        "curves": ctx.rel(curve_png),
        "curve": ctx.rel(curve_json),
        "evaluation": ctx.rel(out_dir / "evaluation.json"),
        "checkpoint": ctx.rel(out_dir / "checkpoints" / "last.pt"),
        "tensorboard": ctx.rel(out_dir / "tensorboard"),
    }
    if result["video"]:
        artifacts["best_episode"] = ctx.rel(result["video"])
    return StageOutput(
        data=TrainData(
            env_steps=int(agent.step),
            config=config.model_dump(),
            episode_seeds=sorted({int(agent.seed), *seeds}),
        ),
        metrics=metrics,
        artifacts=artifacts,
    )
