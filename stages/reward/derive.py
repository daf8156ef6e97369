"""Demonstration-grounded rewards: what changed in a segment, turned into expressions.

For one segment ``[start, end)`` of a demo's feature log this picks the configuration
features that changed most (relative to their range over the whole demo, so metres and
radians compare), and writes three things in the safe expression language:

- reward: per-step progress toward the segment's end values,
  ``sum_i w_i * (|prev_f_i - T_i| - |f_i - T_i|)`` with ``w_i = scale / (n |dF_i|)`` so
  the demonstrated segment earns about ``scale``, minus a small penalty on tilt *rates*
  (``base_wx``, ``base_wy``: shaking, not a tilt the segment may need) and, for drives
  with ``centring_weight``, plus progress toward the slab's centre line;
- termination: every gating feature within tolerance of its end value, or past it in the
  demonstrated direction (``termination_mode``, default "reached", whose gates latch: see
  :mod:`stages.reward.termination`); a segment whose chassis travels ``travel_gate`` metres
  or more always has ``base_x`` among its gates;
- step limit: ``factor x length + slack``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from stages.reward.config import DemoRewardConfig
from stages.types import DemoDerivation

#: Smallest change (m or rad) that is motion rather than sensor/physics noise.
NOISE_FLOOR = 2e-3
STABILITY_FEATURES = ("base_wx", "base_wy")
#: Least ratio of net change to path length within the segment: a feature that wanders
#: (noise, shaking) rather than heads somewhere is no progress target.
MIN_DIRECTEDNESS = 0.5
#: Smallest range (m or rad) a feature is normalized by: a feature whose range over the whole
#: demo is tiny (a passive joint drifting by 0.05 rad) must not outrank a 5 m drive.
MIN_RANGE = 0.25
#: A joint counts as moved by the demonstrator in a segment when its command (in [-1, 1])
#: exceeds this somewhere in it; joints that move without a command are dragged along.
COMMAND_FLOOR = 0.15
#: Smallest termination tolerance (m or rad) when the change allows it: start states carry
#: about 0.01 rad of noise, so a millimetre tolerance is a goal no option can hit reliably.
TOLERANCE_FLOOR = 0.01
#: Largest 'reached' tolerance (m or rad): 5 % of a 3 rad cabin turn left the cabin 9 degrees
#: short, enough for the lowered arm to drag on the ground on the drive that followed.
REACHED_CAP = 0.05
#: A chosen feature joins the termination only if its normalized change is at least this
#: fraction of the strongest one: incidental features are rewarded but do not gate success.
TERMINATION_SHARE = 0.25
#: Smallest mean tilt rate (rad/s) used to size the stability weight, so a segment that barely
#: shakes does not get a huge weight.
MIN_TILT_RATE = 0.02


def is_configuration_feature(name: str) -> bool:
    """Features that describe where the robot is (progress targets), not how fast it moves.

    Velocities are excluded (a target speed is not a goal), so are the quaternion (roll and
    pitch say the same), the obstacle/goal distances (linear in base and axle x), and the
    heading-keeping features: lateral position and steering angles are small corrections
    that keep the robot on the slab, not where a phase is meant to end.
    """
    if name.endswith("_steering"):
        return False
    return (
        name in ("base_x", "base_z", "base_roll", "base_pitch", "shovel_dx", "shovel_h")
        or name.startswith("q_")
        or name.endswith("_clearance")
    )


@dataclass
class DerivedReward:
    """A segment's reward, termination and step limit, with what they were built from."""

    expression: str
    termination: str
    step_limit: int
    features: list[str]
    targets: dict[str, float] = field(default_factory=dict)
    tolerances: dict[str, float] = field(default_factory=dict)
    changes: dict[str, float] = field(default_factory=dict)  # normalized change per feature
    weak: bool = False  # no feature passed min_change: the strongest one was used anyway
    latched: bool = (
        False  # each gate of the termination counts once reached (stages.reward.termination)
    )

    def record(self) -> DemoDerivation:
        """What the manifest keeps of the derivation (``node.reward.derived``)."""
        return DemoDerivation(
            expression=self.expression,
            termination=self.termination,
            step_limit=self.step_limit,
            features=self.features,
            targets=self.targets,
            tolerances=self.tolerances,
            changes=self.changes,
            weak=self.weak,
        )


