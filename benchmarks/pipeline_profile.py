"""Where the train stage's time goes, on a small manifest.

Two runs of the ``options`` train stage on the same upstream results (a small manifest:
2 demos, small budgets, recorded and rewarded first, untimed):

1. **serial, in this process**, with timers around the operations every activity is made
   of: MuJoCo stepping (``mujoco.mj_step``), the env's Python step (``ArterEnv.step`` less
   its ``mj_step``), policy inference (``BasePolicy.predict`` and the actor-critic forward
   pass used while collecting rollouts), PPO updates (``PPO.train``), behaviour cloning and
   the critic warm-up fit, frame rendering and MP4 writing; and per activity the backend's
   own wall times (first pass, chain passes, chain evaluation, high level, flat baseline,
   video). Shares are of the serial run's wall time.
2. **through Prefect with the manifest's runner** (2 worker processes, as ``arter run``
   does), timing every mapped job where it runs: per activity the share of worker time
   spent idle (``1 - busy / (workers x wall)``; the activities run in the main process,
   such as the flat baseline, leave every worker idle), and the Prefect overhead (the
   stage flow's wall time less the backend's).

``python -m benchmarks.pipeline_profile [--json] [--skip-parallel]``; ratios, not limits.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

# the current schema: a manifest of an older one would migrate to the reference physics
MANIFEST: dict[str, Any] = {
    "schema_version": 3,
    "name": "profile",
    "seed": 0,
    "run_dir": "run",
    "runner": {"kind": "process", "workers": 2},
    "stages": {
        "record": {"backend": "scripted", "demos": 2, "video": {"enabled": False}},
        "segment": {"backend": "ruptures", "plot": False},
        "annotate": {"backend": "kinematic", "clips": {"enabled": False}},
        "reward": {"backend": "demo"},
        "train": {
            "backend": "options",
            "ppo_steps": 512,
            "eval_episodes": 4,
            "chain": {"rounds": 1, "rollouts": 4, "ppo_steps": 512},
            "high_level": {"decisions": 64, "n_steps": 32, "batch_size": 16},
            "evaluation": {"episodes": 4},
        },
    },
}


class Timers:
    """Accumulated seconds per operation (re-entrant calls are not double counted)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self._depth: dict[str, int] = defaultdict(int)

    def wrap(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            self._depth[name] += 1
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self._depth[name] -= 1
                if self._depth[name] == 0:
                    self.seconds[name] += time.perf_counter() - start

        return timed


@contextmanager
def instrumented(timers: Timers) -> Iterator[None]:
    """Patch the timed operations in place; restore them afterwards."""
    import mujoco
    from stable_baselines3 import PPO
    from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy

    from env import arter_env
    from stages.train import evaluation, sb3_utils

    patches = [
        (mujoco, "mj_step", "mujoco_step"),
        (arter_env.ArterEnv, "step", "env_step_total"),
        (BasePolicy, "predict", "policy_inference"),
        (ActorCriticPolicy, "forward", "policy_inference"),
        (PPO, "train", "ppo_updates"),
        (sb3_utils, "behaviour_clone", "behaviour_cloning"),
        (sb3_utils, "fit_value", "behaviour_cloning"),
        (arter_env.ArterEnv, "render", "video_rendering"),
        (evaluation, "write_mp4", "video_writing"),
    ]
    saved = [(owner, attr, getattr(owner, attr)) for owner, attr, _ in patches]
    for owner, attr, name in patches:
        setattr(owner, attr, timers.wrap(name, getattr(owner, attr)))
    try:
        yield
    finally:
        for owner, attr, original in saved:
            setattr(owner, attr, original)


def prepare(folder: Path) -> Path:
    """The small manifest, run up to the reward stage (untimed)."""
    from pipeline.execute import run_stage

    path = folder / "profile.json"
    path.write_text(json.dumps(MANIFEST, indent=1))
    for stage in ("record", "segment", "annotate", "reward"):
        outcome = run_stage(path, stage, log=lambda _: None)
        if outcome.status != "ok":
            raise SystemExit(f"{stage} failed: {outcome.message}")
    return path


def serial_profile(path: Path) -> dict[str, Any]:
    from pipeline.execute import run_stage
    from pipeline.store import load_manifest

    timers = Timers()
    started = time.perf_counter()
    with instrumented(timers):
        outcome = run_stage(path, "train", force=True, log=lambda _: None)
    wall = time.perf_counter() - started
    if outcome.status != "ok":
        raise SystemExit(f"train failed: {outcome.message}")
    seconds = dict(timers.seconds)
    seconds["env_python_step"] = seconds.pop("env_step_total", 0.0) - seconds.get("mujoco_step", 0)
    seconds["other"] = wall - sum(seconds.values())
    activities = load_manifest(path).manifest.results.train.metrics["wall_s"]
    return {
        "wall_s": round(wall, 1),
        "operations_share": {k: round(v / wall, 3) for k, v in sorted(seconds.items())},
        "activities_share": {k: round(v / wall, 3) for k, v in activities.items() if k != "total"},
    }


class TimedJob:
    """A mapped job that reports when and where it ran (picklable: a top-level class)."""

    def __init__(self, fn: Callable[[Any], Any]) -> None:
        self.fn = fn

    def __call__(self, item: Any) -> tuple[Any, float, float, int]:
        start = time.time()
        result = self.fn(item)
        return result, start, time.time(), os.getpid()


def parallel_profile(path: Path) -> dict[str, Any]:
    from pipeline import flows
    from pipeline.server import LocalPrefectServer
    from pipeline.store import load_manifest

    spans: list[tuple[float, float]] = []
    calls: list[tuple[float, float]] = []
    original = flows.RunnerMap.__call__

    def timed_map(
        self: Any, fn: Callable[[Any], Any], items: Any, /, on_result: Any = None
    ) -> list[Any]:
        # the caller's progress callback sees its own results, not the timed tuples
        def unwrap(index: int, timed: tuple[Any, float, float, int]) -> None:
            if on_result is not None:
                on_result(index, timed[0])

        began = time.time()
        out = original(self, TimedJob(fn), items, on_result=unwrap)
        calls.append((began, time.time()))
        spans.extend((start, end) for _, start, end, _ in out)
        return [result for result, *_ in out]

    flows.RunnerMap.__call__ = timed_map  # type: ignore[method-assign]
    try:
        with LocalPrefectServer(home=path.parent / ".prefect"):
            started = time.time()
            state = flows.train_flow(str(path), force=True, return_state=True)
            wall = time.time() - started
            flows.drain_to_api()
    finally:
        flows.RunnerMap.__call__ = original  # type: ignore[method-assign]
    if not state.is_completed():
        raise SystemExit(f"train flow failed: {state.result(raise_on_failure=False)}")
    backend = load_manifest(path).manifest.results.train.metrics["wall_s"]["total"]
    workers = MANIFEST["runner"]["workers"]
    busy = sum(end - start for start, end in spans)
    mapped = sum(end - start for start, end in calls)
    return {
        "wall_s": round(wall, 1),
        "workers": workers,
        "idle_worker_share": round(1 - busy / (workers * wall), 3),
        "idle_worker_share_in_mapped_work": round(1 - busy / (workers * mapped), 3),
        "main_process_only_share": round(1 - mapped / wall, 3),
        "prefect_overhead_share": round(max(wall - backend, 0.0) / wall, 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="One JSON object.")
    parser.add_argument("--skip-parallel", action="store_true", help="Only the serial run.")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    with tempfile.TemporaryDirectory(prefix="arter-profile-") as tmp:
        path = prepare(Path(tmp))
        result: dict[str, Any] = {"serial": serial_profile(path)}
        if not args.skip_parallel:
            result["parallel"] = parallel_profile(path)
    if args.json:
        print(json.dumps(result))
        return
    for part, values in result.items():
        print(f"{part}:")
        for key, value in values.items():
            print(f"  {key}: {value}")


if __name__ == "__main__":
    main()
