"""The options backend on a real recorded demo: option envs, training, bad input, reports."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stages.base import StageError
from stages.train.config import OptionsTrainConfig
from stages.train.option_env import OptionEnv, active_joints_mask
from stages.train.option_training import OptionJob, train_option
from stages.train.options_backend import OptionsBackend
from stages.train.seeds import PassSeeds
from stages.train.toy_demo import make_demo_context
from stages.types import RecordData

TINY = {
    "ppo_steps": 128,
    "eval_episodes": 3,
    "hyperparams": {"n_steps": 64, "batch_size": 32, "n_epochs": 2, "log_std_init": -2.0},
    "bc": {"epochs": 200, "value_warmup_episodes": 1},
    "chain": {"rounds": 1, "rollouts": 2, "ppo_steps": 64},
    "high_level": {"decisions": 16, "n_steps": 8, "batch_size": 8, "n_epochs": 2},
    "baseline": {"n_envs": 1, "hyperparams": {"n_steps": 64, "batch_size": 32, "n_epochs": 2}},
    "evaluation": {"episodes": 2, "video": False},
}


def tensorboard_scalars(folder: Path) -> list[str]:
    """The scalar tags written to the TensorBoard run in ``folder``."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(folder))
    events.Reload()
    return list(events.Tags()["scalars"])


def plan(tmp_path: Path, **kwargs):
    config = OptionsTrainConfig.model_validate(TINY)
    ctx = make_demo_context(tmp_path, config, **kwargs)
    return config, ctx, OptionsBackend(config).plan(ctx)


def test_option_env_pays_progress_ends_on_termination_and_truncates(tmp_path: Path) -> None:
    _config, _ctx, planned = plan(tmp_path)
    arrays, plans, skipped = planned.arrays, planned.options, planned.skipped
    assert [p.node.id for p in plans] == ["1", "2", "3", "4"] and not skipped
    drive = plans[0]
    env = OptionEnv(drive.spec, seed=0)
    obs_a, _ = env.reset(seed=1)
    obs_b, _ = env.reset(seed=2)
    obs_a2, _ = env.reset(seed=1)
    assert np.array_equal(obs_a, obs_a2) and not np.array_equal(obs_a, obs_b)  # seeded noise

    # replaying the demonstration's actions reaches the termination, with positive reward
    env.reset(seed=1)
    total, info, steps = 0.0, {}, 0
    for action in arrays.actions[drive.node.start : drive.node.end + drive.spec.step_limit]:
        _, reward, terminated, truncated, info = env.step(action)
        total, steps = total + reward, steps + 1
        if terminated or truncated:
            break
    assert terminated and info["is_success"] and not info["option_failed"]
    assert steps <= drive.node.end - drive.node.start + 3
    assert total > drive.spec.success_bonus

    # holding still never gets there: truncated at the node's step limit
    env.reset(seed=1)
    for steps in range(1, drive.spec.step_limit + 1):  # noqa: B007  (read after the loop)
        _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
        if terminated or truncated:
            break
    assert (
        truncated and not terminated and not info["is_success"] and steps == drive.spec.step_limit
    )


def test_a_latched_termination_keeps_gates_reached_earlier_in_the_run(tmp_path: Path) -> None:
    from dataclasses import replace

    _config, _ctx, planned = plan(tmp_path)
    arrays, plans = planned.arrays, planned.options
    drive = plans[0]
    probe = OptionEnv(drive.spec, seed=0)
    probe.reset(seed=1)
    x0 = float(probe.base.raw_features()[probe.base.feature_names.index("base_x")])
    # never both at one instant: within 0.15 m of the start (the first step), then 1 m on
    both = f"base_x < {x0 + 0.15:.4f} and base_x > {x0 + 1.0:.4f}"
    ends = {}
    for latched in (False, True):
        env = OptionEnv(replace(drive.spec, termination=both, termination_latched=latched), seed=0)
        for _ in range(2):  # the second run must not inherit the first one's gates
            env.reset(seed=1)
            for steps, action in enumerate(  # noqa: B007  (read after the loop)
                arrays.actions[drive.node.start : drive.node.end], start=1
            ):
                _, _, terminated, truncated, info = env.step(action)
                if terminated or truncated:
                    break
            ends.setdefault(latched, []).append((info["is_success"], steps))
    assert all(not success for success, _ in ends[False])
    assert ends[True][0] == ends[True][1] and ends[True][0][0]
    assert ends[True][0][1] < drive.node.end - drive.node.start


