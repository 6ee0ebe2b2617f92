import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded

import envs  # noqa: F401  (registers the ids)
from envs.grasp_v0 import ClutterGraspEnv
from envs.pick_v0 import ClutterPickEnv
from envs.scene import SceneConfig
from tests.envs.env_checks import check_without_warnings

SMALL = {"pool_per_family": 1,
         "scene_config": SceneConfig(objects_min=2, objects_max=3, settle_max_steps=400)}
IDS = ("OVE6D/ClutterPick-v0", "OVE6D/ClutterGrasp-v0")


@pytest.fixture(scope="module", params=IDS)
def env(request):
    env = gym.make(request.param, **SMALL)
    yield env
    env.close()


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("render_mode", ["rgb_array", "depth_array"])
def test_gymnasium_and_sb3_checkers_pass_on_the_made_env(env_id, render_mode):
    env = gym.make(env_id, render_mode=render_mode, **SMALL)
    check_without_warnings(env)
    env.reset(seed=0)
    image = env.render()
    H, W = env.unwrapped.scene.camera.shape
    assert image.shape == ((H, W, 3) if render_mode == "rgb_array" else (H, W))
    if render_mode == "depth_array":
        assert image.dtype == np.float32 and 0.2 < np.median(image[image > 0]) < 3.0
    env.close()


def test_registered_with_time_limits():
    assert gym.spec("OVE6D/ClutterPick-v0").max_episode_steps == 150
    # one step always terminates Grasp: a limit of 1 would also truncate it there
    assert gym.spec("OVE6D/ClutterGrasp-v0").max_episode_steps is None


def test_render_fps_is_simulated_frames_per_second(env):
    env.reset(seed=0)
    data = env.unwrapped.scene.data
    start = data.time
    env.step(env.action_space.sample())
    fps = env.metadata["render_fps"]
    assert fps * (data.time - start) == pytest.approx(1.0, rel=0.15)


ASYNC_CHECK = """
import sys
import gymnasium as gym
import envs
from envs.scene import SceneConfig
small = dict(pool_per_family=1, scene_config=SceneConfig(objects_min=2, objects_max=3,
                                                         settle_max_steps=400))
if sys.argv[1] == "rendered":  # this process renders before it forks the workers
    env = gym.make("OVE6D/ClutterGrasp-v0", render_mode="depth_array", **small)
    env.reset(seed=5)
    assert env.render().max() > 0
    env.close()
for env_id in ("OVE6D/ClutterPick-v0", "OVE6D/ClutterGrasp-v0"):
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode="async", **small)
    observations, infos = vec.reset(seed=[0, 1])
    assert observations["target_pose"].shape == (2, 7)
    assert infos["R_obj2table"].shape == (2, 3, 3, 3)  # objects_max rows each
    _, rewards, terminated, _, infos = vec.step(vec.action_space.sample())
    assert rewards.shape == (2,) and infos["t_obj2table_m"].shape == (2, 3, 3)
    assert infos["visible_fraction"].shape == (2, 3)
    assert terminated.all() == (env_id == "OVE6D/ClutterGrasp-v0")
    vec.close()
print("ok")
"""


@pytest.mark.parametrize("before", ["fresh", "rendered"])
def test_async_vector_envs_step_both_ids_with_forked_workers(before):
    """In a fresh interpreter, as a training script meets it, and in one that has already
    rendered: its forked workers (the default context) render too, because llvmpipe
    rasterises in the rendering thread (``ove6d.gl``); with Mesa's worker threads they hung."""
    result = subprocess.run([sys.executable, "-c", ASYNC_CHECK, before], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0 and result.stdout.strip().endswith("ok"), result.stderr[-2000:]


def test_headless_gl_is_fork_safe_unless_the_user_chose_threads():
    code = "import ove6d.gl as g, os; g.select_headless_gl(); print(os.environ['LP_NUM_THREADS'])"
    env = {k: v for k, v in os.environ.items() if k not in ("LP_NUM_THREADS", "DISPLAY")}
    env.pop("MUJOCO_GL", None)
    for chosen, expected in ((None, "0"), ("2", "2")):
        run_env = env if chosen is None else {**env, "LP_NUM_THREADS": chosen}
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             env=run_env, timeout=60)
        assert out.stdout.strip() == expected, out.stderr


def test_same_seed_same_episode_other_seed_other_scene(env):
    obs_a, info_a = env.reset(seed=11)
    action = env.action_space.sample()
    step_a = env.step(action)
    obs_b, info_b = env.reset(seed=11)
    step_b = env.step(action)
    for key in obs_a:
        np.testing.assert_array_equal(obs_a[key], obs_b[key])
        np.testing.assert_array_equal(step_a[0][key], step_b[0][key])
    np.testing.assert_array_equal(info_a["t_obj2table_m"], info_b["t_obj2table_m"])
    np.testing.assert_array_equal(step_a[4]["t_obj2table_m"], step_b[4]["t_obj2table_m"])
    _, info_c = env.reset(seed=12)
    assert info_c["object_names"] != info_a["object_names"] or not np.allclose(
        info_c["t_obj2table_m"], info_a["t_obj2table_m"])


