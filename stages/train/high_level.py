"""The high level over trained options: the chain and the learned semi-MDP policy.

Owns: :class:`OptionLibrary` (trained option policies with their terminations, step limits
and start observations, which define where an option may start), the two task controllers
(:class:`ChainController`: the tree's order, each option until its termination or step
limit; :class:`LearnedController`: a (Maskable)PPO policy picking the next option whenever
one ends), :class:`SemiMdpEnv` (the env that policy trains in: one step = one whole option,
reward = the task reward summed over the option's steps). The chain passes' rollouts
live in :mod:`stages.train.chain_passes`.
"""

from __future__ import annotations

import math
import os
from abc import ABC, abstractmethod
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from env.config import EnvConfig
from env.features import feature_groups
from stages.train.option_env import (
    GOAL_REASONS,
    IdlePosture,
    StartStateEnv,
    masked_action,
    termination_reason,
)

#: This process's loaded option policies, by file and version. A pool worker runs many chain
#: rollouts and each builds a library of every option: loading 24 policies again cost about
#: 0.8 s per rollout (the chain-pass replay of one run: 48 s instead of 74 s). Deterministic
#: prediction leaves a policy unchanged, so libraries may share one.
_LOADED_POLICIES: OrderedDict[tuple[str, int, int, int], Any] = OrderedDict()
LOADED_POLICIES_KEPT = 256


def load_option_policy(path: str) -> Any:
    """The SB3 PPO policy saved at ``path``, loaded once per process while its file is
    unchanged (a rewritten file, with a new inode, modification time or size, loads anew:
    the stage saves by atomic rename, so every save is a new inode)."""
    from stable_baselines3 import PPO

    stat = os.stat(path)
    key = (os.path.realpath(path), stat.st_ino, stat.st_mtime_ns, stat.st_size)
    if key in _LOADED_POLICIES:
        _LOADED_POLICIES.move_to_end(key)
        return _LOADED_POLICIES[key]
    policy = PPO.load(path, device="cpu")
    _LOADED_POLICIES[key] = policy
    while len(_LOADED_POLICIES) > LOADED_POLICIES_KEPT:  # the least recently used go
        _LOADED_POLICIES.popitem(last=False)
    return policy


@dataclass
class OptionEntry:
    """A trained option as plain data (picklable for workers)."""

    node_id: str
    policy_path: str
    termination: str
    step_limit: int
    start_observations: np.ndarray  # normalized observations of its start-state pool
    action_mask: np.ndarray | None = None  # joints it drives (see OptionSpec.action_mask)
    termination_latched: bool = False  # see OptionSpec.termination_latched
    hold_targets: np.ndarray | None = None  # see OptionSpec.hold_targets


class OptionLibrary:
    """Loaded option policies: actions, terminations and initiation distances."""

    def __init__(
        self,
        entries: Sequence[OptionEntry],
        env_config: dict[str, Any],
        feature_names: Sequence[str],
        stall_patience: int = 0,
    ):
        from stages.reward.termination import Termination

        # an option run also ends once it has come no closer to its unreached gates for this
        # many steps (0: only its termination or its step limit end it); every controller
        # and the high level's semi-MDP run options through here, so all of them agree
        self.stall_patience = stall_patience

        groups = feature_groups(EnvConfig.model_validate(env_config))
        self.entries = list(entries)
        self.policies = [load_option_policy(e.policy_path) for e in self.entries]
        self.terminations = [
            Termination(e.termination, list(feature_names), groups, e.termination_latched)
            for e in self.entries
        ]
        self.postures = [
            None if e.hold_targets is None else IdlePosture(env_config, e.hold_targets)
            for e in self.entries
        ]

    def __len__(self) -> int:
        return len(self.entries)

    def action(self, k: int, obs: np.ndarray, raw: np.ndarray | None = None) -> np.ndarray:
        """Option ``k``'s command at ``obs``; ``raw`` (this state's features) lets its idle
        joints servo to their posture targets, as in its training env."""
        action, _ = self.policies[k].predict(obs, deterministic=True)
        return masked_action(action, self.entries[k].action_mask, self.postures[k], raw)

    def reached(self, k: int, raw: np.ndarray, prev_raw: np.ndarray) -> bool:
        """Option ``k``'s termination at this state alone (no run behind it)."""
        return self.terminations[k].holds(raw, prev_raw)

    def start_run(self, k: int) -> None:
        self.terminations[k].reset()

    def run_reached(self, k: int, raw: np.ndarray, prev_raw: np.ndarray) -> bool:
        """Has option ``k``'s current run terminated at this state (latched gates kept)?"""
        return self.terminations[k].step(raw, prev_raw)

    def run_stalled(self, k: int) -> bool:
        """Has option ``k``'s current run come no closer to any unreached gate for
        ``stall_patience`` steps?"""
        patience = self.stall_patience
        return patience > 0 and self.terminations[k].steps_without_progress >= patience

    def start_distances(self, obs: np.ndarray) -> np.ndarray:
        """RMS distance (normalized units) from ``obs`` to each option's nearest start state."""
        out = np.empty(len(self.entries))
        for k, entry in enumerate(self.entries):
            diff = entry.start_observations - obs[None, :]
            out[k] = float(np.sqrt(np.mean(diff * diff, axis=1)).min())
        return out

    def mask(self, obs: np.ndarray, ratio: float, raw: np.ndarray | None = None) -> np.ndarray:
        """Options that may start here.

        An option whose termination already holds in ``raw`` would end at once, so it may
        not start; among the others, those within ``ratio`` x the nearest start distance.
        If every option is done here, the nearest may start (a mask must allow one).
        """
        dist = self.start_distances(obs)
        if raw is not None:
            done = np.array([self.reached(k, raw, raw) for k in range(len(self.entries))])
            if not done.all():
                dist = np.where(done, np.inf, dist)
        return dist <= ratio * dist.min() + 1e-9


