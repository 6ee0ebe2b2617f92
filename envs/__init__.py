"""The MuJoCo tabletop world: procedural objects (``envs.objects``), clutter scenes
(``envs.scene``), sensor and mask realism (``envs.sensor``, ``envs.masks``) and two pick
environments registered on import:

- ``OVE6D/ClutterPick-v0`` (``envs.pick_v0``): per-step gripper control, 150 steps;
- ``OVE6D/ClutterGrasp-v0`` (``envs.grasp_v0``): one grasp primitive, one step.

``ove6d`` is imported first so that headless EGL rendering is selected before MuJoCo loads.
"""

from gymnasium.envs.registration import register

import ove6d  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)

register(id="OVE6D/ClutterPick-v0", entry_point="envs.pick_v0:ClutterPickEnv",
         max_episode_steps=150)
register(id="OVE6D/ClutterGrasp-v0", entry_point="envs.grasp_v0:ClutterGraspEnv",
         max_episode_steps=1)
