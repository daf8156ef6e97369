"""The learned recovery: which replays it runs, which choice it takes, how controllers apply it.

The replays run on a scripted stand-in for the task (``run_episodes`` reads the controller's
change and returns the outcome the script says), so the learning rule is tested exactly;
the controllers on the real env are exercised by ``benchmarks/high_level_variants.py``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from stages.train.high_level_recovery import (
    OneChangeChain,
    RecoveringChain,
    RecoveryTable,
    _Recovery,
    forced_options,
    learn_recovery,
)
from tests.train.scripted_options import (
    Library,
    OneStepLibrary,
    StandStillGoalEnv,
    StillEnv,
)


def link(index: int, node: str, reached: bool, **extra: Any) -> dict[str, Any]:
    return {"option": node, "index": index, "reached": reached, "steps": 10, **extra}


class Script:
    """Seeds 1-2 fail and 3-5 win, each after option B (index 1) missed its termination; seed
    6 wins without a miss. ``outcome[(choice, won)]``: what a change after B's miss does to
    an episode the chain failed (won=False) or won."""

    def __init__(
        self, outcome: dict[tuple[str, bool], bool], first_won: int = 3, no_miss: int = 6
    ) -> None:
        self.outcome, self.first_won, self.no_miss = outcome, first_won, no_miss
        self.replayed: list[tuple[int, str]] = []

    def __call__(self, controller: Any, seeds: list[int]) -> list[dict[str, Any]]:
        out = []
        for seed in seeds:
            won = seed >= self.first_won
            links = [link(0, "A", True), link(1, "B", seed == self.no_miss), link(2, "C", True)]
            if isinstance(controller, OneChangeChain):
                assert controller.at == 2  # changed after B's link
                choice = "retry" if controller.choice == 1 else "back"  # B again, or A
                self.replayed.append((seed, choice))
                won = self.outcome[(choice, won)]
            out.append({"seed": seed, "success": won, "steps": 100, "links": links})
        return out


SEEDS = [1, 2, 3, 4, 5, 6]


def test_a_choice_that_saves_failed_episodes_and_breaks_none_is_taken() -> None:
    script = Script({("back", False): True, ("back", True): True,
                     ("retry", False): False, ("retry", True): False})  # fmt: skip
    table = learn_recovery(Library(["A", "B", "C"]), 0, script, SEEDS, branches=16)
    assert table.choices == {"B": "back"}
    rows = {r.choice: r for r in table.evidence["B"]}
    # both choices at both failed episodes, then back (which saved) on the 3 won ones
    assert (rows["back"].saves, rows["back"].controls, rows["back"].breaks) == (2, 3, 0)
    assert (rows["back"].failed_points, rows["back"].won_points) == (2, 3)
    assert rows["back"].expected_gain == pytest.approx(2 * 1.0 - 3 * (1 / 5))
    assert (rows["retry"].saves, rows["retry"].controls) == (0, 0)
    assert sorted(script.replayed) == [(1, "back"), (1, "retry"), (2, "back"), (2, "retry"),
                                       (3, "back"), (4, "back"), (5, "back")]  # fmt: skip
    assert table.replays == 7 and table.episodes == 6
    assert table.env_steps == 100 * (6 + 7)  # the chain's episodes and the replays
    assert RecoveryTable.from_dict(table.as_dict()) == table
    assert "B: back" in table.summary()


def test_a_choice_that_breaks_won_episodes_is_not_taken() -> None:
    script = Script({("back", False): True, ("back", True): False,
                     ("retry", False): False, ("retry", True): True})  # fmt: skip
    table = learn_recovery(Library(["A", "B", "C"]), 0, script, SEEDS, branches=16)
    assert table.choices == {}
    rows = {r.choice: r for r in table.evidence["B"]}
    assert (rows["back"].saves, rows["back"].breaks) == (2, 3)
    assert rows["back"].expected_gain < 0


def test_a_choice_checked_on_too_few_of_its_won_episodes_is_not_taken() -> None:
    """Two failed and ten won episodes miss B; six replays: three at the failed ones (back
    saves one of one), three at won ones (none broken). Taken at every miss of B, back would
    save 2 and, at the cautious rate (0 + 1) / (3 + 2), lose 2 of the 10: no gain."""
    script = Script({("back", False): True, ("back", True): True,
                     ("retry", False): False, ("retry", True): True}, no_miss=0)  # fmt: skip
    seeds = list(range(1, 13))
    table = learn_recovery(Library(["A", "B", "C"]), 0, script, seeds, branches=6)
    rows = {r.choice: r for r in table.evidence["B"]}
    assert (rows["back"].saves, rows["back"].controls, rows["back"].won_points) == (1, 3, 10)
    assert rows["back"].expected_gain == pytest.approx(0.0) and table.choices == {}
    table = learn_recovery(Library(["A", "B", "C"]), 0, script, seeds, branches=1)
    assert table.replays == 0 and table.choices == {}  # half of one replay is none


def test_forced_options_and_the_controllers_queue() -> None:
    assert forced_options("retry", 3) == [3]
    assert forced_options("back", 3) == [2, 3] and forced_options("back", 0) == [0]
    with pytest.raises(ValueError, match="'skip': not a recovery choice"):
        forced_options("skip", 1)
    recovery = _Recovery(RecoveryTable(choices={"B": "back"}))
    assert recovery.next_option([link(0, "A", True)]) is None  # reached: go on
    assert recovery.next_option([link(1, "B", False, env_reason="fell")]) is None
    missed = [link(0, "A", True), link(1, "B", False)]
    assert recovery.next_option(missed) == 0 and recovery.next_option(missed) == 1
    assert recovery.next_option(missed) is None  # B is recovered once per episode
    recovery.restart()
    assert recovery.next_option(missed) == 0


def test_the_recovering_chain_goes_on_in_the_trees_order_after_the_recovery() -> None:
    import numpy as np

    library: Any = Library(["A", "B", "C"])
    chain = RecoveringChain(library, 0, RecoveryTable(choices={"B": "retry"}))
    chain._restart()
    none = np.zeros(1)
    order = [chain._next_option(none, none)]
    chain.runner.links.append(link(0, "A", True))
    order.append(chain._next_option(none, none))
    chain.runner.links.append(link(1, "B", False))
    order.append(chain._next_option(none, none))  # B again
    chain.runner.links.append(link(1, "B", False))
    order.append(chain._next_option(none, none))  # then C, not B a third time
    assert order == [0, 1, 1, 2]


class LastOptionModel:
    """A high-level policy that always picks the last option (the teacher's choice once the
    demo order is through), with the observation layout of a 1-feature env and 3 options."""

    observation_space = gym.spaces.Box(0.0, 1.0, (1 + 3 + 2,), dtype=np.float32)

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[int, None]:
        assert obs.shape == self.observation_space.shape
        return 2, None


def test_after_the_last_option_the_learned_sequence_decides_stops_or_holds() -> None:
    from stages.train.high_level import LearnedController

    library = Library(["A", "B", "C"])
    obs, raw = np.zeros(1), np.zeros(1)

    def controller(after: str, links: list[dict[str, Any]]) -> LearnedController:
        made = LearnedController(library, LastOptionModel(), False, 2.0, 10, hold_after=3,
                                 after_last=after)  # fmt: skip
        made.runner.links = links
        return made

    reached_last = [link(0, "A", True), link(1, "B", True), link(2, "C", True)]
    missed_last = [*reached_last[:2], link(2, "C", False)]
    for after in ("stop", "hold"):
        assert controller(after, reached_last)._next_option(obs, raw) is None  # it holds
        assert controller(after, missed_last)._next_option(obs, raw) == 2  # the policy decides
        assert controller(after, reached_last[:2])._next_option(obs, raw) == 2  # not there yet
    assert controller("decide", reached_last)._next_option(obs, raw) == 2  # C again
    # after the hold, with the episode still running: "stop" is done, "hold" decides on
    stop, hold = controller("stop", reached_last), controller("hold", reached_last)
    assert not stop._goes_on_after_hold()
    assert hold._goes_on_after_hold() and hold._next_option(obs, raw) == 2
    assert not hold._goes_on_after_hold()  # once: then it decides until its limit
    with pytest.raises(ValueError, match="after_last='never': one of decide, stop, hold"):
        controller("never", [])


@pytest.mark.parametrize(
    ("after", "decisions", "holds"), [("decide", 10, 3), ("stop", 1, 3), ("hold", 10, 6)]
)
def test_a_learned_episode_holds_then_decides_on_only_with_hold(
    after: str, decisions: int, holds: int
) -> None:
    from stages.train.high_level import LearnedController

    controller = LearnedController(OneStepLibrary(["A", "B", "C"]), LastOptionModel(), False,
                                   2.0, 10, hold_after=3, after_last=after)  # fmt: skip
    env = StillEnv()
    controller.reset(env)  # type: ignore[arg-type]
    actions = []
    while (action := controller.act(np.zeros(1), env)) is not None:  # type: ignore[arg-type]
        actions.append(float(action[0]))
    assert len(controller.links) == decisions  # C every time, reached at once
    assert actions.count(0.0) == holds and actions.count(1.0) == decisions


@pytest.mark.parametrize(
    ("after", "goal", "decisions", "held", "success"),
    [
        ("decide", True, 4, 2, True),  # C again until the last decision, then the hold
        ("stop", True, 3, 2, True),  # A, B, C, then the hold meets the goal
        ("hold", True, 3, 2, True),
        ("decide", False, 4, 3, False),  # no goal: one hold, after the last decision
        ("stop", False, 3, 3, False),  # the hold ends the episode
        ("hold", False, 4, 6, False),  # it holds, decides on, and holds after its last
    ],
)
def test_the_semi_mdp_ends_its_episodes_as_the_deployed_controller_does(
    after: str, goal: bool, decisions: int, held: int, success: bool
) -> None:
    from stages.train.high_level import SemiMdpEnv

    semi = SemiMdpEnv(StandStillGoalEnv(goal), OneStepLibrary(["A", "B", "C"]), max_decisions=4,  # type: ignore[arg-type]
                      masking=False, after_last=after, hold_after=3)  # fmt: skip
    semi.reset(seed=0)
    order, holds, total, done, info = [], 0, 0.0, False, {}
    while not done:
        k = min(len(order), 2)  # the demo order: A, B, C, then C again
        _, reward, terminated, truncated, info = semi.step(k)
        order.append(k)
        holds += info["held_steps"]
        total += reward
        done = terminated or truncated
    assert len(order) == decisions and holds == held and info["is_success"] is success
    assert total == decisions + held  # the hold's steps earn the task reward too
    assert semi.env_steps == decisions + held
    with pytest.raises(ValueError, match="after_last='never'"):
        SemiMdpEnv(StandStillGoalEnv(), OneStepLibrary(["A"]), 2, after_last="never")  # type: ignore[arg-type]


def test_each_learned_benchmark_variant_trains_under_the_rule_it_is_named_for() -> None:
    from benchmarks.high_level_variants import AFTER_LAST_OF, VARIANTS, _high_level_settings
    from stages.train.config import HighLevelConfig

    base = HighLevelConfig(after_last="stop", masking=True)
    assert set(AFTER_LAST_OF) <= set(VARIANTS)
    trained = {v: _high_level_settings(v, base) for v in AFTER_LAST_OF}
    assert trained["learned_tuned_hold"].after_last == "hold"
    assert trained["learned_tuned_stop"].after_last == "stop"
    # session 17's way: the hold controller on the policy trained in the deciding semi-MDP
    assert AFTER_LAST_OF["learned_hold_decide_trained"] == ("decide", "hold")
    assert trained["learned_hold_decide_trained"] == trained["learned_tuned"]  # one training
    assert trained["learned_recovery_hold"] == trained["learned_tuned_hold"]
    clone = trained["learned_clone_hold"]  # the hold-trained warm start before fine-tuning
    assert clone.decisions == 0 and clone.after_last == "hold"
    assert trained["learned_tuned_hold"].decisions == base.decisions > 0
    # DAgger: the hold-trained policy with the warm start in two rounds, before and after PPO
    dagger, noisy = trained["learned_dagger_hold"], trained["learned_dagger_noise_hold"]
    assert dagger == trained["learned_tuned_hold"].model_copy(update={"imitation_rounds": 2})
    assert noisy == dagger.model_copy(update={"imitation_noise": 0.1})
    assert trained["learned_dagger_noise_clone_hold"] == noisy.model_copy(update={"decisions": 0})
    swap = trained["learned_synthetic_hold"]
    assert swap == trained["learned_tuned_hold"].model_copy(update={"imitation_synthetic": 0.5})
    assert base.imitation_synthetic == 0.5  # the default since session 19
    assert trained["learned_synthetic_clone_hold"] == swap.model_copy(update={"decisions": 0})
    plain = trained["learned_episodes_only_hold"]
    assert plain == swap.model_copy(update={"imitation_synthetic": 0.0})
    assert base.imitation_rounds == 1
    assert not any(settings.masking for settings in trained.values())
    for older in ("learned_scratch", "learned_clone", "learned_tuned_masked"):  # as before
        assert _high_level_settings(older, base).after_last == "decide"
