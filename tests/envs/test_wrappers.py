import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import envs  # noqa: F401  (registers the ids)
from envs.scene import SceneConfig
from envs.wrappers import INVALID_POSE, PoseEstimationConfig, PoseEstimationWrapper
from ove6d.estimator import EstimatorConfig
from ove6d.objects.library import make_object, split_keys
from ove6d.transforms import matrix_from_quat_wxyz

OBJECTS = [make_object(f, s) for f, s in split_keys("test", 1)[:3]]
SCENE = SceneConfig(objects_min=2, objects_max=3, settle_max_steps=600)


@pytest.fixture(scope="module")
def db_dir(tmp_path_factory):
    return str(tmp_path_factory.mktemp("codebooks"))


def _wrapped(db_dir, env_id="OVE6D/ClutterGrasp-v0", time_limit=True, icp="after",
             min_mask_pixels=30, **config):
    env = gym.make(env_id, objects=OBJECTS, scene_config=SCENE)
    env = env if time_limit else env.unwrapped  # check_env refuses Grasp's 1-step limit
    estimator = EstimatorConfig(icp=icp, min_mask_pixels=min_mask_pixels)
    return PoseEstimationWrapper(env, PoseEstimationConfig(views=600, db_dir=db_dir,
                                                           estimator=estimator, **config))


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_observation_space_holds_the_observation_and_check_env_passes(db_dir):
    # ICP off: Open3D's threaded ICP repeats only to ~1e-9 m, check_env wants equal bits.
    env = _wrapped(db_dir, time_limit=False, icp="off")
    observation, info = env.reset(seed=3)
    assert env.observation_space.contains(observation)
    assert set(observation) == {*env.env.observation_space.spaces, "pose_valid",
                                "pose_age_steps"}
    gym_check_env(env, skip_render_check=True)
    env.close()


def test_estimated_pose_is_close_to_ground_truth_with_gt_masks_and_clean_depth(db_dir):
    env = _wrapped(db_dir)
    correct = 0
    for seed in range(5):
        observation, info = env.reset(seed=seed)
        estimate = info["pose_estimate"]
        assert observation["pose_valid"][0] == 1.0 and estimate["status"] == "ok"
        k = info["target_index"]
        t_gt = info["t_obj2table_m"][k]
        assert np.linalg.norm(observation["target_pose"][:3] - t_gt) < 0.01
        assert estimate["translation_error_m"] < 0.01 and estimate["time_ms"] > 0
        assert not np.allclose(observation["target_pose"][:3], t_gt, atol=1e-6)  # not the truth
        correct += estimate["add_correct"]
    assert correct >= 4  # seed 2 (a jar seen from above) comes out upside down: 172°
    env.close()


def test_predicted_masks_find_the_target_without_the_simulator_ids(db_dir):
    env = _wrapped(db_dir, masks="predicted", estimate_all=True)
    found = 0
    for seed in range(5):
        observation, info = env.reset(seed=seed)
        base = env.unwrapped
        truth = base.scene.render(full_masks=False).mask_visible(base.target)
        mask = env.target_mask
        assert mask.shape == truth.shape and mask.dtype == bool
        if info["pose_estimate"]["valid"]:  # the instance chosen is the target's
            found += 1
            assert (mask & truth).sum() > 0.5 * mask.sum()
            assert info["pose_estimate"]["translation_error_m"] < 0.02
    assert found >= 4
    env.close()


@pytest.mark.parametrize("track", [True, False])
def test_a_re_estimate_on_predicted_masks_tracks_the_last_valid_pose(db_dir, track):
    env = _wrapped(db_dir, env_id="OVE6D/ClutterPick-v0", masks="predicted", when="every_k",
                   every_k_steps=1, track=track)
    for seed in range(5):  # the first seed whose target gets a valid pose at reset
        _, info = env.reset(seed=seed)
        if info["pose_estimate"]["valid"]:
            break
    assert info["pose_estimate"]["valid"] and not info["pose_estimate"]["tracked"]
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    estimate = info["pose_estimate"]
    assert estimate["age_steps"] == 0 and estimate["tracked"] == track  # re-estimated
    if track:  # the instance the last pose explains, the pose estimated there again
        assert estimate["valid"] and estimate["translation_error_m"] < 0.02
    env.close()


def test_ground_truth_source_passes_the_true_pose_through(db_dir):
    env = _wrapped(db_dir, pose_source="ground_truth")
    observation, info = env.reset(seed=1)
    k = info["target_index"]
    np.testing.assert_allclose(observation["target_pose"][:3], info["t_obj2table_m"][k],
                               atol=1e-6)
    R = matrix_from_quat_wxyz(observation["target_pose"][3:].astype(np.float64))
    np.testing.assert_allclose(R, info["R_obj2table"][k], atol=1e-5)
    assert info["pose_estimate"]["translation_error_m"] < 1e-6
    env.close()


