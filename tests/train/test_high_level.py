"""The high level over trained options: chain, semi-MDP env with masks, learned controller."""

from __future__ import annotations

import numpy as np
import pytest

from env.features import feature_names
from stages.train.config import HighLevelConfig, OptionsTrainConfig
from stages.train.high_level import (
    ChainController,
    LearnedController,
    OptionLibrary,
    SemiMdpEnv,
    train_high_level,
)
from stages.train.option_env import StartStateEnv
from stages.train.option_plan import option_entries
from stages.train.option_training import OptionJob, train_option
from stages.train.options_backend import OptionsBackend
from stages.train.seeds import PassSeeds
from stages.train.toy_demo import make_demo_context

# 1000 epochs: with 300 the cloned drive stopped 1.5 cm short of its termination under the
# default physics (it reached it under the reference physics; BC on one short demo is marginal)
BC_ONLY = {
    "ppo_steps": 0,
    "eval_episodes": 2,
    "bc": {"epochs": 1000},
    "evaluation": {"episodes": 2},
}


def run_until_done(controller, task_env, seed: int) -> None:
    """One episode of ``controller`` until it is done or the env ends it."""
    obs, _ = task_env.reset(seed=seed)
    controller.reset(task_env)
    while (action := controller.act(obs, task_env)) is not None:
        obs, _, terminated, truncated, _ = task_env.step(action)
        if terminated or truncated:
            break


@pytest.fixture(scope="module")
def cloned(tmp_path_factory):
    """Four options cloned from the scripted demo (no PPO: fast and close to the demo)."""
    tmp_path = tmp_path_factory.mktemp("high_level")
    config = OptionsTrainConfig.model_validate(BC_ONLY)
    ctx = make_demo_context(tmp_path, config)
    backend = OptionsBackend(config)
    plan = backend.plan(ctx)
    arrays, plans = plan.arrays, plan.options
    for p in plans:
        result = train_option(
            OptionJob(
                spec=p.spec,
                config=config.model_dump(),
                seeds=PassSeeds(
                    model=11 + p.index,
                    envs=[21 + p.index],
                    eval_env=31 + p.index,
                    warmup=[],
                    selection=[3, 4],
                    evaluation=[1, 2],
                ),
                out_dir=str(tmp_path / "options"),
                ppo_steps=0,
                bc_observations=p.bc_observations,
                bc_actions=p.bc_actions,
            )
        )
        p.policy = result.policy
    entries = option_entries(plan, ctx.env_config.model_dump())
    library = OptionLibrary(entries, ctx.env_config.model_dump(), feature_names(ctx.env_config))
    task_env = StartStateEnv(ctx.env_config.model_dump(), arrays.states[:1], 0.01, 0.01, seed=0)
    return library, task_env, arrays, plans


def test_chain_runs_every_option_in_order_and_logs_each_link(cloned) -> None:
    library, task_env, _arrays, plans = cloned
    controller = ChainController(library)
    obs, _ = task_env.reset(seed=3)
    controller.reset(task_env)
    steps = 0
    while (action := controller.act(obs, task_env)) is not None:
        obs, _, terminated, truncated, _ = task_env.step(action)
        steps += 1
        assert not (terminated or truncated)
    assert [link["option"] for link in controller.links] == ["1", "2", "3", "4"]
    assert controller.links[0]["reached"]  # the drive
    for link, plan in zip(controller.links, plans, strict=True):
        # a link ends at its termination, or else at its step limit, never anywhere between
        assert link["reached"] or link["steps"] == plan.spec.step_limit
    index = task_env.base.features["q_boom"]
    boom = task_env.base.raw_features()[index]
    start, target = (
        _arrays.features[plans[1].node.start, index],
        plans[1].node.reward.derived.targets["q_boom"],
    )
    assert (boom - start) / (
        target - start
    ) > 0.8  # raised most of the way, even when not within 5 %
    demo_steps = plans[-1].node.end
    assert steps <= sum(p.spec.step_limit for p in plans) and steps >= demo_steps // 2
    raw = task_env.base.raw_features()
    # the chain really did the maneuver: it drove forward and turned the cabin
    assert raw[task_env.base.features["base_x"]] > 0.3
    assert abs(raw[task_env.base.features["q_cabin"]]) > 0.2


def test_a_finished_chain_holds_still_before_it_says_done(cloned) -> None:
    library, task_env, _arrays, _plans = cloned
    runs = {}
    for hold in (0, 4):
        controller = ChainController(library, hold_after=hold)
        obs, _ = task_env.reset(seed=3)
        controller.reset(task_env)
        actions = []
        while (action := controller.act(obs, task_env)) is not None:
            actions.append(np.asarray(action))
            obs, *_ = task_env.step(action)
        runs[hold] = actions
    assert len(runs[4]) == len(runs[0]) + 4
    assert all(not a.any() for a in runs[4][-4:])


