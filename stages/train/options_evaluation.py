"""Evaluating what the ``options`` backend trained, on the whole task.

Owns: the library of trained options, the fixed chain's full-task evaluation, training and
evaluating the learned high level (a semi-MDP over the options), the flat PPO baseline on
the same env-step budget, and filming each controller's best episode. Every controller is
evaluated on the same seeded episodes from the reference demo's first state.

The work after training runs on the manifest's runner in two rounds, so that two workers
share it instead of one working while the other waits:

1. the chain's part (evaluation, film) beside the learned high level's training (warm
   start, fine-tuning), as two :class:`TailJob` items;
2. when the high level's selection is due, the fine-tuned and the cloned policy judged on
   the selection episodes and evaluated, one :class:`CandidateJob` each, side by side.

A learned controller whose best episode is the chain's (same seed, same options, same steps)
gets a copy of the chain's film: the seeded reset and the deterministic policies make it the
same episode, so filming it again would render the same frames. The flat baseline trains
afterwards in the main process, on the env-step budget the hierarchy used, high level
included.
"""

from __future__ import annotations

import shutil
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
    # when the selection is due: label ("fine-tuned", "cloned") -> that policy's saved file
    candidates: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    wall: dict[str, float] = field(default_factory=dict)


@dataclass
class CandidateJob:
    """One of the learned high level's two policies, to judge and evaluate on a worker."""

    tail: TailJob
    label: str  # "fine-tuned" or "cloned"
    policy: str  # its saved MaskablePPO
    chain_best: dict[str, Any]  # the chain's best episode: filmed already


@dataclass
class CandidateResult:
    """A :class:`CandidateJob`'s selection score, evaluation and, when needed, film."""

    label: str
    score: tuple[float, float]  # (goal rate, mean return) on the selection episodes
    selection_steps: int  # env steps of those episodes: part of the training budget
    evaluation: dict[str, Any]
    video: str | None = None  # None: its best episode is the chain's (or no video)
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
        after_last=hl.after_last,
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
        after_last=hl.after_last,  # it trains and is selected as it will be deployed
        hold_after=hierarchy.hold,
    )


def _evaluate(job: TailJob, cfg: OptionsTrainConfig, controller: Any) -> dict[str, Any]:
    evaluation = cfg.evaluation.model_copy(update={"video": False})  # filmed separately
    return evaluate_controller(
        job.env_config, job.task_start, controller, evaluation, job.seeds.task_evaluation()
    )


