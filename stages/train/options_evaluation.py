"""Evaluating what the ``options`` backend trained, on the whole task.

Owns: the library of trained options, the fixed chain's full-task evaluation, training and
evaluating the learned high level (a semi-MDP over the options), the flat PPO baseline on
the same env-step budget, and filming each controller's best episode. Every controller is
evaluated on the same seeded episodes from the reference demo's first state.

The chain's part (evaluation, film) and the learned high level's part (training,
evaluation, film) do not depend on each other, so they are two :class:`TailJob` items on
the manifest's runner: with two workers they run side by side instead of one after the
other in the main process while the workers sit idle. The flat baseline trains afterwards
in the main process, on the env-step budget the hierarchy used, high level included.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from stages.train.config import OptionsTrainConfig
from stages.train.evaluation import best_episode, evaluate_controller, film_controller
from stages.train.option_plan import OptionsRun, option_entries


@dataclass
class ControllerResults:
    """Full-task evaluations (``evaluate_task`` outputs) and what training them produced."""

    chain: dict[str, Any]
    learned: dict[str, Any] | None = None
    ppo: dict[str, Any] | None = None
    high_level_curve: list[dict[str, float]] = field(default_factory=list)
    high_level_steps: int = 0
    high_level_policy: Path | None = None
    ppo_curve: list[dict[str, float]] = field(default_factory=list)
    ppo_policy: Path | None = None
    best_episode_video: Path | None = None
    best_controller: str | None = None
    videos: dict[str, Path] = field(default_factory=dict)  # controller -> its best episode
    entries: list[Any] = field(default_factory=list)  # the options as the high level saw them

    def by_controller(self) -> dict[str, dict[str, Any] | None]:
        return {"chain": self.chain, "learned": self.learned, "ppo": self.ppo}


@dataclass
class TailJob:
    """One controller's part of the evaluation after training, as plain (picklable) data."""

    controller: str  # "chain" or "learned"
    config: dict[str, Any]  # OptionsTrainConfig.model_dump()
    env_config: dict[str, Any]
    task_start: np.ndarray
    entries: list[Any]  # stages.train.high_level.OptionEntry, in chain order
    seeds: Any  # stages.train.seeds.OptionsSeeds
    out_dir: str
    hold: int  # steps to stand still after the last option
    max_steps: int
    max_decisions: int


@dataclass
class TailResult:
    """What a :class:`TailJob` produced."""

    controller: str
    evaluation: dict[str, Any]  # evaluate_task's output
    video: str | None = None  # its best episode, filmed
    curve: list[dict[str, float]] = field(default_factory=list)  # the high level's
    env_steps: int = 0  # the high level's training and selection
    policy: str | None = None  # the high level's saved policy
    notes: list[str] = field(default_factory=list)
    wall: dict[str, float] = field(default_factory=dict)


@dataclass
class _Hierarchy:
    """The trained options as controllers need them."""

    library: Any  # stages.train.high_level.OptionLibrary
    hold: int
    max_steps: int
    max_decisions: int


def _tail_jobs(run: OptionsRun) -> list[TailJob]:
    """The chain's job and, when the high level is enabled, the learned one's; both share
    one computation of the options' entries (their start pools' observations)."""
    from env.config import EnvConfig
    from stages.train.high_level import hold_after_steps

    env_config = run.env_config
    env_cfg = EnvConfig.model_validate(env_config)
    chain = TailJob(
        controller="chain",
        config=run.config.model_dump(),
        env_config=env_config,
        task_start=run.plan.task_start,
        entries=option_entries(run.plan, env_config),
        seeds=run.seeds,
        out_dir=str(run.out_dir),
        hold=hold_after_steps(env_cfg),
        max_steps=run.config.evaluation.max_steps or env_cfg.max_steps,
        max_decisions=run.config.high_level.max_decisions or 2 * len(run.plan.options),
    )
    if not run.config.high_level.enabled:
        return [chain]
    return [chain, replace(chain, controller="learned")]


