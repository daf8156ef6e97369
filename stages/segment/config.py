"""Configuration of the segment stage (the manifest's ``stages.segment``): pydantic only.

Two backends share one shape: a ``depth``, a list of ``levels`` (level 1 splits the whole
demonstration, level 2 splits each level-1 segment, ...; :mod:`stages.segment.levels`), the
``consensus`` across demonstrations, the evaluation ``margin`` and the one-shot baseline. The
ruptures backend's ``preset`` (:mod:`stages.segment.presets`) names a whole configuration:
``discovery_gated`` (default), ``discovery``, ``count_given`` or ``pelt_one_shot``.

This module must stay cheap to import (no ruptures, numpy or pandas): ``arter validate``
reads it.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from stages.base import StageSettings
from stages.segment.levels import (
    MAX_DEPTH,
    BocpdLevel,
    ChannelGroup,
    Criterion,
    LevelFeatures,
    RupturesAlgorithm,
    RupturesCost,
    RupturesLevel,
    check_selector,
)
from stages.segment.presets import (
    ARM,
    ARM_COMMANDED,
    ARM_COMMANDS,
    COMMANDS,
    DEFAULT_PRESET,
    LIFTED_CHANNELS,
    SHOVEL_TRAVELS,
    WHEEL_COMMAND_RATE,
    Preset,
    default_bocpd_levels,
    discovery_levels,
    preset_settings,
)

__all__ = [
    "ARM",
    "ARM_COMMANDED",
    "ARM_COMMANDS",
    "COMMANDS",
    "LIFTED_CHANNELS",
    "MAX_DEPTH",
    "SHOVEL_TRAVELS",
    "WHEEL_COMMAND_RATE",
    "BaselineConfig",
    "BocpdLevel",
    "BocpdSegmentConfig",
    "ChannelGroup",
    "ConsensusConfig",
    "Criterion",
    "LevelFeatures",
    "RupturesLevel",
    "RupturesSegmentConfig",
    "SegmentCommon",
    "check_selector",
]

#: What the segment stage aligns demonstrations on: the train stage's joint positions and
#: chassis pose relative to the obstacle, plus the expert's commands, which mark when each
#: phase starts (with them, each column counted from the demo's first step, 98 % of the
#: expert's phase starts land within 5 steps of the reference's, against 84 % with the
#: train stage's columns alone, on 10 scripted demos).
ALIGN_FEATURES = [
    "q_*",
    "base_z",
    "base_pitch",
    "base_roll",
    "shovel_h",
    "obstacle_dx_front",
    "obstacle_dx_rear",
    "a_*",
]


class BaselineConfig(BaseModel):
    """The source report's method: ruptures PELT once on all features (a flat segmentation)."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = True
    features: list[str] = Field(default_factory=lambda: ["*"], min_length=1)
    cost: RupturesCost = "l2"
    penalty: float = Field(200.0, gt=0, description="Tuned for the best layer-3 F1 of a flat tree.")
    jump: int = Field(1, ge=1)

    @field_validator("features")
    @classmethod
    def _known_selectors(cls, selectors: list[str]) -> list[str]:
        return [check_selector(s) for s in selectors]


