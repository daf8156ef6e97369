"""The segment stage's named configurations (``"preset"`` in ``stages.segment``): pydantic only.

- ``discovery``: every level lets the data choose its number of change points
  (``criterion``), and the demonstrations vote (``consensus``): a boundary is kept where most
  of them found one, and every demo's tree gets the same shape.
- ``count_given``: the earlier default, for comparison: levels 1 and 2 are told to find two
  change points in every parent (``n_bkps``: three children, the ground truth's branching),
  level 3 a penalty tuned on the scripted expert; each demo segmented on its own.
- ``pelt_one_shot``: the source report's method as the tree: PELT once over every log
  column (l2 cost, the penalty tuned for its best layer-3 F1), a flat tree.
- ``discovery_gated`` (the default): ``discovery`` with level 3's channels gated by where the
  machine is, its penalty from the channels whose noise can be measured, and a 5-step
  shortest segment: above every per-layer F1 floor of the discovery issue. Level 3 keeps the
  stance changes (1.1, 3.1) whole, as the expert's tree does, and a whole stance change is a
  long option its chains failed in (goal 0.43 against discovery's 0.975, three training
  seeds), so a fourth level, discovery's level 3 ungated, splits only the phases levels 1-3
  keep whole (``within="unsplit_leaves"``, below a one-child node): the options get their
  part moves while layers 1-3, the scored ones, stay as they were.

A preset fills the settings the manifest leaves out (``levels``, ``depth``, ``algorithm``,
``consensus``, ``min_size``); whatever the manifest gives wins, and a manifest that gives its
own ``levels`` but no ``depth`` gets the usual depth (3), not the preset's. The channel
groups below are shared by the presets and named for what they say about the robot.
"""

from __future__ import annotations

from typing import Any, Literal

from stages.segment.levels import BocpdLevel, ChannelGroup, RupturesLevel

Preset = Literal["discovery", "count_given", "pelt_one_shot", "discovery_gated"]
#: the preset a segment config without one gets: the count-free preset whose layers score
#: above the discovery issue's F1 floors (README, "Segmentation")
DEFAULT_PRESET: Preset = "discovery_gated"

ARM = ["part:boom", "part:dipper", "part:telescope", "part:shovel"]
ARM_COMMANDS = ["part_a:boom", "part_a:dipper", "part_a:telescope", "part_a:shovel"]
COMMANDS = [
    "part_a:boom",
    "part_a:dipper",
    "part_a:telescope",
    "part_a:shovel",
    "part_a:cabin",
    "part_a:legs",
    "part_a:wheels",
]
# |command| over 0.15 of full speed: 7 sigma of the expert's command noise (0.02).
ARM_COMMANDED = {"transform": "abs", "scale": "none", "active_above": 0.15, "combine": "max"}
# A clearance over 5 cm: the wheel is off the ground.
CLEARANCE = {"scale": "none", "active_above": 0.05, "combine": "max"}
# count_given, level 2: driving speed plus "front wheels lifted" and "rear wheels lifted",
# weighted to count against the speed's z-score.
LIFTED = {**CLEARANCE, "weight": 2.0}
LIFTED_CHANNELS = [
    ChannelGroup(features=["group:front_clearances"], **LIFTED),
    ChannelGroup(features=["group:rear_clearances"], **LIFTED),
]
# "The shovel moves horizontally in the world" (its x distance to the obstacle changes by
# over 0.1 m/s): the rear pass (2.3) begins when the arm, posed behind, stops travelling
# and only descends; the lifted-wheel channels alone would put that boundary at the lift.
SHOVEL_TRAVELS = ChannelGroup(
    features=["obstacle_dx_shovel"],
    presmooth=3,
    transform="abs_diff",
    scale="none",
    active_above=0.1,
    combine="max",
    weight=2.5,
)
# Level 3: the wheel commands' rate of change in units of its noise, smoothed over 9 steps
# (1.8 s): positive while accelerating, zero at cruise, negative while decelerating, so the
# short speed sub-phases show as level shifts rather than ramps.
WHEEL_COMMAND_RATE = ChannelGroup(
    features=["part_a:wheels"], presmooth=9, transform="diff", scale="noise", weight=0.4
)

# discovery. Level 1, "engaged with the obstacle": the arm is commanded, a wheel is off the
# ground, or the obstacle lies between the axles. The arm alone is idle for 40-75 steps in
# the middle of the pass (the cabin turns, the chassis rolls the box under its belly), as
# long as the approach's idle, so no count-free criterion can tell those gaps from the
# phases around the pass; the wheels and the box position span them.
ARM_ACTIVE = ChannelGroup(features=ARM_COMMANDS, **ARM_COMMANDED)
WHEEL_LIFTED = ChannelGroup(features=["group:wheel_clearances"], **CLEARANCE)
BOX_UNDER_CHASSIS = ChannelGroup(features=["obstacle_between_axles"], **CLEARANCE)
ENGAGED = [ARM_ACTIVE, WHEEL_LIFTED, BOX_UNDER_CHASSIS]
# Level 2, "travelling on free ground": the chassis moves faster than 0.1 m/s while nothing
# else happens (no arm, cabin or leg command, all wheels down, the box not under it): the
# stance changes before and after the drives push the chassis too. Plus "the front wheels
# have passed" (the front axle is past the obstacle's near face and its wheels are down),
# which splits the pass where the front wheels are set down beyond the box. The lifted
# wheels themselves would split it at every lift and set-down (found on development demos:
# layer-2 F1 0.78 with them, 0.93 with this channel).
OTHER_PARTS_ACTIVE = ChannelGroup(
    features=[*ARM_COMMANDS, "part_a:cabin", "part_a:legs"], **ARM_COMMANDED
)
TRAVELLING = ChannelGroup(
    features=["base_vx"],
    transform="abs",
    scale="none",
    active_above=0.1,
    combine="max",
    unless=[OTHER_PARTS_ACTIVE, WHEEL_LIFTED, BOX_UNDER_CHASSIS],
)
FRONT_LIFTED = ChannelGroup(features=["group:front_clearances"], **CLEARANCE)
FRONT_PASSED = ChannelGroup(
    features=["front_axle_past_obstacle"], **CLEARANCE, unless=[FRONT_LIFTED]
)


