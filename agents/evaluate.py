"""Success rate of pick policies over seeded episodes, with ground-truth poses and poses
estimated from the simulator's masks, from degraded masks or from the segmenter's masks
(``estimated-predicted-masks``), and the pose errors the policies saw.

``python -m agents.evaluate --policy scripted --policy outputs/agents/sac-estimated`` scores the
scripted policy in both env modes and a policy trained by ``agents.train`` in the mode it was
trained in (the residual grasp primitive, or the goal-conditioned per-step pick), each with
every pose source, on the test objects (unseen in training). Writes
``results.json`` and ``success.png`` (a bar per pose source) into ``--out`` and prints a
Markdown table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import get_args

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from agents.common import ENV_IDS, POSE_SOURCES, make_env
from agents.grasp_frame import GraspFrameWrapper
from agents.scripted import ScriptedGraspPolicy, ScriptedPickPolicy, episode_inputs
from agents.train import ENVS, GRASP_ENV, load_policy, run_config
from envs.goal_wrapper import GoalPickWrapper
from envs.scene import ClutterLevel
from ove6d.apps.reports import command_line, write_doc
from ove6d.config import add_config_arguments, config_from_args
from ove6d.parallel import ParallelConfig, parallel_map, work_parts

SCRIPTED = "scripted"
REESTIMATE_KINDS = ("right", "wrong", "not_valid")
"""The estimates during an episode (after its first) by kind, as the tables count them."""


@dataclass(frozen=True)
class Agent:
    """A policy to score: ``scripted`` or the folder of an ``agents.train`` run."""

    name: str

    @property
    def learned(self) -> bool:
        return self.name != SCRIPTED

    @cached_property
    def run(self) -> dict:
        """A learned policy's ``config.json`` (read once; see :func:`agents.train.run_config`)."""
        return run_config(self.name)[1]

    def env_ids(self) -> tuple[str, ...]:
        return (ENVS[self.run["config"].get("env", "grasp")],) if self.learned else ENV_IDS


def run_episodes(agent: Agent, env_id: str, poses: str, episodes: int, seed: int = 10_000,
                 views: int | None = None, objects_max: int = 0,
                 objects: str = "test", clutter: str = "light", progress: bool = True,
                 min_score: float | None = None, parallel: ParallelConfig | None = None) -> dict:
    """Play ``episodes`` seeded episodes (seeds ``seed``, ``seed + 1``, …); success and the
    pose estimate's statistics at the start of each episode. Scenes of the ``clutter`` preset,
    their object count capped by ``objects_max`` (0: the preset's); ``min_score`` overrides
    the estimator's threshold of a valid pose (None: its default). With Ray (``parallel``),
    parts of the seeds are played by parallel tasks, each with its own environment (an
    episode depends on its seed only)."""
    if agent.learned and env_id not in agent.env_ids():
        raise ValueError(f"{agent.name} acts in {agent.env_ids()[0]}, not {env_id}")
    parallel = parallel or ParallelConfig()
    settings = {"views": views, "objects_max": objects_max, "clutter": clutter,
                "objects": objects, "min_score": min_score}
    parts = work_parts(episodes, parallel)
    start = time.perf_counter()
    logs = parallel_map(_play, [(agent, env_id, poses, range(seed + p.start, seed + p.stop),
                                 settings, progress and not parallel.uses_ray)
                                for p in parts], parallel, desc=f"{env_id} {poses}", unit="part")
    log = [entry for part in logs for entry in part]
    return {"policy": agent.name, "env": env_id, "poses": poses, "clutter": clutter,
            "episodes": episodes,
            "success_rate": float(np.mean([e["success"] for e in log])),
            "diverged": sum(e["divergence"] is not None for e in log),
            "pose_errors": pose_statistics(log), "by_family": family_statistics(log),
            "reestimates": {k: sum(e["reestimates"][k] for e in log) for k in REESTIMATE_KINDS},
            "seconds": time.perf_counter() - start, "per_episode": log}


def _play(work: tuple[Agent, str, str, range, dict, bool]) -> list[dict]:
    """The episodes of some seeds in one environment (a Ray task, or the whole run here)."""
    agent, env_id, poses, seeds, settings, progress = work
    policy, env = make_agent_env(agent, env_id, poses, progress=progress, **settings)
    try:
        return [play_episode(agent, policy, env, seed)
                for seed in tqdm(seeds, desc=f"{Path(agent.name).name} {env_id} {poses}",
                                 unit="episode", disable=not progress)]
    finally:
        env.close()


