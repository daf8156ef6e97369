"""Benchmark: high-level controllers over the same trained options, per training seed.

Takes finished ``options`` runs (the child manifests of an ``arter sweep`` over training
seeds), loads each run's saved options (as ``arter evaluate`` does, nothing is retrained
below the high level) and compares, on the same fresh evaluation episodes under the
manifest's pinned protocol:

- ``chain``: the fixed chain (the tree's order), as the train stage evaluates it;
- ``chain_retry``: the chain that reruns an option once when it missed its termination;
- ``chain_retry_travel``: the same, only when the missed gates include the drive's travel
  (``base_x``): a drive that stopped short runs on, an arm pose a little off goes on;
- ``chain_stall5`` / ``chain_stall10``: the chain that ends an option early once it has come
  no closer to its unreached gates for 5 / 10 steps (1 / 2 s);
- ``chain_limit0.75`` / ``chain_limit1.5``: the chain with every option's step limit scaled
  (at evaluation only; the options were trained with their own limits);
- ``learned_scratch``: the learned high level as trained before the warm start existed
  (MaskablePPO from a uniform policy, 256 decisions, masks);
- ``learned_clone``: the warm start alone: the demo order cloned (16 episodes), no masks;
- ``learned_tuned``: the warm start, then the manifest's PPO decisions, then the better of
  the two on 8 selection episodes, no masks, deciding until its decision limit after the
  last option too (``high_level.after_last: decide``, the train stage's way from the warm
  start until session 17);
- ``learned_tuned_masked``: the same with the start-state masks;
- ``learned_tuned_stop`` / ``learned_tuned_hold``: the same, trained, selected and deployed
  with a sequence that ends, as the chain's does, once the tree's last option has
  reached its termination (``after_last: stop``), or that holds still there as the chain
  does and decides on only if the episode outlasts the hold (``after_last: hold``, the
  default); their semi-MDP holds as their controller does (since session 18);
- ``learned_clone_hold``: the warm start alone (no PPO decisions), trained and deployed with
  ``after_last: hold``: what the hold-trained policy is before fine-tuning;
- ``learned_dagger_hold``: ``learned_tuned_hold`` with a DAgger round
  (``high_level.imitation_rounds: 2``): the demo order acts in 8 of the 16 warm-start
  episodes, the clone (sampling) in the other 8, and every state either visits is labelled
  with the demo order's choice;
- ``learned_dagger_noise_hold`` / ``learned_dagger_noise_clone_hold``: the same with the
  clone straying in one decision of ten to an option near the demo order's choice
  (``high_level.imitation_noise: 0.1``), after PPO fine-tuning / before it;
- ``learned_synthetic_hold`` / ``learned_synthetic_clone_hold``: ``learned_tuned_hold`` /
  ``learned_clone_hold`` cloned with half of each minibatch synthetic decisions (a random
  decision's observation, a random last option, the demo order's choice after it;
  ``high_level.imitation_synthetic: 0.5``): the demo order's choice depends on the last
  option alone, and the clone learns that for every option (0.5 is the default since
  session 19, so these are ``learned_tuned_hold`` / ``learned_clone_hold`` on a manifest
  that does not set it);
- ``learned_episodes_only_hold``: ``learned_tuned_hold`` cloned on the teacher's episodes
  alone (``high_level.imitation_synthetic: 0``, the way until session 19);
- ``learned_hold_decide_trained``: the ``hold`` controller on ``learned_tuned``'s policy,
  trained and selected in the semi-MDP that decides on after the last option (how the
  train stage trained the ``hold`` default in session 17);
- ``chain_recovery`` / ``learned_recovery`` / ``learned_recovery_hold``: the chain /
  ``learned_tuned`` / ``learned_tuned_hold`` with the recovery learned from replayed training
  episodes (:mod:`stages.train.high_level_recovery`:
  ``--recovery-episodes`` chain episodes on the run's own ``high_level_recovery`` seeds, at
  most ``--recovery-replays`` replays), trained once per run and shared by both.

Every training seed comes from the run's own train-stage seed through the same named
streams the train stage uses; the evaluation seeds (``--seed-offset``) are checked against
the seeds the run recorded as its own. One rate per run and controller, then the mean
with its 95 % bootstrap interval over runs (``pipeline.compare.statistics``).

    python -m benchmarks.high_level_variants DIR_OR_MANIFESTS... [--episodes 40]
        [--seed-offset 9000] [--variants chain learned_clone ...] [--json]
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from benchmarks.saved_runs import (
    load_saved_run,
    manifests_named,
    over_runs,
    print_over_runs,
    replay_arguments,
)

VARIANTS = (
    "chain",
    "chain_retry",
    "chain_retry_travel",
    "chain_stall5",
    "chain_stall10",
    "chain_limit0.75",
    "chain_limit1.5",
    "learned_scratch",
    "learned_clone",
    "learned_tuned",
    "learned_tuned_masked",
    "learned_tuned_stop",
    "learned_tuned_hold",
    "learned_hold_decide_trained",
    "learned_clone_hold",
    "learned_dagger_hold",
    "learned_dagger_noise_hold",
    "learned_dagger_noise_clone_hold",
    "learned_synthetic_hold",
    "learned_synthetic_clone_hold",
    "learned_episodes_only_hold",
    "chain_recovery",
    "learned_recovery",
    "learned_recovery_hold",
)


#: The learned variants without masks by what happens after the tree's last option reached
#: its termination (``high_level.after_last``): (in the semi-MDP it trains and is selected
#: in, in its controller). Variants with the same training rule share one policy per run.
AFTER_LAST_OF = {
    "learned_tuned": ("decide", "decide"),
    "learned_tuned_stop": ("stop", "stop"),
    "learned_tuned_hold": ("hold", "hold"),
    "learned_hold_decide_trained": ("decide", "hold"),
    "learned_clone_hold": ("hold", "hold"),
    "learned_dagger_hold": ("hold", "hold"),
    "learned_dagger_noise_hold": ("hold", "hold"),
    "learned_dagger_noise_clone_hold": ("hold", "hold"),
    "learned_synthetic_hold": ("hold", "hold"),
    "learned_synthetic_clone_hold": ("hold", "hold"),
    "learned_episodes_only_hold": ("hold", "hold"),
    "learned_recovery": ("decide", "decide"),
    "learned_recovery_hold": ("hold", "hold"),
}


#: What else a variant of :data:`AFTER_LAST_OF` changes in the high level's settings: the
#: clones train no PPO decisions, the DAgger variants split the 16 warm-start episodes into
#: the demo order's 8 and the clone's own 8, relabelled (``imitation_rounds``), the noisy
#: ones straying from the clone's choice in one decision of ten (``imitation_noise``); the
#: synthetic variants clone half of each minibatch on synthetic decisions
#: (``imitation_synthetic``).
_SETTINGS_OF: dict[str, dict[str, Any]] = {
    "learned_clone_hold": {"decisions": 0},
    "learned_dagger_hold": {"imitation_rounds": 2},
    "learned_dagger_noise_hold": {"imitation_rounds": 2, "imitation_noise": 0.1},
    "learned_dagger_noise_clone_hold": {
        "imitation_rounds": 2,
        "imitation_noise": 0.1,
        "decisions": 0,
    },
    "learned_synthetic_hold": {"imitation_synthetic": 0.5},
    "learned_synthetic_clone_hold": {"imitation_synthetic": 0.5, "decisions": 0},
    "learned_episodes_only_hold": {"imitation_synthetic": 0.0},
}


def _high_level_settings(variant: str, base: Any) -> Any:
    """The high level's settings a variant trains with (``after_last``: its semi-MDP's; the
    variants not in :data:`AFTER_LAST_OF` train and decide as before the rule existed)."""
    if variant in AFTER_LAST_OF:
        update: dict[str, Any] = {"masking": False, "after_last": AFTER_LAST_OF[variant][0]}
        update.update(_SETTINGS_OF.get(variant, {}))
        return base.model_copy(update=update)
    base = base.model_copy(update={"after_last": "decide"})
    if variant == "learned_scratch":
        return base.model_copy(update={"imitation_episodes": 0, "selection_episodes": 0})
    if variant == "learned_clone":
        return base.model_copy(update={"decisions": 0, "masking": False})
    return base.model_copy(update={"masking": True})


def _train_learned(variant: str, run: dict[str, Any], hold: int) -> tuple[Any, Any, dict[str, Any]]:
    """The variant's high-level model, its settings, and what training it cost."""
    from stages.train.high_level import SemiMdpEnv
    from stages.train.high_level_imitation import fit_high_level
    from stages.train.option_env import StartStateEnv

    hl = _high_level_settings(variant, run["config"].high_level)
    noise = run["start_noise"]

    def semi(seed: int) -> SemiMdpEnv:
        task = StartStateEnv(run["env_config"], run["task_start"], noise, noise, seed=seed)
        return SemiMdpEnv(
            task,
            run["library"],
            run["max_decisions"],
            hl.masking,
            hl.mask_ratio,
            run["max_steps"],
            after_last=hl.after_last,
            hold_after=hold,
        )

    fit = fit_high_level(hl, run["seeds"], semi)
    return fit.model, hl, {"env_steps": fit.env_steps, "kept": fit.kept, "notes": fit.notes}


