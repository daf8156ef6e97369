"""Latched terminations: each gate of a conjunction counts once it has held during the run."""

from __future__ import annotations

import numpy as np
import pytest

from env.features import feature_groups
from stages.reward.expression import ExpressionError
from stages.reward.termination import Termination, gate_texts

from .fakes import NAMES

X, H = NAMES.index("base_x"), NAMES.index("shovel_h")


def frames_of(xs, hs):
    frames = np.zeros((len(xs), len(NAMES)))
    frames[:, X], frames[:, H] = xs, hs
    return frames


def make(text, latched):
    return Termination(text, NAMES, feature_groups(), latched=latched)


def test_gates_are_the_top_level_conjuncts():
    assert gate_texts("base_x > 4.7 and shovel_h < 1.37") == ["base_x > 4.7", "shovel_h < 1.37"]
    assert gate_texts("base_x > 4.7 or shovel_h < 1.37") == ["base_x > 4.7 or shovel_h < 1.37"]
    assert gate_texts(" base_x > 1 ") == ["base_x > 1"]
    with pytest.raises(ExpressionError):
        make("base_x > 1 and __import__('os')", latched=True)


def test_a_gate_reached_earlier_still_counts_when_latched():
    # the shovel dips below 1.37 before the chassis passes 4.7 m, then rises again
    run = frames_of([4.0, 4.5, 4.6, 4.8, 5.0], [2.1, 1.35, 2.1, 2.1, 2.1])
    latched, plain = (
        make("base_x > 4.7 and shovel_h < 1.37", True),
        make("base_x > 4.7 and shovel_h < 1.37", False),
    )
    assert list(latched(run)) == [0, 0, 0, 1, 1]
    assert list(plain(run)) == [0, 0, 0, 0, 0]
    latched.reset()
    steps = [latched.step(run[i], run[i - 1]) for i in range(1, len(run))]
    assert steps == [False, False, True, True]
    assert not latched.holds(run[3])  # one state alone: the shovel is up there
    latched.reset()  # a new run forgets the dip
    assert not latched.step(run[3], run[2])


def test_plain_and_latched_agree_on_a_single_condition():
    run = frames_of([4.0, 4.8, 4.6], [0, 0, 0])
    plain, latched = make("base_x > 4.7", False), make("base_x > 4.7", True)
    assert list(plain(run)) == [0, 1, 0]
    assert list(latched(run)) == [0, 1, 1]  # latched: once passed, done


def test_an_unreached_gate_reports_its_best_shortfall():
    # the chassis gets to 4.66 m at best (0.04 short of 4.7); the shovel dips below 1.37
    run = frames_of([4.0, 4.66, 4.6], [2.1, 1.30, 2.1])
    latched = make("base_x > 4.7 and shovel_h < 1.37 and abs(shovel_h - 1) < 0.5", True)
    assert [latched.step(run[i], run[i - 1]) for i in range(1, len(run))] == [False, False]
    assert latched.shortfalls() == {"base_x > 4.7": 0.04}
    latched.reset()
    assert latched.shortfalls() == {
        "base_x > 4.7": None,
        "shovel_h < 1.37": None,
        "abs(shovel_h - 1) < 0.5": None,
    }


@pytest.mark.parametrize(
    ("text", "x", "holds"),
    [
        ("base_x > 4.7", 4.7, False),
        ("base_x >= 4.7", 4.7, True),
        ("base_x < 4.7", 4.7, False),
        ("base_x <= 4.7", 4.7, True),
        ("4.7 < base_x", 4.8, True),
        ("base_x > 4.7 or shovel_h < 0", 4.8, True),  # no single comparison: the plain verdict
    ],
)
def test_a_gate_run_as_its_margin_gives_the_comparisons_verdict(text, x, holds):
    latched = make(f"{text} and shovel_h < 5", True)
    frame = frames_of([x], [0])[0]
    assert latched.step(frame, frame) == holds
    assert latched.holds(frame) == holds


def test_a_run_that_comes_no_closer_to_its_gates_counts_as_stalled():
    # the chassis creeps up to 4.5 m, then sits there; the shovel gate is reached at once
    xs = [4.0, 4.2, 4.4, 4.5, 4.5005, 4.5, 4.5]
    run = frames_of(xs, [1.0] * len(xs))
    latched = make("base_x > 4.7 and shovel_h < 1.37", True)
    counts = []
    for i in range(1, len(run)):
        latched.step(run[i], run[i - 1])
        counts.append(latched.steps_without_progress)
    assert counts == [0, 0, 0, 1, 2, 3]  # half a millimetre is no progress
    latched.reset()
    assert latched.steps_without_progress == 0
