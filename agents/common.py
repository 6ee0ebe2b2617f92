"""What the agents' entry points share: the pose sources a policy can see and the wrapped
environments that provide them.

Convention: a pose source names what the agent knows of the poses — ``gt`` the simulator's,
``estimated`` OVE6D's estimates from clean depth and GT visible masks (ICP on) for the target
and every other visible object, ``estimated-masks`` the same from moderately degraded masks.
All go through :class:`envs.wrappers.PoseEstimationWrapper`, so observations and obstacles
(depth outside the target's mask plus the other objects' surfaces at the known poses, see
:func:`agents.scripted.episode_inputs`) are built alike and only the poses differ.
"""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym

import envs  # noqa: F401  (registers the environments)
from envs.scene import capped_clutter_config
from envs.wrappers import PoseEstimationConfig, PoseEstimationWrapper

ENV_IDS = ("OVE6D/ClutterGrasp-v0", "OVE6D/ClutterPick-v0")
POSE_SOURCES: dict[str, PoseEstimationConfig] = {
    "gt": PoseEstimationConfig(pose_source="ground_truth"),
    "estimated": PoseEstimationConfig(estimate_all=True),
    "estimated-masks": PoseEstimationConfig(masks="moderate", estimate_all=True),
    "estimated-predicted-masks": PoseEstimationConfig(masks="predicted", estimate_all=True),
    "estimated-predicted-masks-tracked": PoseEstimationConfig(masks="predicted",
                                                              estimate_all=True, track=True),
}
"""The ``--poses`` choices: true poses; estimates from the simulator's visible masks, from
those masks degraded (moderate), and from the segmenter's masks with the instances identified
by OVE6D's verification (``-tracked``: re-estimates within an episode tracking the last valid
pose, :class:`envs.wrappers.PoseEstimationConfig` ``track``)."""


def pose_config(poses: str, views: int | None = None, min_score: float | None = None
                ) -> PoseEstimationConfig:
    """The wrapper configuration of a pose source (``views`` overrides the codebook size,
    ``min_score`` the estimator's threshold of a valid pose)."""
    if poses not in POSE_SOURCES:
        raise ValueError(f"poses must be one of {tuple(POSE_SOURCES)}, got {poses!r}")
    config = POSE_SOURCES[poses]
    if views is not None:
        config = replace(config, views=views)
    if min_score is not None:
        config = replace(config, estimator=replace(config.estimator, min_score=min_score))
    return config


def make_env(env_id: str, poses: str, views: int | None = None, objects_max: int = 0,
             clutter: str = "light", progress: bool = False, min_score: float | None = None,
             every_k_steps: int | None = None, on_change: bool = False,
             target_only: bool = False, **env_kwargs) -> PoseEstimationWrapper:
    """``gym.make(env_id, clutter=clutter, **env_kwargs)`` behind the pose-estimation wrapper
    for ``poses``, estimating at reset (and every ``every_k_steps`` steps when given; with
    ``on_change`` at most that often, once the gripper touched an object since), every
    visible object or with ``target_only`` the target alone. Scenes hold the preset's object
    counts (light: 6-10); ``objects_max`` caps them (from half of it up; 0: the preset's)."""
    if env_id not in ENV_IDS:
        raise ValueError(f"env_id must be one of {ENV_IDS}, got {env_id!r}")
    scene = capped_clutter_config(clutter, objects_max)
    config = pose_config(poses, views, min_score)
    if every_k_steps is not None:
        config = replace(config, when="on_change" if on_change else "every_k",
                         every_k_steps=every_k_steps)
    if target_only:
        config = replace(config, estimate_all=False)
    return PoseEstimationWrapper(gym.make(env_id, scene_config=scene, **env_kwargs), config,
                                 progress=progress)
