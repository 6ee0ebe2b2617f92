"""Environment throughput on this machine: ``python -m envs.bench``.

Three tables. **Resets**: median reset time of ``ClutterPick-v0`` per clutter preset, settling a
fresh scene (``scene_bank=0``) and restoring one from a warm scene bank (``scene_bank=N``, filled
first), seeded episodes. **Steps**: steps per second with random actions for both pick
environments (state observations, and depth + segmentation), light, dense and bin clutter; a
``ClutterGrasp-v0`` step is a whole grasp primitive (about 1,800 physics steps). **Vector
envs**: total steps/s of ``gymnasium.make_vec(..., vectorization_mode="async")`` with 1, 2 and
4 ``ClutterPick-v0`` copies (state observations, warm bank, random actions, automatic resets).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers the ids)

PICK, GRASP = "OVE6D/ClutterPick-v0", "OVE6D/ClutterGrasp-v0"


def bench_resets(clutter: str, episodes: int, scene_bank: int) -> dict:
    """Median and mean reset time (s) over ``episodes`` seeded resets of ``ClutterPick-v0``."""
    env = gym.make(PICK, clutter=clutter, scene_bank=scene_bank)
    if scene_bank:
        env.unwrapped.bank.fill(progress=True)
    env.reset(seed=10_000)  # GL contexts, caches
    times = []
    for episode in range(episodes):
        start = time.perf_counter()
        env.reset(seed=episode)
        times.append(time.perf_counter() - start)
    env.close()
    return {"clutter": clutter, "scene_bank": scene_bank, "reset_median_s": float(np.median(times)),
            "reset_mean_s": float(np.mean(times))}


def bench_steps(env_id: str, episodes: int, steps: int, image_observations: bool,
                clutter: str = "light") -> dict:
    """Steps per second with random actions over ``episodes`` seeded episodes."""
    env = gym.make(env_id, image_observations=image_observations, clutter=clutter)
    env.action_space.seed(0)
    step_time, count, settle = 0.0, 0, []
    for episode in range(episodes):
        _, info = env.reset(seed=episode)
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
            "settle_steps": float(np.mean(settle)), "steps_per_s": count / step_time}


def bench_vector(num_envs: int, steps: int, scene_bank: int) -> dict:
    """Total steps/s of ``num_envs`` asynchronous ``ClutterPick-v0`` copies (warm bank)."""
    fill = gym.make(PICK, scene_bank=scene_bank)
    fill.unwrapped.bank.fill(progress=True)
    fill.close()
    vec = gym.make_vec(PICK, num_envs=num_envs, vectorization_mode="async", scene_bank=scene_bank)
    vec.action_space.seed(0)
    vec.reset(seed=0)
    start = time.perf_counter()
    for _ in range(steps):
        vec.step(vec.action_space.sample())
    elapsed = time.perf_counter() - start
    vec.close()
    return {"num_envs": num_envs, "steps_per_s": num_envs * steps / elapsed}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m envs.bench", description=__doc__)
    parser.add_argument("--episodes", type=int, default=5, help="episodes per row")
    parser.add_argument("--steps", type=int, default=50, help="steps per episode (Pick)")
    parser.add_argument("--resets", type=int, default=30, help="seeded resets per reset row")
    parser.add_argument("--scene-bank", type=int, default=200,
                        help="scenes in the bank of the bank rows (filled first)")
    parser.add_argument("--vector-steps", type=int, default=300,
                        help="steps of each vector env row (0: no vector rows)")
    args = parser.parse_args(argv)
    for name in ("episodes", "steps", "resets", "scene_bank"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.vector_steps < 0:
        parser.error(f"--vector-steps must be >= 0, got {args.vector_steps}")
    resets = [bench_resets(clutter, args.resets, bank) for clutter in ("light", "dense", "bin")
              for bank in (0, args.scene_bank)]
    steps = [bench_steps(env_id, args.episodes, args.steps, images)
             for env_id in (PICK, GRASP) for images in (False, True)]
    steps += [bench_steps(PICK, args.episodes, args.steps, False, clutter)
              for clutter in ("dense", "bin")]
    vector = [bench_vector(n, args.vector_steps, args.scene_bank) for n in (1, 2, 4)
              if args.vector_steps]
    print("| clutter | reset from | median reset (ms) | mean reset (ms) |\n| --- | --- | ---: | ---: |")
    for r in resets:
        source = f"a bank of {r['scene_bank']} scenes" if r["scene_bank"] else "a fresh settle"
        print(f"| {r['clutter']} | {source} | {1000 * r['reset_median_s']:.0f} | "
              f"{1000 * r['reset_mean_s']:.0f} |")
    print("\n| environment | clutter | observations | settle steps | env steps/s |\n"
          "| --- | --- | --- | ---: | ---: |")
    for r in steps:
        kind = "state + depth + segmentation" if r["images"] else "state"
        print(f"| {r['env']} | {r['clutter']} | {kind} | {r['settle_steps']:.0f} | "
              f"{r['steps_per_s']:.1f} |")
    if vector:
        print("\n| ClutterPick-v0 copies (async) | total env steps/s |\n| ---: | ---: |")
        for r in vector:
            print(f"| {r['num_envs']} | {r['steps_per_s']:.0f} |")
    print(json.dumps({"resets": resets, "steps": steps, "vector": vector}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