# discovery_gated, level 3: what a phase is depends on where the machine is. On free ground
# (travelling) it is a speed regime of the drive; while engaged with the obstacle, a motion
# of one part after another; elsewhere (rising to the high stance before the approach,
# turning back and lowering it after the pass) the stance and cabin moves are preparation,
# one phase with their settling. Ungated, the speed profile of the roll under the belly
# (2.2.1) and the part-by-part moves of the stance changes (1.1, 3.1) made 5 of
# discovery's 10 extra layer-3 splits per demo (benchmarks/segment_discovery.py,
# development record seeds 0-2).
ENGAGED_PARTS = ChannelGroup(features=COMMANDS, only_while=ENGAGED)
SPEED_PROFILE_ON_FREE_GROUND = WHEEL_COMMAND_RATE.model_copy(update={"only_while": [TRAVELLING]})
#: discovery_gated's shortest segment: 5 control steps (1 s at the default 0.2 s). The arm
#: starts a few steps after the chassis has stopped; with 3, that gap was a phase of its own.
GATED_MIN_SIZE = 5


def _channels(group: ChannelGroup) -> dict[str, Any]:
    return group.model_dump(exclude_defaults=True)


def discovery_levels() -> list[RupturesLevel]:
    """Count-free levels: the data chooses every level's number of change points."""
    return [
        RupturesLevel(
            **_channels(ARM_ACTIVE), more_channels=ENGAGED[1:], any_of=True, criterion="bic"
        ),
        RupturesLevel(**_channels(TRAVELLING), more_channels=[FRONT_PASSED], criterion="bic"),
        RupturesLevel(features=COMMANDS, more_channels=[WHEEL_COMMAND_RATE], criterion="elbow"),
    ]


def gated_discovery_levels() -> list[RupturesLevel]:
    """discovery's levels 1 and 2; level 3's part moves only while engaged with the obstacle,
    its speed profile only while travelling on free ground."""
    first, second, _ = discovery_levels()
    third = RupturesLevel(
        **_channels(ENGAGED_PARTS),
        more_channels=[SPEED_PROFILE_ON_FREE_GROUND],
        criterion="elbow",
        # the gated speed profile is zero through most of a pass: measured over every
        # channel, its bursts set the penalty, and the elbow kept 2 of the pass's 8 points
        noise_from="measured_channels",
    )
    return [first, second, third, gated_motions_level()]


def gated_motions_level() -> RupturesLevel:
    """discovery_gated's level 4: discovery's level 3 (part moves and speed profile, ungated)
    on the phases the first three levels keep whole, for the options."""
    return RupturesLevel(
        features=COMMANDS,
        more_channels=[WHEEL_COMMAND_RATE],
        criterion="elbow",
        within="unsplit_leaves",
    )


def count_given_levels() -> list[RupturesLevel]:
    """The earlier default: two change points per parent at levels 1 and 2 (tuned on 10
    scripted-expert demos of manifest seed 0, checked on seeds 1 and 2), an RBF-kernel
    penalty at level 3."""
    return [
        RupturesLevel(features=ARM_COMMANDS, **ARM_COMMANDED, n_bkps=2),
        RupturesLevel(
            features=["base_vx"], more_channels=[*LIFTED_CHANNELS, SHOVEL_TRAVELS], n_bkps=2
        ),
        RupturesLevel(
            features=COMMANDS, more_channels=[WHEEL_COMMAND_RATE], cost="rbf", penalty=6.0
        ),
    ]


def default_bocpd_levels() -> list[BocpdLevel]:
    return [
        BocpdLevel(features=ARM_COMMANDS, **ARM_COMMANDED, n_bkps=2, hazard_lambda=200.0),
        BocpdLevel(
            features=["base_vx"], more_channels=LIFTED_CHANNELS, n_bkps=2, hazard_lambda=60.0
        ),
        BocpdLevel(features=COMMANDS, threshold=0.8, hazard_lambda=200.0, variance_scale=30.0),
    ]


def preset_settings(name: str) -> dict[str, Any]:
    """The ruptures settings a preset fills in (empty for an unknown name: validation names it)."""
    no_consensus = {"enabled": False}
    if name == "count_given":
        return {
            "levels": [lv.model_dump(exclude_defaults=True) for lv in count_given_levels()],
            "consensus": no_consensus,
        }
    if name == "pelt_one_shot":
        return {
            "depth": 1,
            "algorithm": "pelt",
            "levels": [{"features": ["*"], "cost": "l2", "penalty": 200.0}],
            "consensus": no_consensus,
        }
    if name == "discovery_gated":
        return {
            "depth": 4,
            "levels": [lv.model_dump(exclude_defaults=True) for lv in gated_discovery_levels()],
            "min_size": GATED_MIN_SIZE,
        }
    return {}
