"""The pose-estimation wrapper in a Gymnasium loop: a policy that sees OVE6D's estimate of the
target's pose instead of the simulator's.

The scripted planner picks from the estimated pose; ``info["pose_estimate"]`` says how far the
estimate was from the truth. Codebooks of the object pool are built on first use into
``--db-dir`` (here with few views, so the first run stays short).

    .venv/bin/python examples/wrapper_loop.py --episodes 3
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import envs  # noqa: F401  (registers the OVE6D/ ids)
from agents.scripted import ScriptedGraspPolicy, episode_inputs
from envs.wrappers import PoseEstimationConfig, PoseEstimationWrapper


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--views", type=int, default=500, help="codebook viewpoints N")
    parser.add_argument("--db-dir", default="outputs/example-codebooks",
                        help="codebook database (built on first use)")
    parser.add_argument("--masks", default="gt", choices=["gt", "mild", "moderate", "severe",
                                                          "predicted"])
    args = parser.parse_args(argv)

    env = PoseEstimationWrapper(
        gym.make("OVE6D/ClutterGrasp-v0", pool_per_family=1, objects="test"),
        PoseEstimationConfig(masks=args.masks, depth_noise="kinect", views=args.views,
                             db_dir=args.db_dir))
    policy = ScriptedGraspPolicy()
    successes = 0
    for episode in range(args.episodes):
        observation, info = env.reset(seed=episode)
        estimate = info["pose_estimate"]
        policy.reset(*episode_inputs(env, info))  # the target's mesh, the obstacles it sees
        terminated = truncated = False
        while not (terminated or truncated):
            action = policy(observation)
            observation, reward, terminated, truncated, info = env.step(action)
        successes += bool(info["is_success"])
        print(f"episode {episode}: pose {estimate['status']} (error "
              f"{1000 * estimate.get('translation_error_m', float('nan')):.1f} mm), "
              f"{'picked' if info['is_success'] else 'missed'}")
    env.close()
    print(f"{successes} of {args.episodes} picked on estimated poses")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
