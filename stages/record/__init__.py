"""Record stage: runs a controller in the ARTER env and saves each demonstration.

Per demonstration under ``run_dir/record``: ``demo_XXX.csv`` (step, time, every named raw
feature, every action ``a_<joint>``), ``demo_XXX.npz`` (full MuJoCo state per step and the
env config to reset to), ``demo_XXX.mp4`` and ``demo_XXX_sheet.png``. Registry only
(cheap to import); the backends are imported lazily by :func:`stages.base.load_backend`.
"""

from stages.record.config import PolicyRecordConfig, ScriptedRecordConfig

CONFIGS = (ScriptedRecordConfig, PolicyRecordConfig)
BACKENDS: dict[str, str] = {
    "scripted": "stages.record.scripted:ScriptedRecordBackend",
    "policy": "stages.record.policy:PolicyRecordBackend",
}
DEFAULT_BACKEND = "scripted"

__all__ = ["BACKENDS", "CONFIGS", "DEFAULT_BACKEND", "PolicyRecordConfig", "ScriptedRecordConfig"]
