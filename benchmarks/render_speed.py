"""Benchmark: milliseconds per rendered frame of the ARTER env, three render settings, one run.

Filming the best episodes is a large share of the train stage on a CPU-only machine (Mesa's
software rasterizer draws every frame): two 700-step episodes took 50-100 s of the
``make run`` train stage before this benchmark. Settings, all at the evaluation videos'
320 x 240, the same scene and state:

- ``before``: what the videos used until 2026-12-18: 4x multisampling, reflections,
  shadows with a 2048 px shadow map;
- ``default``: today's default: shadows (512 px map), no multisampling, no reflections;
- ``fast``: no shadows either (the record stage's contact sheets with ``video.fast``).

Prints ms per frame and each setting's speed-up over ``before``, measured in this run.

    python -m benchmarks.render_speed [--frames 40] [--json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import mujoco
import numpy as np

from env._gl import ensure_headless_renderer
from env.arter_env import ArterEnv
from env.config import EnvConfig

MANIFEST = Path(__file__).resolve().parent.parent / "manifests" / "stepping.json"


def _env(fast: bool) -> ArterEnv:
    config = EnvConfig.model_validate(json.loads(MANIFEST.read_text())["env"])
    env = ArterEnv(
        config, render_mode="rgb_array", render_width=320, render_height=240, render_fast=fast
    )
    env.reset(seed=0)
    for _ in range(20):  # off the spawn pose: wheels settled, arm moving
        env.step(np.full(env.action_space.shape, 0.3, dtype=np.float32))
    return env


def _before_renderer(env: ArterEnv) -> mujoco.Renderer:
    """The settings of the earlier default, built by hand."""
    env.model.vis.quality.offsamples = 4
    env.model.vis.quality.shadowsize = 2048
    renderer = mujoco.Renderer(env.model, 240, 320)
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = True
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = True
    return renderer


def ms_per_frame(setting: str, frames: int) -> float:
    env = _env(fast=setting == "fast")
    renderer = _before_renderer(env) if setting == "before" else None

    def frame() -> np.ndarray:
        if renderer is None:
            return env.render_frame()
        renderer.update_scene(env.data, camera=env.camera)
        return renderer.render()

    try:
        frame()  # the context and the first upload are not per-frame costs
        started = time.perf_counter()
        for _ in range(frames):
            frame()
        return (time.perf_counter() - started) / frames * 1000.0
    finally:
        if renderer is not None:
            renderer.close()
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    ensure_headless_renderer()
    times = {s: ms_per_frame(s, args.frames) for s in ("before", "default", "fast")}
    result = {
        "frames": args.frames,
        "ms_per_frame": {k: round(v, 2) for k, v in times.items()},
        "speedup_vs_before": {k: round(times["before"] / v, 2) for k, v in times.items()},
    }
    if args.json:
        print(json.dumps(result))
        return
    for name, ms in times.items():
        print(f"{name:8s} {ms:7.1f} ms/frame  {times['before'] / ms:4.1f}x")


if __name__ == "__main__":
    main()