def _learn_recovery(run: dict[str, Any], hold: int, recovery: tuple[int, int]) -> Any:
    """The run's recovery table, learned on its own ``high_level_recovery`` seeds."""
    from stages.train.config import EvaluationConfig
    from stages.train.evaluation import evaluate_controller
    from stages.train.high_level_recovery import learn_recovery

    episodes, replays = recovery
    seeds = run["seeds"].high_level_recovery(episodes)
    if set(seeds) & set(run["evaluation_seeds"]):
        raise SystemExit("the recovery's training seeds overlap the evaluation episodes")

    def run_episodes(controller: Any, chosen: Any) -> list[dict[str, Any]]:
        settings = EvaluationConfig(
            episodes=len(chosen),
            start_noise=run["start_noise"],
            max_steps=run["max_steps"],
            video=False,
        )
        out = evaluate_controller(
            run["env_config"], run["task_start"], controller, settings, list(chosen), None
        )
        return list(out["episodes"])

    return learn_recovery(run["library"], hold, run_episodes, seeds, replays)


def evaluate_run(
    manifest: Path,
    variants: list[str],
    episodes: int,
    offset: int,
    recovery: tuple[int, int] = (24, 48),
) -> dict[str, Any]:
    from env.config import EnvConfig
    from stages.train.config import EvaluationConfig
    from stages.train.evaluation import evaluate_controller
    from stages.train.high_level import LearnedController
    from stages.train.high_level_recovery import RecoveringChain, RecoveringLearned

    saved = load_saved_run(manifest, episodes, offset)
    config, protocol, library, hold = saved.config, saved.protocol, saved.library, saved.hold
    env_config, start, settings = saved.env_config, saved.task_start, saved.settings
    env_cfg = EnvConfig.model_validate(env_config)
    run = {
        "config": config,
        "seeds": saved.seeds,
        "env_config": env_config,
        "task_start": start,
        "library": library,
        "start_noise": protocol.start_noise,
        "max_decisions": config.high_level.max_decisions or 2 * len(library),
        "max_steps": protocol.max_steps or env_cfg.max_steps,
        "evaluation_seeds": list(settings.seeds),
    }
    evaluation = EvaluationConfig(
        episodes=episodes,
        start_noise=protocol.start_noise,
        max_steps=protocol.max_steps,
        video=False,
    )
    out: dict[str, Any] = {"manifest": str(manifest), "options": len(library), "variants": {}}
    table = None
    trained: dict[str, tuple[Any, Any, dict[str, Any]]] = {}  # by settings: one training
    for variant in variants:
        started = time.perf_counter()
        info: dict[str, Any] = {}
        if "_recovery" in variant and table is None:
            table = _learn_recovery(run, hold, recovery)
            out["recovery"] = table.as_dict()
            out["recovery_seconds"] = round(time.perf_counter() - started, 1)
        if variant == "chain_recovery":
            controller: Any = RecoveringChain(library, hold, table)
        elif variant.startswith("chain"):
            controller = _chain_variant(variant, library, hold)
        else:
            key = _high_level_settings(variant, config.high_level).model_dump_json()
            if key not in trained:
                trained[key] = _train_learned(variant, run, hold)
            model, hl, info = trained[key]
            args = (library, model, hl.masking, hl.mask_ratio, run["max_decisions"], hold)
            after = AFTER_LAST_OF[variant][1] if variant in AFTER_LAST_OF else hl.after_last
            if "_recovery" in variant:
                controller = RecoveringLearned(*args, table=table, after_last=after)
            else:
                controller = LearnedController(*args, after_last=after)
        result = evaluate_controller(
            env_config, start, controller, evaluation, settings.seeds, None
        )
        summary = result["summary"]
        episodes_out = result["episodes"]
        out["variants"][variant] = {
            "goal": summary["success_rate"],
            "crossed": summary["crossed_rate"],
            "falls": summary["fall_rate"],
            "missed_episode_rate": summary["missed_episode_rate"],
            "goal_rate_after_miss": summary["goal_rate_after_miss"],
            "failures": _failures(episodes_out),
            "links": summary.get("links", {}),
            "seconds": round(time.perf_counter() - started, 1),
            **info,
        }
    return out


