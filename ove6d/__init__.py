"""OVE6D: depth-based 6D pose estimation of objects never seen in training.

Importing the package selects headless EGL rendering for MuJoCo when ``MUJOCO_GL`` is unset
and there is no display; this must happen before ``mujoco`` is first imported, so import
``ove6d`` (or ``envs``) before ``mujoco`` in programs that render.
"""

import os

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"