def make_agent_env(agent: Agent, env_id: str, poses: str, progress: bool = False,
                   **settings) -> tuple[object, gym.Env]:
    """The policy of ``agent`` and the env it acts in: ``env_id`` behind the pose-estimation
    wrapper for ``poses`` and, for a learned policy, the observation form it was trained on
    (goal-conditioned per-step pick, or the grasp frame). ``settings``: :func:`make_env`'s
    (``views``, ``clutter``, ``render_mode``, ...)."""
    if agent.learned:
        policy = load_policy(agent.name)
    else:
        policy = ScriptedGraspPolicy() if env_id == GRASP_ENV else ScriptedPickPolicy()
    goal = agent.learned and env_id != GRASP_ENV  # a per-step pick policy: goal-conditioned
    env: gym.Env = make_env(env_id, poses, progress=progress, target_only=goal,
                            every_k_steps=agent.run["config"]["every_k_steps"] if goal else None,
                            on_change=goal and agent.run["config"].get("estimate_on_change", False),
                            **settings)
    if agent.learned:
        env = GoalPickWrapper(env) if goal else GraspFrameWrapper(env)
    return policy, env


def play_episode(agent: Agent, policy, env: gym.Env, seed: int) -> dict:
    """One episode from ``reset(seed=seed)`` to its end; its log entry (target, success,
    divergence, the first estimate's status and errors, and the estimates during the episode
    by kind: valid and right (ADD(-S) within 0.1·d), valid and wrong, not valid)."""
    observation, info = env.reset(seed=seed)
    estimate = info["pose_estimate"]
    if not agent.learned:
        policy.reset(*episode_inputs(env, info))
    done = False
    reestimates = dict.fromkeys(REESTIMATE_KINDS, 0)
    while not done:
        action = (policy.predict(observation, deterministic=True)[0] if agent.learned
                  else policy(observation))
        observation, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        again = info["pose_estimate"]
        if again["age_steps"] == 0:
            reestimates["right" if again["valid"] and again["add_correct"] else
                        "wrong" if again["valid"] else "not_valid"] += 1
    return {"seed": seed, "target": info["target_name"],
            "family": env.unwrapped.target_object.family,
            "success": bool(info["is_success"]), "divergence": info["divergence"],
            "reestimates": reestimates,
            **{k: estimate.get(k) for k in ("status", "valid", "add_correct",
                                            "translation_error_m", "rotation_error_deg",
                                            "time_ms")}}


def pose_statistics(log: list[dict]) -> dict:
    """Valid-pose rate, ADD(-S) recall and median errors over the episodes' first estimates."""
    valid = [e for e in log if e["valid"]]
    if not valid:
        return {"valid_rate": 0.0}
    return {"valid_rate": len(valid) / len(log),
            "add_recall": float(np.mean([e["add_correct"] for e in valid])),
            "median_translation_error_m": float(np.median([e["translation_error_m"]
                                                           for e in valid])),
            "median_rotation_error_deg": float(np.median([e["rotation_error_deg"]
                                                          for e in valid])),
            "median_time_ms": float(np.median([e["time_ms"] for e in valid]))}


def family_statistics(log: list[dict]) -> dict[str, dict[str, int]]:
    """Episodes and successes per target family, most episodes first."""
    counts: dict[str, dict[str, int]] = {}
    for entry in log:
        family = counts.setdefault(entry["family"], {"episodes": 0, "successes": 0})
        family["episodes"] += 1
        family["successes"] += int(entry["success"])
    return dict(sorted(counts.items(), key=lambda item: (-item[1]["episodes"], item[0])))


