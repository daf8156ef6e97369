"""Evaluating what the ``options`` backend trained, on the whole task.

Owns: the library of trained options, the fixed chain's full-task evaluation, training and
evaluating the learned high level (a semi-MDP over the options), the flat PPO baseline on
the same env-step budget, and filming each controller's best episode. Every controller is
evaluated on the same seeded episodes from the reference demo's first state.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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
class _Hierarchy:
    """The trained options as controllers need them."""

    library: Any  # stages.train.high_level.OptionLibrary
    hold: int  # steps to stand still after the last option
    max_steps: int
    max_decisions: int


def _hierarchy(run: OptionsRun) -> _Hierarchy:
    from env.config import EnvConfig
    from env.features import feature_names
    from stages.train.high_level import OptionLibrary, hold_after_steps

    env_config = run.env_config
    entries = option_entries(run.plan, env_config)
    env_cfg = EnvConfig.model_validate(env_config)
    library = OptionLibrary(entries, env_config, feature_names(env_cfg), run.config.stall_patience)
    hold = hold_after_steps(env_cfg)
    max_steps = run.config.evaluation.max_steps or env_cfg.max_steps
    max_decisions = run.config.high_level.max_decisions or 2 * len(run.plan.options)
    return _Hierarchy(library, hold, max_steps, max_decisions)


def _evaluate(run: OptionsRun, controller: Any, seeds: list[int], video: Path | None = None):
    evaluation = run.config.evaluation
    if video is None:
        evaluation = evaluation.model_copy(update={"video": False})
    return evaluate_controller(
        run.env_config, run.plan.task_start, controller, evaluation, seeds, video
    )


def _learned_controller(run: OptionsRun, hierarchy: _Hierarchy, model: Any) -> Any:
    from stages.train.high_level import LearnedController

    hl = run.config.high_level
    return LearnedController(
        hierarchy.library,
        model,
        hl.masking,
        hl.mask_ratio,
        hierarchy.max_decisions,
        hierarchy.hold,
    )


def _semi_mdp(run: OptionsRun, hierarchy: _Hierarchy, env_seed: int) -> Any:
    from stages.train.high_level import SemiMdpEnv
    from stages.train.option_env import StartStateEnv

    hl, noise = run.config.high_level, run.config.evaluation.start_noise
    task_env = StartStateEnv(run.env_config, run.plan.task_start, noise, noise, seed=env_seed)
    return SemiMdpEnv(
        task_env,
        hierarchy.library,
        hierarchy.max_decisions,
        hl.masking,
        hl.mask_ratio,
        hierarchy.max_steps,
    )


def _train_high_level(run: OptionsRun, hierarchy: _Hierarchy) -> tuple[Any, list, int]:
    """The warm-started, fine-tuned and selected high level (stages.train.high_level_imitation);
    returns (model, curve rows, env steps it used)."""
    from stages.train.high_level_imitation import fit_high_level

    fit = fit_high_level(
        run.config.high_level,
        run.seeds,
        lambda env_seed: _semi_mdp(run, hierarchy, env_seed),
        str(run.out_dir / "tensorboard"),  # beside the options' runs
    )
    for note in fit.notes:
        run.ctx.log(f"train[options]: high level: {note}")
    return fit.model, fit.curve, fit.env_steps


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
    """The chain, the learned high level and the flat baseline on the task; the best film."""
    from stages.train.evaluation import PolicyController
    from stages.train.high_level import ChainController

    cfg = run.config
    seeds = run.seeds.task_evaluation()
    hierarchy = _hierarchy(run)

    t = time.perf_counter()
    results = ControllerResults(
        chain=_evaluate(
            run, ChainController(hierarchy.library, hierarchy.hold, cfg.chain.retries), seeds
        ),
        entries=hierarchy.library.entries,
    )
    run.wall["chain_eval"] = time.perf_counter() - t

    model = None
    if cfg.high_level.enabled:
        t = time.perf_counter()
        model, results.high_level_curve, results.high_level_steps = _train_high_level(
            run, hierarchy
        )
        results.high_level_policy = run.out_dir / "high_level.zip"
        model.save(str(results.high_level_policy))
        results.learned = _evaluate(run, _learned_controller(run, hierarchy, model), seeds)
        run.wall["high_level"] = time.perf_counter() - t

    budget = run.option_steps + run.chain_steps + results.high_level_steps
    baseline = None
    if cfg.baseline.enabled and budget > 0:
        t = time.perf_counter()
        baseline = _train_baseline(run, budget)
        results.ppo_curve, results.ppo_policy = baseline.curve, baseline.policy_path
        results.ppo = _evaluate(run, PolicyController(baseline.model), seeds)
        run.wall["ppo"] = time.perf_counter() - t

    # Each controller's best episode, re-run with rendering (the seeded reset and the
    # deterministic policies make it the same episode); the best hierarchical one is
    # the stage's best_episode.
    if cfg.evaluation.video:
        t = time.perf_counter()
        candidates = [
            (
                "chain",
                results.chain,
                ChainController(hierarchy.library, hierarchy.hold, cfg.chain.retries),
            )
        ]
        if results.learned is not None:
            candidates.append(
                ("learned", results.learned, _learned_controller(run, hierarchy, model))
            )
        name = max(candidates, key=lambda c: _episode_key(best_episode(c[1]["episodes"])))[0]
        if results.ppo is not None and baseline is not None:
            candidates.append(("ppo", results.ppo, PolicyController(baseline.model)))
        for controller_name, evaluation, controller in candidates:
            seed = best_episode(evaluation["episodes"])["seed"]
            results.videos[controller_name] = film_controller(
                run.env_config,
                run.plan.task_start,
                controller,
                cfg.evaluation,
                seed,
                run.out_dir / f"best_episode_{controller_name}.mp4",
            )
        results.best_episode_video = results.videos[name]
        results.best_controller = name
        run.wall["video"] = time.perf_counter() - t
    return results
