"""Benchmark: would choosing among the chain passes' option sets beat keeping the last one?

Every chain pass fine-tunes all options at once on the states the previous set handed over,
so after a pass the options' predecessors have changed too, and a pass can break the chain
that the one before had working (training seed 2 of the stall sweep: the chain completed 6
of 8 training rollouts before its last pass and 0 of 8 at its start). Each pass keeps its
option policies on disk (``option_<id>_first.zip``, ``option_<id>_chain<k>.zip``), so this
replays, per finished run and nothing retrained:

- every option set the run had: after the first pass, and after each chain pass;
- its completion on the run's own training rollouts: the rollouts of the pass that started
  from that set (``seeds.chain_rollout(k)``, the ones the training recorded in
  ``metrics.chain_passes``, which this reproduces and checks), and for the last set the
  rollouts a further pass would have made (``seeds.chain_rollout(rounds)``);
- its goal rate on the evaluation episodes (``--seed-offset``, never used in training).

The rule "keep the set that completed most training rollouts (the latest on a tie)" uses
training seeds only; its goal rate on the evaluation episodes is then compared with the
last set's, per run, and as means with 95 % bootstrap intervals over runs.

    python -m benchmarks.chain_pass_selection SWEEP_DIR_OR_MANIFESTS... [--episodes 40]
        [--seed-offset 9000] [--workers 2] [--json]
"""

from __future__ import annotations

import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from benchmarks.saved_runs import (
    load_saved_run,
    manifests_named,
    over_runs,
    print_over_runs,
    replay_arguments,
)


def snapshot_paths(options_dir: Path, node_ids: list[str], rounds: int) -> list[list[str]]:
    """Per option set (after the first pass, after chain pass 0, 1, ...): each option's
    policy file. An option a pass did not fine-tune (nothing handed over to it) keeps the
    policy it had."""
    from stages.train.chain_passes import pass_tag
    from stages.train.option_training import safe_name

    tags = [pass_tag(k) for k in range(rounds + 1)]
    sets: list[list[str]] = []
    for i, tag in enumerate(tags):
        current = []
        for j, node_id in enumerate(node_ids):
            path = options_dir / f"{safe_name(node_id)}_{tag}.zip"
            if not path.is_file():
                if i == 0:
                    raise FileNotFoundError(f"{path}: the first pass's policy is missing")
                path = Path(sets[i - 1][j])
            current.append(str(path))
        sets.append(current)
    return sets


def replay_run(manifest: Path, episodes: int, offset: int) -> dict[str, Any]:
    """Completion on training rollouts and goal rate on evaluation episodes, per option set."""
    import copy
    import dataclasses

    from stages.train.chain_passes import ChainRolloutJob, most_completed, pass_tag, roll_out_chain
    from stages.train.config import EvaluationConfig
    from stages.train.evaluation import evaluate_controller
    from stages.train.high_level import ChainController, load_option_policy

    started = time.perf_counter()
    saved = load_saved_run(manifest, episodes, offset)
    config, library, env_config, start = (
        saved.config,
        saved.library,
        saved.env_config,
        saved.task_start,
    )
    rounds = config.chain.rounds
    node_ids = [e.node_id for e in library.entries]
    sets = snapshot_paths(saved.ctx.stage_dir / "options", node_ids, rounds)
    recorded = saved.loaded.manifest.results.train.metrics.get("chain_passes") or []
    noise = config.evaluation.start_noise
    evaluation = EvaluationConfig(
        episodes=episodes,
        start_noise=saved.protocol.start_noise,
        max_steps=saved.protocol.max_steps,
    )
    rows = []
    for k, paths in enumerate(sets):
        entries = [
            dataclasses.replace(e, policy_path=p)
            for e, p in zip(library.entries, paths, strict=True)
        ]
        rollouts = [
            roll_out_chain(
                ChainRolloutJob(
                    seed,
                    env_config,
                    start,
                    noise,
                    noise,
                    entries,
                    stall_patience=config.stall_patience,
                )
            )
            for seed in saved.seeds.chain_rollout(k)
        ]
        completed = sum(r.reason == "goal" for r in rollouts) / len(rollouts)
        snapshot = copy.copy(library)
        snapshot.entries = entries
        snapshot.policies = [load_option_policy(p) for p in paths]
        result = evaluate_controller(
            env_config,
            start,
            ChainController(
                snapshot, saved.hold, config.chain.retries, config.chain.retry_features
            ),
            evaluation.model_copy(update={"video": False}),
            saved.settings.seeds,
        )
        rows.append(
            {
                "set": pass_tag(k),
                "completed": completed,
                "completed_recorded": recorded[k]["completed"] if k < len(recorded) else None,
                "goal": result["summary"]["success_rate"],
                "falls": result["summary"]["fall_rate"],
            }
        )
    best = most_completed([r["completed"] for r in rows])  # the rule chain.keep applies
    return {
        "manifest": str(manifest),
        "sets": rows,
        "selected": rows[best]["set"],
        "goal_last": rows[-1]["goal"],
        "goal_selected": rows[best]["goal"],
        "seconds": round(time.perf_counter() - started, 1),
    }


def main() -> None:
    parser = replay_arguments(__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=1, help="runs replayed at once")
    args = parser.parse_args()
    manifests = manifests_named(args.paths)
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = [pool.submit(replay_run, m, args.episodes, args.seed_offset) for m in manifests]
        runs = []
        for manifest, future in zip(manifests, futures, strict=True):
            run = future.result()
            runs.append(run)
            if not args.json:
                cells = ", ".join(
                    f"{r['set']} {r['completed']:.2f}/{r['goal']:.3f}" for r in run["sets"]
                )
                print(
                    f"{manifest.name}: completed/goal {cells}; selected {run['selected']}",
                    flush=True,
                )
    summary = over_runs({key: [r[key] for r in runs] for key in ("goal_last", "goal_selected")})
    mismatched = [
        (r["manifest"], s["set"])
        for r in runs
        for s in r["sets"]
        if s["completed_recorded"] is not None and s["completed_recorded"] != s["completed"]
    ]
    if args.json:
        print(json.dumps({"runs": runs, "summary": summary, "mismatched": mismatched}))
        return
    print_over_runs(summary, f"{len(runs)} runs", width=14)
    if mismatched:
        print(f"training rollouts not reproduced: {mismatched}")


if __name__ == "__main__":
    main()
