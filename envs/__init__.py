"""The MuJoCo tabletop world: procedural objects (``ove6d.objects``), clutter scenes
(``envs.scene``), sensor and mask realism (``envs.sensor``, ``envs.masks``) and two pick
environments registered on import:

- ``OVE6D/ClutterPick-v0`` (``envs.pick_v0``): per-step gripper control, 150 steps;
- ``OVE6D/ClutterGrasp-v0`` (``envs.grasp_v0``): one grasp primitive; the episode terminates
  at its first step, so it has no time limit (one of 1 step would also *truncate* it there);
- ``OVE6D/ClutterPickGoal-v0`` (``envs.pick_goal_v0``): the pick env in Gymnasium-Robotics'
  goal form (for hindsight experience replay), 150 steps.

Every ``envs`` module is imported after this file, which selects headless EGL rendering
(:func:`ove6d.gl.select_headless_gl`) before any of them imports MuJoCo.
"""

from gymnasium.envs.registration import register

from ove6d.gl import select_headless_gl

select_headless_gl()

register(id="OVE6D/ClutterPick-v0", entry_point="envs.pick_v0:ClutterPickEnv",
         max_episode_steps=150)
register(id="OVE6D/ClutterGrasp-v0", entry_point="envs.grasp_v0:ClutterGraspEnv")
register(id="OVE6D/ClutterPickGoal-v0", entry_point="envs.pick_goal_v0:make_pick_goal_env",
         max_episode_steps=150)
