"""Choice of MuJoCo's OpenGL backend, made once, before ``mujoco`` is imported.

MuJoCo reads ``MUJOCO_GL`` when it is first imported. On a machine without a display (servers,
CI) the default backend fails, so every module of ours that imports ``mujoco`` calls
:func:`select_headless_gl` first; a value the user has set is always kept.

Headless rendering in software (Mesa's llvmpipe, behind EGL) rasterises on worker threads that
Mesa starts with the first GL context. A process forked after that (multiprocessing's default
on Linux: Gymnasium's ``AsyncVectorEnv``, SB3's ``SubprocVecEnv``) has none of those threads,
and its first render waits for them forever. So :func:`select_headless_gl` also asks llvmpipe
to rasterise in the rendering thread (``LP_NUM_THREADS=0``) unless the user chose a thread
count: forked workers then render like any process. On a GPU's EGL the variable does nothing.
What it costs on 2 cores (``python -m ove6d.apps.render_throughput``, three runs of each in
turn, beside another job): 128×128 depth frames (codebooks, training crops) 1.0-1.5× as fast
as with two rasteriser threads, one object at 640×480 0.6-0.8×, eight objects' depth and
labels at 640×480 1.0-1.5×.
"""

from __future__ import annotations

import os

SOFTWARE_RASTER_THREADS = "LP_NUM_THREADS"
"""Mesa llvmpipe's rasteriser thread count (0: the rendering thread itself)."""


def select_headless_gl() -> str | None:
    """Set ``MUJOCO_GL=egl`` when it is unset and there is no display, and, for a headless
    backend, ``LP_NUM_THREADS=0`` when it is unset (fork-safe software rendering, see the
    module docstring); return the backend MuJoCo will use (None: MuJoCo's own default, a
    window system)."""
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"
    backend = os.environ.get("MUJOCO_GL")
    if backend in ("egl", "osmesa"):
        os.environ.setdefault(SOFTWARE_RASTER_THREADS, "0")
    return backend
