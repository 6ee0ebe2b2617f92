"""Train a stable-baselines3 pick policy on (estimated) poses.

``python -m agents.train --algo sac --poses estimated --minutes 30`` trains SAC (or PPO) in
``OVE6D/ClutterGrasp-v0`` behind the pose-estimation wrapper and the residual grasp frame
(:mod:`agents.grasp_frame`), in ``--n-envs`` parallel envs, until the step budget or the time
budget runs out. ``--env pick --her`` learns the per-step ``OVE6D/ClutterPick-v0`` from scratch
instead: absolute actions, the goal-conditioned form (:mod:`envs.goal_wrapper`: lift the
target 15 cm above where it was perceived), SAC with hindsight experience replay, poses
estimated every ``--every-k-steps`` steps (their age in the observation), resets from a scene
bank of ``--scene-bank`` settled scenes. Curriculum stages rerun the command into the same
``--out-dir`` with other ``--objects-max``, ``--start-above-grasp``, ``--start-grasped``,
``--lift-min-m`` and ``--episode-steps`` (see :class:`envs.goal_wrapper.GoalPickConfig`);
``config.json`` lists every stage.

Throughput: the learner's gradient steps (``--gradient-steps`` every ``--train-freq`` vector
steps) run while the env processes step (``--learn-while-stepping``, :class:`LearnWhileStepping`),
and the pick env estimates again only after the gripper touched an object
(``--estimate-on-change``); ``--no-…`` of either gives the earlier schedule.

Writes into ``--out-dir``: ``policy.zip``, ``policy.safetensors`` (the policy's weights
alone: loads without unpickling, which is how ``agents.evaluate`` reads them), ``config.json``
(the configuration and the policy architecture), SB3's ``progress.csv``, the per-episode
``monitor.csv``, TensorBoard events with ``--tensorboard``, and numbered checkpoints every
``--checkpoint-minutes`` (:mod:`agents.checkpoints`: policy, optimizers, replay buffer, step
count). Run the same command again and training resumes from the newest checkpoint (its
episodes go to ``resumed-STEP.monitor.csv``, SB3's log to ``resumed-STEP/``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np
import torch
from safetensors.torch import load_file, save_file
from stable_baselines3 import PPO, SAC, HerReplayBuffer
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    SubprocVecEnv,
    VecEnv,
    VecEnvWrapper,
    VecMonitor,
    unwrap_vec_wrapper,
)
from tqdm import tqdm

from agents.checkpoints import latest_checkpoint, restore_latest, save_checkpoint
from agents.common import make_env, pose_config
from agents.goal_features import GoalFeatures
from agents.grasp_frame import GraspFrameWrapper, frame_spaces
from envs.clutter_env import object_pool
from envs.goal_wrapper import (
    LIFT_GOAL_M,
    GoalPickConfig,
    GoalPickWrapper,
    goal_reward,
    goal_spaces,
)
from envs.scene import ClutterLevel
from envs.wrappers import ensure_codebooks
from ove6d.config import add_config_arguments, check_fields, config_from_args

ALGOS = {"sac": SAC, "ppo": PPO}
GRASP_ENV = "OVE6D/ClutterGrasp-v0"
PICK_ENV = "OVE6D/ClutterPick-v0"
ENVS = {"grasp": GRASP_ENV, "pick": PICK_ENV}
POLICIES_DIR = Path(__file__).parent / "policies"
"""Shipped runs, loadable by name (:func:`load_policy`)."""


@dataclass(frozen=True)
class TrainConfig:
    algo: Literal["sac", "ppo"] = field(default="sac", metadata={"help": "algorithm"})
    env: Literal["grasp", "pick"] = field(default="grasp", metadata={
        "help": "grasp: residual grasp primitive (ClutterGrasp-v0); pick: per-step control "
                "from scratch, goal-conditioned (ClutterPick-v0)"})
    her: bool = field(default=False, metadata={
        "help": "hindsight experience replay (SAC in the pick env)"})
    poses: Literal["gt", "estimated", "estimated-masks"] = field(default="estimated", metadata={
        "help": "pose source (agents.common.POSE_SOURCES)"})
    steps: int = field(default=100_000, metadata={"help": "environment steps (= episodes) at most"})
    minutes: float = field(default=30.0, metadata={"help": "wall-clock budget; 0 = none"})
    n_envs: int = field(default=2, metadata={"help": "parallel envs (subprocesses when > 1)"})
    seed: int = field(default=0, metadata={"help": "seed of the policy and the envs"})
    objects: Literal["train", "val", "test", "heldout"] = field(default="train", metadata={
        "help": "object split of the scenes"})
    views: int = field(default=4000, metadata={"help": "codebook viewpoints N"})
    clutter: ClutterLevel = field(default="light", metadata={
        "help": "clutter preset of the scenes (light 6-10 objects, dense, bin)"})
    objects_max: int = field(default=0, metadata={
        "help": "objects per scene at most, from half of it up (0: the preset's count)"})
    reward_type: Literal["sparse", "dense"] = field(default="dense", metadata={
        "help": "reward"})
    net_arch: tuple[int, ...] = field(default=(128, 128), metadata={
        "help": "hidden layer widths of the policy and value networks"})
    learning_starts: int = field(default=200, metadata={"help": "SAC: random steps first"})
    batch_size: int = field(default=128, metadata={"help": "SAC/PPO minibatch"})
    learning_rate: float = field(default=1e-3, metadata={"help": "Adam step size"})
    buffer_size: int = field(default=300_000, metadata={"help": "SAC: replay buffer transitions"})
    every_k_steps: int = field(default=10, metadata={
        "help": "pick: estimate the target's pose every k steps (and at reset)"})
    estimate_on_change: bool = field(default=True, metadata={
        "help": "pick: estimate again only once the gripper has touched an object since the "
                "last estimate, at most every k steps (envs.wrappers, when='on_change'); "
                "--no-estimate-on-change: every k steps"})
    train_freq: int = field(default=1, metadata={
        "help": "SAC: vector-env steps (n_envs transitions each) between two trainings"})
    gradient_steps: int = field(default=1, metadata={
        "help": "SAC: gradient steps per training"})
    learn_while_stepping: bool = field(default=True, metadata={
        "help": "SAC: run each training while the env processes step (a transition then "
                "enters the buffer after the training that SB3 would run after it); "
                "--no-learn-while-stepping: train after the step, as SB3 does"})
    scene_bank: int = field(default=1000, metadata={
        "help": "pick: settled scenes to reset from (0: settle at every reset)"})
    start_above_grasp: float = field(default=0.0, metadata={
        "help": "pick curriculum: probability an episode starts with the open gripper at or "
                "above a grasp of the perceived target"})
    start_grasped: float = field(default=0.0, metadata={
        "help": "pick curriculum: probability an episode starts with the fingers closed on the "
                "target"})
    lift_min_m: float = field(default=LIFT_GOAL_M, metadata={
        "help": "pick curriculum: the goal lies U(lift_min_m, 0.15) m above the perceived target"})
    episode_steps: int = field(default=150, metadata={
        "help": "pick: steps per episode (the registered limit is 150)"})
    checkpoint_minutes: float = field(default=5.0, metadata={"help": "checkpoint period"})
    out_dir: str = field(default="outputs/agents/sac-estimated", metadata={"help": "output folder"})
    tensorboard: bool = field(default=False, metadata={
        "help": "also log TensorBoard events (needs: pip install tensorboard)"})

    def __post_init__(self) -> None:
        check_fields(self)
        for name in ("steps", "n_envs", "views", "batch_size", "buffer_size", "every_k_steps",
                     "episode_steps", "train_freq", "gradient_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("scene_bank", "objects_max"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.her and (self.env != "pick" or self.algo != "sac"):
            raise ValueError(f"her needs env='pick' and algo='sac', got env={self.env!r}, "
                             f"algo={self.algo!r}")
        if self.minutes < 0 or self.checkpoint_minutes <= 0:
            raise ValueError("minutes must be >= 0 and checkpoint_minutes > 0")
        if not self.net_arch or min(self.net_arch) < 1:
            raise ValueError(f"net_arch must be positive layer widths, got {self.net_arch}")
        _ = self.goal_config  # builds, so checks, the curriculum

    @property
    def overlapped(self) -> bool:
        """Whether the learner trains while the envs step (SAC with ``learn_while_stepping``;
        PPO learns from whole rollouts)."""
        return self.learn_while_stepping and self.algo == "sac"

    @property
    def goal_config(self) -> GoalPickConfig:
        """The pick curriculum stage's start and goal draws."""
        return GoalPickConfig(start_above_grasp=self.start_above_grasp,
                              start_grasped=self.start_grasped, lift_min_m=self.lift_min_m)

    @property
    def policy_kwargs(self) -> dict:
        """The SB3 ``policy_kwargs`` of the run (written to ``config.json``; a pick policy's
        features are :class:`~agents.goal_features.GoalFeatures`, see :func:`_policy_kwargs`)."""
        return {"net_arch": list(self.net_arch)}


