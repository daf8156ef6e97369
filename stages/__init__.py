"""The five pipeline stages (record, segment, annotate, reward, train), one subpackage each.

Each subpackage has ``config.py`` (pydantic configs, the manifest's discriminated union on
``backend``; cheap to import) and a ``BACKENDS`` registry in its ``__init__`` mapping the
backend name to ``"module:Class"``. See :mod:`stages.base` for the backend contract.
"""

STAGE_ORDER: tuple[str, ...] = ("record", "segment", "annotate", "reward", "train")
