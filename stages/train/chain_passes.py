"""Chain passes: robustness along the chain of options.

Owns: one seeded rollout of the trained chain from the task start (:func:`roll_out_chain`,
top level so any worker runs it: the states each option really handed over to the next),
the per-link reach rates of a pass, :func:`run_chain_passes`: roll out, pool the states
each link handed over into the next option's start states, fine-tune those options from
the mixed pool, repeat for ``chain.rounds`` passes; and, with ``chain.keep:
most_completed``, which pass's option set the run keeps (:func:`keep_most_completed`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from stages.train.option_plan import OptionPlan, OptionsRun, option_entry
from stages.train.option_progress import OptionProgress
from stages.train.option_training import OptionJob, train_option
from stages.train.options_resume import ResumeState, restore


@dataclass
class ChainRolloutJob:
    """One chain rollout, as plain (picklable) data."""

    seed: int
    env_config: dict[str, Any]
    start_states: np.ndarray
    position_noise: float
    velocity_noise: float
    entries: list[Any]  # stages.train.high_level.OptionEntry, in chain order
    env_factory: str | None = None
    stall_patience: int = 0  # OptionsTrainConfig.stall_patience


@dataclass
class ChainRollout:
    """What one rollout saw: each link, the state each option handed over, how it ended."""

    seed: int
    links: list[dict[str, Any]]  # per started option: option, index, reached, steps
    # option index -> (the full MuJoCo state it ended in, whether it reached its termination)
    end_states: dict[int, tuple[np.ndarray, bool]] = field(default_factory=dict)
    steps: int = 0
    reason: str | None = None  # the env's termination reason, if it ended the episode


def roll_out_chain(job: ChainRolloutJob) -> ChainRollout:
    """One seeded chain rollout from the task start; the states each option really ended in.

    The state each link handed over to the next option is kept with whether the link
    reached its termination or ran out of steps (the chain goes on from either, so the next
    option must cope with both); links ended by the env (fall, collision) hand over nothing.
    """
    from stages.train.high_level import ChainController, OptionLibrary
    from stages.train.option_env import StartStateEnv, termination_reason
    from stages.train.sb3_utils import seed_worker

    task_env = StartStateEnv(
        job.env_config, job.start_states, job.position_noise, job.velocity_noise, job.env_factory
    )
    library = OptionLibrary(
        job.entries, job.env_config, task_env.base.feature_names, job.stall_patience
    )
    # seeded after the policies are loaded: SB3's load reseeds the global RNGs, and a worker
    # that has them cached (load_option_policy) does not load them again
    seed_worker(job.seed)
    controller = ChainController(library)
    obs, _ = task_env.reset(seed=job.seed)
    controller.reset(task_env)
    rollout = ChainRollout(job.seed, controller.links)
    seen_links = 0
    while True:
        action = controller.act(obs, task_env)
        for link in controller.links[seen_links:]:
            rollout.end_states[link["index"]] = (
                np.asarray(task_env.base.get_state(), dtype=np.float64),
                bool(link["reached"]),
            )
        seen_links = len(controller.links)
        if action is None:
            break
        obs, _, terminated, truncated, info = task_env.step(action)
        rollout.steps += 1
        if terminated or truncated:
            rollout.reason = termination_reason(info)
            controller.end(rollout.reason)
            break
    task_env.close()
    rollout.links = controller.links
    return rollout


def link_rates(rollouts: list[ChainRollout], ids: list[str]) -> dict[str, dict[str, float]]:
    """Per option: how many rollouts started it, and the share of those that reached its end."""
    out = {}
    for node_id in ids:
        reached = [
            link["reached"] for x in rollouts for link in x.links if link["option"] == node_id
        ]
        out[node_id] = {
            "started": len(reached),
            "reached": float(np.mean(reached)) if reached else 0.0,
        }
    return out


def _rollout_job(run: OptionsRun, seed: int) -> ChainRolloutJob:
    # a chain rollout never masks by start distance: no start observations to ship
    entries = [option_entry(p, np.zeros((1, 1), dtype=np.float32)) for p in run.plan.options]
    noise = run.config.evaluation.start_noise
    return ChainRolloutJob(
        seed,
        run.env_config,
        run.plan.task_start,
        noise,
        noise,
        entries,
        stall_patience=run.config.stall_patience,
    )


def _fine_tune_job(
    run: OptionsRun,
    option: OptionPlan,
    rollouts: list[ChainRollout],
    chain_pass: int,
    resume: ResumeState,
) -> OptionJob | None:
    """The next fine-tuning of ``option`` from the states its predecessor handed over, or
    None when there are none to add (or no fine-tuning steps)."""
    cfg = run.config
    handed = [
        x.end_states[option.index - 1] for x in rollouts if (option.index - 1) in x.end_states
    ]
    ends = [state for state, reached in handed if reached or cfg.chain.pool == "all"]
    if not ends or cfg.chain.ppo_steps == 0:
        return None
    pooled = (
        np.stack(ends)
        if option.spec.chain_states is None
        else np.concatenate([option.spec.chain_states, np.stack(ends)])
    )
    option.spec = replace(
        option.spec, chain_states=pooled, demo_fraction=cfg.chain.pool_demo_fraction
    )
    return OptionJob(
        spec=option.spec,
        config=cfg.model_dump(),
        seeds=run.seeds.option_pass(option.index, chain_pass),
        out_dir=str(run.out_dir),
        ppo_steps=cfg.chain.ppo_steps,
        init_policy=option.policy,
        tag=f"chain{chain_pass}",
        steps_before=option.env_steps,
        progress_file=str(resume.result_file(option.node.id, f"chain{chain_pass}")),
    )


def run_chain_passes(run: OptionsRun, resume: ResumeState) -> None:
    """``chain.rounds`` passes of: roll the chain out, pool the handed-over states, fine-tune
    (passes that finished before an interruption are taken from ``resume``)."""
    ctx, plans = run.ctx, run.plan.options
    for chain_pass in range(run.config.chain.rounds):
        t = time.perf_counter()
        jobs = [_rollout_job(run, seed) for seed in run.seeds.chain_rollout(chain_pass)]
        if resume.load_pass(run, chain_pass):
            ctx.log(f"train[options]: resumed: chain pass {chain_pass} was done")
            continue
        rollouts = ctx.map(roll_out_chain, jobs)
        rollout_steps = sum(x.steps for x in rollouts)
        run.chain_steps += rollout_steps
        rates = link_rates(rollouts, [p.node.id for p in plans])
        run.chain_passes.append(
            {
                "pass": chain_pass,
                "links": rates,
                "completed": float(np.mean([x.reason == "goal" for x in rollouts])),
            }
        )
        ctx.log(
            f"train[options]: chain pass {chain_pass}: links reached "
            + ", ".join(f"{k}={v['reached']:.2f}" for k, v in rates.items())
        )
        by_id = {p.node.id: p for p in plans}
        tune = []
        for p in plans[1:]:
            job = _fine_tune_job(run, p, rollouts, chain_pass, resume)
            if job is not None and not restore(p, resume.finished(p.node.id, job.tag)):
                tune.append(job)
        progress = OptionProgress(ctx.log, f"chain pass {chain_pass}", len(tune))
        for result in ctx.map(train_option, tune, on_result=progress):
            by_id[result.node_id].record(result)
        resume.save_pass(run, chain_pass, rollout_steps)
        run.wall[f"chain_pass_{chain_pass}"] = time.perf_counter() - t
    if run.config.chain.keep == "most_completed" and run.config.chain.rounds > 0:
        keep_most_completed(run)


def pass_tag(option_set: int) -> str:
    """The training pass that produced option set ``option_set`` (0: the first pass, k: chain
    pass k - 1): the tag of its results."""
    return "first" if option_set == 0 else f"chain{option_set - 1}"


def most_completed(completed: list[float]) -> int:
    """The option set that completed most training rollouts; the later one on a tie."""
    return max(range(len(completed)), key=lambda k: (completed[k], k))


def keep_most_completed(run: OptionsRun) -> None:
    """Keep the option set whose chain completed the task in most of its training rollouts.

    Set k (0: after the first pass, k: after chain pass k - 1) was rolled out at the start of
    chain pass k (``run.chain_passes[k]``); the last set gets the rollouts a further pass
    would start with (``seeds.chain_rollout(rounds)``, recomputed identically on a resumed
    run). On a tie the later set is kept. Every option then deploys its policy of the kept
    set's pass (an option that pass did not fine-tune keeps the one it had before).
    """
    t = time.perf_counter()
    rounds = run.config.chain.rounds
    jobs = [_rollout_job(run, seed) for seed in run.seeds.chain_rollout(rounds)]
    rollouts = run.ctx.map(roll_out_chain, jobs)
    run.chain_steps += sum(x.steps for x in rollouts)
    final = float(np.mean([x.reason == "goal" for x in rollouts]))
    completed = [float(p["completed"]) for p in run.chain_passes[:rounds]] + [final]
    kept = most_completed(completed)
    tags = {pass_tag(k) for k in range(kept + 1)}
    for p in run.plan.options:
        p.keep_passes(tags)
    run.chain_selection = {"completed": completed, "kept": pass_tag(kept)}
    run.ctx.log(
        "train[options]: kept the option set of pass "
        f"{pass_tag(kept)} (chain completed in training rollouts, per set: "
        + ", ".join(f"{pass_tag(k)} {c:.2f}" for k, c in enumerate(completed))
        + ")"
    )
    run.wall["chain_selection"] = time.perf_counter() - t
