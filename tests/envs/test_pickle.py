"""Every registered env and every wrapper survives ``pickle`` and ``copy.deepcopy`` mid-episode
and continues as the original (vector and distributed training copy envs): a deep copy
bit-exactly, a pickled one within MuJoCo's restored-state tolerance (``PhysicsSnapshot``)."""

import copy
import dataclasses
import io
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence

import envs  # noqa: F401  (registers the ids)
from envs.goal_wrapper import GoalPickWrapper
from envs.scene import SceneConfig
from envs.wrappers import PoseEstimationConfig, PoseEstimationWrapper
from ove6d.estimator import EstimatorConfig
from ove6d.objects.library import make_object, split_keys

OBJECTS = [make_object(f, s) for f, s in split_keys("test", 1)[:3]]
SMALL = {"objects": OBJECTS,
         "scene_config": SceneConfig(objects_min=2, objects_max=3, settle_max_steps=400)}


_UNPICKLED_PACKAGES = {"envs", "ove6d", "agents", "gymnasium", "numpy", "mujoco", "torch",
                       "trimesh", "collections", "copyreg", "functools", "_codecs"}
_UNPICKLED_BUILTINS = {"set", "frozenset", "slice", "range", "complex", "bytearray", "object",
                       "getattr"}  # bound methods (e.g. a bit generator's) pickle through it


class _OwnClassesUnpickler(pickle.Unpickler):
    """Rebuilds only classes of the packages an env is made of: no ``eval``, ``exec``, ``os``
    or ``subprocess`` a crafted stream could name (``getattr`` stays, for bound methods, so this
    narrows what the bytes could do rather than sandboxing them; they are this test's own)."""

    def find_class(self, module: str, name: str):
        package = module.split(".")[0]
        if package in _UNPICKLED_PACKAGES or (module == "builtins"
                                              and name in _UNPICKLED_BUILTINS):
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"{module}.{name} is not allowed here")


def _pickled_copy(env: gym.Env) -> gym.Env:
    """``env`` through pickle and back, in memory (pickle support is what is tested here; the
    project's files load with safetensors, JSON and ``allow_pickle=False``), read back by an
    unpickler that rebuilds only the classes an env is made of."""
    return _OwnClassesUnpickler(io.BytesIO(pickle.dumps(env))).load()


def _untimed(data):
    """``data`` without its ``time_ms`` entries (an estimate's timing is not its state)."""
    if isinstance(data, dict):
        return {k: _untimed(v) for k, v in data.items() if k != "time_ms"}
    if isinstance(data, tuple):
        return tuple(_untimed(v) for v in data)
    return data


def _steps(env: gym.Env, actions: list[np.ndarray]) -> list[tuple]:
    """The transitions of ``actions`` (timings left out), the episode's end stopping them."""
    out = []
    for action in actions:
        out.append(_untimed(env.step(action)))
        if out[-1][2] or out[-1][3]:
            break
    return out


def _same(a, b, atol: float = 0.0) -> bool:
    """``a`` and ``b`` equal (containers and dataclasses item by item, floats within
    ``atol``; 0: bit for bit)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(
            _same(a[k], b[k], atol) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(
            _same(x, y, atol) for x, y in zip(a, b))
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and _same(vars(a), vars(b), atol)
    if isinstance(a, (float, np.floating, np.ndarray)) and np.asarray(a).dtype.kind == "f":
        return np.shape(a) == np.shape(b) and (np.array_equal(a, b) if atol == 0 else
                                               np.allclose(a, b, rtol=0.0, atol=atol))
    return data_equivalence(a, b, exact=True)


def check_copies_continue(env: gym.Env, seed: int, before: int = 3, after: int = 5) -> None:
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(before + after)]
    _steps(env, actions[:before]) if before else None
    copies = {"pickle": _pickled_copy(env), "deepcopy": copy.deepcopy(env)}
    expected = _steps(env, actions[before:])
    for how, other in copies.items():
        steps = _steps(other, actions[before:])
        assert _same(steps, expected, atol=0.0 if how == "deepcopy" else 1e-5), how
        assert _same(_untimed(other.reset(seed=seed + 1)), _untimed(env.reset(seed=seed + 1))), \
            how  # a new episode: the same bits again  # a new episode: the same bits again
        other.close()
    env.close()


@pytest.mark.parametrize("env_id", ["OVE6D/ClutterPick-v0", "OVE6D/ClutterPickGoal-v0"])
def test_made_pick_envs_continue_identically_after_pickle_and_deepcopy(env_id):
    check_copies_continue(gym.make(env_id, **SMALL), seed=0)


def test_a_grasp_copy_made_after_reset_steps_and_renders_as_the_original():
    env = gym.make("OVE6D/ClutterGrasp-v0", render_mode="depth_array", **SMALL)
    env.reset(seed=2)
    twin = _pickled_copy(env)
    np.testing.assert_array_equal(twin.render(), env.render())  # its own GL context
    action = env.action_space.sample()
    assert data_equivalence(twin.step(action), env.step(action), exact=True)
    twin.close()
    env.close()


def test_the_wrappers_continue_identically_after_pickle_and_deepcopy():
    truth = PoseEstimationConfig(pose_source="ground_truth", when="every_k", every_k_steps=2)
    env = GoalPickWrapper(PoseEstimationWrapper(gym.make("OVE6D/ClutterPick-v0", **SMALL), truth))
    check_copies_continue(env, seed=4)


def test_a_copy_of_the_estimating_wrapper_builds_its_estimator_and_estimates_alike(tmp_path):
    config = PoseEstimationConfig(views=600, db_dir=str(tmp_path), when="every_k",
                                  every_k_steps=2, estimator=EstimatorConfig(icp="off"))
    env = PoseEstimationWrapper(gym.make("OVE6D/ClutterPick-v0", **SMALL), config)
    check_copies_continue(env, seed=1, before=1, after=4)