def plot_success(results: list[dict], path: Path) -> None:
    """Grouped bars: one group per (policy, env), one bar per pose source."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = list(dict.fromkeys((Path(r["policy"]).name, r["env"].split("/")[-1])
                                for r in results))
    sources = list(dict.fromkeys(r["poses"] for r in results))
    width = 0.8 / len(sources)
    fig, ax = plt.subplots(figsize=(3.2 + 1.6 * len(groups), 3.6))
    for j, source in enumerate(sources):
        rates = [next((100 * r["success_rate"] for r in results
                       if (Path(r["policy"]).name, r["env"].split("/")[-1]) == g
                       and r["poses"] == source), 0.0) for g in groups]
        bars = ax.bar(np.arange(len(groups)) + (j - (len(sources) - 1) / 2) * width, rates,
                      width, label=source)
        ax.bar_label(bars, fmt="%.0f", fontsize=7)
    ax.set_xticks(np.arange(len(groups)), [f"{p}\n{e}" for p, e in groups], fontsize=8)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 105)
    ax.legend(title="poses", fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def format_table(results: list[dict]) -> str:
    lines = ["| policy | environment | poses | episodes | success | ADD(-S) of poses | "
             "median t / R error | diverged | re-estimates right / wrong / not valid |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in results:
        p = r["pose_errors"]
        errors = (f"{1000 * p['median_translation_error_m']:.1f} mm / "
                  f"{p['median_rotation_error_deg']:.1f}°" if "add_recall" in p else "–")
        recall = f"{100 * p['add_recall']:.0f} %" if "add_recall" in p else "–"
        again = r["reestimates"]
        counts = (" / ".join(str(again[k]) for k in REESTIMATE_KINDS) if any(again.values())
                  else "–")
        lines.append(f"| {Path(r['policy']).name} | {r['env']} | {r['poses']} | {r['episodes']} "
                     f"| {100 * r['success_rate']:.0f} % | {recall} | {errors} | "
                     f"{r['diverged']} | {counts} |")
    return "\n".join(lines)


def format_families(results: list[dict]) -> str:
    """Successes / episodes per target family, one row per result."""
    families = list(dict.fromkeys(f for r in results for f in r["by_family"]))
    lines = ["| policy | environment | poses | " + " | ".join(families) + " |",
             "| --- | --- | --- |" + " ---: |" * len(families)]
    for r in results:
        cells = [f"{r['by_family'][f]['successes']}/{r['by_family'][f]['episodes']}"
                 if f in r["by_family"] else "–" for f in families]
        lines.append(f"| {Path(r['policy']).name} | {r['env']} | {r['poses']} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.evaluate",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", action="append",
                        help="'scripted', a shipped policy (sac-estimated, sac-gt, her-pick) or an "
                             "agents.train output folder (repeatable; "
                             "default: scripted)")
    parser.add_argument("--env", choices=ENV_IDS, action="append",
                        help="environments (default: those the policy acts in)")
    parser.add_argument("--poses", choices=tuple(POSE_SOURCES), nargs="+",
                        default=list(POSE_SOURCES), help="pose sources")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=10_000, help="first episode seed")
    parser.add_argument("--views", type=int, default=None, help="codebook viewpoints N")
    parser.add_argument("--clutter", choices=get_args(ClutterLevel), default="light",
                        help="clutter preset of the scenes")
    parser.add_argument("--objects-max", type=int, default=0,
                        help="objects per scene at most, from half of it up (0: the preset's "
                             "count; as agents.train)")
    parser.add_argument("--min-score", type=float, default=None,
                        help="estimated poses scoring less are not valid (default: the "
                             "estimator's, 0.8; 0: every estimate)")
    parser.add_argument("--out-dir", default="outputs/evaluate")
    parser.add_argument("--doc", default="", help="also write the tables, headed by this "
                        "command line, to this markdown file (the docs include docs/tables/)")
    add_config_arguments(parser, ParallelConfig)
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    agents = [Agent(name) for name in args.policy or [SCRIPTED]]
    results = []
    try:
        for agent in agents:
            env_ids = [e for e in args.env or agent.env_ids() if e in agent.env_ids()]
            for env_id in env_ids:
                for poses in args.poses:
                    results.append(run_episodes(agent, env_id, poses, args.episodes, args.seed,
                                                args.views, args.objects_max,
                                                clutter=args.clutter, min_score=args.min_score,
                                                parallel=config_from_args(ParallelConfig, args)))
    except ValueError as error:
        parser.error(str(error))
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=2))
    plot_success(results, out / "success.png")
    tables = f"{format_table(results)}\n\nSuccesses / episodes per target family:\n\n" \
             f"{format_families(results)}\n"
    (out / "table.md").write_text(tables)
    print(tables)
    write_doc(args.doc, command_line("agents.evaluate", argv), tables)
    print(f"results: {out / 'results.json'}, plot: {out / 'success.png'}")
    return 0


if __name__ == "__main__":
    # Run the importable module's main, not this __main__ copy: Ray tasks then pickle its
    # functions by reference (a __main__ function is pickled by value, with its globals).
    from agents import evaluate

    sys.exit(evaluate.main())
