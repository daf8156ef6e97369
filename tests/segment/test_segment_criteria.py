"""Levels that choose their own number of change points, the presets, the channel language."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from pydantic import ValidationError

from stages.segment.config import RupturesSegmentConfig
from stages.segment.detectors import bic_penalty, knee, noise_variances, ruptures_breakpoints
from stages.segment.levels import ChannelGroup, LevelFeatures, RupturesLevel
from stages.segment.signals import level_signal, with_derived_columns


def found(signal: np.ndarray, criterion: str) -> list[int]:
    return ruptures_breakpoints(
        signal,
        algorithm="kernelcpd",
        cost="l2",
        jump=1,
        min_size=3,
        penalty=None,
        n_bkps=None,
        criterion=criterion,
    )


def steps(levels: list[float], length: int, sigma: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    values = np.repeat(levels, length)
    return (values + rng.normal(0, sigma, len(values)))[:, None]


def test_noise_variance_from_differences_and_the_bound_for_indicators() -> None:
    noisy = steps([0.0, 3.0, 1.0], 200, sigma=0.1, seed=0)
    assert noise_variances(noisy)[0] == pytest.approx(0.01, rel=0.15)
    indicator = np.repeat([0.0, 2.0, 0.0], 50)[:, None]
    assert noise_variances(indicator)[0] == pytest.approx(1.0)  # (range / 2) ** 2
    n, d = noisy.shape
    assert bic_penalty(noisy) == pytest.approx((d + 1) * np.log(n) * noise_variances(noisy)[0])


@pytest.mark.parametrize("seed", range(4))
def test_bic_finds_the_changes_and_none_in_noise(seed: int) -> None:
    signal = steps([0.0, 1.0, -0.5, 0.5], 40, sigma=0.2, seed=seed)
    assert np.abs(np.array(found(signal, "bic")) - [40, 80, 120]).max() <= 2
    noise = np.random.default_rng(seed).normal(0, 0.2, (160, 3))
    assert found(noise, "bic") == [] and found(noise, "elbow") == []


def test_elbow_keeps_the_strong_changes_the_bic_counts_with_the_weak() -> None:
    # two big steps and three small ones, all well above the noise
    signal = steps([0.0, 0.3, 5.0, 5.3, 0.0, 0.3], 30, sigma=0.03, seed=5)
    assert len(found(signal, "bic")) == 5
    assert np.abs(np.array(found(signal, "elbow")) - [60, 120]).max() <= 1


def test_knee_of_a_cost_curve() -> None:
    assert knee([100.0, 40.0, 10.0, 8.0, 7.0, 6.5]) == 2
    assert knee([100.0, 50.0]) == 1 and knee([100.0]) == 0
    assert knee([10.0, 10.0, 10.0]) == 2  # no decrease: the BIC's count stands


def test_a_level_needs_exactly_one_stopping_rule() -> None:
    assert RupturesLevel(criterion="elbow").criterion == "elbow"
    for rules in ({}, {"criterion": "bic", "n_bkps": 2}, {"penalty": 3.0, "n_bkps": 1}):
        with pytest.raises(ValidationError, match="exactly one of criterion, penalty and n_bkps"):
            RupturesLevel(**rules)
    with pytest.raises(ValidationError, match="Input should be 'bic' or 'elbow'"):
        RupturesLevel(criterion="aic")


def test_the_default_gives_no_counts_and_no_level_sizes() -> None:
    config = RupturesSegmentConfig()
    assert config.preset == "discovery_gated" and config.consensus.enabled and config.depth == 4
    for level in config.levels:
        assert level.criterion in ("bic", "elbow")
        assert level.n_bkps is None and level.penalty is None and level.min_size is None


def test_presets_fill_what_the_manifest_leaves_out() -> None:
    given = RupturesSegmentConfig(preset="count_given")
    assert [lv.n_bkps for lv in given.levels] == [2, 2, None]
    assert given.levels[2].penalty == 6.0 and not given.consensus.enabled
    flat = RupturesSegmentConfig.model_validate({"preset": "pelt_one_shot"})
    assert flat.depth == 1 and flat.algorithm == "pelt" and flat.levels[0].penalty == 200.0
    # the manifest's own settings win
    mine = RupturesSegmentConfig.model_validate(
        {"preset": "count_given", "consensus": {"min_share": 0.5}}
    )
    assert mine.consensus.enabled and mine.consensus.min_share == 0.5
    assert RupturesSegmentConfig.model_validate(given.model_dump()) == given
    gated = RupturesSegmentConfig(preset="discovery_gated")
    assert gated.min_size == 5 and gated.consensus.enabled
    plain = RupturesSegmentConfig(preset="discovery")
    assert gated.levels[:2] == plain.levels[:2] and plain.depth == 3 and plain.min_size == 3
    assert [len(g.only_while) for g in (gated.levels[2], *gated.levels[2].more_channels)] == [3, 1]
    # level 4: discovery's level 3 on the phases kept whole
    assert gated.depth == 4 and gated.levels[3].within == "unsplit_leaves"
    assert gated.levels[3].features == plain.levels[2].features
    # a manifest with its own levels and no depth gets the usual depth, not the preset's 4
    own = RupturesSegmentConfig.model_validate({"levels": [lv.model_dump() for lv in plain.levels]})
    assert own.preset == "discovery_gated" and own.depth == 3
    with pytest.raises(ValidationError, match="'pelt_one_shot' or 'discovery_gated'"):
        RupturesSegmentConfig.model_validate({"preset": "best"})


def test_between_axles_unless_and_any_of() -> None:
    frame = pd.DataFrame(
        {
            "obstacle_dx_front": [2.0, 1.0, -0.5, -1.0, -2.0, -3.0],
            "obstacle_dx_rear": [5.0, 4.0, 2.5, 1.0, -0.5, -1.0],
            "base_vx": [0.0, 0.5, 0.5, 0.5, 0.5, 0.0],
            "a_boom": [0.0, 0.0, 0.0, 0.0, 0.5, 0.0],
        }
    )
    frame = with_derived_columns(frame)
    assert frame["front_axle_past_obstacle"].tolist() == [0, 0, 1, 1, 1, 1]
    assert frame["rear_axle_past_obstacle"].tolist() == [0, 0, 0, 0, 1, 1]
    assert frame["obstacle_between_axles"].tolist() == [0, 0, 1, 1, 0, 0]
    indicator = {"scale": "none", "active_above": 0.1, "combine": "max"}
    between = ChannelGroup(features=["obstacle_between_axles"], **indicator)
    arm = ChannelGroup(features=["a_boom"], transform="abs", **indicator)
    moving = {"features": ["base_vx"], "transform": "abs", **indicator}
    free = LevelFeatures(**moving, unless=[between, arm])
    assert level_signal(frame, free, 0.2)[0][:, 0].tolist() == [0, 1, 0, 0, 0, 0]
    engaged = LevelFeatures(**between.model_dump(), more_channels=[arm], any_of=True)
    assert level_signal(frame, engaged, 0.2)[0][:, 0].tolist() == [0, 0, 1, 1, 1, 0]
    # a glob reads the recorded columns only
    assert level_signal(frame, LevelFeatures(features=["*"]), 0.2)[1] == [
        "obstacle_dx_front",
        "obstacle_dx_rear",
        "base_vx",
        "a_boom",
    ]
    with pytest.raises(ValidationError, match="needs active_above"):
        ChannelGroup(features=["base_vx"], unless=[ChannelGroup(features=["a_boom"])])


def test_only_while_keeps_a_group_where_one_of_its_gates_is_active() -> None:
    frame = with_derived_columns(
        pd.DataFrame(
            {
                "obstacle_dx_front": [2.0, 1.0, -0.5, -1.0, -2.0, -3.0],
                "obstacle_dx_rear": [5.0, 4.0, 2.5, 1.0, -0.5, -1.0],
                "a_wheels_front": [0.2, 0.4, 0.4, 0.4, 0.3, 0.0],
                "a_boom": [0.0, 0.0, 0.0, 0.0, 0.5, 0.0],
            }
        )
    )
    indicator = {"scale": "none", "active_above": 0.1, "combine": "max"}
    between = ChannelGroup(features=["obstacle_between_axles"], **indicator)
    arm = ChannelGroup(features=["a_boom"], transform="abs", **indicator)
    wheels = {"features": ["a_wheels_front"], "scale": "none"}
    gated = LevelFeatures(**wheels, only_while=[between, arm])
    assert level_signal(frame, gated, 0.2)[0][:, 0].tolist() == [0.0, 0.0, 0.4, 0.4, 0.3, 0.0]
    both = LevelFeatures(**wheels, only_while=[between], unless=[arm])
    assert level_signal(frame, both, 0.2)[0][:, 0].tolist() == [0.0, 0.0, 0.4, 0.4, 0.0, 0.0]
    with pytest.raises(ValidationError, match="'only_while' needs active_above"):
        ChannelGroup(features=["base_vx"], only_while=[ChannelGroup(features=["a_boom"])])


def test_a_silenced_channel_does_not_set_the_penalty_when_noise_comes_from_measured_channels() -> (
    None
):
    rng = np.random.default_rng(0)
    noisy = rng.normal(0.0, 0.1, 200)
    burst = np.zeros(200)
    burst[90:110] = 8.0  # zero but for a burst: no measurable noise, range 8
    signal = np.column_stack([noisy, burst])
    n, d = signal.shape
    every = bic_penalty(signal)
    measured = bic_penalty(signal, "measured_channels")
    assert every == pytest.approx((d + 1) * np.log(n) * np.mean([noise_variances(signal)[0], 16.0]))
    assert measured == pytest.approx((d + 1) * np.log(n) * noise_variances(signal)[0])
    # with no measurable channel at all, every channel counts again
    assert bic_penalty(burst[:, None], "measured_channels") == bic_penalty(burst[:, None])
