"""The offscreen OpenGL backend MuJoCo renders through (read by MuJoCo when it is imported)."""

from __future__ import annotations

import os


def use_offscreen_gl() -> str:
    """Set ``MUJOCO_GL=egl`` when it is unset and there is no display; returns the backend in use.

    MuJoCo reads the variable once, at ``import mujoco``, so this runs before any module of the
    package imports it. EGL through Mesa renders without a GPU or an X server; ``osmesa`` is not
    installed on these machines (``/work/shared/ENVIRONMENT.md``).
    """
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"
    return os.environ.get("MUJOCO_GL", "")
