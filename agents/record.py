"""Episode videos of a pick policy: ``python -m agents.record``.

Seeded episodes of a policy (``scripted``, a shipped name such as ``her-pick``, or an
``agents.train`` run folder), recorded by Gymnasium's ``RecordVideo`` (MP4 through moviepy:
``pip install -e ".[video]"``) from the env's colour camera, each frame with the target's
outline at its true pose (green) and at the pose the policy was given (magenta, when valid),
and the estimate's status and age (:meth:`envs.wrappers.PoseEstimationWrapper.render`). Writes
``<policy>-<env>-<poses>-episode-<n>.mp4`` per episode and ``<policy>-<env>-<poses>.json``
(each episode's seed, target, success and first estimate) into ``--out-dir``.

Convention: episode ``n`` plays seed ``seed + n`` (``agents.evaluate``'s seeds: the same
episodes it scores).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

from gymnasium.wrappers import RecordVideo

from agents.common import POSE_SOURCES
from agents.evaluate import Agent, make_agent_env, play_episode
from agents.train import ENVS
from envs.scene import ClutterLevel
from ove6d.config import add_config_arguments, check_fields, config_from_args


@dataclass(frozen=True)
class RecordConfig:
    """What to record (defaults: two scripted pick episodes on estimated poses, light
    clutter)."""

    policy: str = field(default="scripted", metadata={
        "help": "scripted, a shipped policy name (her-pick) or an agents.train run folder"})
    env: Literal["pick", "grasp"] = field(default="pick", metadata={
        "help": "environment of the scripted policy (a learned one acts in its own)"})
    poses: str = field(default="estimated", metadata={
        "help": f"pose source, one of {tuple(POSE_SOURCES)}"})
    episodes: int = field(default=2, metadata={"help": "episodes, one video each"})
    seed: int = field(default=10_000, metadata={"help": "seed of the first episode"})
    clutter: ClutterLevel = field(default="light", metadata={"help": "clutter preset"})
    views: int = field(default=4000, metadata={"help": "codebook viewpoints of the estimator"})
    out_dir: str = field(default="outputs/videos", metadata={"help": "output folder"})

    def __post_init__(self) -> None:
        check_fields(self)
        if self.poses not in POSE_SOURCES:
            raise ValueError(f"poses must be one of {tuple(POSE_SOURCES)}, got {self.poses!r}")
        if self.episodes < 1 or self.views < 1:
            raise ValueError(f"episodes and views must be >= 1, got {self.episodes}, "
                             f"{self.views}")


def record(config: RecordConfig) -> list[dict]:
    """Play and record ``config.episodes`` episodes; their log entries (also written beside the
    videos, see the module docstring)."""
    agent = Agent(config.policy)
    env_id = agent.env_ids()[0] if agent.learned else ENVS[config.env]
    policy, env = make_agent_env(agent, env_id, config.poses, views=config.views,
                                 clutter=config.clutter, render_mode="rgb_array")
    env_name = {env_id: name for name, env_id in ENVS.items()}[env_id]
    out = Path(config.out_dir)
    prefix = f"{Path(config.policy).name}-{env_name}-{config.poses}"
    env = RecordVideo(env, str(out), episode_trigger=lambda _: True, disable_logger=True,
                      name_prefix=prefix)
    try:
        log = [play_episode(agent, policy, env, config.seed + n) for n in range(config.episodes)]
    finally:
        env.close()
    (out / f"{prefix}.json").write_text(json.dumps({"config": asdict(config), "episodes": log},
                                                  indent=1))
    return log


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.record", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_arguments(parser, RecordConfig)
    args = parser.parse_args(argv)
    try:
        config = config_from_args(RecordConfig, args)
    except (TypeError, ValueError) as error:
        parser.error(str(error))
    for n, entry in enumerate(record(config)):
        print(f"episode {n} (seed {entry['seed']}): {entry['target']}, "
              f"{'success' if entry['success'] else 'failure'}, first estimate "
              f"{entry['status']}")
    print(f"videos in {config.out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
