"""Configs of the train stage's own backends: ``ppo`` (the flat baseline) and ``options``.

Pydantic only (no SB3, torch or mujoco import) so that reading a manifest stays instant.
Budgets are counted in control steps of the env ("env steps"); the defaults are the small
ones that fit the default manifest on a 2-core laptop, ``stepping-full.json`` raises them.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from stages.base import StageSettings


class PpoHyperparams(BaseModel):
    """The SB3 PPO arguments a manifest may set (names as in ``stable_baselines3.PPO``)."""

    model_config = ConfigDict(extra="forbid")

    learning_rate: float = Field(3e-4, gt=0)
    n_steps: int = Field(256, ge=8, description="Rollout length per env before each update.")
    batch_size: int = Field(64, ge=2)
    n_epochs: int = Field(10, ge=1)
    gamma: float = Field(0.99, gt=0, le=1)
    gae_lambda: float = Field(0.95, gt=0, le=1)
    clip_range: float = Field(0.2, gt=0)
    ent_coef: float = Field(0.0, ge=0)
    vf_coef: float = Field(0.5, ge=0)
    max_grad_norm: float = Field(0.5, gt=0)
    target_kl: float | None = Field(None, gt=0)
    net_arch: list[int] = Field(default_factory=lambda: [64, 64], min_length=1)
    log_std_init: float = Field(0.0, description="Initial log std of the Gaussian actor.")

    def sb3_kwargs(self) -> dict:
        """Keyword arguments for ``PPO(...)`` (policy_kwargs included)."""
        kwargs = self.model_dump(exclude={"net_arch", "log_std_init"})
        kwargs["policy_kwargs"] = {
            "net_arch": {"pi": list(self.net_arch), "vf": list(self.net_arch)},
            "log_std_init": self.log_std_init,
        }
        return kwargs


class EvaluationConfig(BaseModel):
    """Full-task evaluation: seeded episodes from the task start state."""

    model_config = ConfigDict(extra="forbid")

    episodes: int = Field(10, ge=1)
    start_noise: float = Field(
        0.01, ge=0, description="Std of the noise on joint positions (rad or m) at the start."
    )
    max_steps: int | None = Field(
        None, ge=1, description="Episode step cap; default env.max_steps."
    )
    video: bool = Field(True, description="Write an MP4 of the best episode.")
    video_width: int = Field(320, ge=16)
    video_height: int = Field(240, ge=16)


class PpoTrainConfig(StageSettings):
    """The flat baseline: SB3 PPO on the env's task reward (source report §6.1.3)."""

    model_config = ConfigDict(extra="forbid")

    backend: Literal["ppo"] = "ppo"
    total_timesteps: int = Field(20_000, ge=1, description="Env steps (all envs together).")
    n_envs: int = Field(2, ge=1)
    vec_env: Literal["dummy", "subproc"] = Field(
        "dummy", description="subproc steps the envs in worker processes."
    )
    hyperparams: PpoHyperparams = Field(default_factory=PpoHyperparams)
    start: Literal["demo", "env"] = Field(
        "demo",
        description="Episodes start at the reference demo's first state (with noise), like "
        "the options' full-task evaluation, or at the env's own reset state.",
    )
    demo_id: str | None = Field(None, description="Reference demo; default the first success.")
    checkpoint_every: int = Field(5_000, ge=1, description="Env steps between checkpoints.")
    resume: bool = Field(True, description="Continue from the last checkpoint if one exists.")
    progress_bar: bool = True
    tensorboard: bool = True
    evaluation: EvaluationConfig = Field(default_factory=EvaluationConfig)


