"""reward stage: a reward, termination and step limit per leaf node, in the safe expression
language of :mod:`stages.reward.expression`, each validated against the demonstration."""

from stages.reward.config import DemoRewardConfig, TransformersRewardConfig

CONFIGS = (DemoRewardConfig, TransformersRewardConfig)

BACKENDS: dict[str, str] = {
    "demo": "stages.reward.demo_backend:DemoRewardBackend",
    "transformers": "stages.reward.llm_backend:TransformersRewardBackend",
}

DEFAULT_BACKEND = "demo"