def _policy_kwargs(env: str, written: dict) -> dict:
    """``policy_kwargs`` as SB3 takes them: a pick policy sees no privileged key."""
    return {**written, "features_extractor_class": GoalFeatures} if env == "pick" else written


def _policy_spaces(env: str):
    """Observation and action spaces of a learned policy in ``env``."""
    return goal_spaces() if env == "pick" else frame_spaces()


def make_policy_env(poses: str, views: int, objects: str = "test", objects_max: int = 10,
                    reward_type: str = "sparse", clutter: str = "light") -> GraspFrameWrapper:
    """One grasp-primitive env as a learned policy sees it (pose source ``poses``; scenes of
    the ``clutter`` preset, ``objects_max`` 0: its own count)."""
    return GraspFrameWrapper(make_env(GRASP_ENV, poses, views=views, clutter=clutter,
                                      objects_max=objects_max, objects=objects,
                                      reward_type=reward_type))


def make_goal_pick_env(poses: str, views: int, objects: str = "test", objects_max: int = 10,
                       every_k_steps: int = 10, scene_bank: int = 0,
                       goal_config: GoalPickConfig | None = None,
                       episode_steps: int = 150, clutter: str = "light",
                       on_change: bool = False) -> GoalPickWrapper:
    """One goal-conditioned per-step pick env (pose source ``poses``, estimated every k steps,
    or with ``on_change`` at most every k steps once the gripper touched an object; episodes
    as ``goal_config`` says, ``episode_steps`` long; scenes of the ``clutter`` preset,
    ``objects_max`` 0: its own count)."""
    return GoalPickWrapper(make_env(PICK_ENV, poses, views=views, clutter=clutter,
                                    objects_max=objects_max, objects=objects,
                                    every_k_steps=every_k_steps, on_change=on_change,
                                    target_only=True, scene_bank=scene_bank,
                                    max_episode_steps=episode_steps), goal_config)