def test_info_carries_ground_truth_and_success(env):
    obs, info = env.reset(seed=3)
    n, rows = len(info["object_names"]), SMALL["scene_config"].objects_max
    assert info["object_count"] == n
    assert info["R_obj2table"].shape == (rows, 3, 3) and info["visible_fraction"].shape == (rows,)
    assert not info["R_obj2table"][n:].any()  # zero rows beyond the scene's objects
    assert info["visible_fraction"][info["target_index"]] >= 0.3
    np.testing.assert_allclose(obs["target_pose"][:3], info["t_obj2table_m"][info["target_index"]],
                               atol=1e-6)
    assert info["is_success"] is False and set(info["reward_parts"]) == {"reach", "grasp", "lift",
                                                                         "success"}


def test_invalid_actions_raise(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(7))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full(env.action_space.shape, np.nan))


def test_a_diverging_simulation_is_flagged_restored_and_truncated(env):
    env.reset(seed=5)
    scene = env.unwrapped.scene
    before = scene.data.qpos.copy()
    dof = scene._qvel[scene.active[0]]
    scene.data.qvel[dof : dof + 3] = [0.0, 0.0, 1e9]  # an object shot out of the workspace
    obs, reward, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
    assert truncated and info["diverged"] and info["divergence"]
    assert reward == 0.0
    assert all(np.isfinite(v).all() for v in obs.values())
    np.testing.assert_array_equal(scene.data.qpos, before)  # the state before the step


def test_image_observations_show_the_target():
    env = gym.make("OVE6D/ClutterGrasp-v0", image_observations=True, render_mode="rgb_array",
                   **SMALL)
    obs, _ = env.reset(seed=2)
    assert env.observation_space.contains(obs)
    assert obs["depth"].shape == (240, 320) and (obs["depth"] > 0).mean() > 0.5
    assert (obs["segmentation"] == obs["target_label"][0]).sum() > 50
    assert env.render().shape == (240, 320, 3)
    env.close()


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="reward_type"):
        gym.make("OVE6D/ClutterGrasp-v0", reward_type="shaped", **SMALL)
    with pytest.raises(ValueError, match="objects must be a split"):
        gym.make("OVE6D/ClutterGrasp-v0", objects="kitchen")


@pytest.mark.parametrize("env_class", [ClutterPickEnv, ClutterGraspEnv])
def test_stepping_a_raw_env_before_reset_asks_for_reset(env_class):
    env = env_class(**SMALL)  # not through gym.make: no OrderEnforcing wrapper
    with pytest.raises(ResetNeeded, match=r"call reset\(\) first"):
        env.step(env.action_space.sample())
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()


def test_stepping_after_a_reset_that_raised_asks_for_reset_again():
    env = ClutterPickEnv(**SMALL)
    env.reset(seed=0)
    env._graspable = lambda k: False  # no scene can offer a target
    with pytest.raises(RuntimeError, match="target_min_visible"):
        env.reset(seed=1)
    with pytest.raises(ResetNeeded):
        env.step(env.action_space.sample())
    env.close()


@pytest.mark.parametrize("render_mode", [3, "Human", "rgb", ["rgb_array"],
                                         np.array(["rgb_array", "depth_array"])])
def test_unknown_render_modes_raise_naming_the_allowed_ones(render_mode):
    with pytest.raises(ValueError, match=r"render_mode must be None or one of "
                                         r"\['human', 'rgb_array', 'depth_array'\]"):
        ClutterGraspEnv(render_mode=render_mode, **SMALL)


@pytest.mark.filterwarnings("ignore:.*not in the possible render_modes")
def test_an_unknown_render_mode_raises_through_gym_make_too():
    with pytest.raises(ValueError, match="render_mode must be None or one of"):
        gym.make("OVE6D/ClutterPick-v0", render_mode="rgb", **SMALL)


BAD_ARGUMENTS = [
    ("target_min_visible", 2.0, ValueError), ("target_min_visible", 1.01, ValueError),
    ("target_min_visible", 0.0, ValueError), ("target_min_visible", -0.3, ValueError),
    ("target_min_visible", float("nan"), ValueError), ("target_min_visible", "0.3", TypeError),
    ("target_min_visible", None, TypeError), ("target_min_visible", True, TypeError),
    ("pool_per_family", 0, ValueError), ("pool_per_family", -2, ValueError),
    ("pool_per_family", 1.5, TypeError), ("pool_per_family", float("nan"), TypeError),
    ("reward_type", np.array(["dense"]), ValueError), ("clutter", "heavy", ValueError),
    ("scene_config", {"objects_max": 3}, TypeError), ("camera", (320, 240), TypeError),
    ("image_observations", "no", TypeError),
]


@pytest.mark.parametrize("name, value, error", BAD_ARGUMENTS)
def test_bad_constructor_arguments_raise_at_once_naming_the_argument(name, value, error,
                                                                     monkeypatch):
    def too_late(*args, **kwargs):
        pytest.fail("the pool or scene was built before the arguments were checked")

    monkeypatch.setattr("envs.clutter_env.object_pool", too_late)
    monkeypatch.setattr("envs.clutter_env.ClutterScene", too_late)
    with pytest.raises(error, match=name):
        ClutterPickEnv(**{**SMALL, name: value})