def test_masks_allow_the_option_whose_start_is_nearest(cloned) -> None:
    library, task_env, _, _ = cloned
    semi = SemiMdpEnv(task_env, library, max_decisions=8, masking=True, mask_ratio=1.5)
    obs, _ = semi.reset(seed=4)
    # env observation, "which option ran last" (one-hot, or none) and "it missed its end"
    assert obs.shape == (task_env.observation_space.shape[0] + len(library) + 2,)
    mask = semi.action_masks()
    assert mask[0] and not mask.all()
    obs, reward, _terminated, _truncated, info = semi.step(0)
    assert 1 <= info["option_steps"] <= library.entries[0].step_limit
    assert semi.env_steps == info["option_steps"] and np.isfinite(reward)
    assert obs[task_env.observation_space.shape[0] + 0] == 1.0  # "option 1 ran last"
    assert obs[-1] == float(not info["option_reached"])
    assert semi.action_masks()[1]  # after driving, raising the boom may start


def test_learned_high_level_trains_and_picks_options(cloned) -> None:
    library, task_env, _, _ = cloned
    semi = SemiMdpEnv(task_env, library, max_decisions=6, masking=True, mask_ratio=1.5)
    model, curve, cloned = train_high_level(
        semi, HighLevelConfig(decisions=24, n_steps=12, batch_size=6, n_epochs=2), seed=0
    )
    assert semi.env_steps > 0 and curve and all(np.isfinite(r["return"]) for r in curve)
    assert cloned is None  # no teacher given: no warm start
    controller = LearnedController(library, model, masking=True, mask_ratio=1.5, max_decisions=6)
    run_until_done(controller, task_env, seed=9)
    assert 1 <= controller.decisions <= 6
    assert controller.links[0]["option"] == "1"  # only option 1 may start at the task start


def test_a_chain_with_retries_reruns_an_option_that_missed_its_termination(cloned) -> None:
    import copy
    import dataclasses

    library, task_env, _, _ = cloned
    # one step per option: every option runs into its step limit, none reaches its end
    short = copy.copy(library)
    short.entries = [dataclasses.replace(e, step_limit=1) for e in library.entries]
    thrice = [node for node in ("1", "2", "3", "4") for _ in range(3)]
    for retries, expected in ((0, ["1", "2", "3", "4"]), (2, thrice)):
        controller = ChainController(short, retries=retries)
        obs, _ = task_env.reset(seed=3)
        controller.reset(task_env)
        while (action := controller.act(obs, task_env)) is not None:
            obs, *_ = task_env.step(action)
        assert [link["option"] for link in controller.links] == expected
        assert not any(link["reached"] for link in controller.links)


def test_a_travel_only_retry_reruns_a_drive_that_stopped_short_and_not_an_arm_pose(
    cloned,
) -> None:
    import copy

    from env.features import feature_groups
    from stages.reward.termination import Termination
    from stages.train.config import ChainConfig

    library, task_env, _, _ = cloned
    names = list(library.terminations[0].expression.feature_names)
    short = copy.copy(library)
    short.terminations = list(library.terminations)
    # option 1 must drive 100 m (never reached); option 2 must raise the boom to 40 rad
    short.terminations[0] = Termination("base_x > 100", names, feature_groups(), latched=True)
    short.terminations[1] = Termination("q_boom > 40", names, feature_groups(), latched=True)
    controller = ChainController(short, retries=1, retry_features=["base_x"])
    run_until_done(controller, task_env, seed=3)
    ran = [link["option"] for link in controller.links]
    assert ran[:4] == ["1", "1", "2", "3"]  # the drive ran again, the arm pose went on
    assert controller.links[0]["missed_features"] == ["base_x"]
    assert controller.links[2]["missed_features"] == ["q_boom"]
    with pytest.raises(ValueError, match="base_xx: no such feature"):
        ChainConfig.model_validate({"retries": 1, "retry_features": ["base_xx"]})


def test_the_warm_start_clones_the_demo_order_into_the_learned_high_level(cloned) -> None:
    from stages.train.high_level_imitation import clone_into, demo_order, teacher_rollouts

    library, task_env, _, _ = cloned
    # no masks: they may forbid the teacher's next option where a link fell short
    semi = SemiMdpEnv(task_env, library, max_decisions=6, masking=False)
    teacher = teacher_rollouts(semi, [5, 6], gamma=0.99)
    assert teacher.episodes == 2 and len(teacher.actions) >= 8 and 0 <= teacher.masked <= 8
    assert teacher.observations.shape[1] == semi.observation_space.shape[0]
    assert np.isfinite(teacher.returns).all()
    # the teacher's choices are the tree's order, read from the "last option" one-hot
    base = task_env.observation_space.shape[0]
    for obs, action in zip(teacher.observations, teacher.actions, strict=True):
        onehot = obs[base : base + len(library) + 1]
        last = int(np.argmax(onehot))
        assert action == demo_order(None if last == len(library) else last, len(library))
    config = HighLevelConfig(decisions=0, n_steps=12, batch_size=6, imitation_epochs=300)
    model, curve, cloned_weights = train_high_level(
        semi, config, seed=0, warm_start=lambda m: clone_into(m, teacher, config, 0)
    )
    assert curve == [] and cloned_weights is not None  # no fine-tuning: the clone itself
    controller = LearnedController(library, model, masking=False, mask_ratio=1.5, max_decisions=6)
    run_until_done(controller, task_env, seed=9)
    # a uniform policy over four options would give this order with probability 1/256
    assert [link["option"] for link in controller.links][:4] == ["1", "2", "3", "4"]


