"""The MuJoCo tabletop world: procedural objects (``envs.objects``) and, next, clutter scenes
and pick environments.

``ove6d`` is imported first so that headless EGL rendering is selected before MuJoCo loads.
"""

import ove6d  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
