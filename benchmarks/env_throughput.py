"""Throughput of the ARTER env: control steps/s, raw physics limit, overhead, parallel speedup.

Every figure is measured in this run and reported against a baseline of the same run:

- ``env_steps_per_s``: control steps/s of one ``ArterEnv`` (zero actions; random actions
  reported too), resets included when an episode ends;
- ``raw_steps_per_s``: a bare ``mj_step(model, data, nstep=substeps)`` loop on the same
  ``MjModel`` with the same substeps per control step (the physics limit);
- ``overhead_ratio`` = env time / raw time per control step (target <= 1.15);
- ``parallel_speedup``: 2 SubprocVecEnv workers against 1 (target >= 1.7), and the same
  for the threaded in-process VecEnv and for two independent processes (no IPC);
- ``seconds_per_1M``: projected wall time of 1M control steps on this machine with the
  fastest 2-worker setup measured (target <= 1,000 s).

Blocks of the compared loops are interleaved and the median kept, because the machine is
shared and noisy. ``--quick`` runs in under a minute; ``--json`` prints one JSON object.

    python benchmarks/env_throughput.py [--quick] [--json] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import multiprocessing as mp
import os
import pstats
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mujoco
import numpy as np

from env.config import EnvConfig


def _make_env(config: EnvConfig):
    from env.arter_env import ArterEnv

    return ArterEnv(config)


def env_rate(env, steps: int, random_actions: bool, rng: np.random.Generator) -> float:
    """Control steps/s of one env, resetting when an episode ends."""
    n = env.action_space.shape[0]
    zero = np.zeros(n, dtype=np.float32)
    start = time.perf_counter()
    for _ in range(steps):
        action = rng.uniform(-1, 1, n).astype(np.float32) if random_actions else zero
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def raw_rate(model: mujoco.MjModel, data: mujoco.MjData, steps: int, substeps: int) -> float:
    """Control steps/s of a bare mj_step loop (zero controls) on the same model."""
    data.ctrl[:] = 0.0
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data, nstep=substeps)
    return steps / (time.perf_counter() - start)


def _worker_loop(args: tuple[dict, int, int]) -> tuple[int, float]:
    """One process stepping its own env (no IPC while it runs): (steps, seconds)."""
    config_dict, steps, seed = args
    env = _make_env(EnvConfig.model_validate(config_dict))
    env.reset(seed=seed)
    env_rate(env, max(steps // 10, 1), False, np.random.default_rng(seed))  # warm up
    start = time.perf_counter()
    env_rate(env, steps, False, np.random.default_rng(seed))
    elapsed = time.perf_counter() - start
    env.close()
    return steps, elapsed


def independent_rate(config: EnvConfig, n_procs: int, steps: int, pool) -> float:
    """Total control steps/s of ``n_procs`` processes each running its own env loop."""
    start = time.perf_counter()
    results = pool.map(_worker_loop, [(config.model_dump(), steps, i) for i in range(n_procs)])
    wall = time.perf_counter() - start
    del wall  # process start-up is excluded: each worker times its own loop
    return sum(s for s, _ in results) / max(t for _, t in results)


def vec_rate(vec_env, steps: int) -> float:
    """Total control steps/s of a VecEnv under zero actions."""
    actions = np.zeros((vec_env.num_envs, vec_env.action_space.shape[0]), dtype=np.float32)
    vec_env.reset()
    for _ in range(max(steps // 10, 2)):  # warm up (pools, page faults)
        vec_env.step(actions)
    start = time.perf_counter()
    for _ in range(steps):
        vec_env.step(actions)
    return steps * vec_env.num_envs / (time.perf_counter() - start)


def profile_env(env, steps: int) -> str:
    """cProfile of ``steps`` zero-action env steps: the top entries by internal time."""
    zero = np.zeros(env.action_space.shape[0], dtype=np.float32)
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(zero)
        if terminated or truncated:
            env.reset()
    profiler.disable()
    out = io.StringIO()
    pstats.Stats(profiler, stream=out).sort_stats("tottime").print_stats(15)
    return out.getvalue()


def run(quick: bool, profile: bool) -> dict:
    from env.vec_env import make_vec_env

    config = EnvConfig()
    substeps = config.substeps
    blocks = 3
    steps = 150 if quick else 600
    vec_steps = 100 if quick else 400

    env = _make_env(config)
    env.reset(seed=0)
    base = env.unwrapped
    raw_data = mujoco.MjData(base.model)
    mujoco.mj_resetData(base.model, raw_data)
    rng = np.random.default_rng(0)
    env_rate(env, 20, False, rng)  # warm up
    raw_rate(base.model, raw_data, 20, substeps)

    env_zero, env_random, raw = [], [], []
    for _ in range(blocks):  # interleaved so that load changes hit all three alike
        mujoco.mj_resetData(base.model, raw_data)
        raw.append(raw_rate(base.model, raw_data, steps, substeps))
        env.reset(seed=1)
        env_zero.append(env_rate(env, steps, False, rng))
        env.reset(seed=2)
        env_random.append(env_rate(env, steps, True, rng))
    env_steps = statistics.median(env_zero)
    raw_steps = statistics.median(raw)
    profile_text = profile_env(env, steps) if profile else None
    env.close()

    rates: dict[str, dict[int, float]] = {}
    for kind in ("subproc", "threaded"):
        rates[kind] = {}
        for n in (1, 2):
            vec = make_vec_env(config, n_envs=n, kind=kind, seed=0)
            rates[kind][n] = vec_rate(vec, vec_steps)
            vec.close()
    ctx = mp.get_context("forkserver")
    with ctx.Pool(2) as pool:
        pool.map(_worker_loop, [(config.model_dump(), 10, i) for i in range(2)])  # start workers
        independent = {n: independent_rate(config, n, steps, pool) for n in (1, 2)}

    best_two = max(rates["subproc"][2], rates["threaded"][2], independent[2])
    result = {
        "machine_cpus": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
        "substeps": substeps,
        "physics_dt": config.physics_dt,
        "env_steps_per_s": env_steps,
        "env_random_steps_per_s": statistics.median(env_random),
        "raw_steps_per_s": raw_steps,
        "raw_physics_steps_per_s": raw_steps * substeps,
        "overhead_ratio": raw_steps / env_steps,
        "subproc_1_steps_per_s": rates["subproc"][1],
        "subproc_2_steps_per_s": rates["subproc"][2],
        "parallel_speedup": rates["subproc"][2] / rates["subproc"][1],
        "threaded_1_steps_per_s": rates["threaded"][1],
        "threaded_2_steps_per_s": rates["threaded"][2],
        "threaded_speedup": rates["threaded"][2] / rates["threaded"][1],
        "threaded_vs_subproc_2": rates["threaded"][2] / rates["subproc"][2],
        "independent_2_procs_speedup": independent[2] / independent[1],
        "seconds_per_1M": 1e6 / best_two,
        "seconds_per_1M_one_env": 1e6 / env_steps,
        "report_seconds_per_1M": {"genesis_gpu": 16300, "pybullet": 34000},
    }
    if profile_text is not None:
        result["profile"] = profile_text
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short blocks (under a minute)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--profile", action="store_true", help="add a cProfile of env.step")
    args = parser.parse_args()
    result = run(args.quick, args.profile)
    if args.json:
        print(json.dumps(result))
        return
    rows = [
        ("one env, zero actions", f"{result['env_steps_per_s']:.0f} steps/s"),
        ("one env, random actions", f"{result['env_random_steps_per_s']:.0f} steps/s"),
        ("raw mj_step loop", (f"{result['raw_steps_per_s']:.0f} steps/s "
                              f"({result['raw_physics_steps_per_s']:.0f} physics steps/s)")),
        ("overhead env/raw (target <= 1.15)", f"{result['overhead_ratio']:.3f}"),
        ("SubprocVecEnv 2 vs 1 (target >= 1.7)", f"{result['parallel_speedup']:.2f}x"),
        ("ThreadedVecEnv 2 vs 1", f"{result['threaded_speedup']:.2f}x"),
        ("threaded 2 / subproc 2", f"{result['threaded_vs_subproc_2']:.2f}"),
        ("2 independent processes vs 1", f"{result['independent_2_procs_speedup']:.2f}x"),
        ("s per 1M steps, best 2-worker (target <= 1000)", f"{result['seconds_per_1M']:.0f} s"),
        ("s per 1M steps, one env", f"{result['seconds_per_1M_one_env']:.0f} s"),
        ("load average (1 min)", f"{result['load_average_1min']:.2f} on {result['machine_cpus']} CPUs"),
    ]
    width = max(len(r[0]) for r in rows)
    for name, value in rows:
        print(f"{name:<{width}}  {value}")
    if "profile" in result:
        print(result["profile"])


if __name__ == "__main__":
    main()
