"""A demonstration of the scripted stepping expert as the annotate stage reads it.

This logs what the record stage logs (stages/record/recording.py): row t holds the raw
named features of state s_t and the action a_t applied from it, t = 0..T-1, plus the
expert's ground-truth tree; no video (the kinematic backend reads only the log).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from env.arter_env import ArterEnv
from env.config import EnvConfig
from env.expert.stepping import SteppingExpert
from stages.types import SegmentNode


def expert_demo(seed: int = 0, config: EnvConfig | None = None,
                **expert_kwargs) -> tuple[pd.DataFrame, SegmentNode, bool]:
    env = ArterEnv(config or EnvConfig())
    try:
        env.reset(seed=seed)
        rows = [env.raw_features()]
        actions: list[np.ndarray] = []

        def on_step(action: np.ndarray, info: dict) -> None:
            actions.append(np.asarray(action, dtype=float))
            rows.append(env.raw_features())

        result = SteppingExpert(env, rng=np.random.default_rng(seed), **expert_kwargs).run(on_step)
        log = pd.DataFrame(np.array(rows[:-1]), columns=env.feature_names)
        acts = np.vstack(actions)
        for i, name in enumerate(env.action_names):
            log[name] = acts[:, i]
        log.insert(0, "time", np.arange(len(log)) * env.config.control_dt)
        log.insert(0, "step", np.arange(len(log)))
        return log, SegmentNode.model_validate(result.tree), result.success
    finally:
        env.close()