class _OptionRunner:
    """Shared bookkeeping of "which option runs, since when, did it end" for controllers."""

    def __init__(self, library: OptionLibrary) -> None:
        self.library = library
        self.links: list[dict[str, Any]] = []
        self.current: int | None = None
        self._steps = 0
        self._last_raw: np.ndarray | None = None
        self.total_steps = 0

    def reset(self) -> None:
        self.links = []
        self.current = None
        self._steps = 0
        self._last_raw = None
        self.total_steps = 0

    def current_finished(self, raw: np.ndarray) -> bool:
        """Did the running option reach its termination or its step limit at this state?"""
        if self.current is None:
            return True
        k = self.current
        if (
            self._steps > 0
            and self._last_raw is not None
            and self.library.run_reached(k, raw, self._last_raw)
        ):
            self._close(True)
            return True
        if self._steps >= self.library.entries[k].step_limit:
            self._close(False)
            return True
        if self._steps > 0 and self.library.run_stalled(k):
            self._close(False, stalled=True)
            return True
        return False

    def _close(self, reached: bool, stalled: bool = False) -> None:
        link: dict[str, Any] = {
            "option": self.library.entries[self.current].node_id,
            "index": self.current,
            "reached": reached,
            "steps": self._steps,
        }
        if stalled:
            link["stalled"] = True
        if not reached:  # which gates the run missed, and by how much at best
            termination = self.library.terminations[self.current]
            link["short_of"] = termination.shortfalls()
            link["missed_features"] = termination.missed_features()
        self.links.append(link)
        self.current = None

    def start(self, k: int) -> None:
        self.current = k
        self._steps = 0
        self.library.start_run(k)

    def act(self, obs: np.ndarray, raw: np.ndarray) -> np.ndarray:
        action = self.library.action(self.current, obs, raw)
        self._steps += 1
        self.total_steps += 1
        self._last_raw = raw
        return action

    def close_episode(self, env_reason: str | None) -> None:
        """The env ended the episode while an option ran: the link ends there."""
        if self.current is not None:
            self.links.append(
                {
                    "option": self.library.entries[self.current].node_id,
                    "index": self.current,
                    "reached": env_reason in GOAL_REASONS,
                    "steps": self._steps,
                    "env_reason": env_reason,
                }
            )
            self.current = None


class _OptionSequence(ABC):
    """Runs one option at a time; a subclass says which option comes next (or none).

    When the sequence is over it holds still (zero commands: servos keep their pose, wheels
    stop) for ``hold_after`` more steps before it says it is done: the task's goal needs the
    robot to stand at the goal for a while, which no option's segment contains in full.
    """

    name = ""

    def __init__(self, library: OptionLibrary, hold_after: int = 0) -> None:
        self.runner = _OptionRunner(library)
        self.done = False
        self.hold_after = hold_after
        self._held = 0

    @property
    def links(self) -> list[dict[str, Any]]:
        return self.runner.links

    def reset(self, env: StartStateEnv) -> None:
        self.runner.reset()
        self.done = False
        self._held = 0
        self._restart()

    def act(self, obs: np.ndarray, env: StartStateEnv) -> np.ndarray | None:
        raw = np.asarray(env.base.raw_features(), dtype=np.float64)
        if self.runner.current_finished(raw):
            k = None if self._held else self._next_option(obs, raw)
            if k is None:
                if self._held < self.hold_after:
                    self._held += 1
                    return np.zeros(env.action_space.shape, dtype=np.float32)
                if self._goes_on_after_hold():
                    self._held = 0
                    return self.act(obs, env)
                self.done = True
                return None
            self.runner.start(k)
        return self.runner.act(obs, raw)

    def end(self, env_reason: str | None) -> None:
        self.runner.close_episode(env_reason)

    def _restart(self) -> None:  # noqa: B027  (a hook: the chain and learned ones override it)
        """Forget the previous episode's choices (nothing to forget by default)."""

    def _goes_on_after_hold(self) -> bool:
        """Whether, the hold over and the episode still running, the sequence starts again
        (never, by default: it is done)."""
        return False

    @abstractmethod
    def _next_option(self, obs: np.ndarray, raw: np.ndarray) -> int | None:
        """The next option's index, or None when the sequence is over."""


