"""The learned high level's warm start beyond plain cloning: the DAgger rounds (how episodes
split, how the clone's own choices are labelled, their noise, that they are reproducible)
and the synthetic decisions that make the clone follow the option that ran last.

The semi-MDP runs on the scripted task of the recovery tests (options that reach their
termination at once, a goal of standing still for two steps), so that every label and
count is known; the real env's rounds are exercised by ``benchmarks/high_level_variants.py``
(``learned_dagger_hold``).
"""

from __future__ import annotations

import numpy as np
import pytest

from stages.train.config import HighLevelConfig
from stages.train.high_level import SemiMdpEnv, new_high_level_model
from stages.train.high_level_imitation import (
    TeacherData,
    clone_teacher,
    demo_order,
    imitate,
    imitation_rounds,
    sampling_actor,
    teacher_rollouts,
)
from tests.train.scripted_options import OneStepLibrary, StandStillGoalEnv


def scripted_semi() -> SemiMdpEnv:
    """A, B, C, then the hold meets the goal; four decisions at most."""
    return SemiMdpEnv(StandStillGoalEnv(), OneStepLibrary(["A", "B", "C"]), max_decisions=4,  # type: ignore[arg-type]
                      masking=False, after_last="hold", hold_after=3)  # fmt: skip


def last_option(obs: np.ndarray, n: int) -> int | None:
    """The "last option" one-hot of a high-level observation (base size 1 here)."""
    k = int(np.argmax(obs[1 : 1 + n + 1]))
    return None if k == n else k


def test_the_warm_start_episodes_split_over_the_rounds_in_order() -> None:
    episodes = list(range(100, 116))
    assert imitation_rounds(episodes, 1) == [episodes]
    assert imitation_rounds(episodes, 2) == [episodes[:8], episodes[8:]]
    assert [len(r) for r in imitation_rounds(episodes[:5], 3)] == [2, 2, 1]
    assert sum(imitation_rounds(episodes[:5], 3), []) == episodes[:5]
    for bad in (0, 17):
        with pytest.raises(ValueError, match=f"{bad} imitation rounds for 16 episodes"):
            imitation_rounds(episodes, bad)
    with pytest.raises(ValueError, match="imitation_rounds=3 is more than imitation_episodes=2"):
        HighLevelConfig(imitation_episodes=2, imitation_rounds=3)


def test_the_clones_own_choices_run_and_are_labelled_with_the_demo_order() -> None:
    semi = scripted_semi()
    teacher = teacher_rollouts(semi, [1], gamma=1.0)
    assert teacher.actions.tolist() == [0, 1, 2] and teacher.goals == 1
    assert teacher.off_order == 0
    # an actor that runs A every time: the labels say what the demo order does after A
    acted = teacher_rollouts(semi, [1, 2], gamma=1.0, actor=lambda obs, mask, label: 0)
    assert acted.actions.tolist() == [0, 1, 1, 1] * 2
    # the decision that spends the last of the four holds still, and holding is the goal
    assert acted.off_order == 6 and acted.goals == 2
    for obs, label in zip(acted.observations, acted.actions, strict=True):
        assert last_option(obs, 3) in (None, 0)  # only A ever ran
        assert label == demo_order(last_option(obs, 3), 3)
    # the actor's episodes earn what they earned: 4 decisions, then 2 held steps to the goal
    assert acted.returns.tolist() == [6, 5, 4, 3] * 2
    both = teacher.joined(acted)
    assert len(both.actions) == 11 and both.episodes == 3 and both.goals == 3
    assert both.off_order == 6