def _env_factory(config: TrainConfig):
    def make() -> gym.Env:
        torch.set_num_threads(1)  # one core per env process
        if config.env == "pick":
            return make_goal_pick_env(config.poses, config.views, config.objects,
                                      config.objects_max, config.every_k_steps, config.scene_bank,
                                      config.goal_config, config.episode_steps, config.clutter,
                                      config.estimate_on_change)
        return make_policy_env(config.poses, config.views, config.objects, config.objects_max,
                               config.reward_type, config.clutter)
    return make


class LearnWhileStepping(VecEnvWrapper):
    """A vector env that calls ``during_step()`` (the learner's gradient steps) after sending
    the actions and before collecting the results, so that the learner updates while the env
    processes step instead of after them. While they step, their pipes are busy: the methods
    named in ``pure_methods`` (functions of their arguments alone, such as HER's
    ``compute_reward``) are answered in this process, and any other ``env_method`` raises."""

    def __init__(self, venv: VecEnv, pure_methods: Mapping[str, Callable] | None = None) -> None:
        super().__init__(venv)
        self.during_step: Callable[[], None] | None = None
        self.pure_methods = dict(pure_methods or {})
        self._stepping = False

    def reset(self):
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(actions)
        self._stepping = True

    def step_wait(self):
        if self.during_step is not None:
            self.during_step()
        results = self.venv.step_wait()
        self._stepping = False
        return results

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
        if not self._stepping:
            return self.venv.env_method(method_name, *method_args, indices=indices,
                                        **method_kwargs)
        if method_name not in self.pure_methods:
            raise RuntimeError(f"env_method({method_name!r}) while the envs step: only "
                               f"{sorted(self.pure_methods)} are answered then")
        method = self.pure_methods[method_name]
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]


