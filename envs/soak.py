"""Environment soak: ``python -m envs.soak``.

Seeded random-action episodes over both pick environments, as made by ``gym.make`` and behind
the pose-estimation wrapper (ground-truth poses, and every ``estimate_every``-th episode the
real estimator), counting what must never happen: observations or rewards with NaN or inf,
exceptions (crashes: the first few with a one-line summary and the episode's seed), and
divergences the env did not flag (the scene's :meth:`~envs.scene.ClutterScene.diverged` true
after a step without ``info["diverged"]``, or right after a reset), besides the flagged
divergences (expected now and then: the env restores the state and truncates). Prints a table
per environment and route, writes the summary as JSON to ``out_file`` (atomically, also every
:data:`WRITE_EVERY` episodes while it runs) and exits with status 1 when anything that must
never happen did. ``max_minutes`` bounds a run by time instead of episodes.

Convention: episode ``e`` runs on ``env_ids[e % len(env_ids)]``; its ``j = e // len(env_ids)``
selects the route ``routes[j % len(routes)]``, or ``estimate`` when ``estimate_every`` divides
``j + 1``. Its seed (for ``reset`` and the action space) comes from ``SeedSequence([seed,
e])``: episode ``e`` is the same in a longer run, and can be replayed alone (:func:`replay`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import traceback
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import envs  # noqa: F401  (registers the ids)
from envs.scene import ClutterLevel, SceneConfig, clutter_config
from envs.wrappers import PoseEstimationConfig, PoseEstimationWrapper
from ove6d.cache import default_codebook_dir
from ove6d.config import add_config_arguments, check_fields, config_from_args
from ove6d.files import write_atomically

EnvId = Literal["OVE6D/ClutterPick-v0", "OVE6D/ClutterGrasp-v0"]
Route = Literal["env", "ground_truth", "estimate"]
ENV_IDS: tuple[EnvId, ...] = ("OVE6D/ClutterPick-v0", "OVE6D/ClutterGrasp-v0")
CRASH_EXAMPLES = 5
"""Crashes whose summary the report keeps (all are counted)."""
WRITE_EVERY = 50
"""Episodes between two writes of the summary while the soak runs (``finished`` false)."""
COUNTS = ("episodes", "steps", "nonfinite_observations", "nonfinite_rewards",
          "outside_observation_space", "crashes", "flagged_divergences", "unflagged_divergences",
          "unflagged_at_reset", "untruncated_divergences")
"""What the summary counts, per environment and route and in total."""
FAILURES = ("nonfinite_observations", "nonfinite_rewards", "outside_observation_space",
            "crashes", "unflagged_divergences", "untruncated_divergences")
"""The counts that must stay 0 (any of them above makes the exit status 1)."""


@dataclass(frozen=True)
class SoakConfig:
    """What the soak runs (defaults: both ids, light clutter, whole 150-step Pick episodes,
    half of the episodes behind the wrapper with true poses, one in ten with estimates)."""

    episodes: int = field(default=1000, metadata={
        "help": "episodes in all, alternating between the env ids"})
    steps: int = field(default=150, metadata={
        "help": "random-action steps per episode at most (Pick's time limit is 150; a Grasp "
                "episode ends at its first)"})
    seed: int = field(default=0, metadata={"help": "seed of the episodes' seeds"})
    env_ids: tuple[EnvId, ...] = field(default=ENV_IDS, metadata={"help": "environments"})
    routes: tuple[Route, ...] = field(default=("env", "ground_truth"), metadata={
        "help": "observation routes, in turn for each env id: the env as gym.make gives it, "
                "behind the pose-estimation wrapper with ground-truth poses, or with estimates"})
    estimate_every: int = field(default=10, metadata={
        "help": "every k-th episode of each env id goes through the real estimator instead "
                "(0: never)"})
    views: int = field(default=4000, metadata={
        "help": "codebook viewpoints of the estimator (codebooks come from --db-dir)"})
    db_dir: str = field(default_factory=default_codebook_dir, metadata={
        "help": "codebook cache (missing codebooks are built there once)"})
    clutter: ClutterLevel = field(default="light", metadata={"help": "clutter preset"})
    per_family: int = field(default=0, metadata={
        "help": "procedural objects per family in the pool (0: 2, or enough for the scenes)"})
    objects_min: int = field(default=0, metadata={
        "help": "fewest objects per scene (0: the preset's)"})
    objects_max: int = field(default=0, metadata={
        "help": "most objects per scene (0: the preset's)"})
    settle_max_steps: int = field(default=0, metadata={
        "help": "physics steps to settle a scene, at most (0: the preset's)"})
    image_observations: bool = field(default=False, metadata={
        "help": "add depth and segmentation to the observations (checked for NaN too)"})
    out_file: str = field(default="outputs/soak/soak.json", metadata={
        "help": "JSON summary to write"})
    max_minutes: float = field(default=0.0, metadata={
        "help": "stop starting episodes after this many minutes (0: run them all)"})
    progress: bool = field(default=True, metadata={"help": "show a progress bar"})

    def __post_init__(self) -> None:
        check_fields(self)
        if self.episodes < 1 or self.steps < 1:
            raise ValueError(f"episodes and steps must be >= 1, got {self.episodes}, "
                             f"{self.steps}")
        if min(self.estimate_every, self.per_family, self.objects_min, self.objects_max,
               self.settle_max_steps) < 0:
            raise ValueError("estimate_every, per_family, objects_min, objects_max and "
                             "settle_max_steps must be >= 0 (0: the default)")
        if not self.max_minutes >= 0:
            raise ValueError(f"max_minutes must be >= 0, got {self.max_minutes}")
        if self.views < 1:
            raise ValueError(f"views must be >= 1, got {self.views}")
        if not self.env_ids or not self.routes:
            raise ValueError("env_ids and routes must name at least one each")
        if not self.out_file:
            raise ValueError("out_file must name a file")
        self.scene_config()  # objects_min <= objects_max

    def scene_config(self) -> SceneConfig:
        """The preset's :class:`~envs.scene.SceneConfig` with this config's overrides."""
        scene = clutter_config(self.clutter, self.objects_min, self.objects_max)
        return replace(scene, settle_max_steps=self.settle_max_steps or scene.settle_max_steps)

    def schedule(self) -> list[tuple[str, str, int]]:
        """``(env_id, route, seed)`` of every episode (see the module's convention)."""
        out = []
        for e in range(self.episodes):
            seed = int(np.random.SeedSequence([self.seed, e]).generate_state(1)[0] >> 1)
            j = e // len(self.env_ids)
            estimated = self.estimate_every and (j + 1) % self.estimate_every == 0
            out.append((self.env_ids[e % len(self.env_ids)],
                        "estimate" if estimated else self.routes[j % len(self.routes)], seed))
        return out


class _Envs:
    """One environment per (env id, route), made on first use; a crash closes it (the next
    episode of that pair gets a fresh one)."""

    def __init__(self, config: SoakConfig) -> None:
        self.config = config
        self._made: dict[tuple[str, str], gym.Env] = {}
        self.make_seconds: dict[tuple[str, str], float] = {}
        """Time spent making each pair's envs (codebooks built or loaded included)."""

    def get(self, env_id: str, route: str) -> gym.Env:
        if (env_id, route) not in self._made:
            start = time.perf_counter()
            try:
                self._made[env_id, route] = self._make(env_id, route)
            finally:
                self.make_seconds[env_id, route] = (self.make_seconds.get((env_id, route), 0.0)
                                                    + time.perf_counter() - start)
        return self._made[env_id, route]

    def _make(self, env_id: str, route: str) -> gym.Env:
        c = self.config
        env = gym.make(env_id, scene_config=c.scene_config(), pool_per_family=c.per_family or None,
                       image_observations=c.image_observations)
        if route == "env":
            return env
        poses = "ground_truth" if route == "ground_truth" else "estimate"
        return PoseEstimationWrapper(env, PoseEstimationConfig(pose_source=poses, views=c.views,
                                                               db_dir=c.db_dir))

    def discard(self, env_id: str, route: str) -> None:
        env = self._made.pop((env_id, route), None)
        if env is not None:
            try:
                env.close()
            except Exception:  # noqa: BLE001  (a broken env may fail to close too)
                pass

    def close(self) -> None:
        for key in list(self._made):
            self.discard(*key)


def _finite(observation: dict) -> bool:
    return all(np.isfinite(np.asarray(v, dtype=np.float64)).all() for v in observation.values())


def run_episode(env: gym.Env, seed: int, steps: int) -> dict:
    """One random-action episode from ``reset(seed=seed)``, at most ``steps`` steps; its
    counts (:data:`COUNTS` but ``episodes`` and ``crashes``)."""
    counts = dict.fromkeys(COUNTS[1:], 0)
    del counts["crashes"]
    scene = env.unwrapped.scene

    def check(observation: dict) -> None:
        counts["nonfinite_observations"] += not _finite(observation)
        counts["outside_observation_space"] += not env.observation_space.contains(observation)

    observation, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    check(observation)
    if scene.diverged() is not None:  # reset flags nothing: a diverged start goes unflagged
        counts["unflagged_divergences"] += 1
        counts["unflagged_at_reset"] += 1
    for _ in range(steps):
        observation, reward, terminated, truncated, info = env.step(env.action_space.sample())
        counts["steps"] += 1
        check(observation)
        counts["nonfinite_rewards"] += not np.isfinite(reward)
        if info["diverged"]:
            counts["flagged_divergences"] += 1
            counts["untruncated_divergences"] += not truncated
        elif scene.diverged() is not None:  # the state the episode goes on from is unsound
            counts["unflagged_divergences"] += 1
        if terminated or truncated:
            break
    return counts


def soak(config: SoakConfig) -> dict:
    """Run the soak (see the module docstring); the summary, also written to
    ``config.out_file`` (every :data:`WRITE_EVERY` episodes while it runs, and at the end)."""
    rows: dict[tuple[str, str], dict] = {}
    crashes: list[dict] = []
    made = _Envs(config)
    start = time.perf_counter()
    schedule = config.schedule()
    bar = tqdm(schedule, desc="soak", unit="episode", disable=not config.progress)
    try:
        for e, (env_id, route, seed) in enumerate(bar):
            if config.max_minutes and time.perf_counter() - start > 60 * config.max_minutes:
                break
            row = rows.setdefault((env_id, route), {"env": env_id, "route": route,
                                                    **dict.fromkeys(COUNTS, 0), "seconds": 0.0,
                                                    "make_seconds": 0.0})
            made_before = made.make_seconds.get((env_id, route), 0.0)
            t0 = time.perf_counter()
            try:
                counts = run_episode(made.get(env_id, route), seed, config.steps)
            except Exception as error:  # noqa: BLE001  (counting crashes is the point)
                counts = {"crashes": 1}
                if len(crashes) < CRASH_EXAMPLES:
                    crashes.append({"episode": e, "env": env_id, "route": route, "seed": seed,
                                    "error": _one_line(error)})
                made.discard(env_id, route)
            making = made.make_seconds.get((env_id, route), 0.0) - made_before
            row["seconds"] += time.perf_counter() - t0 - making
            row["make_seconds"] += making
            row["episodes"] += 1
            for key, value in counts.items():
                row[key] += value
            bar.set_postfix({k.split("_")[0]: sum(r[k] for r in rows.values())
                             for k in ("crashes", "nonfinite_observations",
                                       "unflagged_divergences")}, refresh=False)
            if (e + 1) % WRITE_EVERY == 0 and e + 1 < len(schedule):
                _write(config, _summary(config, rows, crashes, start, finished=False))
    finally:
        bar.close()
        made.close()
    summary = _summary(config, rows, crashes, start, finished=True)
    _write(config, summary)
    return summary


def _summary(config: SoakConfig, rows: dict, crashes: list[dict], start: float,
             finished: bool) -> dict:
    """``rows`` (per env id and route) with their per-episode time, totals and the verdict:
    ``ok`` when every count of :data:`FAILURES` is 0; ``finished`` False while it runs."""
    table = [{**row, "seconds_per_episode": row["seconds"] / max(row["episodes"], 1)}
             for row in rows.values()]
    totals = {key: sum(r[key] for r in table) for key in COUNTS}
    return {"config": asdict(config), "finished": finished,
            "stopped_at_time_limit": finished and totals["episodes"] < config.episodes,
            "rows": table, "totals": totals, "crash_examples": list(crashes),
            "seconds": time.perf_counter() - start, "ok": not any(totals[k] for k in FAILURES)}


def _write(config: SoakConfig, summary: dict) -> None:
    path = Path(config.out_file)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(summary, indent=1)
    write_atomically(path, lambda tmp: Path(tmp).write_text(text))


def replay(config: SoakConfig, episode: int) -> dict:
    """Run episode ``episode`` of the schedule alone (a crash raises here, with its traceback)."""
    env_id, route, seed = config.schedule()[episode]
    made = _Envs(config)
    try:
        return run_episode(made.get(env_id, route), seed, config.steps)
    finally:
        made.close()


def _one_line(error: BaseException) -> str:
    """``Type: message`` and where it was raised (the innermost frame)."""
    frames = traceback.extract_tb(error.__traceback__)
    where = f" ({Path(frames[-1].filename).name}:{frames[-1].lineno} in {frames[-1].name})" \
        if frames else ""
    message = traceback.format_exception_only(type(error), error)[-1].strip()
    return message.splitlines()[0][:300] + where


def format_table(summary: dict) -> str:
    """The summary as a Markdown table: one row per environment and route, and the total."""
    lines = ["| environment | route | episodes | steps | s/episode | NaN/inf obs or reward | "
             "obs outside space | crashes | divergences flagged | unflagged | flagged, not "
             "truncated |", "| --- | --- |" + " ---: |" * 9]
    total = {"env": "total", "route": "", **summary["totals"],
             "seconds": sum(r["seconds"] for r in summary["rows"])}
    for r in summary["rows"] + [total]:
        lines.append(f"| {r['env']} | {r['route']} | {r['episodes']} | {r['steps']} | "
                     f"{r['seconds'] / max(r['episodes'], 1):.2f} | "
                     f"{r['nonfinite_observations'] + r['nonfinite_rewards']} | "
                     f"{r['outside_observation_space']} | {r['crashes']} | "
                     f"{r['flagged_divergences']} | {r['unflagged_divergences']} | "
                     f"{r['untruncated_divergences']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m envs.soak", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_arguments(parser, SoakConfig)
    parser.add_argument("--replay", type=int, metavar="EPISODE", help="run only this episode "
                        "of the same options' schedule (a crash shows its whole traceback) and "
                        "print its counts; writes nothing")
    args = parser.parse_args(argv)
    try:
        config = config_from_args(SoakConfig, args)
    except (TypeError, ValueError) as error:
        parser.error(str(error))
    if args.replay is not None:
        if not 0 <= args.replay < config.episodes:
            parser.error(f"--replay must be an episode in [0, {config.episodes}), got "
                         f"{args.replay}")
        counts = replay(config, args.replay)
        print(json.dumps(counts))
        return 0 if not any(counts.get(k) for k in FAILURES) else 1
    summary = soak(config)
    print(format_table(summary))
    for crash in summary["crash_examples"]:
        print(f"crash in episode {crash['episode']} ({crash['env']}, {crash['route']}, seed "
              f"{crash['seed']}): {crash['error']}")
    cut = " (stopped at --max-minutes)" if summary["stopped_at_time_limit"] else ""
    print(f"{summary['totals']['episodes']} of {config.episodes} episodes in "
          f"{summary['seconds']:.0f} s{cut}; {'ok' if summary['ok'] else 'FAILED'}; summary in "
          f"{config.out_file}")
    return 0 if summary["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
