"""Choice of MuJoCo's OpenGL backend, made once, before ``mujoco`` is imported.

MuJoCo reads ``MUJOCO_GL`` when it is first imported. On a machine without a display (servers,
CI) the default backend fails, so every module of ours that imports ``mujoco`` calls
:func:`select_headless_gl` first; a value the user has set is always kept.
"""

from __future__ import annotations

import os


def select_headless_gl() -> str | None:
    """Set ``MUJOCO_GL=egl`` when it is unset and there is no display; return the backend
    MuJoCo will use (None: MuJoCo's own default, a window system)."""
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"
    return os.environ.get("MUJOCO_GL")
