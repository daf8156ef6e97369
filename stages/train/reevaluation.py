"""Re-evaluating saved agents without retraining (``arter evaluate --episodes N``).

Owns: the evaluation env of a protocol (the manifest's env with the protocol's goal
criteria and step cap pinned, optionally another box height), the task start (the
reference demonstration's first state, as the protocol says), and :func:`reevaluate`:
every controller a train backend saved, each run on the same N seeded episodes
(``seed_offset + 0 .. N-1``), summarized and recorded as a typed
:class:`~stages.evaluations.Evaluation`. A train backend takes part by offering
``load_controllers(ctx, env_config) -> {name: controller}``.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from stages.base import StageContext, StageError
from stages.evaluations import (
    ControllerEvaluation,
    EpisodeOutcome,
    EpisodeSummary,
    Evaluation,
    MissedTermination,
)
from stages.protocol import EvaluationProtocol
from stages.train.evaluation import missed_termination, unreached_links
from stages.types import TrainData


class SavesControllers(Protocol):
    """A train backend whose trained agents can be loaded again."""

    def load_controllers(self, ctx: StageContext, env_config: dict[str, Any]) -> dict[str, Any]: ...


@dataclass(frozen=True)
class ReevaluationSettings:
    """How one re-evaluation runs."""

    protocol: EvaluationProtocol
    episodes: int
    seed_offset: int
    obstacle_height: float | None = None  # None: the manifest's box
    video: bool = False

    @property
    def seeds(self) -> list[int]:
        return list(range(self.seed_offset, self.seed_offset + self.episodes))


def evaluation_env(ctx: StageContext, settings: ReevaluationSettings) -> dict[str, Any]:
    """The manifest's env with the protocol's success criteria (and box height) pinned."""
    env = ctx.env_config.model_dump()
    env.update(settings.protocol.env_overrides(), max_steps=settings.protocol.max_steps)
    if settings.obstacle_height is not None:
        env["obstacle"] = {**env["obstacle"], "height": settings.obstacle_height}
    return env


def task_start(ctx: StageContext) -> np.ndarray:
    """The reference demo's first full state: where the protocol's task starts."""
    from stages.train.demos import load_demo_states
    from stages.types import RecordData

    demo_id = ctx.upstream(TrainData).demo_id
    demos = ctx.upstream(RecordData).demos
    if demo_id is None:  # flat backends: the first success at the env's box, as they train
        from stages.reference_demo import reference_demo

        return load_demo_states(ctx, reference_demo(ctx, None))[:1]
    match = [d for d in demos if d.demo_id == demo_id]
    if not match:
        raise StageError(f"evaluate: the reference demo {demo_id!r} is not in results.record")
    return load_demo_states(ctx, match[0])[:1]


def missed_terminations_of(links: list[dict[str, Any]]) -> list[MissedTermination]:
    """The links of one episode that missed their termination while it went on."""
    return [
        MissedTermination(
            option=str(link["option"]),
            position=position,
            steps=int(link["steps"]),
            stalled=bool(link.get("stalled", False)),
            short_of=dict(link.get("short_of", {})),
        )
        for position, link in enumerate(links)
        if missed_termination(link)
    ]


def _outcomes(episodes: list[dict[str, Any]]) -> list[EpisodeOutcome]:
    return [
        EpisodeOutcome(
            seed=e["seed"],
            success=e["success"],
            reason=str(e["reason"]),
            steps=e["steps"],
            progress=e["progress"],
            crossed_obstacle=e["crossed_obstacle"],
            fell=e["fell"],
            missed_links=unreached_links(e["links"]),
            missed_terminations=e.get("missed_terminations"),
            missed=missed_terminations_of(e["links"]),
            lateral_offset_max=e.get("lateral_offset_max"),
            end_x=e.get("end_x"),
            end_y=e.get("end_y"),
            last_option=e.get("last_option"),
            struck_parts=e.get("struck_parts", []),
        )
        for e in episodes
    ]


def reevaluate(
    ctx: StageContext,
    backend: SavesControllers,
    settings: ReevaluationSettings,
    evaluation_id: str,
    video_dir: Path | None = None,
) -> Evaluation:
    """Every saved controller on ``settings.episodes`` fresh seeded episodes."""
    from stages.train.config import EvaluationConfig
    from stages.train.evaluation import evaluate_controller

    started = datetime.now(UTC)
    env_config = evaluation_env(ctx, settings)
    start_states = task_start(ctx)
    protocol = settings.protocol
    evaluation = EvaluationConfig(
        episodes=settings.episodes,
        start_noise=protocol.start_noise,
        max_steps=protocol.max_steps,
        video=settings.video and video_dir is not None,
    )
    controllers: dict[str, ControllerEvaluation] = {}
    for name, controller in backend.load_controllers(ctx, env_config).items():
        ctx.log(f"evaluate: {name} on {settings.episodes} episodes")
        video = None if video_dir is None else video_dir / f"{name}_best_episode.mp4"
        result = evaluate_controller(
            env_config, start_states, controller, evaluation, settings.seeds, video
        )
        controllers[name] = ControllerEvaluation(
            summary=EpisodeSummary.model_validate(result["summary"]),
            episodes=_outcomes(result["episodes"]),
            video=None if result["video"] is None else ctx.rel(result["video"]),
        )
    if not controllers:
        raise StageError("evaluate: the train stage saved no controller to evaluate")
    return Evaluation(
        id=evaluation_id,
        started=started,
        finished=datetime.now(UTC),
        protocol=protocol.name,
        protocol_digest=protocol.digest(),
        episodes=settings.episodes,
        seed_offset=settings.seed_offset,
        obstacle_height=env_config["obstacle"]["height"],
        controllers=controllers,
    )
