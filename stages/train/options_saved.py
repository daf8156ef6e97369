"""The ``options`` backend's trained agents, loaded back from a finished run's results.

Owns: rebuilding the high level's view of every trained option from what the stage stored
(each leaf's ``node.option``: policy, driven joints, idle-joint targets, start pool; and
``node.reward``: termination, latch, step limit) and the controllers built on it: the
fixed chain, the learned high level (``high_level.zip``) and the flat PPO baseline
(``ppo_policy``). Used to re-evaluate without retraining; an option whose policy file is
missing or does not fit the env stops with a one-line error naming the option.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from stages.base import StageContext, StageError
from stages.train.config import OptionsTrainConfig
from stages.types import SegmentData, SegmentNode, TrainData


def _entry(ctx: StageContext, node: SegmentNode, joints: list[str]) -> Any:
    from stages.train.high_level import OptionEntry

    option, reward = node.option, node.reward
    if option is None or reward is None or not option.trained:
        raise StageError(f"evaluate: option {node.id} has no trained result in the manifest")
    if option.policy is None or not ctx.abs(option.policy).is_file():
        raise StageError(f"evaluate: option {node.id}: policy file {option.policy} is missing")
    if option.start_pool is None or not ctx.abs(option.start_pool).is_file():
        raise StageError(
            f"evaluate: option {node.id}: start pool {option.start_pool} is missing "
            "(trained before start pools were saved: run the train stage again)"
        )
    with np.load(ctx.abs(option.start_pool)) as pool:
        starts = np.asarray(pool["observations"], dtype=np.float32)
    driven = set(option.joints if option.joints is not None else joints)
    mask = np.array([1.0 if j in driven else 0.0 for j in joints])
    targets = None
    if option.hold_targets is not None:
        targets = np.array([option.hold_targets.get(j, np.nan) for j in joints])
    return OptionEntry(
        node.id,
        str(ctx.abs(option.policy)),
        reward.termination,
        option.step_limit or reward.step_limit,  # an option over merged leaves has their sum
        starts,
        mask,
        reward.termination_latched,
        targets,
    )


def _check_fits(library: Any, env_config: dict[str, Any]) -> None:
    """Each option's policy must take the env's observations and give its actions."""
    from env.config import EnvConfig
    from env.features import action_names, feature_names

    config = EnvConfig.model_validate(env_config)
    n_obs, n_act = len(feature_names(config)), len(action_names(config))
    for entry, policy in zip(library.entries, library.policies, strict=True):
        obs, act = policy.observation_space.shape, policy.action_space.shape
        if obs != (n_obs,) or act != (n_act,):
            raise StageError(
                f"evaluate: option {entry.node_id}: its policy maps {obs} observations to "
                f"{act} actions, the env has ({n_obs},) and ({n_act},)"
            )


def load_option_controllers(
    ctx: StageContext, config: OptionsTrainConfig, env_config: dict[str, Any]
) -> dict[str, Any]:
    """The chain, the learned high level and the flat baseline a finished run saved."""
    from stable_baselines3 import PPO

    from env.config import EnvConfig
    from env.features import feature_names
    from stages.train.evaluation import PolicyController
    from stages.train.high_level import (
        ChainController,
        LearnedController,
        OptionLibrary,
        hold_after_steps,
        takes_missed_flag,
    )

    data = ctx.upstream(TrainData)
    if data.demo_id is None or not data.options:
        raise StageError("evaluate: results.train has no trained options")
    tree = ctx.upstream(SegmentData).demos[data.demo_id].tree
    joints = list(ctx.env_config.controlled_joints)
    entries = [_entry(ctx, tree.find(node_id), joints) for node_id in data.options]
    env_cfg = EnvConfig.model_validate(env_config)
    library = OptionLibrary(entries, env_config, feature_names(env_cfg), config.stall_patience)
    _check_fits(library, env_config)
    hold = hold_after_steps(env_cfg)
    chain = ChainController(library, hold, config.chain.retries, config.chain.retry_features)
    controllers: dict[str, Any] = {"chain": chain}
    artifacts = ctx.results["train"].artifacts
    if "high_level" in artifacts:
        from sb3_contrib import MaskablePPO

        hl = config.high_level
        model = MaskablePPO.load(str(ctx.abs(artifacts["high_level"])), device="cpu")
        max_decisions = hl.max_decisions or 2 * len(entries)
        masking = hl.masking
        n_obs = len(feature_names(env_cfg))
        if "masking" not in hl.model_fields_set and not takes_missed_flag(
            model, n_obs, len(entries)
        ):
            masking = True  # trained before 2026-12-18, when masks were the default
        controllers["learned"] = LearnedController(
            library, model, masking, hl.mask_ratio, max_decisions, hold, hl.after_last
        )
    if "ppo_policy" in artifacts:
        model = PPO.load(str(ctx.abs(artifacts["ppo_policy"])), device="cpu")
        controllers["ppo"] = PolicyController(model)
    return controllers