def test_joint_masks_see_commands_not_the_recorders_noise() -> None:
    rng = np.random.default_rng(0)
    actions = 0.02 * rng.standard_normal((200, 4))  # the scripted recorder's command noise
    actions[50:60, 1] += 0.6  # a real command
    actions[120:125, 3] -= 0.15  # a small steering correction
    assert active_joints_mask(actions).tolist() == [0.0, 1.0, 0.0, 1.0]
    assert active_joints_mask(actions, threshold=1e-3).tolist() == [1.0, 1.0, 1.0, 1.0]


def test_failed_validation_is_skipped_and_reported(tmp_path: Path) -> None:
    _, _, planned = plan(tmp_path, failed_leaf="2")
    assert [p.node.id for p in planned.options] == ["1", "3", "4"]
    assert [(s.node_id, s.reason) for s in planned.skipped] == [
        ("2", "reward failed validation: test: marked failed")
    ]


def test_leaf_without_reward_stops_the_stage_naming_it(tmp_path: Path) -> None:
    with pytest.raises(StageError, match=r"leaf node 3 of demo_000 has no reward"):
        plan(tmp_path, missing_reward="3")


def test_same_seed_same_option(tmp_path: Path) -> None:
    config, _ctx, planned = plan(tmp_path)
    p = planned.options[1]

    def job(folder: str, tensorboard: bool = True) -> OptionJob:
        return OptionJob(
            spec=p.spec,
            config=config.model_dump(),
            seeds=PassSeeds(
                model=5, envs=[6], eval_env=7, warmup=[8], selection=[3, 4], evaluation=[1, 2]
            ),
            out_dir=str(tmp_path / folder),
            ppo_steps=64,
            bc_observations=p.bc_observations,
            bc_actions=p.bc_actions,
            tensorboard=tensorboard,
        )

    # the TensorBoard log changes nothing: same numbers with and without it
    a, b = train_option(job("a")), train_option(job("b", tensorboard=False))
    assert a.bc_loss == b.bc_loss and a.curve == b.curve
    assert a.final == b.final and a.env_steps == b.env_steps > 64
    runs = sorted(path.name for path in (tmp_path / "a" / "tensorboard").iterdir())
    assert runs == [f"option_{p.node.id}_first_1"]
    assert not (tmp_path / "b" / "tensorboard").exists()
    assert "time/fps" in tensorboard_scalars(tmp_path / "a" / "tensorboard" / runs[0])


