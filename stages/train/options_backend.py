"""The ``options`` train backend: one SB3 PPO option per leaf, trained concurrently.

Owns the order of the steps, each in its own module: plan the options from the reference
demo's tree and the leaves' rewards (:mod:`stages.train.option_plan`), train every option
once (:mod:`stages.train.option_training`), make the chain robust in chain passes
(:mod:`stages.train.chain_passes`), evaluate the chain, the learned high level and the flat
baseline on the task (:mod:`stages.train.options_evaluation`) and write the results
(:mod:`stages.train.options_results`). The steps pass one :class:`OptionsRun` along.

All per-option and per-rollout work goes through ``ctx.map`` with top-level functions and
plain-data jobs, so the manifest's runner (thread, process, dask) spreads it.
"""

from __future__ import annotations

import time
from typing import Any

from stages.base import StageContext, StageOutput
from stages.train.chain_passes import run_chain_passes
from stages.train.config import OptionsTrainConfig
from stages.train.option_plan import OptionsPlan, OptionsRun, plan_options
from stages.train.option_progress import OptionProgress
from stages.train.option_training import OptionJob, train_option
from stages.train.options_evaluation import evaluate_options
from stages.train.options_results import options_output
from stages.train.options_resume import ResumeState, restore
from stages.train.seeds import OptionsSeeds


def train_first_pass(run: OptionsRun, resume: ResumeState) -> None:
    """Every option once: behaviour cloning, then PPO on its leaf's reward (options that
    finished before an interruption are taken from ``resume``)."""
    cfg = run.config
    seeds = {p.node.id: run.seeds.option_pass(p.index) for p in run.plan.options}
    jobs = [
        OptionJob(
            spec=p.spec,
            config=cfg.model_dump(),
            seeds=seeds[p.node.id],
            out_dir=str(run.out_dir),
            ppo_steps=cfg.ppo_steps,
            bc_observations=p.bc_observations,
            bc_actions=p.bc_actions,
            progress_file=str(resume.result_file(p.node.id, "first")),
        )
        for p in run.plan.options
        if not restore(p, resume.finished(p.node.id, "first"))
    ]
    if len(jobs) < len(run.plan.options):
        run.ctx.log(
            f"train[options]: resumed: {len(run.plan.options) - len(jobs)} options of the "
            "first pass were done"
        )
    by_id = {p.node.id: p for p in run.plan.options}
    progress = OptionProgress(run.ctx.log, "first pass", len(jobs))
    for result in run.ctx.map(train_option, jobs, on_result=progress):
        by_id[result.node_id].record(result)
    run.wall["options_first"] = time.perf_counter() - run.started
    run.ctx.log(
        "train[options]: first pass success "
        + ", ".join(f"{p.node.id}={p.history[-1].final.success:.2f}" for p in run.plan.options)
    )


class OptionsBackend:
    """Options per leaf, their chain, a learned high level, and flat PPO on the same budget."""

    name = "options"
    # 2: every demo's aligned spans, noise-aware joint masks; 3: latched terminations,
    # joint masks over every demo's phase, idle joints servoed to the demo's pose
    version = "3"

    def __init__(self, config: OptionsTrainConfig) -> None:
        self.config = config

    def plan(self, ctx: StageContext) -> OptionsPlan:
        """The options this config would train from ``ctx``'s upstream results."""
        return plan_options(ctx, self.config)

    def seeds(self, ctx: StageContext) -> OptionsSeeds:
        cfg = self.config
        return OptionsSeeds(
            stage=ctx.seed,
            option_episodes=cfg.eval_episodes,
            chain_rollouts=cfg.chain.rollouts,
            task_episodes=cfg.evaluation.episodes,
            envs=cfg.n_envs,
            warmup_episodes=cfg.bc.value_warmup_episodes,
        )

    def load_controllers(self, ctx: StageContext, env_config: dict[str, Any]) -> dict[str, Any]:
        """The chain, learned high level and flat baseline a finished run saved."""
        from stages.train.options_saved import load_option_controllers

        return load_option_controllers(ctx, self.config, env_config)

    def run(self, ctx: StageContext) -> StageOutput:
        from stages.train.sb3_utils import seed_worker

        started = time.perf_counter()
        seed_worker(ctx.seed)
        run = OptionsRun(ctx, self.config, self.plan(ctx), self.seeds(ctx), started=started)
        ctx.log(
            f"train[options]: {len(run.plan.options)} options from {run.plan.demo.demo_id} "
            f"({len(run.plan.skipped)} skipped: reward not validated)"
        )
        resume = ResumeState(run)
        train_first_pass(run, resume)
        run_chain_passes(run, resume)
        output = options_output(run, evaluate_options(run))
        resume.clear()
        return output
