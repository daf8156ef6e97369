"""The typed contract between stages: what one stage writes into the manifest, the next reads.

A stage never talks to another stage directly; these models are what one writes into
``results.<stage>.data`` (one data model per stage: :data:`STAGE_DATA`) and onto the
segment trees' nodes (``annotation``, ``reward``, ``option``), and what the next one reads
back. Every model forbids unknown keys, so a misspelt key in a hand edit or a backend fails
validation with its JSON path instead of being silently ignored.

Node ids follow the source report's Table A.5 ("1", "1.2", "1.2.3"); ``start``/``end`` are
control steps, ``end`` exclusive, so children partition their parent exactly when
child[0].start == parent.start, each child's end is the next child's start and
child[-1].end == parent.end.

Every file a result points to is an :class:`ArtifactPath` (:mod:`stages.paths`): relative
to the manifest file, POSIX style, found and checked wherever it appears.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field

from stages.paths import (
    ArtifactPath,
    artifact_path_problem,
    iter_artifact_paths,
    map_artifact_paths,
    path_inside,
)

__all__ = [  # the path helpers live in stages.paths; importable from here as before
    "ArtifactPath",
    "artifact_path_problem",
    "iter_artifact_paths",
    "map_artifact_paths",
    "path_inside",
]


class Payload(BaseModel):
    """Base of every stored model: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid")


# --------------------------------------------------------------------------- annotate


class MovedPart(Payload):
    """A part group that moved during a segment, with the signed change of its joints."""

    part: str = Field(description="Part group (env.joints.PART_NAMES).")
    change: float = Field(description="Signed change of its most-moved joint (rad or m).")
    unit: str = Field(description='"rad", "m" or "mixed".')
    direction: str = Field(description='"positive", "negative", "both" or "mixed".')
    travel: float = Field(ge=0, description="Path length of its most-moving joint.")
    salience: float = Field(ge=0, description="Travel relative to the detection threshold.")
    joints: dict[str, float] = Field(description="Joint name -> signed change.")


class BaseMotion(Payload):
    """How the chassis moved during a segment."""

    dx: float = Field(description="Displacement along the slab (m).")
    dy: float = Field(description="Lateral displacement (m).")
    dz: float = Field(description="Height change (m).")
    dyaw_deg: float = Field(description="Heading change (degrees).")
    mean_vx: float = Field(description="Mean forward speed (m/s).")
    max_speed: float = Field(ge=0, description="Peak planar speed (m/s).")
    motion: str = Field(description="The dominant motion word (advance, reverse, lift, ...).")
    motions: list[str] = Field(description="Every motion past its threshold.")


class ObstaclePosition(Payload):
    """Where the axles were relative to the box at the segment's start and end."""

    start: str = Field(description='"before", "front_on", "straddling", "rear_on" or "past".')
    end: str
    front_dx_start: float = Field(description="Front axle to the box's near face (m).")
    front_dx_end: float


class ShovelMotion(Payload):
    """Shovel tip motion and contact (the surface is the box when the tip is over it)."""

    contact: str = Field(description='"none", "ground", "box" or "ground+box".')
    contact_fraction: float = Field(ge=0, le=1)
    contact_start: bool
    contact_end: bool
    tip_dx_change: float = Field(description="Change of the tip's reach (m).")
    tip_h_change: float = Field(description="Change of the tip's height above the surface (m).")


class KinematicSummary(Payload):
    """The structured, log-derived description of one segment (the kinematic backend)."""

    moved_parts: list[MovedPart]
    base: BaseMotion
    pitch_change_deg: float
    roll_change_deg: float
    max_abs_pitch_deg: float
    max_abs_roll_deg: float
    wheels_lifted: list[str] = Field(description="Wheels on the ground first, off it later.")
    wheels_landed: list[str] = Field(description="Wheels off the ground first, on it later.")
    wheels_off_ground: list[str] = Field(description="Wheels in the air the whole segment.")
    obstacle_position: ObstaclePosition
    shovel: ShovelMotion


class GenerationSettings(Payload):
    """The decoding settings a language model answered with."""

    max_new_tokens: int = Field(ge=1)
    do_sample: bool
    temperature: float | None = None


class ModelAnswer(Payload):
    """How a vision-language model produced an annotation (the transformers backend)."""

    model: str = Field(description="Model folder name or id.")
    model_type: str = Field(description="transformers' model_type.")
    prompt_sha256: str
    prompt_chars: int = Field(ge=0)
    frames: int = Field(ge=0, description="Video frames shown to the model.")
    generation: GenerationSettings
    log_summary: str | None = Field(None, description="The kinematic summary in the prompt.")
    raw: str = Field(description="The model's answer before whitespace folding.")
    seconds: float = Field(ge=0, description="Generation wall time.")


