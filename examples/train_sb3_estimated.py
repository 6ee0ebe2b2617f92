"""Stable-Baselines3 on estimated poses: SAC with hindsight experience replay learns the
per-step pick (``OVE6D/ClutterPick-v0`` in its goal form) from what OVE6D perceives.

A few hundred steps show the loop working, not a policy that picks; the shipped
``training/her-pick`` run is the same recipe trained for 4 hours (``python -m agents.train``
has the curriculum and checkpoints). Codebooks of the object pool are built on first use into
OUT_DIR/codebooks (few views here, so the first run stays short).

    .venv/bin/python examples/train_sb3_estimated.py --steps 500 --out-dir outputs/example-sac
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.monitor import Monitor

import envs  # noqa: F401  (registers the OVE6D/ ids)
from envs.goal_wrapper import GoalPickWrapper
from envs.scene import clutter_config
from envs.wrappers import PoseEstimationConfig, PoseEstimationWrapper


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500, help="environment steps")
    parser.add_argument("--views", type=int, default=300, help="codebook viewpoints N")
    parser.add_argument("--out-dir", default="outputs/example-sac")
    args = parser.parse_args(argv)
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)

    # The target's pose estimated by OVE6D every 10 steps; scenes of 1-3 objects from a pool of
    # one training-split object per family; 50-step episodes; the goal form HER relabels.
    scene = replace(clutter_config("light"), objects_min=1, objects_max=3)
    pick = PoseEstimationWrapper(
        gym.make("OVE6D/ClutterPick-v0", scene_config=scene, objects="train", pool_per_family=1,
                 max_episode_steps=50),
        PoseEstimationConfig(when="every_k", every_k_steps=10, views=args.views,
                             db_dir=str(out / "codebooks")))
    env = Monitor(GoalPickWrapper(pick), str(out / "monitor"), info_keywords=("is_success",))
    model = SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
                learning_starts=100, batch_size=64, gamma=0.98, seed=0, verbose=0)
    start = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    seconds = time.perf_counter() - start
    model.save(out / "policy.zip")
    returns = env.get_episode_rewards()
    print(f"{args.steps} steps in {seconds:.0f} s ({args.steps / seconds:.0f} steps/s), "
          f"{len(returns)} episodes, mean return {np.mean(returns) if returns else 0:.1f}; "
          f"policy in {out / 'policy.zip'}, episodes in {out / 'monitor.monitor.csv'}")
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
