"""A node's termination as it is evaluated along one option run: plain or latched.

A plain termination holds at a state when its expression does. A *latched* one (what the
demo backend's "reached" mode writes) is a conjunction of gates, each of which counts once
it has held at any step since the option started: ``base_x > 4.78 and shovel_h < 1.37``
ends the option when the chassis has passed 4.78 m *and* the shovel has been lowered at
some point, not only when both hold at the same instant. Without the latch an imitating
option that lowered the shovel a second early and lifted it again drove on past its end
and reversed to find the conjunction (seen in chain replays).

The gates are the top-level ``and`` operands, each compiled by the safe expression compiler
(:mod:`stages.reward.expression`); the latch lives here, not in the expression language,
because it is state over an option's run.

A gate that is one comparison (``a > b``, ``a < b``, also ``>=`` and ``<=``) is evaluated as
its *margin* (``a - b``, or ``b - a``), which is positive exactly where the comparison holds;
the best margin of each gate over the run is kept, so a run that ends unterminated can say
which gates it missed and by how much (:meth:`Termination.shortfalls`), in the feature's
units. This is what sizes tolerances against what the servos really reach. The same margins
say when a run has stalled: :attr:`Termination.steps_without_progress` counts the steps since
some unreached gate last came :data:`STALL_PROGRESS` closer (a gate that is no comparison
counts as progressing, since nothing says otherwise).
"""

from __future__ import annotations

import ast
from collections.abc import Sequence

import numpy as np

from stages.reward.expression import CompiledExpression, compile_expression, parse_expression

#: A gate's margin must grow by this much (m or rad) to count as progress towards it.
STALL_PROGRESS = 1e-3

_MARGINS: dict[type[ast.cmpop], tuple[bool, bool]] = {
    # comparison -> (margin is left - right, the comparison holds at a zero margin)
    ast.Gt: (True, False),
    ast.GtE: (True, True),
    ast.Lt: (False, False),
    ast.LtE: (False, True),
}


def margin_text(gate: str) -> tuple[str, bool] | None:
    """``(margin expression, holds at zero)`` of a single-comparison gate, else None."""
    body = parse_expression(gate).body
    if not (isinstance(body, ast.Compare) and len(body.ops) == 1):
        return None
    rule = _MARGINS.get(type(body.ops[0]))
    if rule is None:
        return None
    left, right = ast.unparse(body.left), ast.unparse(body.comparators[0])
    first, second = (left, right) if rule[0] else (right, left)
    return f"({first}) - ({second})", rule[1]


def gate_texts(text: str) -> list[str]:
    """The top-level ``and`` operands of ``text`` (the whole text when it is no conjunction)."""
    body = parse_expression(text).body
    if isinstance(body, ast.BoolOp) and isinstance(body.op, ast.And):
        return [ast.unparse(value) for value in body.values]
    return [text.strip()]


class Termination:
    """``text`` compiled for one option run; ``latched`` makes each gate count once reached.

    - :meth:`holds`: the expression at one state, no history (masks, "already done here").
    - :meth:`reset` / :meth:`step`: along a run, one state at a time.
    - ``termination(frames)``: per frame of a whole run (frame 0 its start), 1.0 where the run
      has terminated by that frame under the same rule, so validation can treat it like a
      compiled expression.
    """

    def __init__(
        self,
        text: str,
        feature_names: Sequence[str],
        groups: dict[str, list[str]],
        latched: bool = False,
    ) -> None:
        self.latched = latched
        self.expression: CompiledExpression = compile_expression(text, feature_names, groups)
        self.gate_texts = gate_texts(text) if latched else [text.strip()]
        self.gates = (
            [compile_expression(g, feature_names, groups) for g in self.gate_texts]
            if latched
            else [self.expression]
        )
        # a comparison gate runs as its margin (see the module docstring): same verdict
        self._margins: list[tuple[CompiledExpression, bool] | None] = []
        for gate in self.gate_texts if latched else []:
            margin = margin_text(gate)
            self._margins.append(
                None
                if margin is None
                else (compile_expression(margin[0], feature_names, groups), margin[1])
            )
        self._hit = np.zeros(len(self.gates), dtype=bool)
        self._best = np.full(len(self.gates), -np.inf)
        self._progress_mark = np.full(len(self.gates), -np.inf)
        self.steps_without_progress = 0

    def holds(self, raw: np.ndarray, prev: np.ndarray | None = None) -> bool:
        return bool(self.expression(raw, prev) > 0.5)

    def reset(self) -> None:
        self._hit[:] = False
        self._best[:] = -np.inf
        self._progress_mark[:] = -np.inf
        self.steps_without_progress = 0

    def step(self, raw: np.ndarray, prev: np.ndarray | None = None) -> bool:
        """Has the run terminated at ``raw`` (with every earlier state of the run seen)?"""
        if not self.latched:
            return self.holds(raw, prev)
        progressed = False
        for i, gate in enumerate(self.gates):
            if self._hit[i]:
                continue
            margin = self._margins[i]
            if margin is None:
                self._hit[i] = gate(raw, prev) > 0.5
                progressed = True
                continue
            value = float(margin[0](raw, prev))
            self._best[i] = max(self._best[i], value)
            if value > self._progress_mark[i] + STALL_PROGRESS:
                self._progress_mark[i] = value
                progressed = True
            self._hit[i] = value > 0 or (margin[1] and value == 0)
        self.steps_without_progress = 0 if progressed else self.steps_without_progress + 1
        return bool(self._hit.all())

    def missed_features(self) -> list[str]:
        """The features the gates not reached yet in this run compare (without latching: every
        feature of the expression), so a controller can tell a drive that stopped short
        (``base_x``) from an arm pose a few hundredths off."""
        if not self.latched:
            return list(self.expression.features_used)
        missed = zip(self.gates, self._hit, strict=True)
        return sorted({name for gate, hit in missed if not hit for name in gate.features_used})

    def shortfalls(self) -> dict[str, float | None]:
        """The gates of this run not reached yet: by how much each fell short at its best
        (feature units; None for a gate that is no single comparison or was never seen)."""
        if not self.latched:
            return {}
        out: dict[str, float | None] = {}
        for text, hit, best in zip(self.gate_texts, self._hit, self._best, strict=True):
            if not hit:
                out[text] = round(-float(best), 4) if np.isfinite(best) else None
        return out

    def __call__(self, frames: np.ndarray, prev: np.ndarray | None = None) -> np.ndarray:
        if not self.latched:
            return self.expression(frames, prev)
        hits = np.stack([np.asarray(g(frames, prev)) > 0.5 for g in self.gates])
        return np.logical_and.reduce(np.maximum.accumulate(hits, axis=1), axis=0).astype(np.float64)
