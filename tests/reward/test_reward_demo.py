"""Demo-derived rewards and their validation, on a fake kinematic env and a synthetic demo."""

from __future__ import annotations

import numpy as np
import pytest

from stages.reward.config import DemoRewardConfig, ValidationSettings
from stages.reward.derive import derive_reward, rank_changes, segment_frames
from stages.reward.expression import compile_expression
from stages.reward.validation import Baselines, make_baselines, validate_reward

from .fakes import NAMES, FakeRollouts, demo_frames


@pytest.fixture(scope="module")
def demo():
    frames, actions, bounds = demo_frames()
    return frames, actions, bounds


def test_ranking_finds_the_feature_each_phase_moves(demo):
    frames, _, bounds = demo
    top = [rank_changes(frames, NAMES, s, e)[0][0] for s, e in bounds]
    assert top == ["base_x", "q_boom", "front_left_wheel_clearance"]


def test_derived_reward_pays_the_demo_about_the_progress_scale(demo):
    frames, _, bounds = demo
    config = DemoRewardConfig(stability_weight=0.0)
    start, end = bounds[1]
    derived = derive_reward(frames, NAMES, start, end, config)
    assert derived.features == ["q_boom"]
    reward = compile_expression(derived.expression)
    seg = segment_frames(frames, start, end)
    assert reward(seg[1:], seg[:-1]).sum() == pytest.approx(config.progress_scale, rel=0.02)
    done = compile_expression(derived.termination)(seg)
    assert done[0] == 0 and done[-1] == 1
    # tolerance: 15 % of the change, so the last ~15 % of the motion counts as done
    assert 0.05 < done.mean() < 0.3
    assert derived.step_limit == 2 * (end - start) + 10


def test_every_phase_validates_against_hold_and_random(demo):
    frames, _, bounds = demo
    source = FakeRollouts(frames)
    config = DemoRewardConfig()
    for i, (start, end) in enumerate(bounds):
        derived = derive_reward(frames, NAMES, start, end, config)
        seg = segment_frames(frames, start, end)
        baselines = make_baselines(source, start, len(seg) - 1, config.validation, seed=i)
        result = validate_reward(
            compile_expression(derived.expression),
            compile_expression(derived.termination),
            seg,
            baselines,
            config.validation,
        )
        assert result.passed, result
        assert result.returns.demo > 8
        assert abs(result.returns.hold) < 1e-9
        assert len(result.returns.random) == 2
    assert source.calls == 3 * 3


def test_rewards_that_ignore_the_demo_fail_with_the_right_check(demo):
    frames, _, bounds = demo
    start, end = bounds[0]
    seg = segment_frames(frames, start, end)
    settings = ValidationSettings()
    baselines = make_baselines(FakeRollouts(frames), start, len(seg) - 1, settings, seed=0)
    good_term = compile_expression(
        derive_reward(frames, NAMES, start, end, DemoRewardConfig()).termination
    )

    def check(reward: str, termination=good_term):
        return validate_reward(compile_expression(reward), termination, seg, baselines, settings)

    constant = check("1")  # holding still and random actions earn as much as the demo
    assert not constant.passed and constant.failed == ["beats_hold", "beats_random"]
    backwards = check("prev_base_x - base_x")
    assert not backwards.passed and "beats_hold" in backwards.failed
    forward = check("base_x - prev_base_x")
    assert forward.passed
    infinite = check("log(base_x - 1)")  # base_x starts at 0: log of a negative
    assert "finite" in infinite.failed
    always_done = check("base_x - prev_base_x", compile_expression("base_z > 0"))
    assert "termination_false_at_start" in always_done.failed
    assert "hold_does_not_terminate" in always_done.failed
    never_done = check("base_x - prev_base_x", compile_expression("base_z < 0"))
    assert never_done.failed == ["termination_true_at_end"]


def test_validation_without_env_checks_only_the_demo(demo):
    frames, _, bounds = demo
    start, end = bounds[2]
    seg = segment_frames(frames, start, end)
    derived = derive_reward(frames, NAMES, start, end, DemoRewardConfig())
    result = validate_reward(
        compile_expression(derived.expression),
        compile_expression(derived.termination),
        seg,
        Baselines(hold=None),
        ValidationSettings(use_env=False),
    )
    assert result.passed and not result.env_baselines
    assert "beats_hold" not in result.checks


def test_early_ending_rollouts_are_scored_over_what_they_ran(demo):
    frames, _, bounds = demo
    start, end = bounds[0]
    baselines = make_baselines(
        FakeRollouts(frames, fall_after=3), start, end - start, ValidationSettings(), seed=1
    )
    assert all(len(r) == 4 for r in baselines.random)


