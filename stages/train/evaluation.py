"""Full-task evaluation shared by every trainer: seeded episodes from the task start state.

Owns: running a controller (anything with ``reset(env)``, ``act(obs, env) -> action or
None`` and optionally ``links`` and ``end(reason)``) for N seeded episodes of a
:class:`~stages.train.option_env.StartStateEnv`; per episode the outcome (goal reached,
termination reason, falls, collisions), the progress toward the goal, whether the robot
crossed the obstacle, the task return, where it ended and, for option controllers, the
per-link success along the chain, the option that ran last and how many options missed
their termination while the episode went on; the summary over episodes (with the failed
episodes by the option that ran last, and the goal rate of the episodes in which some
option missed: what recovery is measured on); and an MP4 of the best episode
(re-run with rendering, which the seeded reset and deterministic policies make identical);
:func:`evaluate_controller` runs it with a manifest's evaluation settings.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from env.config import EnvConfig
from env.video import write_mp4
from stages.train.config import EvaluationConfig
from stages.train.option_env import FAILURE_REASONS, GOAL_REASONS, StartStateEnv, termination_reason


class PolicyController:
    """A flat SB3 policy as a controller (deterministic actions)."""

    name = "ppo"

    def __init__(self, model: Any) -> None:
        self.model = model
        self.links: list[dict[str, Any]] = []

    def reset(self, env: StartStateEnv) -> None:
        pass

    def act(self, obs: np.ndarray, env: StartStateEnv) -> np.ndarray:
        action, _ = self.model.predict(obs, deterministic=True)
        return action


def _raw(env: StartStateEnv, name: str) -> float:
    return float(env.base.raw_features()[env.base.features[name]])


def _raws(env: StartStateEnv, *names: str) -> list[float]:
    raw = env.base.raw_features()
    return [float(raw[env.base.features[name]]) for name in names]


def run_episode(
    env: StartStateEnv,
    controller: Any,
    seed: int,
    max_steps: int,
    frames: list[np.ndarray] | None = None,
) -> dict[str, Any]:
    """One seeded episode; ``frames`` (a list) collects rendered frames when given."""
    obs, _ = env.reset(seed=seed)
    controller.reset(env)
    config = env.base.config
    x0 = _raw(env, "base_x")
    span = max(config.goal_x - x0, 1e-6)
    far_face = config.obstacle.depth  # obstacle_dx_rear < -depth: rear axle past the box
    best_x, total, steps, reason, crossed = x0, 0.0, 0, None, False
    struck: list[str] = []
    lateral = abs(_raw(env, "base_y"))  # the slab's centre line is y = 0
    if frames is not None:
        frames.append(env.render())
    while steps < max_steps:
        action = controller.act(obs, env)
        if action is None:
            reason = reason or "controller_done"
            break
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        total += float(reward)
        x, y, dx_rear = _raws(env, "base_x", "base_y", "obstacle_dx_rear")  # one feature pass
        best_x, lateral = max(best_x, x), max(lateral, abs(y))
        crossed = crossed or dx_rear < -far_face
        if frames is not None:
            frames.append(env.render())
        if terminated or truncated:
            reason = termination_reason(info) or ("truncated" if truncated else "terminated")
            struck = list(info.get("struck_parts", []))  # the env names them on a collision
            if hasattr(controller, "end"):
                controller.end(reason)
            break
    else:
        reason = "max_steps"
    x_end, y_end = _raws(env, "base_x", "base_y")
    success = reason in GOAL_REASONS
    links = list(getattr(controller, "links", []))
    return {
        "seed": seed,
        "success": bool(success),
        "reason": reason,
        "steps": steps,
        "return": total,
        "progress": float(np.clip((x_end - x0) / span, 0.0, 1.0)),
        "max_progress": float(np.clip((best_x - x0) / span, 0.0, 1.0)),
        "crossed_obstacle": bool(crossed or success),
        "fell": reason in FAILURE_REASONS and "collision" not in str(reason),
        "collision": "collision" in str(reason),
        "struck_parts": struck,
        "lateral_offset_max": lateral,
        "lateral_offset_end": abs(y_end),
        "end_x": x_end,
        "end_y": y_end,
        "last_option": links[-1]["option"] if links else None,
        "missed_terminations": missed_terminations(links),
        "links": links,
    }


def unreached_links(links: Sequence[dict[str, Any]]) -> int:
    """Links that ended without reaching their termination, for any reason (the env's end
    included): ``EpisodeOutcome.missed_links``."""
    return sum(1 for link in links if not link["reached"])


def missed_termination(link: dict[str, Any]) -> bool:
    """A link that ran into its step limit or stalled without reaching its termination,
    after which the controller chose what came next (a link the env ended, by a fall, a
    collision or at the goal, is not a miss to recover from)."""
    return not link["reached"] and "env_reason" not in link


def missed_terminations(links: Sequence[dict[str, Any]]) -> int:
    """How many links of an episode :func:`missed_termination`."""
    return sum(1 for link in links if missed_termination(link))


def summarize(episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Rates and means over episodes, and per-link success along the chain if links exist."""
    n = len(episodes)
    summary: dict[str, Any] = {
        "episodes": n,
        "success_rate": sum(e["success"] for e in episodes) / n,
        "crossed_rate": sum(e["crossed_obstacle"] for e in episodes) / n,
        "fall_rate": sum(e["fell"] for e in episodes) / n,
        "collision_rate": sum(e["collision"] for e in episodes) / n,
        "progress_mean": float(np.mean([e["progress"] for e in episodes])),
        "max_progress_mean": float(np.mean([e["max_progress"] for e in episodes])),
        "return_mean": float(np.mean([e["return"] for e in episodes])),
        "steps_mean": float(np.mean([e["steps"] for e in episodes])),
        "reasons": _count([str(e["reason"]) for e in episodes]),
        "lateral_offset_max": max(e["lateral_offset_max"] for e in episodes),
        "lateral_offset_at_goal_max": max(
            (e["lateral_offset_end"] for e in episodes if e["success"]), default=None
        ),
        "failures_by_last_option": failures_by_last_option(episodes),
        "collision_parts": _count([p for e in episodes for p in e.get("struck_parts", ())]),
        **recovery(episodes),
    }
    links: dict[str, list[bool]] = {}
    shortfalls: dict[str, dict[str, list[float]]] = {}
    for e in episodes:
        for link in e["links"]:
            links.setdefault(link["option"], []).append(bool(link["reached"]))
            for gate, short in (link.get("short_of") or {}).items():
                if short is not None:
                    shortfalls.setdefault(link["option"], {}).setdefault(gate, []).append(short)
    if links:
        summary["links"] = {
            k: {"started": len(v), "reached": float(np.mean(v))} for k, v in links.items()
        }
        for k, gates in shortfalls.items():
            # a link that ran into its step limit: per gate it missed, how often and by how
            # much (median of each run's best shortfall, in the feature's units)
            summary["links"][k]["missed_gates"] = {
                gate: {"runs": len(v), "shortfall_median": round(float(np.median(v)), 4)}
                for gate, v in sorted(gates.items(), key=lambda kv: -len(kv[1]))
            }
    return summary


