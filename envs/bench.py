"""Environment throughput on this machine: ``python -m envs.bench``.

For both pick environments with the ``light`` clutter preset (6-10 objects, 320×240 camera):
reset time (settling and target choice included) and its settle steps, and environment steps
per second with random actions, without images and with depth + segmentation observations; for
the ``dense`` and ``bin`` presets the same for ``ClutterPick-v0`` with state observations. A
``ClutterGrasp-v0`` step is a whole grasp primitive (about 1,800 physics steps).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers the ids)


def bench(env_id: str, episodes: int, steps: int, image_observations: bool,
          clutter: str = "light") -> dict:
    env = gym.make(env_id, image_observations=image_observations, clutter=clutter)
    env.action_space.seed(0)
    resets, settle, step_time, count = [], [], 0.0, 0
    for episode in range(episodes):
        start = time.perf_counter()
        _, info = env.reset(seed=episode)
        resets.append(time.perf_counter() - start)
        settle.append(info["settle_steps"])
        start = time.perf_counter()
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            count += 1
            if terminated or truncated:
                break
        step_time += time.perf_counter() - start
    env.close()
    return {"env": env_id, "clutter": clutter, "images": image_observations,
            "reset_s": float(np.mean(resets)),
            "settle_steps": float(np.mean(settle)), "steps_per_s": count / step_time}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m envs.bench", description=__doc__)
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--steps", type=int, default=50, help="steps per episode (Pick)")
    args = parser.parse_args(argv)
    for name in ("episodes", "steps"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    rows = [bench(env_id, args.episodes, args.steps, images)
            for env_id in ("OVE6D/ClutterPick-v0", "OVE6D/ClutterGrasp-v0")
            for images in (False, True)]
    rows += [bench("OVE6D/ClutterPick-v0", args.episodes, args.steps, False, clutter)
             for clutter in ("dense", "bin")]
    print("| environment | clutter | observations | reset (s) | settle steps | env steps/s |")
    print("| --- | --- | --- | ---: | ---: | ---: |")
    for r in rows:
        kind = "state + depth + segmentation" if r["images"] else "state"
        print(f"| {r['env']} | {r['clutter']} | {kind} | {r['reset_s']:.2f} | "
              f"{r['settle_steps']:.0f} | {r['steps_per_s']:.1f} |")
    print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