def number(value: float) -> str:
    """A constant as expression text: 6 significant digits, no exponent surprises."""
    text = f"{value:.6g}"
    return "0" if text in ("-0", "0") else text


def distance_to(feature: str, target: float) -> str:
    if target < 0:
        return f"abs({feature} + {number(-target)})"
    return f"abs({feature} - {number(target)})"


def progress_weight(config: DemoRewardConfig, n_features: int, delta: float) -> float:
    """Reward per unit of progress on one of ``n_features`` features that changes by
    ``delta`` in the segment: each feature's share of ``progress_scale``."""
    return config.progress_scale / (n_features * abs(delta))


def reached_condition(feature: str, target: float, tolerance: float, delta: float) -> str:
    """``feature`` within ``tolerance`` of ``target`` or beyond it, the way ``delta`` went."""
    if delta > 0:
        return f"{feature} > {number(target - tolerance)}"
    return f"{feature} < {number(target + tolerance)}"


def segment_frames(frames: np.ndarray, start: int, end: int) -> np.ndarray:
    """Rows ``start..end`` inclusive of the state reached after the last step (when logged)."""
    if not 0 <= start < end <= len(frames):
        raise ValueError(f"segment [{start}, {end}) outside the log's {len(frames)} rows")
    return frames[start : min(end + 1, len(frames))]


def rank_changes(
    frames: np.ndarray,
    names: Sequence[str],
    start: int,
    end: int,
    commands: dict[str, np.ndarray] | None = None,
) -> list[tuple[str, float, float]]:
    """(feature, normalized change, signed change) of configuration features, largest first.

    Normalized change: net change over the segment / the feature's range over the whole demo
    (at least ``MIN_RANGE``). Features that barely move (``NOISE_FLOOR``), wander
    (``MIN_DIRECTEDNESS``), or are joints the demonstrator did not command in the segment
    (``commands``: joint -> the log's ``a_<joint>`` column, when known) are left out.
    """
    seg = segment_frames(frames, start, end)
    ranges = np.maximum(frames.max(axis=0) - frames.min(axis=0), MIN_RANGE)
    ranked = []
    for i, name in enumerate(names):
        if not is_configuration_feature(name):
            continue
        joint = name[2:] if name.startswith("q_") else None
        if (
            commands is not None
            and joint in commands
            and np.abs(commands[joint][start:end]).max(initial=0.0) < COMMAND_FLOOR
        ):
            continue
        delta = float(seg[-1, i] - seg[0, i])
        path = float(np.abs(np.diff(seg[:, i])).sum())
        if abs(delta) < NOISE_FLOOR or abs(delta) < MIN_DIRECTEDNESS * path:
            continue
        ranked.append((name, abs(delta) / float(ranges[i]), delta))
    ranked.sort(key=lambda item: -item[1])
    return ranked


def derive_reward(
    frames: np.ndarray,
    names: Sequence[str],
    start: int,
    end: int,
    config: DemoRewardConfig,
    commands: dict[str, np.ndarray] | None = None,
) -> DerivedReward:
    """The demo backend's reward, termination and step limit for segment ``[start, end)``."""
    seg = segment_frames(frames, start, end)
    index = {n: i for i, n in enumerate(names)}
    ranked = rank_changes(frames, names, start, end, commands)
    chosen = [r for r in ranked if r[1] >= config.min_change][: config.max_features]
    weak = not chosen
    if weak:
        chosen = ranked[:1]
    chosen += _pose_joints(ranked, chosen, config.pose_share)
    travel = _travel(ranked, config.travel_gate)
    if travel is not None and travel not in chosen:
        chosen.append(travel)
    step_limit = int(np.ceil(config.step_limit_factor * (end - start))) + config.step_limit_slack
    if not chosen:
        # Nothing moved beyond noise: the segment is a pause; reward keeping still.
        expression = "-(abs(base_vx) + abs(base_vy) + abs(base_wx) + abs(base_wy))"
        return DerivedReward(expression, "0", step_limit, [], weak=True)

    terms, conditions = [], []
    targets, tolerances, changes = {}, {}, {}
    strongest = chosen[0][1]
    for name, change, delta in chosen:
        target = float(seg[-1, index[name]])
        weight = progress_weight(config, len(chosen), delta)
        terms.append(
            f"{number(weight)}*({distance_to('prev_' + name, target)} - "
            f"{distance_to(name, target)})"
        )
        # below half the change, so the termination stays false at the segment's start
        if config.termination_mode == "reached":
            # passing counts, so no wide window is needed: a 3 rad cabin turn ends within 0.05 rad
            tolerance = max(
                min(config.reached_tolerance * abs(delta), REACHED_CAP),
                min(0.5 * abs(delta), TOLERANCE_FLOOR),
            )
        else:
            tolerance = max(config.tolerance * abs(delta), min(0.5 * abs(delta), TOLERANCE_FLOOR))
        if change >= TERMINATION_SHARE * strongest or (travel is not None and name == travel[0]):
            conditions.append(
                reached_condition(name, target, tolerance, delta)
                if config.termination_mode == "reached"
                else f"{distance_to(name, target)} < {number(tolerance)}"
            )
        targets[name], tolerances[name], changes[name] = target, tolerance, round(change, 4)

    centring = _centring_term(travel, len(chosen), index, config)
    if centring:
        terms.append(centring)
    stability = _stability_term(seg, index, config)
    expression = " + ".join(terms) + (f" - {stability}" if stability else "")
    return DerivedReward(
        expression=expression,
        termination=" and ".join(conditions),
        step_limit=step_limit,
        features=[c[0] for c in chosen],
        targets=targets,
        tolerances=tolerances,
        changes=changes,
        weak=weak,
        latched=config.termination_mode == "reached",
    )


