"""What one segmentation level looks at and how it stops: pydantic only, cheap to import.

Owns the channel language (:class:`ChannelGroup`: which log columns, how they are
transformed, scaled, thresholded into indicators, combined and silenced), a level's channels
(:class:`LevelFeatures`) and the two backends' level models with their stopping rules
(:class:`RupturesLevel`: a data-driven ``criterion``, a fixed ``penalty`` or a given count
``n_bkps``; :class:`BocpdLevel`: ``threshold`` or ``n_bkps``).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from env.features import feature_groups
from env.joints import PART_NAMES

MAX_DEPTH = 6
"""Deeper trees are refused: a level needs at least two minimum-size segments per parent,
and the ground truth (source report Table A.5) has three layers."""

RupturesAlgorithm = Literal["pelt", "binseg", "bottomup", "window", "dynp", "kernelcpd"]
RupturesCost = Literal["l1", "l2", "normal", "rbf", "cosine", "linear", "clinear", "rank", "ar"]
KernelName = Literal["linear", "rbf", "cosine"]
Transform = Literal["raw", "abs", "diff", "abs_diff"]
Scaling = Literal["std", "noise", "range", "none"]
Combine = Literal["none", "norm", "max", "part_max"]
Within = Literal["level_above", "unsplit_leaves"]


def check_selector(selector: str) -> str:
    """Reject selectors whose prefix names an unknown feature group or part group."""
    kind, sep, name = selector.partition(":")
    if not sep:
        if not selector:
            raise ValueError("empty feature selector")
        return selector
    if kind == "group":
        if name not in feature_groups():
            known = ", ".join(sorted(feature_groups()))
            raise ValueError(f"unknown feature group {name!r} in {selector!r}; known: {known}")
    elif kind in ("part", "part_q", "part_a"):
        if name not in PART_NAMES:
            raise ValueError(
                f"unknown part group {name!r} in {selector!r}; known: {', '.join(PART_NAMES)}"
            )
    else:
        raise ValueError(
            f"feature selector {selector!r}: prefix must be group:, part:, part_q: or part_a:"
        )
    return selector


class ChannelGroup(BaseModel):
    """A set of log columns and how they become channels: transform, scale, combine, smooth."""

    model_config = ConfigDict(extra="forbid")

    features: list[str] = Field(
        default_factory=lambda: ["dq_*"],
        min_length=1,
        description="Log columns: exact names ('dq_boom'), globs ('a_front_*'), 'group:<feature "
        "group>' (env.features.feature_groups), 'part:<part>' (joint velocities dq_ of a part "
        "group), 'part_q:<part>' (joint positions), 'part_a:<part>' (action columns), or a "
        "derived column (stages.segment.signals.DERIVED_COLUMNS, e.g. "
        "'obstacle_between_axles').",
    )
    presmooth: int = Field(
        1,
        ge=1,
        le=101,
        description="Centred moving-average window (steps) on the raw columns, before the "
        "transform (e.g. before differencing a noisy speed).",
    )
    transform: Transform = Field(
        "raw",
        description="Per column: raw value, absolute value, first difference per second, "
        "or its absolute value (diff turns velocity ramps into steps).",
    )
    active_above: float | None = Field(
        None,
        gt=0,
        description="After scaling: replace each column by 1 where it exceeds this "
        "(e.g. with scale 'range' and transform 'abs', 0.1 = moving faster than a tenth of its top "
        "speed) and 0 elsewhere: which parts move, not how fast.",
    )
    combine: Combine = Field(
        "none",
        description="After scaling: keep the columns, or fold them into one channel, their "
        "Euclidean norm or their maximum (e.g. 'is any arm joint moving'), or into one channel "
        "per part group, the maximum over its joints ('part_max': which parts move).",
    )
    smooth: int = Field(
        1,
        ge=1,
        le=101,
        description="Centred moving-average window in steps (1: none), applied after combining.",
    )
    weight: float = Field(
        1.0,
        gt=0,
        description="Factor on this group's channels after scaling: how much its changes count "
        "against the other groups' (an l2 cost grows with its square).",
    )
    scale: Scaling = Field(
        "std",
        description="Per column, over the whole demonstration: z-score ('std'), divide by "
        "the noise level estimated from first differences ('noise'), by the range, or not at all.",
    )

    unless: list[ChannelGroup] = Field(
        default_factory=list,
        description="Indicator groups (each with active_above) that silence this group: its "
        "channels are 0 wherever any of them is active (e.g. 'driving, unless engaged with "
        "the obstacle').",
    )

    only_while: list[ChannelGroup] = Field(
        default_factory=list,
        description="Indicator groups (each with active_above) outside of which this group is "
        "silent: its channels are 0 wherever none of them is active (e.g. 'the drive's speed "
        "profile, only while travelling on free ground').",
    )

    @field_validator("features")
    @classmethod
    def _known_selectors(cls, selectors: list[str]) -> list[str]:
        return [check_selector(s) for s in selectors]

    @model_validator(mode="after")
    def _gates_are_indicators(self) -> ChannelGroup:
        for name in ("unless", "only_while"):
            if any(group.active_above is None for group in getattr(self, name)):
                raise ValueError(f"every group in {name!r} needs active_above (it is an indicator)")
        return self


class LevelFeatures(ChannelGroup):
    """What one level looks at: its own channel group plus any ``more_channels``."""

    more_channels: list[ChannelGroup] = Field(
        default_factory=list,
        description="Further channel groups appended to this level's signal (e.g. part "
        "activity plus wheel acceleration).",
    )
    any_of: bool = Field(
        False,
        description="Fold all of this level's channels (its own group and more_channels) into "
        "one, their maximum: with indicator groups, 'any of these is active'.",
    )
    min_size: int | None = Field(
        None,
        ge=1,
        description="Shortest segment at this level (steps); None: the stage's min_size.",
    )
    snap: int = Field(
        0,
        ge=0,
        description="Re-time this level's change points on those the deepest level finds in the "
        "same parent segment within this many steps: the subset (same count) with the least "
        "squared error of this level's signal (0: off).",
    )
    within: Within = Field(
        "level_above",
        description="Which segments this level splits: every segment of the level above, or "
        "('unsplit_leaves', the deepest level only) just the leaves the levels above kept "
        "whole, each reached through one-child nodes so that a layer keeps its meaning: a "
        "phase the scored layers keep as one is still split into its motions for the options "
        "(a node with one child spans the same steps as its child).",
    )


Criterion = Literal["bic", "elbow"]
NoiseFrom = Literal["every_channel", "measured_channels"]


class RupturesLevel(LevelFeatures):
    """One level for the ruptures backend: exactly one of criterion, penalty and n_bkps."""

    criterion: Criterion | None = Field(
        None,
        description="Let the data choose how many change points each parent segment has: "
        "'bic' (the Schwarz criterion: a change point must lower the l2 cost by more than "
        "(channels + 1) x log(steps) x the noise variance estimated from the segment), "
        "'elbow' (the knee of the optimal cost against the number of change points, from "
        "none up to the BIC's count). Needs algorithm kernelcpd with cost l2 or linear.",
    )
    noise_from: NoiseFrom = Field(
        "every_channel",
        description="With criterion: whose noise variance the penalty is scaled by: every "
        "channel (one without measurable noise, an indicator or a held command, counts with "
        "(range / 2)^2) or only the channels whose noise can be measured (a channel silenced "
        "for most of a segment by only_while then does not set the penalty by its bursts).",
    )
    penalty: float | None = Field(
        None, gt=0, description="ruptures' pen (cost units of the scaled signal)."
    )
    n_bkps: int | None = Field(
        None, ge=0, description="Change points per parent segment (the count is given)."
    )
    algorithm: RupturesAlgorithm | None = Field(
        None, description="Override of the stage's algorithm."
    )
    cost: RupturesCost | None = Field(None, description="Override of the stage's cost model.")

    @model_validator(mode="after")
    def _one_stopping_rule(self) -> RupturesLevel:
        rules = [r for r in (self.criterion, self.penalty, self.n_bkps) if r is not None]
        if len(rules) != 1:
            raise ValueError("a ruptures level needs exactly one of criterion, penalty and n_bkps")
        return self


class BocpdLevel(LevelFeatures):
    """One level for the bocpd backend: exactly one of threshold and n_bkps."""

    variance_scale: float = Field(
        1.0,
        gt=0,
        description="Prior expected within-segment variance as a multiple of each channel's "
        "noise variance (estimated from first differences of the segment being split); larger "
        "tolerates more variation (ramps, jitter) within a segment.",
    )
    hazard_lambda: float = Field(
        50.0,
        gt=1,
        description="Expected segment length (steps): the constant hazard is 1/hazard_lambda.",
    )
    threshold: float | None = Field(
        None, gt=0, lt=1, description="Change-point probability a peak must reach."
    )
    n_bkps: int | None = Field(
        None, ge=0, description="Change points per parent segment (the most probable ones)."
    )

    @model_validator(mode="after")
    def _one_stopping_rule(self) -> BocpdLevel:
        if (self.threshold is None) == (self.n_bkps is None):
            raise ValueError("a bocpd level needs exactly one of threshold and n_bkps")
        return self