def test_old_high_level_policies_without_the_missed_flag_still_load(cloned) -> None:
    library, task_env, _, _ = cloned
    old = SemiMdpEnv(task_env, library, max_decisions=6, missed_flag=False)
    new = SemiMdpEnv(task_env, library, max_decisions=6)
    assert new.observation_space.shape[0] == old.observation_space.shape[0] + 1
    model, _, _ = train_high_level(
        old, HighLevelConfig(decisions=12, n_steps=12, batch_size=6, n_epochs=1), seed=0
    )
    controller = LearnedController(library, model, masking=True, mask_ratio=1.5, max_decisions=2)
    obs, _ = task_env.reset(seed=9)
    controller.reset(task_env)
    assert controller.act(obs, task_env) is not None  # the old observation layout is used


def test_episodes_report_how_far_the_robot_strayed_from_the_slab_centre(cloned) -> None:
    from stages.train.evaluation import run_episode, summarize

    library, task_env, _, _ = cloned
    episode = run_episode(task_env, ChainController(library), seed=3, max_steps=400)
    y_end = abs(task_env.base.raw_features()[task_env.base.features["base_y"]])
    assert episode["lateral_offset_end"] == pytest.approx(y_end)
    assert episode["lateral_offset_max"] >= episode["lateral_offset_end"] >= 0.0
    summary = summarize([episode, {**episode, "lateral_offset_max": 1.5, "success": False}])
    assert summary["lateral_offset_max"] == 1.5
    # only episodes that reached the goal count for the offset at the goal
    assert summary["lateral_offset_at_goal_max"] == (y_end if episode["success"] else None)


def test_failed_episodes_are_counted_by_the_option_that_ran_last(cloned) -> None:
    from stages.evaluations import EpisodeSummary
    from stages.train.evaluation import run_episode, summarize

    library, task_env, _, _ = cloned
    episode = run_episode(task_env, ChainController(library), seed=3, max_steps=400)
    raw = task_env.base.raw_features()
    assert episode["end_x"] == pytest.approx(raw[task_env.base.features["base_x"]])
    assert episode["end_y"] == pytest.approx(raw[task_env.base.features["base_y"]])
    assert episode["last_option"] == episode["links"][-1]["option"]
    lost = {**episode, "success": False, "reason": "fell", "last_option": "3"}
    summary = summarize([lost, lost, {**lost, "reason": "collision"}, {**lost, "success": True}])
    assert summary["failures_by_last_option"] == {"3": {"fell": 2, "collision": 1}}
    flat = summarize([{**lost, "last_option": None}])  # a flat policy has no options
    assert flat["failures_by_last_option"] == {"-": {"fell": 1}}
    line = EpisodeSummary.model_validate(
        {
            **summary,
            "failures_by_last_option": {"3": {"fell": 2}, "4": {"fell": 1, "time_limit": 2}},
        }
    ).failure_line()
    assert line == "4 fell 1, time_limit 2; 3 fell 2"