class BehaviourCloningConfig(BaseModel):
    """Warm start of each option's actor on the demonstration's (observation, action) pairs."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = True
    epochs: int = Field(400, ge=1)
    batch_size: int = Field(64, ge=1)
    learning_rate: float = Field(1e-3, gt=0)
    log_std: float = Field(
        -2.0, description="Actor log std after cloning: small, so PPO explores near the demo."
    )
    context_steps: int = Field(
        0,
        ge=0,
        description="Demo steps before the segment added to its data (those after it belong to the "
        "next phase: cloned, they leaked its arm motion into a short stop phase).",
    )
    hold_pairs: int = Field(
        3,
        ge=0,
        description="Copies of (segment end state, zero command) added: an option that reaches its "
        "end values but not its termination then holds still instead of extrapolating.",
    )
    value_warmup_episodes: int = Field(
        4, ge=0, description="Rollouts of the cloned actor used to fit the critic before PPO."
    )


class ChainConfig(BaseModel):
    """Robustness along the chain: later options also start where earlier ones really end."""

    model_config = ConfigDict(extra="forbid")

    rounds: int = Field(
        1, ge=0, description="Chain passes: roll out the chain, pool the end states, fine-tune."
    )
    rollouts: int = Field(6, ge=1, description="Seeded chain rollouts per pass.")
    ppo_steps: int = Field(512, ge=0, description="PPO fine-tuning steps per option per pass.")
    pool: Literal["all", "reached"] = Field(
        "all",
        description="Pool the states every link handed over, or only those of links that "
        "reached their termination.",
    )
    pool_demo_fraction: float = Field(
        0.5, ge=0, le=1, description="Share of resets drawn from the demo start afterwards."
    )
    retries: int = Field(
        0,
        ge=0,
        description="When the chain controller is evaluated: reruns of an option that ran into "
        "its step limit short of its termination before the chain goes on (the chain passes' "
        "rollouts stay plain).",
    )
    retry_features: list[str] = Field(
        default_factory=list,
        description="With retries: rerun only an option whose missed gates compare one of "
        "these features (['base_x']: a drive that stopped short of its travel; arm poses a "
        "few hundredths off go on); empty: any option that missed.",
    )
    keep: Literal["last", "most_completed"] = Field(
        "last",
        description="Which pass's option set the run keeps: the last one, or the one whose "
        "chain completed the task in most of its training rollouts (the latest on a tie; the "
        "last set gets one more round of rollouts to be judged by). A pass fine-tunes every "
        "option at once, so it can break a chain the set before had working.",
    )

    @field_validator("retry_features")
    @classmethod
    def _known_features(cls, names: list[str]) -> list[str]:
        from env.features import feature_names

        known = set(feature_names())
        unknown = [name for name in names if name not in known]
        if unknown:
            raise ValueError(f"{', '.join(unknown)}: no such feature (e.g. base_x, q_boom)")
        return names


class HighLevelConfig(BaseModel):
    """The learned high level: (Maskable)PPO over Discrete(n_options), a semi-MDP."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = True
    decisions: int = Field(
        256, ge=0, description="High-level decisions of PPO fine-tuning (0: the warm start only)."
    )
    imitation_episodes: int = Field(
        16,
        ge=0,
        description="Warm start: episodes of the demonstration's option order (the chain) "
        "cloned into the policy before PPO; 0 = start from a uniform policy.",
    )
    imitation_rounds: int = Field(
        1,
        ge=1,
        description="DAgger: the imitation episodes split over this many rounds. In the first "
        "the demo order acts; in each later one the clone so far acts (sampling its option "
        "distribution), every state it reaches is labelled with the demo order's choice there, "
        "and the policy is cloned again on all rounds' decisions. 1 = plain cloning; same "
        "episodes (env steps) either way.",
    )
    imitation_noise: float = Field(
        0.0,
        ge=0,
        le=1,
        description="DAgger rounds: the probability per decision that the acting clone runs "
        "instead an option up to two places before or after the demo order's choice (a retry, "
        "a step back, a skipped option), so that the rounds reach the states missed "
        "terminations leave, which a confident clone never strays into by itself.",
    )
    imitation_synthetic: float = Field(
        0.5,
        ge=0,
        le=1,
        description="Share of each cloning minibatch replaced by synthetic decisions: a random "
        "decision's env observation with a random last option and missed flag, labelled with "
        "the demo order's choice after that option. The order depends on the last option "
        "alone; the teacher's episodes alone teach the clone to read the robot's position as "
        "the phase, and never show it the states after the last option missed. 0 = the "
        "teacher's episodes alone (the way until session 19; README, 'The clone that follows "
        "the last option').",
    )
    imitation_epochs: int = Field(200, ge=1, description="Epochs of cloning the teacher.")
    imitation_learning_rate: float = Field(1e-3, gt=0)
    selection_episodes: int = Field(
        8,
        ge=0,
        description="Seeded episodes on which the fine-tuned policy must do at least as well "
        "as the cloned one (goal rate, then return) to be kept; 0 = keep the fine-tuned one.",
    )
    n_steps: int = Field(64, ge=4)
    batch_size: int = Field(32, ge=2)
    n_epochs: int = Field(10, ge=1)
    learning_rate: float = Field(3e-4, gt=0)
    gamma: float = Field(0.99, gt=0, le=1)
    ent_coef: float = Field(0.01, ge=0)
    masking: bool = Field(
        False,
        description="Mask options whose start states are far away. Off by default: where a "
        "link fell short the masks forbid the next option of the demo order (goal rate 0.56 "
        "against 0.64 without, same options, 5 training seeds; benchmarks/high_level_variants).",
    )
    mask_ratio: float = Field(
        2.0, ge=1, description="Options within this factor of the nearest start distance may start."
    )
    max_decisions: int = Field(
        0, ge=0, description="Decisions per episode before truncation; 0 = 2 x n_options."
    )
    after_last: Literal["decide", "stop", "hold"] = Field(
        "hold",
        description="What the learned controller does once the tree's last option has reached "
        "its termination: decide: the policy decides on until max_decisions (its teacher runs "
        "the last option again and again there); stop: the sequence ends, as the chain's does; "
        "hold: it holds still as the chain does and decides on only if the episode still runs "
        "after the hold (no goal). After a last option that missed, the policy decides in "
        "every case. Its semi-MDP follows the same rule, so it trains and is selected as it "
        "is deployed (README, 'Where there is room').",
    )

    @model_validator(mode="after")
    def _rounds_have_episodes(self) -> HighLevelConfig:
        if self.imitation_episodes and self.imitation_rounds > self.imitation_episodes:
            raise ValueError(
                f"imitation_rounds={self.imitation_rounds} is more than imitation_episodes="
                f"{self.imitation_episodes}: every round needs an episode"
            )
        return self


