"""A demonstration of the scripted stepping expert as the annotate stage reads it.

Until the record stage's own output is used here, this logs what it logs: one row per
control step (the state before the step's action, then the final state), the raw named
features and the action columns, plus the expert's ground-truth tree.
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
        log = pd.DataFrame(np.array(rows), columns=env.feature_names)
        acts = np.vstack(actions + [np.zeros_like(actions[0])])
        for i, name in enumerate(env.action_names):
            log[name] = acts[:, i]
        log.insert(0, "time", np.arange(len(log)) * env.config.control_dt)
        log.insert(0, "step", np.arange(len(log)))
        return log, SegmentNode.model_validate(result.tree), result.success
    finally:
        env.close()