def test_a_link_that_runs_out_of_steps_says_which_gate_it_missed_and_by_how_much(
    cloned,
) -> None:
    import copy

    from env.features import feature_groups
    from stages.reward.termination import Termination
    from stages.train.evaluation import (
        missed_terminations,
        run_episode,
        summarize,
        unreached_links,
    )

    library, task_env, _, _ = cloned
    unreachable = copy.copy(library)  # the fixture's library stays as it is
    unreachable.terminations = list(library.terminations)
    gates = "q_boom > 40 and base_x > -100"  # the boom never gets to 40 rad
    unreachable.terminations[1] = Termination(
        gates,
        list(library.terminations[1].expression.feature_names),
        feature_groups(),
        latched=True,
    )
    episode = run_episode(task_env, ChainController(unreachable), seed=3, max_steps=400)
    link = episode["links"][1]
    assert not link["reached"] and link["steps"] == unreachable.entries[1].step_limit
    boom_best = 40 - link["short_of"]["q_boom > 40"]
    assert set(link["short_of"]) == {"q_boom > 40"} and -2 < boom_best < 2
    missed = summarize([episode, episode])["links"][link["option"]]["missed_gates"]
    assert missed == {
        "q_boom > 40": {"runs": 2, "shortfall_median": link["short_of"]["q_boom > 40"]}
    }
    # the chain went on after the miss: an episode to judge recovery on
    assert episode["missed_terminations"] >= 1
    from stages.train.reevaluation import missed_terminations_of

    recorded = missed_terminations_of(episode["links"])
    assert len(recorded) == episode["missed_terminations"]
    assert recorded[0].model_dump() == {
        "option": link["option"], "position": 1, "steps": link["steps"], "stalled": False,
        "short_of": link["short_of"],
    }  # fmt: skip
    fell = {**episode, "success": False, "reason": "fell", "missed_terminations": 0}
    fell["links"] = [*episode["links"][:1], {**episode["links"][1], "env_reason": "fell"}]
    assert missed_terminations(fell["links"]) == 0  # a fall ends a link; it is no miss
    assert unreached_links(fell["links"]) == 1  # but the link did not reach its gates
    recovered = {**episode, "success": True}
    lost = {**episode, "success": False}
    summary = summarize([recovered, lost, lost, fell])
    assert summary["missed_episode_rate"] == 0.75
    assert summary["goal_rate_after_miss"] == pytest.approx(1 / 3)
    assert summarize([fell])["goal_rate_after_miss"] is None  # nothing to recover from


def test_a_stalled_option_hands_over_before_its_step_limit(cloned) -> None:
    import copy

    from env.features import feature_groups
    from stages.reward.termination import Termination
    from stages.train.evaluation import run_episode

    library, task_env, _, _ = cloned
    stuck = copy.copy(library)
    stuck.terminations = list(library.terminations)
    names = list(library.terminations[1].expression.feature_names)
    # the second option raises the boom and does not drive: the chassis stays where it is
    stuck.terminations[1] = Termination("base_x > 100", names, feature_groups(), latched=True)
    stuck.stall_patience = 3
    links = run_episode(task_env, ChainController(stuck), seed=3, max_steps=400)["links"]
    assert links[1]["stalled"] and not links[1]["reached"]
    assert links[1]["steps"] < stuck.entries[1].step_limit
    stuck.stall_patience = 0
    plain = run_episode(task_env, ChainController(stuck), seed=3, max_steps=400)["links"]
    assert plain[1]["steps"] == stuck.entries[1].step_limit and "stalled" not in plain[1]
    # the high level's semi-MDP ends an option run by the same rule
    stuck.stall_patience = 3
    semi = SemiMdpEnv(task_env, stuck, max_decisions=4, masking=False)
    semi.reset(seed=3)
    semi.step(0)
    _, _, _, _, info = semi.step(1)
    assert not info["option_reached"] and info["option_steps"] < stuck.entries[1].step_limit


def test_a_worker_loads_each_option_policy_once_until_its_file_changes(cloned, tmp_path) -> None:
    import os
    import shutil

    from stages.train.high_level import load_option_policy

    library = cloned[0]
    path = tmp_path / "policy.zip"
    shutil.copy(library.entries[0].policy_path, path)
    first = load_option_policy(str(path))
    assert load_option_policy(str(path)) is first  # the next rollout's library shares it
    shutil.copy(library.entries[1].policy_path, path)  # a later pass rewrote the file
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))
    second = load_option_policy(str(path))
    assert second is not first
    obs = np.zeros(second.observation_space.shape, dtype=np.float32)
    expected = library.policies[1].predict(obs, deterministic=True)[0]
    assert np.allclose(second.predict(obs, deterministic=True)[0], expected)


def test_one_changed_decision_starts_the_chosen_option_and_the_chain_goes_on_from_it(
    cloned,
) -> None:
    import copy
    import dataclasses

    from benchmarks.recovery_headroom import OneChangeChain, change_points

    library, task_env, _, _ = cloned
    short = copy.copy(library)  # every option runs into its step limit: all are misses
    short.entries = [dataclasses.replace(e, step_limit=1) for e in library.entries]
    controller = OneChangeChain(short, 0, at=2, choice=0)  # "back to 1" after 1 and 2
    run_until_done(controller, task_env, seed=3)
    assert [link["option"] for link in controller.links] == ["1", "2", "1", "2", "3", "4"]
    # every missed link is a change point; changes outside the library are left out
    episode = {"links": controller.links[:2]}
    assert change_points(episode, len(short)) == [
        (1, "retry", 0), (1, "skip", 2), (2, "retry", 1), (2, "back", 0), (2, "skip", 3)
    ]  # fmt: skip
    # a link the env ended (a fall) is no choice point
    fell = dict(controller.links[0], env_reason="tipped")
    assert change_points({"links": [fell]}, len(short)) == []