class Annotation(Payload):
    """``node.annotation``: a description of one segment node (the annotate stage)."""

    backend: str = Field(description="The annotate backend that wrote it.")
    version: str = Field(description="That backend's version.")
    text: str = Field(description="One or two sentences.")
    parts: list[str] = Field(description="Part groups the text says moved.")
    kinematics: KinematicSummary | None = Field(None, description="Kinematic backend only.")
    model_answer: ModelAnswer | None = Field(None, description="Transformers backend only.")
    clip_window_s: tuple[float, float] | None = Field(
        None, description="The node's window in the demo video (seconds of video)."
    )
    video_speedup: float | None = Field(None, gt=0, description="Simulated / video seconds.")
    clip: ArtifactPath | None = Field(None, description="MP4 of the node's window.")
    keyframe: ArtifactPath | None = Field(None, description="PNG of the window's middle frame.")


# --------------------------------------------------------------------------- reward


class ValidationReturns(Payload):
    """Returns of a reward on the demonstrated segment and on the baselines."""

    demo: float | None = None
    hold: float | None = None
    random: list[float | None] = Field(default_factory=list)


class RewardValidation(Payload):
    """A reward checked in MuJoCo against the demonstration (stages.reward.validation)."""

    passed: bool
    reason: str | None = Field(None, description="The first failed check, in words.")
    checks: dict[str, bool] = Field(description="Check name -> passed.")
    failed: list[str] = Field(default_factory=list, description="Names of failed checks.")
    returns: ValidationReturns
    steps: int = Field(ge=0, description="Demo steps the checks ran over.")
    env_baselines: bool = Field(description="Whether hold/random baselines ran in the env.")


class DemoDerivation(Payload):
    """What the demo backend derived from the segment (also the fallback of LLM rewards)."""

    expression: str
    termination: str
    step_limit: int = Field(ge=1)
    features: list[str] = Field(description="The features the reward drives to their end values.")
    targets: dict[str, float] = Field(default_factory=dict, description="Feature -> end value.")
    tolerances: dict[str, float] = Field(default_factory=dict)
    changes: dict[str, float] = Field(
        default_factory=dict, description="Feature -> normalized change over the segment."
    )
    weak: bool = Field(False, description="No feature passed min_change; the strongest was used.")


class RewardSource(Payload):
    """Who wrote a reward: the demo backend, or an LLM (and from which prompt)."""

    backend: str
    model: str | None = None
    prompt_hash: str | None = None
    template_hash: str | None = None
    fallback_from: RewardSource | None = Field(
        None, description="The LLM source whose candidates all failed (demo fallback)."
    )


class TermReturns(Payload):
    """One additive term of a candidate reward: its return on the demo and the baselines
    (what the reflection prompt reports back, as Eureka reports per-component statistics)."""

    expression: str
    demo: float | None = None
    hold: float | None = None
    random: float | None = Field(None, description="Mean over the random-action rollouts.")


class RewardCandidate(Payload):
    """One LLM answer: its extracted expression and how it fared."""

    round: int = Field(0, ge=0, description="Reflection round that sampled it (0: the first).")
    mode: str | None = Field(
        None, description='"constrained" (a filled reward template) or "free" (free text).'
    )
    cut: bool = Field(False, description="Generation hit max_new_tokens before the answer ended.")
    tokens: int | None = Field(None, ge=0, description="New tokens the model generated.")
    answer: str | None = None
    expression: str | None = None
    extraction_error: str | None = None
    compiled: bool = False
    compile_error: str | None = None
    features_used: list[str] = Field(default_factory=list)
    validation: RewardValidation | None = None
    passed: bool = False
    advantage: float | None = Field(None, description="Demo return's lead over the baselines.")
    terms: list[TermReturns] = Field(
        default_factory=list, description="Per additive term: returns on demo and baselines."
    )


class NodeReward(Payload):
    """``node.reward``: a leaf's reward, termination and step limit (the reward stage)."""

    expression: str = Field(description="Per-step reward, in the safe expression language.")
    termination: str = Field(description="When the option has done its segment's job.")
    termination_latched: bool = Field(
        False, description="Each gate counts once it has held (stages.reward.termination)."
    )
    step_limit: int = Field(ge=1)
    features: list[str] = Field(default_factory=list, description="Features the reward targets.")
    features_used: list[str] = Field(default_factory=list, description="Every feature it reads.")
    validation: RewardValidation
    fallback: bool = Field(False, description="The LLM failed; the demo reward is used.")
    source: RewardSource
    derived: DemoDerivation
    candidates: list[RewardCandidate] = Field(default_factory=list)
    chosen: int | None = Field(None, ge=0, description="Index of the chosen candidate.")
    rounds: int | None = Field(
        None, ge=0, description="LLM rounds run for this leaf (reflection on validation)."
    )
    llm_seconds: float | None = Field(
        None, ge=0, description="Wall time of the leaf's generation and candidate checks."
    )


