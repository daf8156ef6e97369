"""From a demonstration log to the signal one segmentation level looks at.

Owns: reading and checking a CSV log (finite numbers, enough rows), resolving a level's
feature selectors to columns, and the per-column transform, smoothing and scaling. Scales
are computed over the whole demonstration, so a level's penalty means the same thing in
every parent segment it splits.
"""

from __future__ import annotations

import fnmatch
from pathlib import Path

import numpy as np
import pandas as pd

from env.features import feature_groups
from env.joints import PART_GROUPS, part_of
from stages.base import StageError
from stages.segment.config import ChannelGroup, LevelFeatures

NON_SIGNAL_COLUMNS = ("step", "time")

#: Columns computed from the log's own (name -> what it says); a level selects them by name.
DERIVED_COLUMNS = {
    "front_axle_past_obstacle": "1 once the front axle is past the obstacle's near face "
    "(obstacle_dx_front < 0)",
    "rear_axle_past_obstacle": "1 once the rear axle is past the obstacle's near face "
    "(obstacle_dx_rear < 0)",
    "obstacle_between_axles": "1 while the obstacle's near face lies between the axles (the "
    "front axle is past it, the rear axle not yet: obstacle_dx_front < 0 < obstacle_dx_rear)",
}
CONSTANT_EPS = 1e-9
"""A column whose spread is below this (in its own units) carries no change and is dropped."""


def load_log(path: Path, demo_id: str) -> pd.DataFrame:
    """Read a demonstration CSV; StageError naming the demo, column and row of a bad value."""
    if not path.is_file():
        raise StageError(f"{demo_id}: log {path} does not exist")
    try:
        frame = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise StageError(
            f"{demo_id}: cannot read log {path.name}: {str(exc).splitlines()[0]}"
        ) from None
    check_log(frame, demo_id)
    return with_derived_columns(frame)


def with_derived_columns(frame: pd.DataFrame) -> pd.DataFrame:
    """The log plus each derived column whose source columns it has (a new frame)."""
    derived = {}
    if "obstacle_dx_front" in frame.columns:
        derived["front_axle_past_obstacle"] = (frame["obstacle_dx_front"] < 0).astype(float)
    if "obstacle_dx_rear" in frame.columns:
        derived["rear_axle_past_obstacle"] = (frame["obstacle_dx_rear"] < 0).astype(float)
    if {"obstacle_dx_front", "obstacle_dx_rear"} <= set(frame.columns):
        derived["obstacle_between_axles"] = (
            (frame["obstacle_dx_front"] < 0) & (frame["obstacle_dx_rear"] > 0)
        ).astype(float)
    return frame.assign(**derived) if derived else frame


def check_log(frame: pd.DataFrame, demo_id: str) -> None:
    """Every signal column numeric and finite, at least one row."""
    if len(frame) == 0:
        raise StageError(f"{demo_id}: the log has no rows")
    signal = [c for c in frame.columns if c not in NON_SIGNAL_COLUMNS]
    if not signal:
        raise StageError(f"{demo_id}: the log has no signal columns")
    non_numeric = [c for c in signal if not pd.api.types.is_numeric_dtype(frame[c])]
    if non_numeric:
        raise StageError(
            f"{demo_id}: non-numeric column(s) in the log: {', '.join(non_numeric[:5])}"
        )
    values = frame[signal].to_numpy(dtype=float)
    bad = ~np.isfinite(values)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        kind = "NaN" if np.isnan(values[row, col]) else "inf"
        raise StageError(
            f"{demo_id}: {kind} in column {signal[col]!r} at row {row} "
            f"({int(bad.sum())} non-finite value(s) in the log)"
        )


def resolve_columns(selectors: list[str], columns: list[str]) -> list[str]:
    """Column names a level's selectors pick, in log order, each once.

    A selector that matches nothing is an error (a typo would otherwise silently change
    what a level looks at). Derived columns are picked by their exact name only.
    """
    available = [c for c in columns if c not in NON_SIGNAL_COLUMNS]
    present = set(available)
    groups = feature_groups()
    picked: set[str] = set()
    for selector in selectors:
        kind, sep, name = selector.partition(":")
        if not sep and selector in DERIVED_COLUMNS:
            matches = [selector] if selector in present else []
        elif not sep:
            # a glob reads the recorded columns only: '*' means the same with or without
            # the derived ones
            matches = [
                c
                for c in available
                if c not in DERIVED_COLUMNS and fnmatch.fnmatchcase(c, selector)
            ]
        elif kind == "group":
            matches = [c for c in groups[name] if c in present]
        else:
            prefix = {"part": "dq_", "part_q": "q_", "part_a": "a_"}[kind]
            matches = [f"{prefix}{j}" for j in PART_GROUPS[name] if f"{prefix}{j}" in present]
        if not matches:
            raise StageError(f"feature selector {selector!r} matches no column of the log")
        picked.update(matches)
    return [c for c in available if c in picked]


