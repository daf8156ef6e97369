"""Segment stage: hierarchical change-point segmentation of demonstrations into a phase tree.

Registry only (cheap to import): the configs live in :mod:`stages.segment.config`, the
backends in :mod:`stages.segment.backends` and are imported lazily by
:func:`stages.base.load_backend`.
"""

from stages.segment.config import BocpdSegmentConfig, RupturesSegmentConfig

CONFIGS = (RupturesSegmentConfig, BocpdSegmentConfig)
BACKENDS: dict[str, str] = {
    "ruptures": "stages.segment.backends:RupturesSegmentBackend",
    "bocpd": "stages.segment.backends:BocpdSegmentBackend",
}
DEFAULT_BACKEND = "ruptures"

__all__ = ["BACKENDS", "CONFIGS", "DEFAULT_BACKEND", "BocpdSegmentConfig", "RupturesSegmentConfig"]
