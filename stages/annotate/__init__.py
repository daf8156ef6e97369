"""annotate stage: a description of every segment node (kinematic from the log, or a VLM).

Registry only (cheap to import): the backends live in ``kinematic`` and ``vlm``.
"""

from stages.annotate.config import KinematicAnnotateConfig, TransformersAnnotateConfig

CONFIGS = (KinematicAnnotateConfig, TransformersAnnotateConfig)
BACKENDS = {
    "kinematic": "stages.annotate.kinematic:KinematicBackend",
    "transformers": "stages.annotate.vlm:TransformersBackend",
}
DEFAULT_BACKEND = "kinematic"
