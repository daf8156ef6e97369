"""Pick MuJoCo's headless OpenGL backend before mujoco is imported anywhere under env/."""

from __future__ import annotations

import os


def use_headless_gl_by_default() -> None:
    """MUJOCO_GL=egl when there is no display and the user chose nothing (Renderer needs it)."""
    if not os.environ.get("DISPLAY") and "MUJOCO_GL" not in os.environ:
        os.environ["MUJOCO_GL"] = "egl"


def ensure_headless_renderer() -> None:
    """Switch MuJoCo's Renderer to EGL when mujoco was imported before MUJOCO_GL was set.

    mujoco picks its OpenGL backend when first imported; a script that imports mujoco
    before env/ would get GLFW, which fails without a display. The Renderer looks the
    context class up when it is built, so pointing it at EGL then is enough.
    """
    if os.environ.get("DISPLAY") or os.environ.get("MUJOCO_GL", "egl").lower() != "egl":
        return
    from mujoco.rendering.classic import gl_context

    current = getattr(gl_context, "GLContext", None)
    if current is None or current.__module__.startswith("mujoco.glfw"):
        from mujoco.egl import GLContext

        gl_context.GLContext = GLContext