def _pose_joints(
    ranked: list[tuple[str, float, float]],
    chosen: list[tuple[str, float, float]],
    share: float | None,
) -> list[tuple[str, float, float]]:
    """Joints of ``ranked`` not yet ``chosen`` whose normalized change is at least ``share``.

    With three features per segment, the arm's last phase before the cabin turn rewarded the
    dipper, telescope and shovel but not the boom, which moved as much. Options ended it with
    the boom 0.15 rad short, so the turn's gate on the shovel's reach could not be met: the
    cabin turned past its target until the step limit, and the robot fell (chain replays).
    """
    if share is None:
        return []
    names = {c[0] for c in chosen}
    return [r for r in ranked if r[0].startswith("q_") and r[0] not in names and r[1] >= share]


def _travel(
    ranked: list[tuple[str, float, float]], gate: float | None
) -> tuple[str, float, float] | None:
    """The ``base_x`` entry of ``ranked`` when the chassis travels at least ``gate`` metres.

    Normalized by the whole demo's 20 m of travel, the 2.6 m drive over the obstacle ranks
    below the arm joints that move meanwhile and was left out of the termination: the
    option ended when the arm was posed, 0.5 m into the drive, with the rear wheels over
    the box (chain replays).
    """
    if gate is None:
        return None
    return next((r for r in ranked if r[0] == "base_x" and abs(r[2]) >= gate), None)


def _centring_term(
    travel: tuple[str, float, float] | None,
    n_chosen: int,
    index: dict[str, int],
    config: DemoRewardConfig,
) -> str:
    """A drive's progress toward the slab's centre line, ``w*(|prev_base_y| - |base_y|)``.

    ``w`` is ``centring_weight`` times the drive's weight per metre of travel along x, so the
    term pays for coming back toward y = 0 (and charges for drifting away) in the same coin as
    the drive itself. The demonstrations' start spread leaves the machine up to ~0.4 m off the
    centre line and its heading a little off, which an 8 m drive turns into a departure off the
    slab's side; the demo's own lateral path is no target (it wanders; see
    ``is_configuration_feature``), the centre line is.
    """
    if config.centring_weight == 0 or travel is None or "base_y" not in index:
        return ""
    weight = config.centring_weight * progress_weight(config, n_chosen, travel[2])
    return f"{number(weight)}*(abs(prev_base_y) - abs(base_y))"


def _stability_term(seg: np.ndarray, index: dict[str, int], config: DemoRewardConfig) -> str:
    present = [f for f in STABILITY_FEATURES if f in index]
    if not present or config.stability_weight == 0:
        return ""
    steps = max(len(seg) - 1, 1)
    tilt_rate_sum = float(np.abs(seg[1:, [index[f] for f in present]]).sum())
    weight = (
        config.stability_weight
        * config.progress_scale
        / max(tilt_rate_sum, MIN_TILT_RATE * steps * len(present))
    )
    return f"{number(weight)}*(" + " + ".join(f"abs({f})" for f in present) + ")"
