"""Re-evaluations of trained agents, as ``results.train.evaluations`` stores them.

Owns the typed record of one ``arter evaluate --episodes N --seed-offset K`` call
(:class:`Evaluation`): under which protocol and settings it ran, and per controller (chain,
learned high level, flat PPO, HIRO, Option-Critic, ...) the summary over its episodes and
each episode's outcome, so that statistics over episodes and seeds (``arter compare``) and
questions such as "on the episodes where an option missed its termination, who still got
there" can be answered from the manifest alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime
from typing import Any

from pydantic import Field

from stages.types import ArtifactPath, Payload


class GateMiss(Payload):
    """One termination gate that runs of an option missed (they ran into the step limit)."""

    runs: int = Field(ge=1, description="Runs of the option that ended without this gate.")
    shortfall_median: float = Field(
        description="Median over those runs of how far the gate stayed from holding at its "
        "best, in the feature's units (m, rad, ...)."
    )


class LinkRate(Payload):
    """One option's link along the chain: how often it started, the share that reached."""

    started: int = Field(ge=0)
    reached: float = Field(ge=0, le=1)
    missed_gates: dict[str, GateMiss] = Field(
        default_factory=dict,
        description="Per gate of the termination (a comparison such as 'q_boom > 0.41') that "
        "unterminated runs missed; empty when every run reached, or evaluated before this "
        "was recorded.",
    )


class EpisodeSummary(Payload):
    """Rates and means over a controller's evaluation episodes."""

    episodes: int = Field(ge=1)
    success_rate: float = Field(ge=0, le=1, description="Goal reached (the protocol's criteria).")
    crossed_rate: float = Field(ge=0, le=1, description="Rear axle past the box's far face.")
    fall_rate: float = Field(ge=0, le=1, description="Fell, tipped or left the slab.")
    collision_rate: float = Field(ge=0, le=1)
    progress_mean: float = Field(description="Share of the way to the goal at the end.")
    max_progress_mean: float
    return_mean: float = Field(description="Task reward (source report 6.1.3) per episode.")
    steps_mean: float
    reasons: dict[str, int] = Field(description="Why episodes ended, counted.")
    lateral_offset_max: float | None = Field(
        None,
        description="Largest |base_y| (m) any episode reached; the slab's edge is at "
        "half its width (None: evaluated before it was recorded).",
    )
    lateral_offset_at_goal_max: float | None = Field(
        None, description="Largest |base_y| (m) at the end of an episode that reached the goal."
    )
    links: dict[str, LinkRate] = Field(
        default_factory=dict, description="Per option (chain controllers): started, reached."
    )
    missed_episode_rate: float | None = Field(
        None,
        ge=0,
        le=1,
        description="Share of episodes in which some option ran into its step limit or "
        "stalled short of its termination and the episode went on (None: evaluated before "
        "it was recorded).",
    )
    goal_rate_after_miss: float | None = Field(
        None,
        ge=0,
        le=1,
        description="Goal rate of those episodes: how often the controller recovered from "
        "a missed termination (None: no such episode).",
    )
    failures_by_last_option: dict[str, dict[str, int]] = Field(
        default_factory=dict,
        description="Episodes that missed the goal, by the option running when they ended "
        "('-' for a flat policy), then by why they ended.",
    )
    collision_parts: dict[str, int] = Field(
        default_factory=dict,
        description="Part groups that struck the box when an episode ended on a collision, "
        "counted (an episode counts each part it struck with).",
    )

    def failure_line(self) -> str:
        """``failures_by_last_option`` as text, most failures first:
        ``3.2.2 fell 6, collision 1; 3.3 controller_done 2``."""
        ranked = sorted(self.failures_by_last_option.items(), key=lambda kv: -sum(kv[1].values()))
        return "; ".join(
            f"{option} " + ", ".join(f"{reason} {n}" for reason, n in sorted(by.items()))
            for option, by in ranked
        )


class MissedTermination(Payload):
    """One link of an episode that ended short of its termination and after which the
    episode went on (the option ran into its step limit, or stalled): a choice point for a
    high level's recovery."""

    option: str = Field(description="The option's node id.")
    position: int = Field(ge=0, description="Which link of the episode it was (0: the first).")
    steps: int = Field(ge=0, description="Steps the option ran.")
    stalled: bool = Field(False, description="Ended early, no closer to its gates (stall).")
    short_of: dict[str, float | None] = Field(
        default_factory=dict,
        description="Per termination gate it did not reach: how far it stayed from holding "
        "at its best, in the feature's units (None: no single comparison).",
    )