class BaselineConfig(BaseModel):
    """Flat PPO trained on as many env steps as the options used together."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = True
    n_envs: int = Field(2, ge=1)
    vec_env: Literal["dummy", "subproc"] = Field(
        "subproc",
        description="subproc steps its envs in their own processes: the baseline trains after "
        "the options, when the runner's workers are idle (same numbers as dummy).",
    )
    hyperparams: PpoHyperparams = Field(default_factory=PpoHyperparams)


class OptionsTrainConfig(StageSettings):
    """One SB3 PPO option per leaf of the reference demo's tree, trained concurrently."""

    model_config = ConfigDict(extra="forbid")

    backend: Literal["options"] = "options"
    demo_id: str | None = Field(None, description="Reference demo; default the first success.")
    demos: Literal["reference", "all"] = Field(
        "all",
        description="Demos the options learn from: the reference only, or every successful demo at "
        "the env's obstacle height, its spans matched to the reference tree by time warping "
        "(behaviour-cloning pairs and start states).",
    )
    start_noise: float = Field(
        0.01, ge=0, description="Std of the noise on joint positions (rad or m) at option starts."
    )
    velocity_noise: float = Field(0.01, ge=0, description="Std of the noise on joint velocities.")
    hold_idle_joints: bool = Field(
        True,
        description="Options command only the joints their demos command in their phase (see "
        "mask_share); the rest hold.",
    )
    command_threshold: float = Field(
        0.1,
        gt=0,
        le=1,
        description="A joint counts as moved in a segment when its demo command exceeds this "
        "(in [-1, 1]); keep it above the demos' command noise.",
    )
    idle_joints: Literal["hold", "demo_pose"] = Field(
        "hold",
        description="What the joints an option does not drive do: hold: zero command, they stay "
        "wherever the previous option left them; demo_pose: servo to the reference demo's position "
        "at the segment's start (a stance the option was shown; on stepping.json it tipped the "
        "chain more often: goal 0.4 against 0.6).",
    )
    steer_with_wheels: bool = Field(
        False,
        description="An option that drives an axle's wheels also commands that axle's "
        "steering (the expert steers every drive, but under command_threshold), so it can "
        "correct its heading.",
    )
    mask_share: float = Field(
        0.25,
        gt=0,
        le=1,
        description="With demos 'all', a joint the reference does not command in a segment is "
        "still the option's when at least this share of all demos command it in their aligned "
        "phase.",
    )
    success_bonus: float = Field(10.0, ge=0, description="Added when the termination holds.")
    failure_penalty: float = Field(10.0, ge=0, description="Subtracted on fall or collision.")
    ppo_steps: int = Field(1_024, ge=0, description="PPO env steps per option (first pass).")
    n_envs: int = Field(1, ge=1, description="Envs per option (options already run in parallel).")
    hyperparams: PpoHyperparams = Field(
        default_factory=lambda: PpoHyperparams(
            learning_rate=1e-4,
            n_steps=256,
            batch_size=64,
            clip_range=0.1,
            target_kl=0.05,
            log_std_init=-2.0,
        )
    )
    bc: BehaviourCloningConfig = Field(default_factory=BehaviourCloningConfig)
    keep_best: bool = Field(
        True,
        description="Keep the cloned policy if PPO made it worse on the selection episodes "
        "(seeded apart from the evaluation episodes).",
    )
    eval_episodes: int = Field(10, ge=1, description="Per-option evaluation episodes.")
    stall_patience: int = Field(
        0,
        ge=0,
        description="Wherever options run one after another (chain passes, the chain and the "
        "learned high level, the semi-MDP it trains in): an option that has come no closer to "
        "its unreached termination gates for this many steps hands over before its step limit "
        "(0: only the termination or the step limit end a run).",
    )
    merge_below: int = Field(
        0,
        ge=0,
        description="Leaves too short to learn from: a run of consecutive leaves (in chain "
        "order) shorter than this many control steps in the reference demo joins the leaf "
        "after it as one option, from the first leaf's start to the last one's end, with the "
        "last one's reward and termination and the sum of their step limits (a short last leaf "
        "stays alone); node.option of each leaf records the merge (0: one option per leaf).",
    )
    chain: ChainConfig = Field(default_factory=ChainConfig)
    high_level: HighLevelConfig = Field(default_factory=HighLevelConfig)
    baseline: BaselineConfig = Field(default_factory=BaselineConfig)
    evaluation: EvaluationConfig = Field(default_factory=EvaluationConfig)

    @model_validator(mode="after")
    def _check(self) -> OptionsTrainConfig:
        if not self.bc.enabled and self.ppo_steps == 0:
            raise ValueError(
                "options: nothing would train (bc.enabled is false and ppo_steps is 0)"
            )
        return self