@pytest.mark.slow
def test_options_backend_learns_options_and_reports_everything(tmp_path: Path) -> None:
    config = OptionsTrainConfig.model_validate(TINY)
    ctx = make_demo_context(tmp_path, config, failed_leaf="4")
    logged: list[str] = []
    ctx.log = logged.append
    out = OptionsBackend(config).run(ctx)
    m = out.metrics
    # progress as each option comes back: done / total and the best success so far
    progress = [line for line in logged if "options done" in line]
    assert [line.split(" options done")[0].rsplit(" ", 1)[1] for line in progress] == [
        "1/3", "2/3", "3/3", "1/2", "2/2"
    ]  # fmt: skip
    first = [o.first_pass_success for o in out.node_payloads["demo_000"].values() if o.trained]
    assert progress[2].startswith("train[options]: first pass 3/3")
    assert f"best success {max(first):.2f}" in progress[2]
    assert progress[3].startswith("train[options]: chain pass 0 1/2")
    # the cloned-then-tuned options reach their terminations from their start states
    assert set(m["option_success"]) == {"1", "2", "3"}
    assert m["option_success_median"] >= 0.5
    assert set(m["task_success"]) == {"chain", "learned", "ppo"}
    assert all(0.0 <= v <= 1.0 for v in m["task_success"].values())
    assert m["options_skipped"][0]["node_id"] == "4"
    steps = m["env_steps"]
    assert (
        steps["ppo"]
        == steps["total"]
        == steps["options"] + steps["chain_rollouts"] + steps["high_level"]
    )
    assert steps["options"] >= 3 * 128
    # per-link success along the chain, measured on the evaluation episodes
    assert set(m["chain_links"]) == {"1", "2", "3"}
    options = out.node_payloads["demo_000"]
    assert options["4"].trained is False and "failed validation" in options["4"].skipped
    for node_id in ("1", "2", "3"):
        option = options[node_id]
        assert option.trained and 0.0 <= option.success <= 1.0
        assert option.bc_success is not None and option.ppo_success is not None
        assert ctx.abs(option.policy).exists() and ctx.abs(option.curve).exists()
    for key, path in out.artifacts.items():  # artifacts are files the pipeline can check
        assert ctx.abs(path).exists(), key
    assert {"option_curves", "high_level", "ppo_policy", "evaluation"} <= set(out.artifacts)
    # TensorBoard: a run per option and pass, the high level's, the baseline's
    board = ctx.stage_dir / "options" / "tensorboard"
    runs = {path.name for path in board.iterdir()}
    assert {f"option_{n}_first_1" for n in ("1", "2", "3")} <= runs and "high_level_1" in runs
    assert any(name.startswith("option_2_chain0") for name in runs)
    assert "time/fps" in tensorboard_scalars(board / "high_level_1")
    assert (ctx.stage_dir / "ppo" / "tensorboard" / "ppo_1").is_dir()
    # the high level's selection ran as its own round: both policies judged, the kept one is
    # high_level.zip, byte for byte
    kept = [line for line in logged if "high level: kept the" in line]
    assert len(kept) == 1 and "on 8 selection episodes" in kept[0]
    label = "fine_tuned" if "kept the fine-tuned" in kept[0] else "cloned"
    folder = ctx.stage_dir / "options"
    candidate = (folder / f"high_level_{label}.zip").read_bytes()
    assert (folder / "high_level.zip").read_bytes() == candidate
    assert ctx.abs(out.artifacts["high_level"]) == folder / "high_level.zip"


def test_every_demo_adds_its_aligned_phase_to_each_option(tmp_path: Path) -> None:
    config = OptionsTrainConfig.model_validate({"ppo_steps": 0})
    ctx = make_demo_context(tmp_path, config)
    demos = ctx.upstream(RecordData).demos
    demos.append(demos[0].model_copy(update={"demo_id": "demo_001"}))  # the same recording again
    planned = OptionsBackend(config).plan(ctx)
    arrays, plans = planned.arrays, planned.options
    reference = OptionsBackend(config.model_copy(update={"demos": "reference"})).plan(ctx).options
    for both, alone in zip(plans, reference, strict=True):
        assert len(both.spec.start_states) == 2 and len(alone.spec.start_states) == 1
        # an identical demo aligns onto the reference's own spans: twice the same pairs and start
        np.testing.assert_array_equal(both.spec.start_states[1], arrays.states[both.node.start])
        np.testing.assert_array_equal(
            both.bc_observations, np.concatenate([alone.bc_observations] * 2)
        )
        np.testing.assert_array_equal(both.bc_actions, np.concatenate([alone.bc_actions] * 2))


def test_a_joint_another_demo_commands_in_a_phase_is_the_options_to_drive(tmp_path: Path) -> None:
    config = OptionsTrainConfig.model_validate({"ppo_steps": 0})
    ctx = make_demo_context(tmp_path, config)
    demos = ctx.upstream(RecordData).demos
    first = OptionsBackend(config).plan(ctx).options[0]  # one demo so far: the reference's mask
    idle = int(np.flatnonzero(first.spec.action_mask == 0)[0])
    with np.load(ctx.abs(demos[0].npz)) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["actions"] = arrays["actions"].copy()
    arrays["actions"][first.node.start + 2, idle] = (
        0.5  # this demo's expert corrects with that joint
    )
    np.savez(tmp_path / "run" / "record" / "demo_001.npz", **arrays)
    demos.append(
        demos[0].model_copy(update={"demo_id": "demo_001", "npz": "run/record/demo_001.npz"})
    )
    both = OptionsBackend(config).plan(ctx).options
    alone = OptionsBackend(config.model_copy(update={"demos": "reference"})).plan(ctx).options
    assert both[0].spec.action_mask[idle] == 1 and alone[0].spec.action_mask[idle] == 0
    for b, a in zip(both[1:], alone[1:], strict=True):  # the other phases: nothing new commanded
        np.testing.assert_array_equal(b.spec.action_mask, a.spec.action_mask)