def build_vec_env(config: TrainConfig, monitor_path: Path | None = None) -> VecEnv:
    """``n_envs`` policy envs (codebooks built once, here, before they start), behind
    :class:`LearnWhileStepping` when the config is ``overlapped``."""
    if config.poses != "gt":
        ensure_codebooks(object_pool(config.objects, 2), pose_config(config.poses, config.views),
                         progress=True)
    factories = [_env_factory(config) for _ in range(config.n_envs)]
    vec = SubprocVecEnv(factories) if config.n_envs > 1 else DummyVecEnv(factories)
    vec.seed(config.seed)
    if config.overlapped:
        vec = LearnWhileStepping(vec, {"compute_reward": goal_reward})
    return VecMonitor(vec, str(monitor_path) if monitor_path else None,
                      info_keywords=("is_success", "start") if config.env == "pick"
                      else ("is_success",))


def learn_while_stepping(model: OffPolicyAlgorithm, env: VecEnv, config: TrainConfig) -> None:
    """Move ``model``'s training into ``env``'s steps (its :class:`LearnWhileStepping`):
    ``config.gradient_steps`` every ``config.train_freq`` vector steps once learning has
    started, as SB3 would after the step; ``model`` itself then trains no more."""
    stepping = unwrap_vec_wrapper(env, LearnWhileStepping)
    if stepping is None:
        raise ValueError("learn_while_stepping needs an env built with learn_while_stepping")
    steps = itertools.count()
    model.gradient_steps = 0  # SB3 skips its own training for 0

    def update() -> None:
        if model.num_timesteps > model.learning_starts and next(steps) % config.train_freq == 0:
            model.train(gradient_steps=config.gradient_steps, batch_size=model.batch_size)
            model.policy.set_training_mode(False)  # collecting, as SB3 leaves it between steps

    stepping.during_step = update