def hold_after_steps(env_config: EnvConfig) -> int:
    """Steps to stand still after the last option: twice the env's goal hold, plus five (the
    machine rolls to a stop first)."""
    return 2 * math.ceil(env_config.goal_hold_s / env_config.control_dt) + 5


class ChainController(_OptionSequence):
    """Runs the options in the tree's order; each until its termination or step limit.

    With ``retries``, an option that ran into its step limit without reaching its
    termination runs again from where it stopped, up to that many times, before the chain
    goes on (the simple recovery of the hierarchy issue; 0 = the plain chain). With
    ``retry_features``, only an option whose missed gates compare one of those features
    runs again (``["base_x"]``: a drive that stopped short; arm poses a little off go on).
    """

    name = "chain"

    def __init__(
        self,
        library: OptionLibrary,
        hold_after: int = 0,
        retries: int = 0,
        retry_features: Sequence[str] = (),
    ) -> None:
        super().__init__(library, hold_after)
        self.next_index = 0
        self.retries = retries
        self.retry_features = set(retry_features)
        self._retried = 0

    def _restart(self) -> None:
        self.next_index = 0
        self._retried = 0

    def _next_option(self, obs: np.ndarray, raw: np.ndarray) -> int | None:
        links = self.runner.links
        if links and self._retried < self.retries and self._worth_retrying(links[-1]):
            self._retried += 1
            return int(links[-1]["index"])
        self._retried = 0
        if self.next_index >= len(self.runner.library):
            return None
        self.next_index += 1
        return self.next_index - 1

    def _worth_retrying(self, link: dict[str, Any]) -> bool:
        if link["reached"]:
            return False
        return not self.retry_features or bool(
            self.retry_features.intersection(link.get("missed_features", ()))
        )


def high_level_observation(
    obs: np.ndarray, last_option: int | None, n_options: int, last_missed: bool | None = None
) -> np.ndarray:
    """The high level sees the env observation, which option ran last (one-hot, or none)
    and, unless ``last_missed`` is None (policies trained before it existed), whether that
    option ended at its step limit without reaching its termination."""
    onehot = np.zeros(n_options + 1, dtype=np.float32)
    onehot[n_options if last_option is None else last_option] = 1.0
    parts = [np.asarray(obs, dtype=np.float32), onehot]
    if last_missed is not None:
        parts.append(np.array([1.0 if last_missed else 0.0], dtype=np.float32))
    return np.concatenate(parts)


def takes_missed_flag(model: Any, base_size: int, n_options: int) -> bool:
    """Does this high-level policy see the "last option missed" flag (newer layout)?"""
    return int(model.observation_space.shape[0]) == base_size + n_options + 2


#: What the learned high level does once the tree's last option has reached its
#: termination (:class:`LearnedController`, ``high_level.after_last``).
AFTER_LAST = ("decide", "stop", "hold")


def checked_after_last(after_last: str) -> str:
    """``after_last`` if it names a rule of :data:`AFTER_LAST`; a ValueError otherwise."""
    if after_last not in AFTER_LAST:
        raise ValueError(f"after_last={after_last!r}: one of {', '.join(AFTER_LAST)}")
    return after_last


