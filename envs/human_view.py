"""The ``render_mode="human"`` window: the scene drawn by MuJoCo into a GLFW window.

Like Gymnasium's MuJoCo envs, the window lives in the env's own thread and is redrawn at each
``reset``, ``step`` and ``render`` (no viewer thread of its own, so closing it races nothing);
it shows the table from a fixed orbit camera, the depth camera's view being what
``rgb_array`` returns. It needs a window system: a display (``DISPLAY``, e.g. a virtual one from
Xvfb) when ``mujoco`` is first imported, so that MuJoCo uses GLFW rather than headless EGL.

Convention: the orbit camera looks at the table's centre from ``distance_m``, at
``azimuth_deg`` / ``elevation_deg`` (MuJoCo's free-camera angles).
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

WINDOW_SIZE = (960, 720)
"""Width and height of the window, pixels."""


def check_window_system() -> None:
    """Raise a clear error where no window can be opened.

    Raises:
        RuntimeError: MuJoCo renders headless (``MUJOCO_GL`` egl or osmesa, chosen when there
            was no display at import), or there is no display.
    """
    backend = os.environ.get("MUJOCO_GL", "glfw")
    if backend != "glfw" or not os.environ.get("DISPLAY"):
        raise RuntimeError(
            f"render_mode='human' needs a window system: a display (DISPLAY, e.g. from Xvfb) "
            f"when mujoco is first imported, and MUJOCO_GL unset or glfw; this process has "
            f"MUJOCO_GL={backend!r}, DISPLAY={os.environ.get('DISPLAY')!r}. Use "
            f"render_mode='rgb_array' without a display")


class HumanWindow:
    """A GLFW window drawing ``model``'s scene (see the module docstring).

    Args:
        model: the scene's model. option: which geom groups are drawn.
    """

    def __init__(self, model: mujoco.MjModel, option: mujoco.MjvOption, distance_m: float = 1.1,
                 azimuth_deg: float = 135.0, elevation_deg: float = -35.0) -> None:
        check_window_system()
        import glfw  # MuJoCo's own window library, installed with it

        if not glfw.init():
            raise RuntimeError("render_mode='human': GLFW could not start (no display?)")
        self._glfw = glfw
        self.model, self.option = model, option
        self.window = glfw.create_window(*WINDOW_SIZE, "OVE6D-Sim", None, None)
        if not self.window:
            raise RuntimeError("render_mode='human': GLFW could not open a window")
        glfw.make_context_current(self.window)
        glfw.swap_interval(0)
        self.scene = mujoco.MjvScene(model, maxgeom=10_000)
        self.context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.lookat[:] = (0.0, 0.0, 0.05)
        self.camera.distance, self.camera.azimuth = distance_m, azimuth_deg
        self.camera.elevation = elevation_deg

    @property
    def is_open(self) -> bool:
        """False once the window was closed (by :meth:`close` or its close button)."""
        return self.window is not None and not self._glfw.window_should_close(self.window)

    def show(self, data: mujoco.MjData) -> None:
        """Draw ``data``'s state and show it (a closed window draws nothing)."""
        if not self.is_open:
            return
        glfw = self._glfw
        glfw.make_context_current(self.window)
        width, height = glfw.get_framebuffer_size(self.window)
        mujoco.mjv_updateScene(self.model, data, self.option, None, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        mujoco.mjr_render(mujoco.MjrRect(0, 0, width, height), self.scene, self.context)
        glfw.swap_buffers(self.window)
        glfw.poll_events()

    def read_pixels(self) -> np.ndarray:
        """(H, W, 3) uint8 what the window shows now (top row first)."""
        glfw = self._glfw
        glfw.make_context_current(self.window)
        width, height = glfw.get_framebuffer_size(self.window)
        rgb = np.zeros((height, width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, mujoco.MjrRect(0, 0, width, height), self.context)
        return np.flipud(rgb)

    def close(self) -> None:
        """Close the window (twice is fine)."""
        if self.window is not None:
            self.context.free()
            self._glfw.destroy_window(self.window)
            self.window = None