def build_model(config: TrainConfig, env: VecEnv) -> BaseAlgorithm:
    """SAC or PPO with small MLPs. Grasp episodes are one step long, so γ hardly matters; pick
    episodes are 150 steps (γ 0.98, Fetch's), with HER's "future" relabelling (4 goals per
    transition) when ``config.her``."""
    common = {"learning_rate": config.learning_rate, "seed": config.seed, "verbose": 0,
              "policy_kwargs": _policy_kwargs(config.env, config.policy_kwargs)}
    if config.env == "pick":
        her = {"replay_buffer_class": HerReplayBuffer, "replay_buffer_kwargs": {
            "n_sampled_goal": 4, "goal_selection_strategy": "future"}} if config.her else {}
        return SAC("MultiInputPolicy", env, batch_size=config.batch_size,
                   buffer_size=config.buffer_size, learning_starts=config.learning_starts,
                   train_freq=config.train_freq, gradient_steps=config.gradient_steps,
                   gamma=0.98, **her, **common)
    if config.algo == "sac":
        return SAC("MlpPolicy", env, batch_size=config.batch_size,
                   learning_starts=config.learning_starts, train_freq=config.train_freq,
                   gradient_steps=config.gradient_steps, gamma=0.9, **common)
    return PPO("MlpPolicy", env, n_steps=max(config.batch_size // config.n_envs, 8),
               batch_size=config.batch_size, n_epochs=10, gamma=0.9, **common)


def run_config(run: str | Path) -> tuple[Path, dict]:
    """The folder of a run written by :func:`train` (or of a shipped run by name: a folder of
    :data:`POLICIES_DIR`) and its ``config.json``.

    Raises:
        ValueError: not such a folder (no ``config.json`` / ``policy.safetensors``, or a
            ``config.json`` that is not JSON).
    """
    folder = Path(run)
    if not folder.is_dir() and (POLICIES_DIR / str(run)).is_dir():
        folder = POLICIES_DIR / str(run)
    config_path = folder / "config.json"
    for path in (config_path, folder / "policy.safetensors"):
        if not path.is_file():
            shipped = sorted(p.name for p in POLICIES_DIR.iterdir() if p.is_dir())
            raise ValueError(f"{path} is missing: not a folder written by agents.train "
                             f"(shipped policies: {shipped})")
    try:
        written = json.loads(config_path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{config_path} is not an agents.train config: {error!r}") from error
    if not isinstance(written, dict) or not isinstance(written.get("config"), dict):
        raise ValueError(f"{config_path} is not an agents.train config (no 'config' object)")
    return folder, written


def load_policy(run: str | Path) -> BasePolicy:
    """The trained policy of a run folder written by :func:`train`, or of a shipped run by name
    (``"sac-estimated"``, ``"sac-gt"``, ``"her-pick"``: folders of :data:`POLICIES_DIR`), in
    evaluation mode.
    The algorithm and architecture come from the run's ``config.json``, the weights from
    ``policy.safetensors`` (no unpickling, unlike SB3's ``load`` of ``policy.zip``)."""
    folder, written = run_config(run)
    try:
        algo, policy_kwargs = written["config"]["algo"], written["policy_kwargs"]
        env = written["config"].get("env", "grasp")
        kind = "MultiInputPolicy" if env == "pick" else "MlpPolicy"
        policy_cls = ALGOS[algo].policy_aliases[kind]
    except (KeyError, TypeError) as error:
        raise ValueError(f"{folder / 'config.json'} is not an agents.train config: "
                         f"{error!r}") from error
    weights = folder / "policy.safetensors"
    observation_space, action_space = _policy_spaces(env)
    policy = policy_cls(observation_space, action_space, lambda _: 0.0,
                        **_policy_kwargs(env, policy_kwargs))
    policy.load_state_dict(load_file(str(weights)))
    policy.set_training_mode(False)
    return policy


class BudgetCallback(BaseCallback):
    """Progress bar (over env steps, or over minutes when ``budget_s`` is set), a checkpoint
    every ``checkpoint_s`` and a stop after ``budget_s``."""

    def __init__(self, out: Path, total_steps: int, budget_s: float, checkpoint_s: float) -> None:
        super().__init__()
        self.out, self.budget_s, self.checkpoint_s = out, budget_s, checkpoint_s
        self.bar = (tqdm(total=round(budget_s / 60, 1), desc="training", unit="min")
                    if budget_s else tqdm(total=total_steps, desc="training", unit="step"))
        self.recent: deque[float] = deque(maxlen=100)  # success of the last episodes
        self.start = self.last_checkpoint = time.perf_counter()

    def _on_step(self) -> bool:
        now = time.perf_counter()
        if self.budget_s:
            minutes = round(min(now - self.start, self.budget_s) / 60, 1)
            if minutes != self.bar.n:  # a redraw per tenth of a minute, not per step
                self.bar.n = minutes
                self.bar.refresh()
        else:
            self.bar.update(self.training_env.num_envs)
        ends = [i["episode"] for i in self.locals.get("infos", []) if "episode" in i]
        self.recent.extend(float(e.get("is_success", 0.0)) for e in ends)
        if ends:
            self.bar.set_postfix(steps=self.num_timesteps, success=f"{np.mean(self.recent):.2f}",
                                 refresh=False)
        if now - self.last_checkpoint >= self.checkpoint_s:
            save_checkpoint(self.model, self.out)
            self.last_checkpoint = now
        return not (self.budget_s and now - self.start >= self.budget_s)

    def _on_training_end(self) -> None:
        self.bar.close()


def train(config: TrainConfig) -> dict:
    """Train (or resume from the newest checkpoint in ``out_dir``), save ``policy.zip``,
    ``policy.safetensors``, a final checkpoint and ``config.json``; return the summary."""
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if config.tensorboard:
        try:
            import tensorboard  # noqa: F401
        except ImportError as error:
            raise ValueError("--tensorboard needs the tensorboard package: "
                             "pip install tensorboard") from error
    torch.set_num_threads(1)
    latest = latest_checkpoint(out)
    resumed = "" if latest is None else f"resumed-{latest.name}"
    env = build_vec_env(config, out / (f"{resumed}.monitor.csv" if resumed else "monitor.csv"))
    model = build_model(config, env)
    if config.overlapped:
        learn_while_stepping(model, env, config)
    done = restore_latest(model, out)
    formats = ["csv"] + (["tensorboard"] if config.tensorboard else [])
    model.set_logger(configure(str(out / resumed), formats))
    start = time.perf_counter()
    callback = BudgetCallback(out, config.steps - done, 60 * config.minutes,
                              60 * config.checkpoint_minutes)
    if done < config.steps:
        model.learn(total_timesteps=config.steps - done, callback=callback,
                    reset_num_timesteps=done == 0)
    seconds = time.perf_counter() - start
    if config.overlapped:
        model.gradient_steps = config.gradient_steps  # policy.zip as SB3 would train it on
    model.save(out / "policy.zip")
    save_file({k: v.contiguous() for k, v in model.policy.state_dict().items()},
              str(out / "policy.safetensors"))
    save_checkpoint(model, out)
    model.logger.close()  # SB3 keeps progress.csv (and TensorBoard files) open otherwise
    env.close()
    stage = {"config": asdict(config), "policy_kwargs": config.policy_kwargs,
             "env": ENVS[config.env],
             "steps": int(model.num_timesteps), "episodes": int(model._episode_num),
             "resumed_at": done, "seconds": seconds,
             "policy": str(out / "policy.zip")}
    summary = {**stage, "stages": _earlier_stages(out, done) + [stage]}
    (out / "config.json").write_text(json.dumps(summary, indent=2))
    return summary


def _earlier_stages(out: Path, resumed_at: int) -> list[dict]:
    """The stages a resumed run's ``config.json`` lists (those that ended by ``resumed_at``)."""
    path = out / "config.json"
    if not resumed_at or not path.is_file():
        return []
    try:
        written = json.loads(path.read_text())
    except json.JSONDecodeError:
        return []
    stages = written.get("stages", [written]) if isinstance(written, dict) else []
    return [s for s in stages if isinstance(s, dict) and s.get("steps", 0) <= resumed_at]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.train",
                                     description=__doc__.split("\n\n")[0])
    add_config_arguments(parser, TrainConfig)
    try:
        config = config_from_args(TrainConfig, parser.parse_args(argv))
    except ValueError as error:
        parser.error(str(error))
    summary = train(config)
    print(f"trained {summary['steps']} steps ({summary['episodes']} episodes) in "
          f"{summary['seconds'] / 60:.1f} min -> "
          f"{summary['policy']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