# --------------------------------------------------------------------------- train


class OptionResult(Payload):
    """``node.option``: how this leaf's option trained (the train stage)."""

    trained: bool
    skipped: str | None = Field(None, description="Why it was not trained.")
    leaves: list[str] | None = Field(
        None,
        description="The consecutive leaves this option covers, when several (merge_below: "
        "leaves too short to learn from); it is stored on the last of them.",
    )
    merged_into: str | None = Field(
        None, description="The option (the id of its last leaf) that covers this leaf."
    )
    success: float | None = Field(None, ge=0, le=1, description="Final success from its starts.")
    bc_success: float | None = Field(None, ge=0, le=1)
    ppo_success: float | None = Field(None, ge=0, le=1)
    first_pass_success: float | None = Field(None, ge=0, le=1)
    chain_start_success: float | None = Field(None, ge=0, le=1)
    selected: list[str] = Field(default_factory=list, description="Policy kept per pass.")
    kept_pass: str | None = Field(
        None,
        description="With chain.keep most_completed: the pass whose policy the option "
        "deploys, 'first' or 'chain<k>' (None: the last pass's, chain.keep last).",
    )
    selection_success: list[dict[str, float]] = Field(default_factory=list)
    env_steps: int = Field(0, ge=0)
    step_limit: int | None = Field(None, ge=1)
    start: int | None = Field(None, ge=0)
    end: int | None = Field(None, ge=0)
    bc_loss: float | None = None
    eval_episodes: int | None = Field(None, ge=0)
    policy: ArtifactPath | None = None
    curve: ArtifactPath | None = None
    joints: list[str] | None = Field(
        None, description="The controlled joints this option drives (the others hold)."
    )
    hold_targets: dict[str, float] | None = Field(
        None, description="Idle joints servoed to these positions (idle_joints: demo_pose)."
    )
    start_pool: ArtifactPath | None = Field(
        None,
        description="NPZ of the normalized observations it was trained to start from (demo "
        "starts and chain states): where a learned high level may start it.",
    )


# --------------------------------------------------------------------------- trees and demos


class SegmentNode(Payload):
    """One node of a segment tree (ground truth or predicted)."""

    id: str = Field(description='Hierarchical id, "1", "1.2", "1.2.3"; the root is "0".')
    start: int = Field(ge=0, description="First control step, inclusive.")
    end: int = Field(ge=0, description="Last control step, exclusive.")
    t_start: float = Field(ge=0, description="Start time in seconds.")
    t_end: float = Field(ge=0, description="End time in seconds.")
    label: str | None = Field(None, description="Phase name (ground truth) or a short title.")
    parts: list[str] | None = Field(
        None, description="Part groups this phase moves (env.joints.PART_NAMES); ground truth."
    )
    children: list[SegmentNode] = Field(default_factory=list)
    support: int | None = Field(
        None,
        ge=0,
        description="Consensus trees: how many of the consensus demos found the boundary this "
        "node starts at themselves (SegmentData.consensus lists them); None for a first child, "
        "the root and trees segmented per demo.",
    )
    aligned: bool | None = Field(
        None,
        description="Consensus trees: true when this demo found no change point of its own near "
        "the consensus boundary this node starts at, so the alignment placed it.",
    )
    annotation: Annotation | None = Field(None, description="Filled by the annotate stage.")
    reward: NodeReward | None = Field(None, description="Filled by the reward stage.")
    option: OptionResult | None = Field(None, description="Filled by the train stage.")

    @property
    def depth(self) -> int:
        return 0 if self.id == "0" else self.id.count(".") + 1

    @property
    def kept_whole(self) -> bool:
        """A phase kept whole at its layer and split one layer down: its one child spans the
        same steps (``within: unsplit_leaves``; see stages.segment.hierarchy.pass_through).
        The two are one phase, shown on one line and annotated once."""
        return (
            len(self.children) == 1
            and self.children[0].start == self.start
            and self.children[0].end == self.end
        )

    def walk(self) -> Iterator[SegmentNode]:
        """Pre-order traversal (parents before children, children in time order)."""
        yield self
        for child in self.children:
            yield from child.walk()

    def leaves(self) -> list[SegmentNode]:
        return [n for n in self.walk() if not n.children]

    def find(self, node_id: str) -> SegmentNode:
        for n in self.walk():
            if n.id == node_id:
                return n
        raise KeyError(node_id)