def test_idle_joints_servo_to_the_demos_pose_at_the_segment_start(tmp_path: Path) -> None:
    from dataclasses import replace

    from stages.train.option_env import IdlePosture

    config, ctx, held = plan(tmp_path)
    assert config.idle_joints == "hold" and all(p.spec.hold_targets is None for p in held.options)
    posed = OptionsBackend(config.model_copy(update={"idle_joints": "demo_pose"})).plan(ctx)
    arrays, plans = posed.arrays, posed.options
    drive = plans[0]
    targets = drive.spec.hold_targets
    joints = list(ctx.env_config.controlled_joints)
    idle = [
        j
        for j, m in zip(joints, drive.spec.action_mask, strict=True)
        if m == 0 and not j.endswith("wheel")
    ]
    assert idle and all(
        np.isnan(t) for t, m in zip(targets, drive.spec.action_mask, strict=True) if m == 1
    )
    boom = joints.index("boom")
    assert drive.spec.action_mask[boom] == 0  # the drive does not move the arm
    names = list(OptionEnv(drive.spec).base.feature_names)
    assert targets[boom] == pytest.approx(arrays.features[drive.node.start, names.index("q_boom")])

    posture = IdlePosture(drive.spec.env_config, targets)
    raw = arrays.features[drive.node.start].copy()
    assert np.allclose(
        posture.apply(np.zeros(len(joints)), raw)[posture.columns], 0.0
    )  # at the pose: still
    raw[names.index("q_boom")] += 0.3  # the chain left the boom 0.3 rad up
    command = posture.apply(np.full(len(joints), 0.7), raw)
    assert -1.0 <= command[boom] < 0.0  # it comes back down, within the action range
    assert command[joints.index("front_left_wheel")] == 0.7  # the option's own columns are its own

    # in the option env a boom lifted by an earlier option returns to the demo's angle while it
    # drives; with plain holding it stays up
    state = arrays.states[drive.node.start]
    q = names.index("q_boom")
    ends = []
    for hold_targets in (targets, None):
        env = OptionEnv(
            replace(drive.spec, hold_targets=hold_targets, position_noise=0.0, velocity_noise=0.0),
            seed=0,
        )
        env.reset(seed=0, options={"state": state})
        for _ in range(3):
            env.base.step(np.eye(len(joints))[boom])
        lifted = env.base.raw_features()[q]
        for _ in range(15):
            env.step(np.zeros(len(joints)))
        ends.append((lifted, env.base.raw_features()[q]))
    (lift_a, end_a), (lift_b, end_b) = ends
    assert abs(lift_a - targets[boom]) > 0.05 and abs(end_a - targets[boom]) < 0.3 * abs(
        lift_a - targets[boom]
    )
    assert abs(end_b - lift_b) < 0.02


def test_short_leaves_merge_into_runs_of_at_least_merge_below_steps() -> None:
    from stages.train.option_plan import merge_groups

    assert merge_groups([10, 3, 12, 4], 0) == [[0], [1], [2], [3]]
    assert merge_groups([10, 3, 12, 4], 1) == [[0], [1], [2], [3]]
    # a short leaf joins the one after it; a short last one has none and stays alone
    assert merge_groups([10, 3, 12, 4], 5) == [[0], [1, 2], [3]]
    assert merge_groups([10, 3, 1, 12, 6], 5) == [[0], [1, 2, 3], [4]]
    assert merge_groups([2, 2, 2, 9], 5) == [[0, 1, 2], [3]]
    assert merge_groups([9, 2, 2], 5) == [[0], [1, 2]]
    assert merge_groups([3], 5) == [[0]]
    assert merge_groups([], 5) == []