class ConsensusConfig(BaseModel):
    """How the demonstrations vote on boundaries (stages.segment.consensus)."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(
        True,
        description="Grow every demo's tree from the boundaries most demos share (same node "
        "ids, same phases); false: segment each demo on its own.",
    )
    min_share: float = Field(
        0.7,
        gt=0,
        le=1,
        description="A candidate boundary is kept when at least this share of the consensus "
        "demos (and at least two) found a change point within radius of it.",
    )
    radius: int = Field(
        5, ge=0, description="Steps on the reference's time axis within which boundaries agree."
    )
    align_features: list[str] = Field(
        default_factory=lambda: list(ALIGN_FEATURES),
        min_length=1,
        description="Log columns the demos are aligned on by dynamic time warping, each "
        "counted from the demo's first step and scaled by its range in the reference demo.",
    )
    max_cost_ratio: float = Field(
        3.0,
        gt=1,
        description="A demo whose alignment cost per step exceeds this multiple of the "
        "median over the demos is too different to align: left out of the consensus.",
    )

    @field_validator("align_features")
    @classmethod
    def _known_selectors(cls, selectors: list[str]) -> list[str]:
        return [check_selector(s) for s in selectors]


class SegmentCommon(StageSettings):
    """Settings both backends share."""

    model_config = ConfigDict(extra="forbid")

    depth: int = Field(3, description=f"Tree depth below the root, 1..{MAX_DEPTH}.")
    min_size: int = Field(3, ge=1, description="Shortest segment (control steps).")
    margin: int = Field(5, ge=0, description="Evaluation tolerance (steps) for a true positive.")
    plot: bool = Field(True, description="Write one PNG per demonstration.")
    plot_features: list[str] = Field(
        default_factory=lambda: [
            *ARM,
            "q_cabin",
            "base_vx",
            "front_left_wheel_clearance",
            "rear_left_wheel_clearance",
        ],
        description="Columns drawn in the PNG's signal panel.",
    )
    baseline: BaselineConfig = Field(default_factory=BaselineConfig)
    consensus: ConsensusConfig = Field(default_factory=ConsensusConfig)

    @field_validator("plot_features")
    @classmethod
    def _known_plot_selectors(cls, selectors: list[str]) -> list[str]:
        return [check_selector(s) for s in selectors]

    @field_validator("depth")
    @classmethod
    def _depth_in_range(cls, depth: int) -> int:
        if not 1 <= depth <= MAX_DEPTH:
            raise ValueError(f"depth must be between 1 and {MAX_DEPTH}, got {depth}")
        return depth

    @model_validator(mode="after")
    def _enough_levels(self) -> SegmentCommon:
        levels = getattr(self, "levels", None)
        if levels is not None and len(levels) < self.depth:
            raise ValueError(
                f"depth {self.depth} needs {self.depth} entries in levels, got {len(levels)}"
            )
        for i, level in enumerate((levels or [])[: self.depth], start=1):
            if level.within == "unsplit_leaves" and not 1 < i == self.depth:
                raise ValueError(
                    f"level {i}: within 'unsplit_leaves' is for the deepest level "
                    f"(level {self.depth}) of a tree at least 2 deep"
                )
        return self


class RupturesSegmentConfig(SegmentCommon):
    """Top-down recursive change-point detection with ruptures."""

    backend: Literal["ruptures"] = "ruptures"
    preset: Preset = Field(
        DEFAULT_PRESET,
        description="A named configuration that fills what is left out (stages.segment."
        "presets): 'discovery_gated' (the default: each level's criterion chooses its count, "
        "demos vote, level 3 gated by where the machine is, and a level 4 that splits the "
        "phases levels 1-3 keep whole into part moves for the options), 'discovery' (the same "
        "without the gates and level 4: lower layer-3 F1), 'count_given' (two change points "
        "per parent at levels 1-2, per demo), 'pelt_one_shot' (the source report's flat "
        "PELT).",
    )
    algorithm: RupturesAlgorithm = "kernelcpd"
    cost: RupturesCost = Field(
        "l2",
        description="Cost model; for kernelcpd l2/linear -> linear "
        "kernel, rbf -> rbf, cosine -> cosine.",
    )
    jump: int = Field(1, ge=1, description="Candidate change points every `jump` steps.")
    window_width: int = Field(20, ge=4, description="Window algorithm's width (steps).")
    levels: list[RupturesLevel] = Field(default_factory=discovery_levels, min_length=1)

    @model_validator(mode="before")
    @classmethod
    def _preset_fills_the_rest(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        preset = data.get("preset", DEFAULT_PRESET)
        if not isinstance(preset, str):
            return data  # validation names the field
        filled = preset_settings(preset)
        if "levels" in data and "depth" not in data:
            filled.pop("depth", None)  # the manifest's own levels: depth as for any levels
        return {**filled, **data}

    @model_validator(mode="after")
    def _compatible(self) -> RupturesSegmentConfig:
        for i, level in enumerate(self.levels[: self.depth], start=1):
            algorithm = level.algorithm or self.algorithm
            cost = level.cost or self.cost
            if level.criterion is not None and (
                algorithm != "kernelcpd" or cost not in ("l2", "linear")
            ):
                raise ValueError(
                    f"level {i}: criterion {level.criterion} needs algorithm kernelcpd with "
                    f"cost l2 or linear, not {algorithm} with {cost}"
                )
            if algorithm == "dynp" and level.n_bkps is None:
                raise ValueError(f"level {i}: algorithm dynp needs n_bkps, not penalty")
            if algorithm == "pelt" and level.n_bkps is not None:
                raise ValueError(f"level {i}: algorithm pelt needs penalty, not n_bkps")
            if algorithm == "kernelcpd" and cost not in ("l2", "linear", "rbf", "cosine"):
                raise ValueError(
                    f"level {i}: kernelcpd supports cost l2, linear, rbf or cosine, not {cost}"
                )
        return self


class BocpdSegmentConfig(SegmentCommon):
    """Top-down recursive Bayesian online change-point detection (Adams and MacKay 2007)."""

    backend: Literal["bocpd"] = "bocpd"
    prior_kappa: float = Field(
        0.1,
        gt=0,
        description="Normal-Gamma prior: pseudo-count of the mean "
        "(small: a new segment may sit anywhere).",
    )
    prior_alpha: float = Field(
        1.0, gt=0, description="Normal-Gamma prior: pseudo-count of the precision."
    )
    candidate_threshold: float = Field(
        0.3,
        gt=0,
        lt=1,
        description="Levels with n_bkps choose among the change points at least "
        "this probable (the subset with the least squared error).",
    )
    max_lag: int = Field(
        25,
        ge=1,
        description="Steps after a change within which the filter "
        "may confirm it (the change probability is read up to this lag).",
    )
    levels: list[BocpdLevel] = Field(default_factory=default_bocpd_levels, min_length=1)