def centred_moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Moving average over ``window`` steps centred on each step (edges use what exists).

    Centred so smoothing does not shift change points in time.
    """
    if window <= 1:
        return values
    half = window // 2
    padded = np.concatenate([np.zeros((1, values.shape[1])), np.cumsum(values, axis=0)])
    n = len(values)
    lo = np.clip(np.arange(n) - half, 0, n)
    hi = np.clip(np.arange(n) + half + 1, 0, n)
    return (padded[hi] - padded[lo]) / (hi - lo)[:, None]


def transform_columns(values: np.ndarray, transform: str, dt: float) -> np.ndarray:
    if transform == "raw":
        return values
    if transform == "abs":
        return np.abs(values)
    # A centred difference keeps a velocity step at the step instead of half a sample late.
    derivative = np.gradient(values, dt, axis=0) if len(values) > 1 else np.zeros_like(values)
    return np.abs(derivative) if transform == "abs_diff" else derivative


def column_scales(values: np.ndarray, scaling: str) -> np.ndarray:
    """One divisor per column; 0 marks a column with no spread (dropped by the caller)."""
    if scaling == "none":
        spread = np.ptp(values, axis=0) if len(values) else np.zeros(values.shape[1])
        return np.where(spread > CONSTANT_EPS, 1.0, 0.0)
    if scaling == "std":
        scale = values.std(axis=0)
    elif scaling == "range":
        scale = np.ptp(values, axis=0)
    else:
        # noise: the median absolute first difference, robust to the few level shifts
        # (for Gaussian noise sigma = median |diff| x 1.4826 / sqrt 2)
        diffs = (
            np.abs(np.diff(values, axis=0)) if len(values) > 1 else np.zeros((1, values.shape[1]))
        )
        scale = np.median(diffs, axis=0) * 1.4826 / np.sqrt(2.0)
        # A noiseless piecewise signal has a zero median difference: fall back to its spread.
        scale = np.where(scale > CONSTANT_EPS, scale, values.std(axis=0) * 1e-2)
    return np.where(scale > CONSTANT_EPS, scale, 0.0)


def column_part(column: str) -> str:
    """The part group of a joint column (q_/dq_/a_<joint>), else the column itself."""
    _, _, joint = column.partition("_")
    try:
        return part_of(joint)
    except KeyError:
        return column


def combine_columns(values: np.ndarray, columns: list[str], combine: str) -> np.ndarray:
    if combine == "none" or values.shape[1] == 0:
        return values
    if combine == "norm":
        return np.linalg.norm(values, axis=1, keepdims=True)
    if combine == "max":
        return values.max(axis=1, keepdims=True)
    parts = [column_part(c) for c in columns]
    order = list(dict.fromkeys(parts))
    return np.stack([values[:, [p == part for p in parts]].max(axis=1) for part in order], axis=1)


def combined_channels(
    frame: pd.DataFrame, group: ChannelGroup, dt: float
) -> tuple[np.ndarray, list[str]]:
    """A group's channels up to combining: select, presmooth, transform, scale per column
    (constant columns dropped), threshold into activity, combine."""
    columns = resolve_columns(group.features, list(frame.columns))
    raw = centred_moving_average(frame[columns].to_numpy(dtype=float), group.presmooth)
    values = transform_columns(raw, group.transform, dt)
    scales = column_scales(values, group.scale)
    keep = scales > 0
    kept_columns = [c for c, k in zip(columns, keep, strict=True) if k]
    signal = values[:, keep] / scales[keep]
    if group.active_above is not None:
        signal = (signal > group.active_above).astype(float)
    return combine_columns(signal, kept_columns, group.combine), kept_columns


def any_active(frame: pd.DataFrame, indicators: list[ChannelGroup], dt: float) -> np.ndarray:
    """Per step: is any of these indicator groups active?"""
    active = [combined_channels(frame, g, dt)[0] for g in indicators]
    return np.hstack([np.zeros((len(frame), 1)), *active]).max(axis=1) > 0


def group_signal(
    frame: pd.DataFrame, group: ChannelGroup, dt: float
) -> tuple[np.ndarray, list[str]]:
    """One channel group: :func:`combined_channels`, silenced where an ``unless`` group is
    active and where no ``only_while`` group is, smoothed, centred, weighted."""
    signal, kept_columns = combined_channels(frame, group, dt)
    if group.unless:
        signal = signal * ~any_active(frame, group.unless, dt)[:, None]
    if group.only_while:
        signal = signal * any_active(frame, group.only_while, dt)[:, None]
    signal = centred_moving_average(signal, group.smooth)
    if group.scale != "none" and len(signal):
        signal = signal - signal.mean(axis=0)
    return signal * group.weight, kept_columns


def level_signal(
    frame: pd.DataFrame, level: LevelFeatures, dt: float
) -> tuple[np.ndarray, list[str]]:
    """The (steps x channels) signal a level segments and the log columns it used.

    The level's own channel group, then each of ``more_channels``, side by side. The result
    may have zero channels (all columns constant): the level then finds no change.
    """
    parts = [group_signal(frame, level, dt)]
    parts += [group_signal(frame, group, dt) for group in level.more_channels]
    signal = np.hstack([p[0] for p in parts]) if parts else np.zeros((len(frame), 0))
    if level.any_of and signal.shape[1] > 1:
        signal = signal.max(axis=1, keepdims=True)
    used = list(dict.fromkeys(c for p in parts for c in p[1]))
    return np.ascontiguousarray(signal), used
