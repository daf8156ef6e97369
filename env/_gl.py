"""Pick MuJoCo's headless OpenGL backend before mujoco is imported anywhere under env/."""

from __future__ import annotations

import os


def use_headless_gl_by_default() -> None:
    """MUJOCO_GL=egl when there is no display and the user chose nothing (Renderer needs it)."""
    if not os.environ.get("DISPLAY") and "MUJOCO_GL" not in os.environ:
        os.environ["MUJOCO_GL"] = "egl"