def test_failed_estimate_sets_the_validity_flag_and_no_pose(db_dir):
    env = _wrapped(db_dir, min_mask_pixels=10**7)  # every mask is refused as too small
    observation, info = env.reset(seed=0)
    assert observation["pose_valid"][0] == 0.0
    np.testing.assert_array_equal(observation["target_pose"], INVALID_POSE)
    estimate = info["pose_estimate"]
    assert estimate["status"] == "mask_too_small" and not estimate["valid"]
    assert "add_m" not in estimate
    assert env.observation_space.contains(observation)
    env.close()


def test_pose_ages_between_estimates_and_on_demand_re_estimates(db_dir):
    env = _wrapped(db_dir, "OVE6D/ClutterPick-v0", pose_source="ground_truth", when="every_k",
                   every_k_steps=3)
    env.reset(seed=0)
    ages = [env.step(np.zeros(5, np.float32))[0]["pose_age_steps"][0] for _ in range(4)]
    assert ages == [1.0, 2.0, 0.0, 1.0]
    with pytest.raises(ValueError, match="on_demand"):
        env.request_estimate()
    env.close()
    env = _wrapped(db_dir, "OVE6D/ClutterPick-v0", pose_source="ground_truth", when="on_demand")
    env.reset(seed=0)
    assert env.step(np.zeros(5, np.float32))[0]["pose_age_steps"][0] == 1.0
    env.request_estimate()
    assert env.step(np.zeros(5, np.float32))[0]["pose_age_steps"][0] == 0.0
    env.close()


def test_on_change_estimates_again_only_after_the_gripper_touched_an_object(db_dir):
    env = _wrapped(db_dir, "OVE6D/ClutterPick-v0", pose_source="ground_truth", when="on_change",
                   every_k_steps=2)
    env.reset(seed=0)
    base = env.unwrapped
    still = np.zeros(5, np.float32)
    ages = [env.step(still)[0]["pose_age_steps"][0] for _ in range(4)]
    assert ages == [1.0, 2.0, 3.0, 4.0]  # the gripper above the pile touches nothing
    top = base.scene.hull_points(base.target)[:, 2].max()
    x, y = base.scene.object_poses()[1][base.target][:2]
    base.gripper.place(np.array([x, y, top + 0.13]), 0.0)  # the pads 3.5 cm above the target
    down, close = np.array([0, 0, -0.5, 0, -1], np.float32), np.array([0, 0, 0, 0, 1], np.float32)
    ages = [env.step(down)[0]["pose_age_steps"][0] for _ in range(7)]
    assert ages == [5.0 + i for i in range(7)]  # the open fingers pass beside it: no touch
    touched = []
    for _ in range(6):
        age = env.step(close)[0]["pose_age_steps"][0]
        touched.append(base.gripper_touches_objects())
        if age == 0.0:
            break
    assert age == 0.0 and any(touched)  # estimated again once the fingers closed on it
    assert len(touched) <= touched.index(True) + 2  # within every_k_steps of the first touch
    env.close()


def test_estimate_all_reports_every_object(db_dir):
    env = _wrapped(db_dir, estimate_all=True, icp="off")
    _, info = env.reset(seed=0)
    names = set(info["object_names"])
    assert set(info["all_pose_estimates"]) == names
    target = info["all_pose_estimates"][info["target_name"]]
    assert target["status"] == "ok" and len(target["pose"]) == 7
    env.close()


def test_degraded_masks_and_noise_are_seeded(db_dir):
    env = _wrapped(db_dir, masks="severe", depth_noise="kinect", icp="off")
    a = env.reset(seed=5)[0]["target_pose"]
    b = env.reset(seed=5)[0]["target_pose"]
    np.testing.assert_array_equal(a, b)
    env.close()


def test_bad_configuration_and_bad_env_raise(db_dir):
    with pytest.raises(ValueError, match="masks"):
        PoseEstimationConfig(masks="blurry")
    with pytest.raises(ValueError, match="every_k_steps"):
        PoseEstimationConfig(every_k_steps=0)
    with pytest.raises(TypeError, match="clutter env"):
        PoseEstimationWrapper(gym.make("CartPole-v1"), PoseEstimationConfig(db_dir=db_dir))


def test_rgb_frames_outline_the_target_where_it_is(db_dir):
    """The frames RecordVideo records: the target's outline (true and perceived, the same here)
    on the boundary of its unoccluded silhouette, and the status written in the corner."""
    import cv2

    env = PoseEstimationWrapper(gym.make("OVE6D/ClutterPick-v0", objects=OBJECTS,
                                         scene_config=SCENE, render_mode="rgb_array"),
                                PoseEstimationConfig(pose_source="ground_truth"))
    _, info = env.reset(seed=1)
    plain, drawn = env.env.render(), env.render()
    assert drawn.shape == plain.shape and drawn.dtype == np.uint8
    changed = (plain != drawn).any(axis=-1)
    assert changed[:40].any()  # the status line
    full = env.unwrapped.scene.render().masks_full[info["target_index"]].astype(np.uint8)
    boundary = full - cv2.erode(full, np.ones((3, 3), np.uint8))
    far = cv2.distanceTransform((1 - boundary).astype(np.uint8), cv2.DIST_L2, 3) > 4.0
    outline = changed.copy()
    outline[:40] = False
    assert outline.sum() > 20 and not (outline & far).any()  # a 2 px line, anti-aliased
    env.close()