def test_a_dagger_round_relabels_the_clones_episodes_and_is_reproducible() -> None:
    config = HighLevelConfig(
        decisions=0, imitation_episodes=6, imitation_rounds=2, imitation_epochs=100,
        n_steps=8, batch_size=4,
    )  # fmt: skip
    results = []
    for _ in range(2):
        semi = scripted_semi()
        model = new_high_level_model(semi, config, seed=3)
        rounds = imitation_rounds([11, 12, 13, 14, 15, 16], config.imitation_rounds)
        data, notes = imitate(model, semi, rounds, config, seed=3)
        results.append((data, notes, semi.env_steps))
    (data, notes, steps), (again, notes_again, steps_again) = results
    assert data.episodes == 6 and notes == notes_again and steps == steps_again
    assert np.array_equal(data.actions, again.actions)
    assert np.array_equal(data.observations, again.observations)
    assert notes[0].startswith("the demo order reached the goal in 3/3")
    assert notes[1].startswith("DAgger round 1: the clone reached the goal in")
    # every decision, the teacher's and the clone's, carries the demo order's label
    for obs, label in zip(data.observations, data.actions, strict=True):
        assert label == demo_order(last_option(obs, 3), 3)
    # cloned on both rounds, the policy gives the demo order's choice in every state seen
    chosen, _ = model.predict(data.observations, deterministic=True)
    assert chosen.tolist() == data.actions.tolist()


def test_the_rounds_noise_runs_options_near_the_demo_orders_choice() -> None:
    semi = scripted_semi()
    model = new_high_level_model(semi, HighLevelConfig(n_steps=8, batch_size=4), seed=0)
    obs, mask = semi.reset(seed=0)[0], np.ones(3, dtype=bool)
    strays = sampling_actor(model, np.random.default_rng(0), noise=1.0)
    # after A (label B): a retry of A or a skip to C, never the demo order's B
    assert {strays(obs, mask, 1) for _ in range(40)} == {0, 2}
    assert {strays(obs, np.array([True, True, False]), 1) for _ in range(20)} == {0}
    # masks rule out every neighbour: the clone's own distribution decides
    assert strays(obs, np.array([False, True, False]), 1) == 1
    plain = sampling_actor(model, np.random.default_rng(0))
    again = sampling_actor(model, np.random.default_rng(0))
    picks = [plain(obs, mask, 1) for _ in range(30)]
    assert picks == [again(obs, mask, 1) for _ in range(30)]  # its own generator
    assert set(picks) <= {0, 1, 2} and len(set(picks)) > 1  # the untrained policy's spread


def phase_teacher() -> TeacherData:
    """The demo order's decisions where the env observation (x = 5 x the phase) tells the
    phase as well as the one-hot does: None -> A, A -> B, B -> C; the episodes end with C,
    so no decision ever comes after it."""
    rows, labels = [], []
    for phase, last in enumerate([None, 0, 1]):
        for _ in range(8):
            onehot = np.zeros(4, dtype=np.float32)
            onehot[3 if last is None else last] = 1.0
            rows.append(np.concatenate([[5.0 * phase], onehot, [0.0]]).astype(np.float32))
            labels.append(demo_order(last, 3))
    n = len(rows)
    return TeacherData(
        observations=np.asarray(rows), actions=np.asarray(labels), masks=np.ones((n, 3), bool),
        returns=np.zeros(n, np.float32), goals=0, episodes=1, masked=0, base_size=1,
    )  # fmt: skip


def test_synthetic_decisions_teach_the_clone_the_order_after_every_option() -> None:
    config = HighLevelConfig(n_steps=8, batch_size=8)
    teacher = phase_teacher()
    # every last option (C, which no decision came after, too), missed or not, with the
    # position of every phase: options that overshot or stopped short
    grid = np.array(
        [np.concatenate([[x], np.eye(4)[k], [missed]]) for k in range(4) for missed in (0, 1)
         for x in (0.0, 5.0, 10.0)], dtype=np.float32,
    )  # fmt: skip
    expected = [demo_order(None if k == 3 else k, 3) for k in range(4) for _ in range(6)]
    answers = {}
    for synthetic in (0.0, 0.5):
        model = new_high_level_model(scripted_semi(), config, seed=1)
        clone_teacher(model, teacher, epochs=300, batch_size=8, learning_rate=1e-3, seed=1,
                      synthetic=synthetic)  # fmt: skip
        chosen, _ = model.predict(grid, deterministic=True)
        answers[synthetic] = chosen.tolist()
    assert answers[0.5] == expected
    assert answers[0.0] != expected  # read the position as the phase, or guessed after C