def test_static_segment_gets_a_keep_still_reward_that_is_reported_weak():
    frames = np.zeros((30, len(NAMES)))
    frames[:, 0] = np.linspace(0, 3, 30)  # base_x moves, but not in [10, 20)
    frames[10:20, 0] = frames[10, 0]
    frames[20:, 0] = frames[20:, 0] - (frames[20, 0] - frames[10, 0])
    derived = derive_reward(frames, NAMES, 10, 19, DemoRewardConfig())
    assert derived.weak and derived.features == []
    assert compile_expression(derived.termination)(frames[10:20]).max() == 0


def test_joints_moved_without_a_command_are_not_progress_targets(demo):
    frames, actions, bounds = demo
    start, end = bounds[1]  # the boom phase
    commands = {"boom": np.zeros(len(actions)), "dipper": np.zeros(len(actions))}
    commands["boom"][start:end] = 0.8
    assert rank_changes(frames, NAMES, start, end, commands)[0][0] == "q_boom"
    commands["boom"][:] = 0.05  # below the command floor: the boom was dragged, not driven
    assert "q_boom" not in [r[0] for r in rank_changes(frames, NAMES, start, end, commands)]


def test_small_range_features_do_not_outrank_a_long_drive():
    frames = np.zeros((41, len(NAMES)))
    idx = {n: i for i, n in enumerate(NAMES)}
    frames[:, idx["base_x"]] = np.linspace(0, 20, 41)  # 20 m over the demo, 2.5 m here
    drift = np.r_[np.zeros(10), np.linspace(0, 1, 5), np.ones(26)]
    frames[:, idx["q_front_left_swivel"]] = 0.02 * drift  # its whole range: 0.02 rad
    frames[:, idx["q_front_left_steering"]] = 0.08 * drift
    frames[:, idx["base_y"]] = 0.08 * drift
    ranked = [r[0] for r in rank_changes(frames, NAMES, 10, 15)]
    # normalized by its own range the swivel's drift would score 1.0; by MIN_RANGE, 0.08
    assert ranked[:2] == ["base_x", "q_front_left_swivel"]
    assert "q_front_left_steering" not in ranked and "base_y" not in ranked  # heading keeping
    frames[:, idx["q_front_left_swivel"]] = 0.2 * drift  # a bigger drift, but never commanded
    commands = {"front_left_swivel": np.full(40, 0.05)}
    assert [r[0] for r in rank_changes(frames, NAMES, 10, 15, commands)] == ["base_x"]


def test_reached_termination_stays_true_past_the_target_and_window_does_not(demo):
    frames, _, bounds = demo
    start, end = bounds[1]
    seg = segment_frames(frames, start, end)
    reached = derive_reward(frames, NAMES, start, end, DemoRewardConfig())
    window = derive_reward(frames, NAMES, start, end, DemoRewardConfig(termination_mode="window"))
    assert "abs(" in window.termination and "abs(" not in reached.termination
    boom = NAMES.index("q_boom")
    delta = seg[-1, boom] - seg[0, boom]
    overshoot = seg[-1:].copy()
    overshoot[0, boom] += 2.0 * delta  # gone well past the end value, the demonstrated way
    backwards = seg[-1:].copy()
    backwards[0, boom] = seg[0, boom] - delta  # moved the other way
    done_reached, done_window = (
        compile_expression(reached.termination),
        compile_expression(window.termination),
    )
    assert done_reached(seg)[0] == 0 and done_reached(seg)[-1] == 1
    assert done_reached(overshoot)[0] == 1 and done_window(overshoot)[0] == 0
    assert done_reached(backwards)[0] == 0 and done_window(backwards)[0] == 0


def test_a_drive_of_a_metre_or_more_gates_the_termination_whatever_its_share():
    frames = np.zeros((41, len(NAMES)))
    idx = {n: i for i, n in enumerate(NAMES)}
    frames[:, idx["base_x"]] = np.linspace(
        0, 20, 41
    )  # 2.5 m in the segment: 1/8 of the demo's range
    ramp = np.r_[np.zeros(10), np.linspace(0, 1, 6), np.ones(25)]
    for joint in ("q_boom", "q_dipper", "q_telescope"):  # each its whole range in the segment
        frames[:, idx[joint]] = 1.5 * ramp
    gated = derive_reward(frames, NAMES, 10, 15, DemoRewardConfig())
    ungated = derive_reward(frames, NAMES, 10, 15, DemoRewardConfig(travel_gate=None))
    assert "base_x" not in ungated.features and "base_x" not in ungated.termination
    assert "base_x" in gated.features and "base_x >" in gated.termination
    assert gated.latched  # "reached" gates latch; a window conjunction does not
    assert not derive_reward(
        frames, NAMES, 10, 15, DemoRewardConfig(termination_mode="window")
    ).latched
    # arm posed, chassis 0.5 m into its drive: not done; at the end of the drive: done
    done = compile_expression(gated.termination)
    arm_posed = frames[15].copy()
    arm_posed[idx["base_x"]] = frames[10, idx["base_x"]] + 0.5
    assert done(arm_posed) == 0 and done(frames[15]) == 1
    short = frames.copy()
    short[:, idx["base_x"]] = np.linspace(0, 3.2, 41)  # 0.4 m in the segment: below the gate
    assert "base_x" not in derive_reward(short, NAMES, 10, 15, DemoRewardConfig()).termination