class EpisodeOutcome(Payload):
    """One evaluation episode."""

    seed: int
    success: bool
    reason: str
    steps: int = Field(ge=0)
    progress: float
    crossed_obstacle: bool
    fell: bool
    missed_links: int = Field(
        0,
        ge=0,
        description="Links that ended short of their termination: step limit, stall, or the "
        "env ended the episode (a fall) while the option ran.",
    )
    missed_terminations: int | None = Field(
        None,
        ge=0,
        description="Of those, the ones after which the episode went on (step limit or "
        "stall): the misses a high level can recover from (None: evaluated before it was "
        "recorded).",
    )
    missed: list[MissedTermination] = Field(
        default_factory=list,
        description="Those misses, in order (empty too for evaluations before this was "
        "recorded: missed_terminations counts them there).",
    )
    lateral_offset_max: float | None = Field(None, description="Largest |base_y| (m) reached.")
    end_x: float | None = Field(None, description="base_x (m) when the episode ended.")
    end_y: float | None = Field(None, description="base_y (m) when it ended; y = 0 is the centre.")
    last_option: str | None = Field(None, description="The option running when it ended.")
    struck_parts: list[str] = Field(
        default_factory=list,
        description="Ended on a collision: the part groups touching the box that may not.",
    )


class ControllerEvaluation(Payload):
    """One controller's episodes."""

    summary: EpisodeSummary
    episodes: list[EpisodeOutcome]
    video: ArtifactPath | None = Field(None, description="Its best episode, filmed.")


class Evaluation(Payload):
    """One re-evaluation of a finished train stage (appended, never rewritten)."""

    id: str = Field(description='"eval-1", "eval-2", ... in the order they were run.')
    started: datetime
    finished: datetime
    protocol: str = Field(description="The evaluation protocol's name (stages.protocol).")
    protocol_digest: str = Field(description="Hash of its settings when this one ran.")
    episodes: int = Field(ge=1, description="Episodes per controller.")
    seed_offset: int = Field(ge=0, description="Episode seeds are seed_offset + 0..episodes-1.")
    obstacle_height: float = Field(gt=0, description="Box height of the evaluation env (m).")
    controllers: dict[str, ControllerEvaluation]

    def rate(self, controller: str, key: str = "success_rate") -> float | None:
        """``summary.<key>`` of one controller, or None when it was not evaluated."""
        evaluation = self.controllers.get(controller)
        return None if evaluation is None else getattr(evaluation.summary, key)

    def as_metrics(self) -> dict[str, Any]:
        """The summary keys the stage's own metrics use, plus the settings."""
        per = {
            "task_success": "success_rate",
            "crossed_obstacle": "crossed_rate",
            "progress": "progress_mean",
            "falls": "fall_rate",
            "lateral_offset": "lateral_offset_max",
            "lateral_offset_at_goal": "lateral_offset_at_goal_max",
            "missed_termination": "missed_episode_rate",
            "goal_after_miss": "goal_rate_after_miss",
        }
        out: dict[str, Any] = {
            key: {name: self.rate(name, field) for name in self.controllers}
            for key, field in per.items()
        }
        chain = self.controllers.get("chain")
        out["chain_links"] = (
            {} if chain is None else {k: v.model_dump() for k, v in chain.summary.links.items()}
        )
        out["summaries"] = {k: v.summary.model_dump() for k, v in self.controllers.items()}
        out["settings"] = self.model_dump(mode="json", include=SETTINGS)
        return out


#: The fields of an Evaluation that say how it ran (what ``--json`` prints as settings).
SETTINGS = {"id", "protocol", "protocol_digest", "episodes", "seed_offset", "obstacle_height"}


def latest_evaluation(
    evaluations: Sequence[Evaluation], obstacle_height: float, seed_offset: int | None = None
) -> Evaluation | None:
    """The latest re-evaluation at that box height (and, when given, from that first
    episode seed), or None: what ``arter compare``, ``arter episodes`` and the report read."""
    matching = [
        e
        for e in evaluations
        if abs(e.obstacle_height - obstacle_height) < 1e-9
        and (seed_offset is None or e.seed_offset == seed_offset)
    ]
    return matching[-1] if matching else None
