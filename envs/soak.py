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

Memory: the process's resident memory (``VmRSS``, MiB = 2**20 bytes; Linux: without ``/proc``
the samples read 0) and the part of it only the process holds (:func:`~ove6d.processes.
private_mb`: heap and anonymous maps, not the pages of mapped files) are sampled every
``memory_every`` episodes, at the end of the warm-up and at the end (the summary's ``memory``,
printed as a table, with the peak ``VmHWM``); the run fails when the private memory rose more
than ``max_growth_mb`` from one sample to a later one, from the end of the warm-up on
(:func:`memory_growth`). The rest, pages of memory-mapped files, grows as the estimator reads
more of its codebooks (each read once; at most the database's size on disk, and the kernel's to
drop): it is reported, not limited. The warm-up is ``memory_warmup`` episodes (100) but at most
half the run's (a 60-episode run counts from episode 30), and never ends before every (env id,
route) of the schedule has run once (making an env, its codebooks loaded, is not growth). A
run cut short by ``max_minutes`` before its warm-up ended checks nothing.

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
from ove6d.config import add_config_arguments, check_fields, config_from_args
from ove6d.files import write_atomically
from ove6d.processes import peak_rss_mb, private_mb, resident_mb

EnvId = Literal["OVE6D/ClutterPick-v0", "OVE6D/ClutterGrasp-v0", "OVE6D/ClutterPickGoal-v0"]
Route = Literal["env", "ground_truth", "estimate"]
ENV_IDS: tuple[EnvId, ...] = ("OVE6D/ClutterPick-v0", "OVE6D/ClutterGrasp-v0")
"""The default environments (``OVE6D/ClutterPickGoal-v0``, the pick env in goal form, on
``--env-ids``; its wrapper routes put the estimator inside it, as ``perception``)."""
GOAL_ENV_ID = "OVE6D/ClutterPickGoal-v0"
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
    db_dir: str = field(default="", metadata={
        "help": "codebook database (default: the user cache, one folder per N)"})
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
    memory_every: int = field(default=50, metadata={
        "help": "episodes between two samples of resident memory (also sampled at the end of "
                "the warm-up and of the run)"})
    memory_warmup: int = field(default=100, metadata={
        "help": "episodes before memory growth counts (at most half the run's; never before "
                "every env id and route has run once)"})
    max_growth_mb: float = field(default=50.0, metadata={
        "help": "fail when private resident memory (not mapped files) rises more than this "
                "(MiB) from one sample to a later one after the warm-up (0: no limit)"})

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
        if self.memory_every < 1 or self.memory_warmup < 0:
            raise ValueError(f"memory_every must be >= 1 and memory_warmup >= 0, got "
                             f"{self.memory_every}, {self.memory_warmup}")
        if not self.max_growth_mb >= 0:
            raise ValueError(f"max_growth_mb must be >= 0 (0: no limit), got "
                             f"{self.max_growth_mb}")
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

    def warmup_episodes(self) -> int:
        """Episodes of the memory warm-up (see the module docstring): ``memory_warmup``, at most
        half the episodes, at least up to the first episode of the schedule's last new (env id,
        route)."""
        first: dict[tuple[str, str], int] = {}
        for e, (env_id, route, _) in enumerate(self.schedule()):
            first.setdefault((env_id, route), e)
        return max(min(self.memory_warmup, self.episodes // 2), max(first.values()) + 1)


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
        kwargs = {"scene_config": c.scene_config(), "pool_per_family": c.per_family or None,
                  "image_observations": c.image_observations}
        perception = None if route == "env" else PoseEstimationConfig(
            pose_source="ground_truth" if route == "ground_truth" else "estimate",
            views=c.views, db_dir=c.db_dir)
        if env_id == GOAL_ENV_ID:  # the wrapper goes between the pick env and the goal form
            return gym.make(env_id, perception=perception, **kwargs)
        env = gym.make(env_id, **kwargs)
        return env if perception is None else PoseEstimationWrapper(env, perception)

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


def memory_growth(samples: list[tuple[int, float]], warmup: int, max_growth_mb: float) -> dict:
    """Memory growth after the warm-up, and whether it stays within the limit: the largest
    rise from a sample to a later one, from the last sample at or before the warm-up's end on
    (a warm-up that ends on a passing high does not hide what grows after it).

    Args:
        samples: ``(episodes done, MiB)`` in increasing episode order.
        warmup: episodes of the warm-up.
        max_growth_mb: the most growth allowed (MiB); 0: no limit.

    Returns:
        ``from_episode`` / ``from_mb`` (the low the largest rise starts from), ``peak_mb`` (the
        high it reaches; ``from_mb`` when memory never rose), ``growth_mb`` (their difference,
        >= 0), ``max_growth_mb`` and ``ok``.

    Raises:
        ValueError: no sample at or before ``warmup``, episodes not increasing, a negative
            limit.
    """
    episodes = [e for e, _ in samples]
    if any(b <= a for a, b in zip(episodes, episodes[1:])):
        raise ValueError(f"memory samples must have increasing episodes, got {episodes}")
    if not max_growth_mb >= 0:
        raise ValueError(f"max_growth_mb must be >= 0 (0: no limit), got {max_growth_mb}")
    before = [e for e, _ in samples if e <= warmup]
    if not before:
        raise ValueError(f"no memory sample at or before the warm-up's end (episode {warmup})")
    after = [(e, mb) for e, mb in samples if e >= before[-1]]
    low_episode, low = after[0]
    start, start_mb, peak = low_episode, low, low
    for episode, mb in after:
        if mb < low:
            low_episode, low = episode, mb
        elif mb - low > peak - start_mb:
            start, start_mb, peak = low_episode, low, mb
    growth = peak - start_mb
    return {"from_episode": start, "from_mb": start_mb, "peak_mb": peak,
            "growth_mb": growth, "max_growth_mb": max_growth_mb,
            "ok": not max_growth_mb or growth <= max_growth_mb}


def soak(config: SoakConfig) -> dict:
    """Run the soak (see the module docstring); the summary, also written to
    ``config.out_file`` (every :data:`WRITE_EVERY` episodes while it runs, and at the end)."""
    rows: dict[tuple[str, str], dict] = {}
    crashes: list[dict] = []
    memory: list[tuple[int, float, float]] = []  # (episodes done, resident MiB, private MiB)
    warmup = config.warmup_episodes()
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
            if (e + 1) % config.memory_every == 0 or e + 1 in (warmup, len(schedule)):
                memory.append((e + 1, resident_mb(), private_mb()))
            bar.set_postfix({**{k.split("_")[0]: sum(r[k] for r in rows.values())
                                for k in ("crashes", "nonfinite_observations",
                                          "unflagged_divergences")},
                             "private_mb": round(memory[-1][2]) if memory else None},
                            refresh=False)
            if (e + 1) % WRITE_EVERY == 0 and e + 1 < len(schedule):
                _write(config, _summary(config, rows, crashes, memory, start, finished=False))
    finally:
        bar.close()
        if rows and (not memory or memory[-1][0] < sum(r["episodes"] for r in rows.values())):
            memory.append((sum(r["episodes"] for r in rows.values()), resident_mb(),
                           private_mb()))  # cut short
        made.close()
    summary = _summary(config, rows, crashes, memory, start, finished=True)
    _write(config, summary)
    return summary


def _summary(config: SoakConfig, rows: dict, crashes: list[dict],
             memory: list[tuple[int, float, float]], start: float, finished: bool) -> dict:
    """``rows`` (per env id and route) with their per-episode time, totals, the memory samples
    and the verdict: ``ok`` when every count of :data:`FAILURES` is 0 and, once the run is past
    its warm-up, private memory grew no more than ``max_growth_mb``; ``finished`` False while it
    runs."""
    table = [{**row, "seconds_per_episode": row["seconds"] / max(row["episodes"], 1)}
             for row in rows.values()]
    totals = {key: sum(r[key] for r in table) for key in COUNTS}
    warmup = config.warmup_episodes()
    growth = memory_growth([(e, private) for e, _, private in memory], warmup,
                           config.max_growth_mb) if memory and memory[-1][0] >= warmup else None
    # The kernel's high-water mark and resident size are counted apart and can differ by a few
    # pages: the peak reported is never below a sample.
    peak_mb = max([peak_rss_mb(), *(rss for _, rss, _ in memory)])
    memory_report = {"warmup_episodes": warmup, "peak_rss_mb": peak_mb,
                     "samples": [{"episode": e, "rss_mb": rss, "private_mb": private}
                                 for e, rss, private in memory],
                     "growth": growth}
    return {"config": asdict(config), "finished": finished,
            "stopped_at_time_limit": finished and totals["episodes"] < config.episodes,
            "rows": table, "totals": totals, "crash_examples": list(crashes),
            "memory": memory_report, "seconds": time.perf_counter() - start,
            "ok": not any(totals[k] for k in FAILURES) and (growth is None or growth["ok"])}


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


def format_memory(summary: dict) -> str:
    """The memory samples as a Markdown table and a line on the growth after the warm-up."""
    memory = summary["memory"]
    lines = ["| episode | resident MiB | private MiB | mapped files MiB |",
             "| ---: | ---: | ---: | ---: |"]
    lines += [f"| {s['episode']} | {s['rss_mb']:.0f} | {s['private_mb']:.0f} | "
              f"{s['rss_mb'] - s['private_mb']:.0f} |" for s in memory["samples"]]
    growth = memory["growth"]
    if growth is None:
        lines.append(f"memory growth not checked: the run ended before its "
                     f"{memory['warmup_episodes']}-episode warm-up")
    else:
        limit = f"limit {growth['max_growth_mb']:g}" if growth["max_growth_mb"] else "no limit"
        lines.append(f"private memory growth after the warm-up (episode "
                     f"{memory['warmup_episodes']}): {growth['growth_mb']:+.0f} MiB "
                     f"({growth['from_mb']:.0f} at episode {growth['from_episode']} -> "
                     f"{growth['peak_mb']:.0f}; {limit}): "
                     f"{'ok' if growth['ok'] else 'TOO MUCH'}; peak "
                     f"{memory['peak_rss_mb']:.0f} MiB")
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
    print(format_memory(summary))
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