def _chain_variant(variant: str, library: Any, hold: int) -> Any:
    """The chain controller a ``chain*`` variant names."""
    import copy
    import dataclasses

    from stages.train.high_level import ChainController

    if variant.startswith("chain_stall"):
        stalling = copy.copy(library)
        stalling.stall_patience = int(variant.removeprefix("chain_stall"))
        return ChainController(stalling, hold)
    if variant.startswith("chain_limit"):
        factor = float(variant.removeprefix("chain_limit"))
        scaled = copy.copy(library)
        scaled.entries = [
            dataclasses.replace(e, step_limit=max(1, round(factor * e.step_limit)))
            for e in library.entries
        ]
        return ChainController(scaled, hold)
    if variant == "chain_retry_travel":
        return ChainController(library, hold, retries=1, retry_features=["base_x"])
    return ChainController(library, hold, retries=int(variant == "chain_retry"))


def _failures(episodes: list[dict[str, Any]]) -> dict[str, int]:
    """Failed episodes by "option that ran last: why the episode ended", most first
    (:func:`stages.train.evaluation.failures_by_last_option`, flattened)."""
    from stages.train.evaluation import failures_by_last_option

    out = {
        f"{option}: {reason}": n
        for option, by_reason in failures_by_last_option(episodes).items()
        for reason, n in by_reason.items()
    }
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def main() -> None:
    parser = replay_arguments(__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    parser.add_argument("--recovery-episodes", type=int, default=24)
    parser.add_argument("--recovery-replays", type=int, default=48)
    args = parser.parse_args()
    recovery = (args.recovery_episodes, args.recovery_replays)
    runs = []
    for manifest in manifests_named(args.paths):
        run = evaluate_run(manifest, args.variants, args.episodes, args.seed_offset, recovery)
        runs.append(run)
        if not args.json:
            cells = ", ".join(
                f"{v} {r['goal']:.3f} (after a miss {r['goal_rate_after_miss'] or 0:.3f})"
                for v, r in run["variants"].items()
            )
            print(f"{manifest.name}: goal {cells}", flush=True)
            if "recovery" in run:
                choices = run["recovery"]["choices"]
                print(f"  recovery: {choices or 'none'} ({run['recovery']['env_steps']} env "
                      f"steps, {run['recovery']['replays']} replays)", flush=True)  # fmt: skip
    summary = over_runs(
        {
            f"{variant}.{key}": [r["variants"][variant][key] for r in runs]
            for variant in args.variants
            for key in ("goal", "goal_rate_after_miss", "crossed", "falls")
            if all(r["variants"][variant][key] is not None for r in runs)
        }
    )
    if args.json:
        out = {"episodes": args.episodes, "seed_offset": args.seed_offset, "runs": runs}
        print(json.dumps({**out, "summary": summary}))
        return
    heading = f"{len(runs)} runs, {args.episodes} episodes each from seed {args.seed_offset}"
    print_over_runs(summary, heading)


if __name__ == "__main__":
    main()
