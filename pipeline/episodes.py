"""``arter episodes``: the episodes of one re-evaluation, one row each, to see why some failed.

Owns choosing the re-evaluation of ``results.train.evaluations`` (by id, or the latest at a
box height and first episode seed, as ``arter compare`` chooses), the rows (per controller
and episode: how it ended, where, how far from the goal, the widest lateral offset, the
options that missed their termination while it went on, with what each gate still lacked,
the option running at the end, the parts that struck the box) and their text form. Reads
the manifest only: no MuJoCo, torch or Prefect.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pipeline.store import LoadedManifest
from stages.base import StageError
from stages.evaluations import EpisodeOutcome, Evaluation, latest_evaluation


def choose_evaluation(
    loaded: LoadedManifest,
    evaluation_id: str | None = None,
    seed_offset: int | None = None,
    obstacle_height: float | None = None,
) -> Evaluation:
    """The re-evaluation named ``evaluation_id``, else the latest at ``obstacle_height``
    (default the manifest's box) whose episode seeds start at ``seed_offset`` (any)."""
    manifest = loaded.manifest
    train = manifest.results.train
    evaluations = list(train.evaluations) if train is not None else []
    name = loaded.path.name
    if not evaluations:
        raise StageError(
            f"{name}: results.train has no re-evaluation: run `arter evaluate MANIFEST "
            "--stage train --episodes 40 --seed-offset K` first"
        )
    if evaluation_id is not None:
        for evaluation in evaluations:
            if evaluation.id == evaluation_id:
                return evaluation
        known = ", ".join(e.id for e in evaluations)
        raise StageError(f"{name}: no re-evaluation {evaluation_id!r} (there are {known})")
    box = obstacle_height if obstacle_height is not None else manifest.env.obstacle.height
    chosen = latest_evaluation(evaluations, box, seed_offset)
    if chosen is None:
        known = ", ".join(
            f"{e.id} (from {e.seed_offset} at {e.obstacle_height:g} m)" for e in evaluations
        )
        wanted = f"at {box:g} m" + ("" if seed_offset is None else f" from seed {seed_offset}")
        raise StageError(f"{name}: no re-evaluation {wanted}; there are {known}")
    return chosen


@dataclass
class EpisodeRow:
    """One episode of one controller, and how far from the goal point it ended (m; None for
    evaluations that did not record where)."""

    controller: str
    episode: EpisodeOutcome
    to_goal: float | None

    def as_dict(self) -> dict[str, Any]:
        return {"controller": self.controller, **self.episode.model_dump(), "to_goal": self.to_goal}


def _row(controller: str, e: EpisodeOutcome, goal_x: float) -> EpisodeRow:
    if e.end_x is None or e.end_y is None:
        return EpisodeRow(controller, e, None)
    return EpisodeRow(controller, e, math.hypot(e.end_x - goal_x, e.end_y))


def episode_rows(
    evaluation: Evaluation,
    goal_x: float,
    controllers: list[str] | None = None,
    failed_only: bool = False,
) -> list[EpisodeRow]:
    """The rows of ``evaluation``: every controller (or those named), every episode (or
    the failed ones)."""
    names = list(evaluation.controllers)
    for wanted in controllers or []:
        if wanted not in evaluation.controllers:
            raise StageError(
                f"--controller {wanted!r}: {evaluation.id} evaluated {', '.join(names)}"
            )
    rows = []
    for name in controllers or names:
        for episode in evaluation.controllers[name].episodes:
            if failed_only and episode.success:
                continue
            rows.append(_row(name, episode, goal_x))
    return rows


def missed_text(row: EpisodeRow) -> str:
    """``3.2.2 (base_x > 19.13: 0.948 short); 3.2.3 stalled (...)``, or the bare count for an
    evaluation that did not record which options missed."""
    episode = row.episode
    if not episode.missed:
        count = episode.missed_terminations
        return "-" if not count else f"{count} (options not recorded)"
    parts = []
    for miss in episode.missed:
        gates = ", ".join(
            f"{gate}: {'?' if short is None else f'{short:g}'} short"
            for gate, short in miss.short_of.items()
        )
        stalled = " stalled" if miss.stalled else ""
        parts.append(f"{miss.option}{stalled}" + (f" ({gates})" if gates else ""))
    return "; ".join(parts)


def _number(value: float | None, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def controller_footer(evaluation: Evaluation, name: str) -> str:
    """One line per controller under its table: goal count, recovery and the failures."""
    result = evaluation.controllers[name]
    episodes = result.episodes
    goals = sum(e.success for e in episodes)
    line = f"{name}: goal {goals}/{len(episodes)}"
    missed = [e for e in episodes if e.missed_terminations]
    if missed:
        line += f", after a missed termination {sum(e.success for e in missed)}/{len(missed)}"
    failures = result.summary.failure_line()
    return line + (f"; failed: {failures}" if failures else "")


def render_tables(evaluation: Evaluation, rows: list[EpisodeRow], goal_radius: float) -> list[Any]:
    """Rich renderables: a heading, then per controller its table and footer line."""
    from rich.table import Table
    from rich.text import Text

    heading = Text(
        f"{evaluation.id}: {evaluation.episodes} episodes from seed {evaluation.seed_offset} at "
        f"{evaluation.obstacle_height:g} m, protocol {evaluation.protocol}; the goal counts "
        f"within {goal_radius:g} m",
        style="bold",
    )
    out: list[Any] = [heading]
    for name in dict.fromkeys(r.controller for r in rows):
        table = Table(title=name, title_justify="left")
        for column in ("seed", "outcome", "steps", "end x, y (m)", "to goal (m)", "max |y| (m)",
                       "last option", "struck", "missed terminations"):  # fmt: skip
            table.add_column(column, overflow="fold", no_wrap=column != "missed terminations")
        for r in (r for r in rows if r.controller == name):
            e = r.episode
            colour = "green" if e.success else "red"
            table.add_row(
                str(e.seed),
                f"[{colour}]{e.reason}[/{colour}]",
                str(e.steps),
                "-" if e.end_x is None else f"{e.end_x:.2f}, {_number(e.end_y)}",
                _number(r.to_goal),
                _number(e.lateral_offset_max),
                e.last_option or "-",
                ", ".join(e.struck_parts) or "-",
                missed_text(r),
            )
        out.extend([table, Text(controller_footer(evaluation, name))])
    return out