def recovery(episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The share of episodes in which some option missed its termination, and the goal rate
    of those episodes (None when there were none): the hierarchy issue's test of whether a
    high level recovers from a miss."""
    missed = [e for e in episodes if e.get("missed_terminations", 0) > 0]
    return {
        "missed_episode_rate": len(missed) / len(episodes),
        "goal_rate_after_miss": (
            sum(e["success"] for e in missed) / len(missed) if missed else None
        ),
    }


def failures_by_last_option(episodes: Sequence[dict[str, Any]]) -> dict[str, dict[str, int]]:
    """Episodes that missed the goal, by the option running when they ended and why they
    ended (a flat policy's episodes count under ``-``): where along the chain the task is
    lost, and how (off the slab, a collision, the chain ran out short of the goal)."""
    by_option: dict[str, list[str]] = {}
    for e in episodes:
        if not e["success"]:
            by_option.setdefault(e.get("last_option") or "-", []).append(str(e["reason"]))
    return {option: _count(reasons) for option, reasons in by_option.items()}


def _count(values: Sequence[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for v in values:
        out[v] = out.get(v, 0) + 1
    return out


def best_episode(episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Success first, then progress, then return."""
    return max(
        episodes,
        key=lambda e: (e["success"], e["crossed_obstacle"], e["max_progress"], e["return"]),
    )


def write_video(frames: Sequence[np.ndarray], path: Path, fps: float) -> Path:
    """An evaluation film: :func:`env.video.write_mp4` at x264's default quality (CRF 23)."""
    return write_mp4(path, frames, fps)


def film_episode(
    make_env: Callable[[str | None], StartStateEnv],
    controller: Any,
    seed: int,
    max_steps: int,
    video_path: Path,
    video_fps: float = 10.0,
) -> Path:
    """Film the episode of ``seed``: one run with rendering (the seeded reset and a
    deterministic controller make it the episode the evaluation saw)."""
    render_env = make_env("rgb_array")
    try:
        frames: list[np.ndarray] = []
        run_episode(render_env, controller, seed, max_steps, frames)
        return write_video(frames, video_path, video_fps)
    finally:
        render_env.close()


def evaluate_task(
    make_env: Callable[[str | None], StartStateEnv],
    controller: Any,
    seeds: Sequence[int],
    max_steps: int,
    video_path: Path | None = None,
    video_fps: float = 10.0,
) -> dict[str, Any]:
    """Evaluate ``controller`` on seeded episodes; optionally film the best one.

    :param make_env: builds a task env; its argument is the render mode (None or
        "rgb_array"), so the filmed re-run uses the same start states and seeds.
    :returns: ``{"summary": ..., "episodes": [...], "video": path or None}``.
    """
    env = make_env(None)
    try:
        episodes = [run_episode(env, controller, seed, max_steps) for seed in seeds]
    finally:
        env.close()
    video = None
    if video_path is not None and episodes:
        seed = best_episode(episodes)["seed"]
        video = film_episode(make_env, controller, seed, max_steps, video_path, video_fps)
    return {
        "summary": summarize(episodes),
        "episodes": episodes,
        "video": None if video is None else str(video),
    }


def film_controller(
    env_config: dict[str, Any],
    start_states: np.ndarray | None,
    controller: Any,
    evaluation: EvaluationConfig,
    seed: int,
    video_path: Path,
) -> Path:
    """:func:`film_episode` with a manifest's evaluation settings (as
    :func:`evaluate_controller` films)."""
    config = EnvConfig.model_validate(env_config)
    make_env = _env_maker(env_config, start_states, evaluation)
    max_steps = evaluation.max_steps or config.max_steps
    return film_episode(make_env, controller, seed, max_steps, video_path, 2.0 / config.control_dt)


def _env_maker(
    env_config: dict[str, Any], start_states: np.ndarray | None, evaluation: EvaluationConfig
) -> Callable[[str | None], StartStateEnv]:
    def make_env(render_mode: str | None) -> StartStateEnv:
        return StartStateEnv(
            env_config,
            start_states,
            evaluation.start_noise,
            evaluation.start_noise,
            render_mode=render_mode,
            render_size=(evaluation.video_width, evaluation.video_height),
        )

    return make_env


def evaluate_controller(
    env_config: dict[str, Any],
    start_states: np.ndarray | None,
    controller: Any,
    evaluation: EvaluationConfig,
    seeds: Sequence[int],
    video_path: Path | None = None,
) -> dict[str, Any]:
    """:func:`evaluate_task` with a manifest's evaluation settings: episodes from
    ``start_states`` with the configured start noise and step cap, the best one filmed to
    ``video_path`` when the settings ask for video (at twice real time)."""
    config = EnvConfig.model_validate(env_config)
    return evaluate_task(
        _env_maker(env_config, start_states, evaluation),
        controller,
        seeds,
        evaluation.max_steps or config.max_steps,
        video_path if evaluation.video else None,
        video_fps=2.0 / config.control_dt,
    )