def test_merged_leaves_train_as_one_option_recorded_in_every_leaf(tmp_path: Path) -> None:
    config = OptionsTrainConfig.model_validate({**TINY, "merge_below": 9})
    ctx = make_demo_context(tmp_path, config)
    planned = OptionsBackend(config).plan(ctx)
    alone = OptionsBackend(config.model_copy(update={"merge_below": 0})).plan(ctx).options
    lengths = {p.node.id: p.node.end - p.node.start for p in alone}
    assert lengths == {"1": 10, "2": 8, "3": 8, "4": 8}
    # "2" (8 steps) joins "3": one option from 2's start to 3's end, with 3's reward and
    # termination; "4", short and last, stays alone
    assert [(p.node.id, p.covers) for p in planned.options] == [
        ("1", []),
        ("3", ["2", "3"]),
        ("4", []),
    ]
    merged, (two, three, four) = planned.options[1], alone[1:]
    assert (merged.node.start, merged.node.end) == (two.node.start, three.node.end)
    assert (merged.spec.reward, merged.spec.termination) == (
        three.spec.reward,
        three.spec.termination,
    )
    assert merged.spec.step_limit == two.spec.step_limit + three.spec.step_limit
    np.testing.assert_array_equal(merged.spec.start_states, two.spec.start_states)
    np.testing.assert_array_equal(planned.options[2].spec.start_states, four.spec.start_states)
    # the option drives what either leaf's demo commands (boom and telescope)
    masks = [p.spec.action_mask for p in (two, three)]
    assert merged.spec.action_mask is not None and all(m is not None for m in masks)
    np.testing.assert_array_equal(merged.spec.action_mask, np.maximum.reduce(masks))
    assert len(merged.bc_actions) > len(three.bc_actions)


def test_a_drive_option_may_steer_the_axles_it_drives(tmp_path: Path) -> None:
    from stages.train.option_plan import with_axle_steering

    joints = ["boom", "front_left_wheel", "front_left_steering", "rear_left_steering"]
    assert with_axle_steering(np.array([0.0, 1.0, 0.0, 0.0]), joints).tolist() == [0, 1, 1, 0]
    assert with_axle_steering(np.array([1.0, 0.0, 0.0, 0.0]), joints).tolist() == [1, 0, 0, 0]

    config = OptionsTrainConfig.model_validate({**TINY, "steer_with_wheels": True})
    ctx = make_demo_context(tmp_path, config)
    steering = OptionsBackend(config).plan(ctx).options
    plain = OptionsBackend(config.model_copy(update={"steer_with_wheels": False})).plan(ctx)
    names = list(ctx.env_config.controlled_joints)
    steer = [i for i, j in enumerate(names) if j.endswith("_steering")]
    drive, boom = steering[0], plain.options[1]  # the toy demo drives, then raises the boom
    assert steer and all(drive.spec.action_mask[i] == 1 for i in steer)
    assert all(plain.options[0].spec.action_mask[i] == 0 for i in steer)  # commands too small
    np.testing.assert_array_equal(steering[1].spec.action_mask, boom.spec.action_mask)


def test_the_same_episode_is_the_same_seed_path_and_end() -> None:
    from stages.train.options_evaluation import same_episode

    links = [
        {"option": "1", "steps": 12, "reached": True},
        {"option": "2", "steps": 30, "reached": False},
    ]
    end = {"end_x": 9.0, "end_y": 0.1, "reason": "goal"}
    chain = {"seed": 5, "steps": 42, "return": 3.5, **end, "links": links}
    assert same_episode(chain, dict(chain, links=[dict(link) for link in links]))
    # another seed, another option's steps, another end: another episode, filmed again
    assert not same_episode(chain, dict(chain, seed=6))
    retried = [links[0], dict(links[1], steps=20), {"option": "2", "steps": 10, "reached": True}]
    assert not same_episode(chain, dict(chain, links=retried))
    assert not same_episode(chain, dict(chain, end_y=0.2))


def test_the_chain_and_the_learned_high_level_film_their_best_episodes(tmp_path: Path) -> None:
    filmed = {**TINY, "evaluation": {"episodes": 2, "video": True, "max_steps": 20}}
    config = OptionsTrainConfig.model_validate(filmed)
    ctx = make_demo_context(tmp_path, config)
    out = OptionsBackend(config).run(ctx)
    folder = ctx.stage_dir / "options"
    for controller in ("chain", "learned"):
        film = ctx.abs(out.artifacts[f"best_episode_{controller}"])
        assert film == folder / f"best_episode_{controller}.mp4"
        assert film.stat().st_size > 1000, controller
    assert ctx.abs(out.artifacts["best_episode"]).exists()
    # the kept candidate's film is best_episode_learned.mp4, the dropped one's is deleted
    assert not (folder / "best_episode_learned_cloned.mp4").exists()