def same_episode(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two evaluated episodes are one and the same: same seed, steps, return and
    end position, and the same options for the same number of steps."""

    def path(e: dict[str, Any]) -> list[tuple[Any, ...]]:
        return [(link["option"], link["steps"], link["reached"]) for link in e["links"]]

    keys = ("seed", "steps", "return", "end_x", "end_y", "reason")
    return all(a[k] == b[k] for k in keys) and path(a) == path(b)


def _film(job: TailJob, cfg: OptionsTrainConfig, controller: Any, seed: int, name: str) -> str:
    """The episode ``seed`` re-run with rendering (the seeded reset and the deterministic
    policies make it the evaluated episode) by a fresh ``controller``."""
    return str(
        film_controller(
            job.env_config,
            job.task_start,
            controller,
            cfg.evaluation,
            seed,
            Path(job.out_dir) / f"best_episode_{name}.mp4",
        )
    )


def run_tail_job(job: TailJob) -> TailResult:
    """The chain's evaluation and its best episode filmed, or the learned high level's
    training (:func:`stages.train.high_level_imitation.fit_high_level`).

    Top level, so that any worker of the manifest's runner can run it. When the high level's
    selection is due, the learned job saves both policies (``result.candidates``) for
    :func:`run_candidate_job`; otherwise it evaluates and films the one it trained.
    """
    from stages.train.high_level_imitation import fit_high_level

    cfg = OptionsTrainConfig.model_validate(job.config)
    hierarchy = _hierarchy(job, cfg)
    # one torch thread and seeded global RNGs, as every worker of this backend (after the
    # policies are loaded: SB3's load reseeds the global RNGs, a cached policy does not);
    # the high level's own randomness is seeded by its named streams
    _seed(job)
    result = TailResult(job.controller, {})
    t = time.perf_counter()
    if job.controller == "chain":
        make_controller: Callable[[], Any] = partial(_chain_controller, cfg, hierarchy)
        result.evaluation = _evaluate(job, cfg, make_controller())
        result.wall["chain_eval"] = time.perf_counter() - t
        _film_best(job, cfg, make_controller, "chain", result)
        return result

    fit = fit_high_level(
        cfg.high_level,
        job.seeds,
        lambda env_seed: _semi_mdp(job, cfg, hierarchy, env_seed),
        str(Path(job.out_dir) / "tensorboard"),  # beside the options' runs
        select=False,
    )
    result.curve, result.env_steps, result.notes = fit.curve, fit.env_steps, fit.notes
    policy = Path(job.out_dir) / "high_level.zip"
    if fit.cloned is not None:  # the selection is due: both policies go to round two
        tuned = Path(job.out_dir) / "high_level_fine_tuned.zip"
        fit.model.save(str(tuned))
        fit.model.policy.load_state_dict(fit.cloned)
        cloned = Path(job.out_dir) / "high_level_cloned.zip"
        fit.model.save(str(cloned))
        result.candidates = {"fine-tuned": str(tuned), "cloned": str(cloned)}
        result.wall["high_level"] = time.perf_counter() - t
        return result
    fit.model.save(str(policy))
    result.policy = str(policy)
    make_controller = partial(_learned_controller, cfg, hierarchy, fit.model)
    result.evaluation = _evaluate(job, cfg, make_controller())
    result.wall["high_level"] = time.perf_counter() - t
    _film_best(job, cfg, make_controller, "learned", result)
    return result


def _film_best(
    job: TailJob,
    cfg: OptionsTrainConfig,
    make_controller: Callable[[], Any],
    name: str,
    result: TailResult,
) -> None:
    """``result``'s best evaluated episode filmed by a fresh controller, if the config films."""
    if not cfg.evaluation.video:
        return
    t = time.perf_counter()
    seed = best_episode(result.evaluation["episodes"])["seed"]
    result.video = _film(job, cfg, make_controller(), seed, name)
    result.wall["video"] = time.perf_counter() - t


def run_candidate_job(job: CandidateJob) -> CandidateResult:
    """One of the high level's two policies: its score on the selection episodes (what
    :func:`~stages.train.high_level_imitation.fit_high_level` judges them by), its evaluation
    on the task's episodes, and its best episode filmed unless that is the chain's.

    The evaluation of the policy the selection drops is discarded; the choice rests on the
    selection episodes alone.
    """
    from sb3_contrib import MaskablePPO

    from stages.train.high_level_imitation import semi_mdp_score

    tail = job.tail
    cfg = OptionsTrainConfig.model_validate(tail.config)
    hierarchy = _hierarchy(tail, cfg)
    model = MaskablePPO.load(job.policy, device="cpu")
    _seed(tail)  # after the loads, as in run_tail_job
    t = time.perf_counter()
    judge = _semi_mdp(tail, cfg, hierarchy, tail.seeds.high_level_selection_env())
    score = semi_mdp_score(
        judge, model, tail.seeds.high_level_selection(cfg.high_level.selection_episodes)
    )
    make_controller = partial(_learned_controller, cfg, hierarchy, model)
    evaluation = _evaluate(tail, cfg, make_controller())
    result = CandidateResult(job.label, score, judge.env_steps, evaluation)
    result.wall["high_level"] = time.perf_counter() - t
    best = best_episode(evaluation["episodes"])
    if cfg.evaluation.video and not same_episode(best, job.chain_best):
        t = time.perf_counter()
        name = "learned" if job.label == "fine-tuned" else "learned_cloned"
        result.video = _film(tail, cfg, make_controller(), best["seed"], name)
        result.wall["video"] = time.perf_counter() - t
    return result


def _seed(job: TailJob) -> None:
    from stages.train.sb3_utils import seed_worker

    seed_worker(job.seeds.high_level_training())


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


def _select_high_level(
    run: OptionsRun, job: TailJob, learned: TailResult, results: ControllerResults
) -> None:
    """Round two: the fine-tuned and the cloned policy judged and evaluated side by side;
    the kept one becomes ``high_level.zip`` and the learned controller's results.

    Updates ``learned`` in place (its notes, training env steps, policy, wall times) as if
    :func:`~stages.train.high_level_imitation.fit_high_level` had selected.
    """
    from stages.train.high_level_imitation import kept_policy, selection_note

    chain_best = best_episode(results.chain["episodes"])
    candidates = [
        CandidateJob(job, label, path, chain_best) for label, path in learned.candidates.items()
    ]
    judged = {r.label: r for r in run.ctx.map(run_candidate_job, candidates)}
    tuned, cloned = judged["fine-tuned"], judged["cloned"]
    kept = judged[kept_policy(tuned.score, cloned.score)]
    episodes = run.config.high_level.selection_episodes
    learned.notes.append(selection_note(kept.label, episodes, tuned.score, cloned.score))
    learned.env_steps += tuned.selection_steps + cloned.selection_steps
    policy = Path(job.out_dir) / "high_level.zip"
    shutil.copyfile(learned.candidates[kept.label], policy)
    learned.policy = str(policy)
    for r in judged.values():
        for key, seconds in r.wall.items():
            learned.wall[key] = learned.wall.get(key, 0.0) + seconds
    results.learned = kept.evaluation
    if not run.config.evaluation.video:
        return
    film = Path(job.out_dir) / "best_episode_learned.mp4"
    for dropped in judged.values():
        if dropped is not kept and dropped.video is not None:
            Path(dropped.video).unlink(missing_ok=True)
    if kept.video is None:  # its best episode is the chain's: the same frames
        shutil.copyfile(results.videos["chain"], film)
        learned.notes.append("its best episode is the chain's: the chain's film, copied")
    elif Path(kept.video) != film:
        shutil.move(kept.video, film)
    results.videos["learned"] = film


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
    results = ControllerResults(chain=tails["chain"].evaluation, entries=jobs[0].entries)
    if tails["chain"].video is not None:
        results.videos["chain"] = Path(tails["chain"].video)
    learned = tails.get("learned")
    if learned is not None and learned.candidates:
        _select_high_level(run, jobs[1], learned, results)
    elif learned is not None:
        results.learned = learned.evaluation
        if learned.video is not None:
            results.videos["learned"] = Path(learned.video)
    run.wall["evaluation"] = time.perf_counter() - t
    for tail in tails.values():
        for note in tail.notes:
            run.ctx.log(f"train[options]: high level: {note}")
        for key, seconds in tail.wall.items():
            run.wall[key] = run.wall.get(key, 0.0) + seconds
    if learned is not None:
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
