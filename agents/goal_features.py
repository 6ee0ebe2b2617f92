"""Policy features of the goal-conditioned pick (:mod:`envs.goal_wrapper`): what a policy may
see of its observation.

SB3's default extractor for ``Dict`` observations reads every key, ``achieved_goal`` included —
the target's true position, which HER needs for its rewards but a policy trained on estimated
poses must not see. :class:`GoalFeatures` concatenates only :data:`envs.goal_wrapper.POLICY_KEYS`.
"""

from __future__ import annotations

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from envs.goal_wrapper import POLICY_KEYS


class GoalFeatures(BaseFeaturesExtractor):
    """``observation`` (B, 20) and ``desired_goal`` (B, 3) → features (B, 23)."""

    def __init__(self, observation_space: spaces.Dict) -> None:
        missing = [k for k in POLICY_KEYS if k not in observation_space.spaces]
        if missing:
            raise ValueError(f"GoalFeatures needs the observation keys {POLICY_KEYS}, "
                             f"missing {missing}")
        size = sum(int(observation_space[k].shape[0]) for k in POLICY_KEYS)
        super().__init__(observation_space, features_dim=size)

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([observations[k].float() for k in POLICY_KEYS], dim=-1)
