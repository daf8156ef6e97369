"""Every seed the ``options`` backend uses, in one place, derived from the stage seed.

Owns: :class:`OptionsSeeds`, one named stream (:mod:`stages.seeding`) per random use: an
option's training in each pass (its model, its training envs, its evaluation env, the
critic warm-up rollouts, its selection episodes), its evaluation episodes (the same in every
pass, so passes compare), each chain pass's rollouts, the task evaluation, the learned high
level and the flat baseline. Listing them here means they can be recorded with a run's
results, and that no seed constant hides in the code that uses them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from stages.seeding import stream_seed, stream_seeds


@dataclass(frozen=True)
class PassSeeds:
    """The seeds of one option in one training pass."""

    model: int  # the PPO model, behaviour cloning and the worker's global RNGs
    envs: list[int]  # one per training env
    eval_env: int  # the evaluation env's start-noise RNG
    warmup: list[int]  # critic warm-up rollouts
    selection: list[int]  # episodes that choose between cloned and fine-tuned
    evaluation: list[int]  # episodes that report the option's success


@dataclass
class OptionsSeeds:
    """The seeds of one options training run.

    :param stage: the train stage's seed (``ctx.seed``).
    :param option_episodes: evaluation episodes per option (``eval_episodes``).
    :param chain_rollouts: rollouts per chain pass.
    :param task_episodes: full-task evaluation episodes.
    :param envs: training envs per option (``n_envs``).
    :param warmup_episodes: critic warm-up rollouts (``bc.value_warmup_episodes``).
    """

    stage: int
    option_episodes: int
    chain_rollouts: int
    task_episodes: int
    envs: int = 1
    warmup_episodes: int = 0
    _handed: set[int] = field(default_factory=set, repr=False, compare=False)

    def _note(self, seeds: list[int]) -> list[int]:
        self._handed.update(seeds)
        return seeds

    def _one(self, name: str, *indices: int) -> int:
        return self._note([stream_seed(self.stage, name, *indices)])[0]

    def _many(self, name: str, count: int, *indices: int) -> list[int]:
        return self._note(stream_seeds(self.stage, name, count, *indices))

    def handed_out(self) -> list[int]:
        """Every seed handed out so far, sorted: what a run records as its own."""
        return sorted(self._handed)

    @property
    def selection_episodes(self) -> int:
        """Selection episodes per option: half the evaluation episodes, at least 3."""
        return max(3, self.option_episodes // 2)

    def option_pass(self, index: int, chain_pass: int | None = None) -> PassSeeds:
        """Option ``index`` (chain order) in the first pass (None) or chain pass ``chain_pass``."""
        p = 0 if chain_pass is None else chain_pass + 1
        return PassSeeds(
            model=self._one("option_model", index, p),
            envs=self._many("option_envs", self.envs, index, p),
            eval_env=self._one("option_eval_env", index, p),
            warmup=self._many("critic_warmup", self.warmup_episodes, index, p),
            selection=self._many("option_selection", self.selection_episodes, index, p),
            evaluation=self.option_evaluation(index),
        )

    def option_evaluation(self, index: int) -> list[int]:
        """Option ``index``'s evaluation episodes (the same in every pass)."""
        return self._many("option_evaluation", self.option_episodes, index)

    def chain_rollout(self, chain_pass: int) -> list[int]:
        """The rollouts of chain pass ``chain_pass``."""
        return self._many("chain_rollout", self.chain_rollouts, chain_pass)

    def task_evaluation(self) -> list[int]:
        """The full-task evaluation episodes of every controller."""
        return self._many("task_evaluation", self.task_episodes)

    def high_level_env(self) -> int:
        """The learned high level's training env (its start noise)."""
        return self._one("high_level_env")

    def high_level_training(self) -> int:
        """The learned high level's MaskablePPO."""
        return self._one("high_level_training")

    def high_level_imitation(self, count: int) -> list[int]:
        """The teacher's episodes of the high level's warm start."""
        return self._many("high_level_imitation", count)

    def high_level_recovery(self, count: int) -> list[int]:
        """The chain's training episodes the learned recovery replays
        (:mod:`stages.train.high_level_recovery`)."""
        return self._many("high_level_recovery", count)

    def high_level_selection_env(self) -> int:
        """The env of those selection episodes (its start noise)."""
        return self._one("high_level_selection_env")

    def high_level_selection(self, count: int) -> list[int]:
        """Episodes that choose between the cloned and the fine-tuned high level."""
        return self._many("high_level_selection", count)

    def baseline_training(self) -> int:
        """The flat PPO baseline on the same budget."""
        return self._one("baseline_training")
