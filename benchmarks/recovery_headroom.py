"""Benchmark: how many of the chain's failed episodes one other choice of option would save.

The hierarchy issue asks the learned high level to beat the fixed chain through recovery:
after an option misses its termination, choose better than "the next one in the tree's
order". This measures the room for that on finished ``options`` runs (the child manifests
of an ``arter sweep``), nothing retrained: for every evaluation episode the chain fails,
and for every link of it that missed its termination (ran into its step limit or stalled;
links the env ended are no choice point), the same seeded episode is run again with one
decision changed there, the chain's order going on from the option chosen:

- ``retry``: the option that missed, again, from where it stopped;
- ``back``: the option before it;
- ``skip``: the option after the next one.

An episode counts as *rescued* when some single change reaches the goal. Because the
episodes and the options are deterministic, the replay up to the changed decision is the
evaluated episode itself. The rescued share bounds what one recovery decision per episode
can add to the chain's goal rate (several changes in one episode are not tried).

A changed decision also changes the rest of a contact-rich episode, so some rescues may be
chance rather than a better choice. The control (``--control N``) applies the same changes
to N episodes the chain wins and counts how often they lose them: per change, the rate at
which changes save failed episodes beside the rate at which they break won ones.

    python -m benchmarks.recovery_headroom DIR_OR_MANIFESTS... [--episodes 40]
        [--seed-offset 9000] [--json]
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
from stages.train.evaluation import missed_termination
from stages.train.high_level import ChainController
from stages.train.high_level_recovery import OneChangeChain

CHANGES = ("retry", "back", "skip")


def change_points(episode: dict[str, Any], n_options: int) -> list[tuple[int, str, int]]:
    """(links run so far, change, option to start) for every link of ``episode`` that missed
    its termination, one row per change that names an option of the library."""
    points = []
    for position, link in enumerate(episode["links"]):
        if not missed_termination(link):
            continue
        index = int(link["index"])
        for change, choice in (("retry", index), ("back", index - 1), ("skip", index + 2)):
            if 0 <= choice < n_options:
                points.append((position + 1, change, choice))
    return points


def headroom(manifest: Path, episodes: int, offset: int, control: int = 0) -> dict[str, Any]:
    """The chain's evaluation of one run and, per failed episode, what one change gives."""
    from stages.train.config import EvaluationConfig
    from stages.train.evaluation import evaluate_controller

    saved = load_saved_run(manifest, episodes, offset)
    library, hold, protocol = saved.library, saved.hold, saved.protocol
    evaluation = EvaluationConfig(
        episodes=1, start_noise=protocol.start_noise, max_steps=protocol.max_steps, video=False
    )

    def run(controller: Any, seeds: list[int]) -> list[dict[str, Any]]:
        out = evaluate_controller(
            saved.env_config, saved.task_start, controller, evaluation, seeds, None
        )
        return list(out["episodes"])

    chain_cfg = saved.config.chain
    retry = {"retries": chain_cfg.retries, "retry_features": chain_cfg.retry_features}
    started = time.perf_counter()
    chain = run(ChainController(library, hold, **retry), list(saved.settings.seeds))
    failed = [e for e in chain if not e["success"]]
    tried = {change: 0 for change in CHANGES}
    rescued_by = {change: 0 for change in CHANGES}
    saves_by = {change: 0 for change in CHANGES}  # changes that saved a failed episode
    rescued, details = 0, []
    for episode in failed:
        saves, kinds = [], set()
        for at, change, choice in change_points(episode, len(library)):
            tried[change] += 1
            (again,) = run(OneChangeChain(library, hold, at, choice, **retry), [episode["seed"]])
            if again["success"]:
                saves.append(f"{change} {library.entries[choice].node_id} after link {at}")
                saves_by[change] += 1
                kinds.add(change)
        for change in kinds:
            rescued_by[change] += 1
        rescued += bool(saves)
        details.append(
            {
                "seed": episode["seed"],
                "reason": episode["reason"],
                "missed": episode["missed_terminations"],
                "saved_by": saves,
            }
        )
    control_tried = {change: 0 for change in CHANGES}
    broken_by = {change: 0 for change in CHANGES}
    for episode in [e for e in chain if e["success"]][:control]:
        for at, change, choice in change_points(episode, len(library)):
            control_tried[change] += 1
            (again,) = run(OneChangeChain(library, hold, at, choice, **retry), [episode["seed"]])
            broken_by[change] += not again["success"]
    saves = sum(saves_by.values())
    broken, changed = sum(broken_by.values()), sum(control_tried.values())
    n = len(chain)
    return {
        "manifest": str(manifest),
        "episodes": n,
        "chain_goal": sum(e["success"] for e in chain) / n,
        "failed": len(failed),
        "rescued": rescued,
        "rescued_by": rescued_by,
        "changes_tried": tried,
        "goal_with_one_change": (n - len(failed) + rescued) / n,
        # per change: how often it saves a failed episode, how often it breaks a won one
        "save_rate_per_change": saves / max(sum(tried.values()), 1),
        "control_episodes": min(control, n - len(failed)),
        "control_changes": changed,
        "break_rate_per_change": broken / changed if changed else None,
        "by_change": {
            c: {
                "saves": saves_by[c],
                "breaks": broken_by[c],
                "control_changes": control_tried[c],
                "save_rate": saves_by[c] / tried[c] if tried[c] else None,
                "break_rate": broken_by[c] / control_tried[c] if control_tried[c] else None,
            }
            for c in CHANGES
        },
        "failures": details,
        "seconds": round(time.perf_counter() - started, 1),
    }


def main() -> None:
    parser = replay_arguments(__doc__.splitlines()[0])
    parser.add_argument(
        "--control", type=int, default=10, help="won episodes to apply the changes to (0: none)"
    )
    args = parser.parse_args()
    runs = []
    for manifest in manifests_named(args.paths):
        row = headroom(manifest, args.episodes, args.seed_offset, args.control)
        runs.append(row)
        if not args.json:
            print(
                f"{manifest.name}: chain {row['chain_goal']:.3f}, {row['rescued']}/"
                f"{row['failed']} failed episodes saved by one change "
                f"({', '.join(f'{c} {k}' for c, k in row['rescued_by'].items())}); per "
                f"change: saves {row['save_rate_per_change']:.2f} of failed, breaks "
                f"{row['break_rate_per_change'] or 0:.2f} of won; {row['seconds']} s",
                flush=True,
            )
    summary = over_runs({k: [r[k] for r in runs] for k in ("chain_goal", "goal_with_one_change")})
    if args.json:
        out = {"episodes": args.episodes, "seed_offset": args.seed_offset, "runs": runs}
        print(json.dumps({**out, "summary": summary}))
        return
    heading = f"{len(runs)} runs, {args.episodes} episodes each from seed {args.seed_offset}"
    print_over_runs(summary, heading, width=22)


if __name__ == "__main__":
    main()