class LearnedController(_OptionSequence):
    """Asks a trained high-level policy for the next option whenever the current one ends.

    ``after_last`` says what happens once the tree's last option has reached its
    termination: ``decide``: the policy decides on until ``max_decisions`` (its teacher
    runs the last option again and again there); ``stop``: the sequence is over, as the
    chain's is (it holds still, then is done); ``hold``: it holds still as the chain does
    and, if the episode is still running after the hold (no goal), decides on. After a
    last option that missed, the policy decides in every case.
    """

    name = "learned"

    def __init__(
        self,
        library: OptionLibrary,
        model: Any,
        masking: bool,
        mask_ratio: float,
        max_decisions: int,
        hold_after: int = 0,
        after_last: str = "decide",
    ) -> None:
        super().__init__(library, hold_after)
        self.model = model
        self.masking = masking
        self.mask_ratio = mask_ratio
        self.max_decisions = max_decisions
        self.after_last = checked_after_last(after_last)
        self.decisions = 0
        self.last: int | None = None
        self._held_once = False  # "hold": the hold after the last option is over

    def _restart(self) -> None:
        self.decisions = 0
        self.last = None
        self._held_once = False

    def choose(self, obs: np.ndarray, raw: np.ndarray) -> int:
        library = self.runner.library
        missed = None
        if takes_missed_flag(self.model, len(obs), len(library)):
            links = self.runner.links
            missed = bool(links) and not links[-1]["reached"]
        hl_obs = high_level_observation(obs, self.last, len(library), missed)
        if self.masking:
            mask = library.mask(np.asarray(obs), self.mask_ratio, raw)
            action, _ = self.model.predict(hl_obs, deterministic=True, action_masks=mask)
        else:
            action, _ = self.model.predict(hl_obs, deterministic=True)
        return int(action)

    def _next_option(self, obs: np.ndarray, raw: np.ndarray) -> int | None:
        if self.decisions >= self.max_decisions or self._last_phase_over():
            return None
        k = self.choose(obs, raw)
        self.decisions += 1
        self.last = k
        return k

    def _last_phase_over(self) -> bool:
        """The last option has just reached its termination and the rule says stop there."""
        if self.after_last == "decide" or self._held_once:
            return False
        links = self.runner.links
        last = len(self.runner.library) - 1
        return bool(links) and links[-1]["index"] == last and bool(links[-1]["reached"])

    def _goes_on_after_hold(self) -> bool:
        if self.after_last != "hold" or not self._last_phase_over():
            return False
        self._held_once = True  # once: from here on the policy decides until its limit
        return self.decisions < self.max_decisions