def _hierarchy(job: TailJob, cfg: OptionsTrainConfig) -> _Hierarchy:
    from env.config import EnvConfig
    from env.features import feature_names
    from stages.train.high_level import OptionLibrary

    names = feature_names(EnvConfig.model_validate(job.env_config))
    library = OptionLibrary(job.entries, job.env_config, names, cfg.stall_patience)
    return _Hierarchy(library, job.hold, job.max_steps, job.max_decisions)


def _chain_controller(cfg: OptionsTrainConfig, hierarchy: _Hierarchy) -> Any:
    from stages.train.high_level import ChainController

    return ChainController(
        hierarchy.library, hierarchy.hold, cfg.chain.retries, cfg.chain.retry_features
    )


def _learned_controller(cfg: OptionsTrainConfig, hierarchy: _Hierarchy, model: Any) -> Any:
    from stages.train.high_level import LearnedController

    hl = cfg.high_level
    return LearnedController(
        hierarchy.library,
        model,
        hl.masking,
        hl.mask_ratio,
        hierarchy.max_decisions,
        hierarchy.hold,
    )


def _semi_mdp(job: TailJob, cfg: OptionsTrainConfig, hierarchy: _Hierarchy, env_seed: int):
    from stages.train.high_level import SemiMdpEnv
    from stages.train.option_env import StartStateEnv

    hl, noise = cfg.high_level, cfg.evaluation.start_noise
    task_env = StartStateEnv(job.env_config, job.task_start, noise, noise, seed=env_seed)
    return SemiMdpEnv(
        task_env,
        hierarchy.library,
        hierarchy.max_decisions,
        hl.masking,
        hl.mask_ratio,
        hierarchy.max_steps,
    )


def _evaluate(job: TailJob, cfg: OptionsTrainConfig, controller: Any) -> dict[str, Any]:
    evaluation = cfg.evaluation.model_copy(update={"video": False})  # filmed separately
    return evaluate_controller(
        job.env_config, job.task_start, controller, evaluation, job.seeds.task_evaluation()
    )


def run_tail_job(job: TailJob) -> TailResult:
    """The chain's or the learned high level's evaluation, and its best episode filmed.

    Top level, so that any worker of the manifest's runner can run it. The learned high
    level is the warm-started, fine-tuned and selected policy of
    :func:`stages.train.high_level_imitation.fit_high_level`.
    """
    from stages.train.high_level_imitation import fit_high_level
    from stages.train.sb3_utils import seed_worker

    cfg = OptionsTrainConfig.model_validate(job.config)
    hierarchy = _hierarchy(job, cfg)
    # one torch thread and seeded global RNGs, as every worker of this backend (after the
    # policies are loaded: SB3's load reseeds the global RNGs, a cached policy does not);
    # the high level's own randomness is seeded by its named streams
    seed_worker(job.seeds.high_level_training())
    result = TailResult(job.controller, {})
    t = time.perf_counter()
    make_controller: Callable[[], Any]
    if job.controller == "chain":
        make_controller = partial(_chain_controller, cfg, hierarchy)
        result.evaluation = _evaluate(job, cfg, make_controller())
        result.wall["chain_eval"] = time.perf_counter() - t
    else:
        fit = fit_high_level(
            cfg.high_level,
            job.seeds,
            lambda env_seed: _semi_mdp(job, cfg, hierarchy, env_seed),
            str(Path(job.out_dir) / "tensorboard"),  # beside the options' runs
        )
        policy = Path(job.out_dir) / "high_level.zip"
        fit.model.save(str(policy))
        result.curve, result.env_steps, result.notes = fit.curve, fit.env_steps, fit.notes
        result.policy = str(policy)
        make_controller = partial(_learned_controller, cfg, hierarchy, fit.model)
        result.evaluation = _evaluate(job, cfg, make_controller())
        result.wall["high_level"] = time.perf_counter() - t
    if cfg.evaluation.video:
        # the best episode re-run with rendering (the seeded reset and the deterministic
        # policies make it the same episode), by a fresh controller
        t = time.perf_counter()
        video = film_controller(
            job.env_config,
            job.task_start,
            make_controller(),
            cfg.evaluation,
            best_episode(result.evaluation["episodes"])["seed"],
            Path(job.out_dir) / f"best_episode_{job.controller}.mp4",
        )
        result.video = str(video)
        result.wall["video"] = time.perf_counter() - t
    return result