def test_centring_pays_a_drive_for_coming_back_to_the_centre_line_in_travel_units():
    frames = np.zeros((41, len(NAMES)))
    idx = {n: i for i, n in enumerate(NAMES)}
    frames[:, idx["base_x"]] = np.linspace(0, 20, 41)  # 2.5 m in segment [10, 15)
    frames[:, idx["base_y"]] = 0.4
    plain = derive_reward(frames, NAMES, 10, 15, DemoRewardConfig(stability_weight=0.0))
    config = DemoRewardConfig(stability_weight=0.0, centring_weight=2.0)
    centred = derive_reward(frames, NAMES, 10, 15, config)
    assert "base_y" not in plain.expression and "base_y" not in centred.features
    assert centred.termination == plain.termination  # shaping only, no new gate
    reward = compile_expression(centred.expression)
    prev = frames[12].copy()
    inward, outward, forward = prev.copy(), prev.copy(), prev.copy()
    inward[idx["base_y"]] = 0.3  # 0.1 m closer to y = 0
    outward[idx["base_y"]] = 0.5
    forward[idx["base_x"]] += 0.1
    # a metre toward the centre line is worth centring_weight metres of forward travel
    assert reward(inward, prev) == pytest.approx(2.0 * reward(forward, prev), rel=1e-3)
    assert reward(outward, prev) == pytest.approx(-reward(inward, prev), rel=1e-3)
    # on the other side of the centre line it pays the same way
    mirrored, mirrored_prev = inward.copy(), prev.copy()
    mirrored[idx["base_y"]], mirrored_prev[idx["base_y"]] = -0.3, -0.4
    assert reward(mirrored, mirrored_prev) == pytest.approx(reward(inward, prev), rel=1e-3)
    # an arm segment without travel gets no centring term
    frames[:, idx["q_boom"]] = np.r_[np.zeros(20), np.linspace(0, 1.5, 21)]
    frames[:, idx["base_x"]] = 0.0
    assert "base_y" not in derive_reward(frames, NAMES, 20, 30, config).expression


def test_centring_needs_the_travel_gate():
    with pytest.raises(ValueError, match="centring_weight: needs travel_gate"):
        DemoRewardConfig(centring_weight=1.0, travel_gate=None)


def test_a_joint_that_moves_a_large_share_joins_the_pose_beyond_max_features():
    frames = np.zeros((41, len(NAMES)))
    idx = {n: i for i, n in enumerate(NAMES)}
    ramp = np.r_[np.zeros(10), np.linspace(0, 1, 11), np.ones(20)]
    # the dipper, telescope and shovel cross their whole demo range; the boom half of it
    for joint in ("q_dipper", "q_telescope", "q_shovel"):
        frames[:, idx[joint]] = 1.5 * ramp
    frames[:, idx["q_boom"]] = np.r_[
        np.zeros(10), np.linspace(0, 0.75, 11), 0.75 * np.ones(10), np.linspace(0.75, 1.5, 10)
    ]  # later phases use the rest
    capped = derive_reward(frames, NAMES, 10, 20, DemoRewardConfig(pose_share=None))
    posed = derive_reward(frames, NAMES, 10, 20, DemoRewardConfig())
    assert "q_boom" not in capped.features and "q_boom" not in capped.termination
    assert posed.features[-1] == "q_boom" and "q_boom >" in posed.termination
    # the arm posed with the boom left short is not the phase's end
    done = compile_expression(posed.termination)
    boom_short = frames[20].copy()
    boom_short[idx["q_boom"]] = 0.5
    assert done(boom_short) == 0 and done(frames[20]) == 1
    # below the share the cap holds
    assert (
        "q_boom"
        not in derive_reward(frames, NAMES, 10, 20, DemoRewardConfig(pose_share=0.6)).features
    )


def test_a_leaf_past_the_end_of_its_demo_log_is_refused_naming_the_node() -> None:
    from stages.base import StageError
    from stages.reward.tasks import DemoTask, LeafTask, check_leaf_spans

    leaves = [LeafTask("1.1", 0, 40), LeafTask("1.2", 40, 120)]
    task = DemoTask("demo_007", "log.csv", None, leaves, env_config={}, config={}, seed=0)
    check_leaf_spans(task, 120)  # the last leaf ends on the log's last row: fine
    with pytest.raises(StageError, match=r"demo_007 node 1\.2: segment \[40, 120\) lies outside"):
        check_leaf_spans(task, 100)