class SemiMdpEnv(gym.Env):
    """The high level's env: an action picks an option, which runs until it ends.

    Reward is the base env's task reward (source report §6.1.3) summed over the option's
    steps; the episode ends when the base env ends (goal, fall, collision) or after
    ``max_decisions`` options. ``action_masks()`` serves sb3-contrib's MaskablePPO.

    ``after_last`` and ``hold_after`` make the episode end as the deployed
    :class:`LearnedController`'s does: once the tree's last option has reached its
    termination, ``stop`` and ``hold`` stand still for ``hold_after`` steps within that
    decision (where the goal's hold time is met); then ``stop`` ends the episode and ``hold``
    decides on (and never holds again); ``decide`` decides on. The decision that spends the
    last of ``max_decisions`` stands still too, as the controller does once it may not
    decide again.
    """

    def __init__(
        self,
        task_env: StartStateEnv,
        library: OptionLibrary,
        max_decisions: int,
        masking: bool = True,
        mask_ratio: float = 2.0,
        max_steps: int | None = None,
        missed_flag: bool = True,
        after_last: str = "decide",
        hold_after: int = 0,
    ) -> None:
        self.after_last = checked_after_last(after_last)
        self.hold_after = hold_after
        self.task_env = task_env
        self.missed_flag = missed_flag
        self.library = library
        self.max_decisions = max_decisions
        self.masking = masking
        self.mask_ratio = mask_ratio
        self.max_steps = max_steps
        n, extra = len(library), len(library) + (2 if missed_flag else 1)
        low = np.concatenate([task_env.observation_space.low, np.zeros(extra)]).astype(np.float32)
        high = np.concatenate([task_env.observation_space.high, np.ones(extra)]).astype(np.float32)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.action_space = gym.spaces.Discrete(n)
        self.env_steps = 0  # low-level steps over the env's lifetime: the training budget
        self._obs: np.ndarray | None = None
        self._last: int | None = None
        self._decisions = 0
        self._episode_steps = 0
        self._held_once = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._obs, info = self.task_env.reset(seed=seed, options=options)
        self._last = None
        self._decisions = 0
        self._episode_steps = 0
        self._held_once = False
        missed = False if self.missed_flag else None
        return high_level_observation(self._obs, None, len(self.library), missed), info

    def action_masks(self) -> np.ndarray:
        if not self.masking:
            return np.ones(len(self.library), dtype=bool)
        raw = np.asarray(self.task_env.base.raw_features(), dtype=np.float64)
        return self.library.mask(np.asarray(self._obs), self.mask_ratio, raw)

    def step(self, action: int):
        k = int(action)
        base = self.task_env.base
        prev_raw = np.asarray(base.raw_features(), dtype=np.float64)
        total, terminated, truncated, info, steps, reached = 0.0, False, False, {}, 0, False
        obs = self._obs
        limit = self.library.entries[k].step_limit
        self.library.start_run(k)
        while steps < limit:
            obs, reward, terminated, truncated, info = self.task_env.step(
                self.library.action(k, obs, prev_raw)
            )
            steps += 1
            total += float(reward)
            raw = np.asarray(base.raw_features(), dtype=np.float64)
            if self.library.run_reached(k, raw, prev_raw):
                reached = True
                break
            if terminated or truncated:
                reached = termination_reason(info) in GOAL_REASONS
                break
            if self.library.run_stalled(k):
                break
            prev_raw = raw
        option_steps = steps
        stops_here = False
        if not (terminated or truncated):
            pauses = reached and self._holds_after(k)
            if pauses:
                self._held_once = True  # once, as the controller does: then it decides on
                stops_here = self.after_last == "stop"
            if pauses or self._decisions + 1 >= self.max_decisions:
                # the controller stands still here: after the last option (stop, hold) or
                # once its decisions are spent (its sequence is over)
                for _ in range(self.hold_after):
                    obs, reward, terminated, truncated, info = self.task_env.step(
                        np.zeros(self.task_env.action_space.shape, dtype=np.float32)
                    )
                    steps += 1
                    total += float(reward)
                    if terminated or truncated:
                        break
        self.env_steps += steps
        self._episode_steps += steps
        self._obs, self._last = obs, k
        self._decisions += 1
        if self.max_steps is not None and self._episode_steps >= self.max_steps:
            truncated = True
        if stops_here and not terminated:
            truncated = True
        if not terminated and self._decisions >= self.max_decisions:
            truncated = True
        info = dict(info)
        info["is_success"] = termination_reason(info) in GOAL_REASONS
        info["option_steps"] = option_steps
        info["held_steps"] = steps - option_steps
        info["option_reached"] = reached
        missed = (not reached) if self.missed_flag else None
        return (
            high_level_observation(obs, k, len(self.library), missed),
            total,
            bool(terminated),
            bool(truncated),
            info,
        )

    def _holds_after(self, k: int) -> bool:
        """Whether the deployed controller would hold after option ``k`` reached its
        termination: the tree's last option, under ``stop`` or ``hold``, the first time."""
        last = len(self.library) - 1
        return k == last and self.after_last != "decide" and not self._held_once


def new_high_level_model(
    env: SemiMdpEnv, config: Any, seed: int, tensorboard_dir: str | None = None
) -> Any:
    """A MaskablePPO (sb3-contrib) policy over ``env``'s options, untrained."""
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.monitor import Monitor

    from stages.train.sb3_utils import silence_logger

    monitored = Monitor(env, info_keywords=("is_success",))
    model = MaskablePPO(
        "MlpPolicy",
        monitored,
        n_steps=config.n_steps,
        batch_size=config.batch_size,
        n_epochs=config.n_epochs,
        learning_rate=config.learning_rate,
        gamma=config.gamma,
        ent_coef=config.ent_coef,
        seed=seed,
        device="cpu",
        verbose=0,
        tensorboard_log=tensorboard_dir,
    )
    silence_logger(model, tensorboard_dir)
    return model


def fine_tune(model: Any, config: Any) -> list[dict[str, float]]:
    """PPO on the task reward for ``config.decisions`` decisions; the curve's rows."""
    from stages.train.sb3_utils import CurveRecorder

    curve = CurveRecorder()
    if config.decisions > 0:
        model.learn(total_timesteps=config.decisions, callback=curve, tb_log_name="high_level")
    return curve.rows


def train_high_level(
    env: SemiMdpEnv,
    config: Any,
    seed: int,
    tensorboard_dir: str | None = None,
    warm_start: Callable[[Any], None] | None = None,
) -> tuple[Any, list[dict[str, float]], dict[str, Any] | None]:
    """MaskablePPO on the semi-MDP, warm-started by ``warm_start(model)`` when given (the
    train stage's: :func:`~stages.train.high_level_imitation.fit_high_level`), then
    fine-tuned; returns (model, curve rows, the warm-started weights before fine-tuning or
    None)."""
    import copy

    model = new_high_level_model(env, config, seed, tensorboard_dir)
    cloned = None
    if warm_start is not None:
        warm_start(model)
        cloned = copy.deepcopy(model.policy.state_dict())
    return model, fine_tune(model, config), cloned