def _train_baseline(run: OptionsRun, budget: int) -> Any:
    """Flat PPO on as many env steps as the hierarchy used."""
    from stages.train.ppo_backend import train_ppo

    cfg, noise = run.config, run.config.evaluation.start_noise
    return train_ppo(
        run.env_config,
        run.ctx.stage_dir / "ppo",
        total_timesteps=budget,
        hyperparams=cfg.baseline.hyperparams,
        seed=run.seeds.baseline_training(),
        n_envs=cfg.baseline.n_envs,
        vec_env=cfg.baseline.vec_env if cfg.baseline.n_envs > 1 else "dummy",
        start_states=run.plan.task_start,
        position_noise=noise,
        velocity_noise=noise,
        checkpoint_every=max(budget // 4, 1),
        resume=True,
        progress_bar=False,
        tensorboard=True,
    )


def _episode_key(e: dict[str, Any]) -> tuple:
    return (e["success"], e["crossed_obstacle"], e["max_progress"], e["return"])


def evaluate_options(run: OptionsRun) -> ControllerResults:
    """The chain, the learned high level and the flat baseline on the task; the best film.

    ``run.wall``: ``evaluation`` is the wall time of the chain's and the high level's parts
    together; ``chain_eval``, ``high_level`` and ``video`` are each part's own seconds
    (``video`` summed over the controllers filmed, which may have run side by side).
    """
    from stages.train.evaluation import PolicyController

    cfg = run.config
    jobs = _tail_jobs(run)
    t = time.perf_counter()
    tails = {r.controller: r for r in run.ctx.map(run_tail_job, jobs)}
    run.wall["evaluation"] = time.perf_counter() - t

    results = ControllerResults(chain=tails["chain"].evaluation, entries=jobs[0].entries)
    for tail in tails.values():
        for note in tail.notes:
            run.ctx.log(f"train[options]: high level: {note}")
        for key, seconds in tail.wall.items():
            run.wall[key] = run.wall.get(key, 0.0) + seconds
        if tail.video is not None:
            results.videos[tail.controller] = Path(tail.video)
    learned = tails.get("learned")
    if learned is not None:
        results.learned = learned.evaluation
        results.high_level_curve, results.high_level_steps = learned.curve, learned.env_steps
        results.high_level_policy = None if learned.policy is None else Path(learned.policy)

    budget = run.option_steps + run.chain_steps + results.high_level_steps
    if cfg.baseline.enabled and budget > 0:
        t = time.perf_counter()
        baseline = _train_baseline(run, budget)
        results.ppo_curve, results.ppo_policy = baseline.curve, baseline.policy_path
        controller = PolicyController(baseline.model)
        results.ppo = evaluate_controller(
            run.env_config,
            run.plan.task_start,
            controller,
            cfg.evaluation.model_copy(update={"video": False}),
            run.seeds.task_evaluation(),
        )
        run.wall["ppo"] = time.perf_counter() - t
        if cfg.evaluation.video:
            t = time.perf_counter()
            results.videos["ppo"] = film_controller(
                run.env_config,
                run.plan.task_start,
                controller,
                cfg.evaluation,
                best_episode(results.ppo["episodes"])["seed"],
                run.out_dir / "best_episode_ppo.mp4",
            )
            run.wall["video"] = run.wall.get("video", 0.0) + time.perf_counter() - t

    # the stage's best_episode: the better hierarchical controller's film
    filmed = [name for name in ("chain", "learned") if name in results.videos]
    if filmed:
        evaluations = {"chain": results.chain, "learned": results.learned}
        name = max(filmed, key=lambda c: _episode_key(best_episode(evaluations[c]["episodes"])))
        results.best_episode_video = results.videos[name]
        results.best_controller = name
    return results