#: The node field each stage fills, and the model it fills it with.
NODE_PAYLOADS: dict[str, tuple[str, type[Payload]]] = {
    "annotate": ("annotation", Annotation),
    "reward": ("reward", NodeReward),
    "train": ("option", OptionResult),
}


class DemoRecord(Payload):
    """One recorded demonstration, as the record stage writes it into the manifest."""

    demo_id: str = Field(description='"demo_000", ...')
    seed: int
    csv: ArtifactPath = Field(description="CSV log (step, time, raw features, actions).")
    npz: ArtifactPath = Field(description="NPZ of full MuJoCo states per step.")
    video: ArtifactPath | None = None
    sheet: ArtifactPath | None = Field(None, description="Contact sheet PNG.")
    steps: int = Field(ge=0)
    duration_s: float = Field(ge=0)
    control_dt: float = Field(gt=0)
    obstacle_height: float
    success: bool
    reason: str = Field(description='Why the episode ended: "goal", "fell", "collision", ...')
    ground_truth: SegmentNode | None = None


# --------------------------------------------------------------------------- stage data


class StageData(Payload):
    """Base of each stage's ``results.<stage>.data``; a backend returns its stage's subclass."""

    stage: ClassVar[str] = ""


class RecordData(StageData):
    """``results.record.data``: the demonstrations."""

    stage: ClassVar[str] = "record"
    demos: list[DemoRecord] = Field(default_factory=list)

    def demo(self, demo_id: str) -> DemoRecord:
        for demo in self.demos:
            if demo.demo_id == demo_id:
                return demo
        raise KeyError(demo_id)


class SegmentedDemo(Payload):
    """One demonstration's predicted segment tree."""

    tree: SegmentNode


class ConsensusSummary(Payload):
    """Which demonstrations voted on the segment trees' boundaries (the segment stage)."""

    reference: str = Field(description="The demo on whose time axis the votes were taken.")
    demos: list[str] = Field(
        description="Demos in the consensus: their trees share one shape, node ids name the "
        "same phase in each."
    )
    left_out: dict[str, str] = Field(
        default_factory=dict, description="Demo -> why it was left out (segmented on its own)."
    )
    min_share: float = Field(gt=0, le=1, description="Share of demos a boundary needed.")
    radius: int = Field(ge=0, description="Steps within which the demos' boundaries agreed.")


class SegmentData(StageData):
    """``results.segment.data``: a segment tree per demo (annotate, reward and train fill
    its nodes' ``annotation``, ``reward`` and ``option``)."""

    stage: ClassVar[str] = "segment"
    demos: dict[str, SegmentedDemo] = Field(default_factory=dict)
    consensus: ConsensusSummary | None = Field(
        None, description="The vote behind the trees; None when each demo was segmented alone."
    )


class AnnotatedDemo(Payload):
    nodes: int = Field(ge=0, description="Nodes annotated.")


class AnnotateData(StageData):
    """``results.annotate.data``: what was annotated per demo (the text is on the nodes)."""

    stage: ClassVar[str] = "annotate"
    demos: dict[str, AnnotatedDemo] = Field(default_factory=dict)


class RewardData(StageData):
    """``results.reward.data``: nothing beyond the nodes' ``reward`` and the metrics."""

    stage: ClassVar[str] = "reward"


class TrainData(StageData):
    """``results.train.data``: what a train backend trained (the backends share one model)."""

    stage: ClassVar[str] = "train"
    demo_id: str | None = Field(None, description="The reference demo (options backend).")
    options: list[str] = Field(default_factory=list, description="Node ids of trained options.")
    env_steps: int | None = Field(None, ge=0, description="Env steps trained (flat backends).")
    episode_seeds: list[int] = Field(
        default_factory=list,
        description="Every seed the training gave its own envs and episodes (option starts, "
        "selection, chain passes, evaluation), sorted: re-evaluations must use others.",
    )
    resumed_from: int | None = Field(None, ge=0, description="Checkpoint step resumed from.")
    config: dict[str, Any] | None = Field(
        None, description="The backend's settings (hiro, option_critic)."
    )


STAGE_DATA: dict[str, type[StageData]] = {
    cls.stage: cls for cls in (RecordData, SegmentData, AnnotateData, RewardData, TrainData)
}
