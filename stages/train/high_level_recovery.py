"""What the high level learns to do after an option misses its termination: go on, run the
option again (``retry``), or run the one before it and then it again (``back``).

Owns: :class:`RecoveryTable` (per option: the choice taken after it misses, with the
paired evidence behind every choice tried), :func:`learn_recovery`, which fills it from
replayed training episodes, and the two controllers that apply it
(:class:`RecoveringChain`, :class:`RecoveringLearned`).

How it learns (Monte Carlo policy improvement at the semi-MDP's miss points, the "rollout"
scheme of approximate policy iteration): the chain runs on training episodes; every link
that ran out of steps or stalled short of its termination is a miss point. Episodes and
options are deterministic, so replaying the same seeded episode with one choice changed at
a miss point, the chain's order going on after it, gives a paired outcome: that episode's
goal with the change against without. A change can save a failed episode or lose a won
one, and it is taken at every miss of its option, most of which happen in episodes the
chain wins: per option, a choice is taken when its expected gain over the training
episodes (:attr:`ChoiceEvidence.expected_gain`: the option's misses in failed episodes
times the replays' save rate, less its misses in won ones times a cautious break rate) is
at least ``min_gain`` episodes; otherwise the controller goes on. Half the ``branches``
replays go to the failed episodes' miss points, the rest to won episodes' miss points of
the options whose change saved one, the options in turn. Each replay is a whole episode.

Not yet part of the train stage: ``benchmarks/high_level_variants.py`` (variants
``chain_recovery``, ``learned_recovery``) trains and evaluates it on finished runs. On the
default trees' runs (5 training seeds each of ``stepping.json`` and ``stepping-full.json``,
24 training episodes and 48 replays per run) it took no choice in any run, so it adds
30-57k env steps and nothing else; a first rule that took a choice on one save and one
harmless control replay lost 0.35 of the goal rate in one seed (README, "The learned
recovery").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from stages.train.evaluation import missed_termination
from stages.train.high_level import ChainController, LearnedController, OptionLibrary

#: The changes a miss point may get (going on is what the controller does without one).
RECOVERY_CHOICES = ("retry", "back")


@dataclass
class ChoiceEvidence:
    """Replays of one choice after one option missed: how often it changed the outcome."""

    choice: str
    replays: int = 0
    saves: int = 0  # failed episodes it turned into goals
    controls: int = 0  # of the replays, those of won episodes
    breaks: int = 0  # won episodes it lost
    failed_points: int = 0  # the option's misses in the chain's failed training episodes
    won_points: int = 0  # and in its won ones

    @property
    def expected_gain(self) -> float:
        """Episodes the choice would change for the better on the training episodes, were it
        taken at every miss of the option: saves over the failed ones' misses at the rate
        the replays saw, less breaks over the won ones' at a cautious rate (Laplace's rule:
        one break more and one won replay more than seen, so that a choice replayed on few
        won episodes cannot look harmless)."""
        failed = self.replays - self.controls
        save_rate = self.saves / failed if failed else 0.0
        break_rate = (self.breaks + 1) / (self.controls + 2)
        return self.failed_points * save_rate - self.won_points * break_rate


@dataclass
class RecoveryTable:
    """Per option (node id): the choice after it misses its termination, and the evidence."""

    choices: dict[str, str] = field(default_factory=dict)
    evidence: dict[str, list[ChoiceEvidence]] = field(default_factory=dict)
    episodes: int = 0  # training episodes of the chain
    replays: int = 0
    env_steps: int = 0  # the chain's episodes and the replays together

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RecoveryTable:
        return cls(
            choices={str(k): str(v) for k, v in data.get("choices", {}).items()},
            evidence={
                str(node): [ChoiceEvidence(**row) for row in rows]
                for node, rows in data.get("evidence", {}).items()
            },
            episodes=int(data.get("episodes", 0)),
            replays=int(data.get("replays", 0)),
            env_steps=int(data.get("env_steps", 0)),
        )

    def summary(self) -> str:
        taken = ", ".join(f"{node}: {c}" for node, c in self.choices.items()) or "none"
        return (
            f"recovery learned from {self.episodes} chain episodes and {self.replays} replays "
            f"({self.env_steps} env steps): {taken}"
        )


def forced_options(choice: str, missed: int) -> list[int]:
    """The options a choice runs after option ``missed`` missed its termination."""
    if choice == "retry":
        return [missed]
    if choice == "back":
        return [missed - 1, missed] if missed > 0 else [missed]
    raise ValueError(f"{choice!r}: not a recovery choice ({', '.join(RECOVERY_CHOICES)})")


class _Recovery:
    """The table's choices for a controller: after a missed link, the options to run first
    (each option recovered at most once per episode)."""

    def __init__(self, table: RecoveryTable | None) -> None:
        self.table = table
        self.queue: list[int] = []
        self.recovered: set[int] = set()

    def restart(self) -> None:
        self.queue, self.recovered = [], set()

    def next_option(self, links: list[dict[str, Any]]) -> int | None:
        if self.queue:
            return self.queue.pop(0)
        if self.table is None or not links or not missed_termination(links[-1]):
            return None
        missed = int(links[-1]["index"])
        choice = self.table.choices.get(str(links[-1]["option"]))
        if choice is None or missed in self.recovered:
            return None
        self.recovered.add(missed)
        self.queue = forced_options(choice, missed)
        return self.queue.pop(0)


class RecoveringChain(ChainController):
    """The chain in the tree's order, with the learned recovery after a missed termination
    (the order goes on after the option that missed)."""

    name = "chain"

    def __init__(self, library: OptionLibrary, hold_after: int, table: RecoveryTable) -> None:
        super().__init__(library, hold_after)
        self.recovery = _Recovery(table)

    def _restart(self) -> None:
        super()._restart()
        self.recovery.restart()

    def _next_option(self, obs: np.ndarray, raw: np.ndarray) -> int | None:
        forced = self.recovery.next_option(self.runner.links)
        return forced if forced is not None else super()._next_option(obs, raw)


class RecoveringLearned(LearnedController):
    """The learned high level's policy, with the learned recovery after a missed termination
    (the policy decides again once the recovery's options have run)."""

    def __init__(self, *args: Any, table: RecoveryTable | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.recovery = _Recovery(table)

    def _restart(self) -> None:
        super()._restart()
        self.recovery.restart()

    def _next_option(self, obs: np.ndarray, raw: np.ndarray) -> int | None:
        if self.decisions >= self.max_decisions:
            return None
        forced = self.recovery.next_option(self.runner.links)
        if forced is None:
            return super()._next_option(obs, raw)
        self.decisions += 1
        self.last = forced
        return forced


class OneChangeChain(ChainController):
    """The chain with one decision changed: once ``at`` links have run, it starts option
    ``choice`` instead of the next one, and goes on in the tree's order from there (with the
    run's own retry settings, ``chain``, everywhere else). ``retry`` is the missed option's
    own index, ``back`` the one before it (then the missed one again, as the order goes on)."""

    def __init__(
        self, library: OptionLibrary, hold_after: int, at: int, choice: int, **chain: Any
    ) -> None:
        super().__init__(library, hold_after, **chain)
        self.at, self.choice = at, choice

    def _next_option(self, obs: np.ndarray, raw: np.ndarray) -> int | None:
        if len(self.runner.links) == self.at:
            self.next_index = self.choice + 1
            return self.choice
        return super()._next_option(obs, raw)


@dataclass(frozen=True)
class _MissPoint:
    seed: int
    at: int  # links run when the choice is made
    option: int
    won: bool  # whether the chain's own episode reached the goal


def _miss_points(episodes: list[dict[str, Any]]) -> list[_MissPoint]:
    return [
        _MissPoint(int(e["seed"]), position + 1, int(link["index"]), bool(e["success"]))
        for e in episodes
        for position, link in enumerate(e["links"])
        if missed_termination(link)
    ]


def _control_plan(points: list[_MissPoint], options: set[int]) -> list[_MissPoint]:
    """The won episodes' miss points of ``options``, taking the options in turn (each
    option's points in episode order), so that a short budget spreads over all of them."""
    queues = {o: [p for p in points if p.won and p.option == o] for o in sorted(options)}
    plan: list[_MissPoint] = []
    while any(queues.values()):
        for queue in queues.values():
            if queue:
                plan.append(queue.pop(0))
    return plan


def learn_recovery(
    library: OptionLibrary,
    hold_after: int,
    run_episodes: Callable[[Any, Sequence[int]], list[dict[str, Any]]],
    seeds: Sequence[int],
    branches: int,
    min_gain: float = 1.0,
) -> RecoveryTable:
    """The recovery table of ``library``'s options, from the chain on training ``seeds``.

    ``run_episodes(controller, seeds)`` runs the controller on those seeded episodes (the
    task env, its start noise and step cap) and returns their records (``success``,
    ``steps``, ``links``). At most ``branches`` replays.
    """
    table = RecoveryTable(episodes=len(seeds))
    chain = run_episodes(ChainController(library, hold_after), list(seeds))
    table.env_steps = sum(int(e["steps"]) for e in chain)
    names = [entry.node_id for entry in library.entries]
    evidence: dict[tuple[int, str], ChoiceEvidence] = {}
    points = _miss_points(chain)

    def replay(point: _MissPoint, choice: str) -> None:
        first = forced_options(choice, point.option)[0]
        (episode,) = run_episodes(
            OneChangeChain(library, hold_after, point.at, first), [point.seed]
        )
        table.replays += 1
        table.env_steps += int(episode["steps"])
        row = evidence.setdefault((point.option, choice), ChoiceEvidence(choice))
        row.replays += 1
        row.saves += int(not point.won and bool(episode["success"]))
        row.controls += int(point.won)
        row.breaks += int(point.won and not bool(episode["success"]))

    def choices_at(point: _MissPoint) -> list[str]:
        return [c for c in RECOVERY_CHOICES if c != "back" or point.option > 0]

    for point in (p for p in points if not p.won):  # half the replays for the failed ones
        for choice in choices_at(point):
            if table.replays < branches // 2:
                replay(point, choice)
    saved = {key for key, row in evidence.items() if row.saves}
    for point in _control_plan(points, {option for option, _choice in saved}):
        for choice in choices_at(point):
            if (point.option, choice) in saved and table.replays < branches:
                replay(point, choice)
    for (option, _choice), row in sorted(evidence.items()):
        row.failed_points = sum(1 for p in points if p.option == option and not p.won)
        row.won_points = sum(1 for p in points if p.option == option and p.won)
        table.evidence.setdefault(names[option], []).append(row)
    for node, rows in table.evidence.items():
        best = max(rows, key=lambda r: (r.expected_gain, r.choice == "retry"))
        if best.expected_gain >= min_gain:
            table.choices[node] = best.choice
    return table
