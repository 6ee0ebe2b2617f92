import numpy as np
import pytest

from envs.scene import ClutterScene, SceneConfig
from ove6d.camera import Camera
from ove6d.objects.library import make_object, split_keys
from ove6d.render import MeshRenderer

CAMERA = Camera.from_K(Camera.linemod().K * [[0.5], [0.5], [1]], 320, 240)


@pytest.fixture(scope="module")
def scene():
    pool = [make_object(f, s) for f, s in split_keys("test", 1)[:6]]
    scene = ClutterScene(pool, SceneConfig(objects_min=4, objects_max=5), CAMERA)
    yield scene
    scene.close()


def test_reset_settles_objects_on_the_table(scene):
    steps = scene.reset(np.random.default_rng(0))
    assert 0 < steps <= 4 * scene.config.settle_max_steps
    assert 4 <= len(scene.active) <= 5
    linear, angular = scene.max_speeds()
    assert linear < 0.02 and angular < 0.5
    _, t = scene.object_poses()
    assert (t[:, 2] > 0).all() and (np.abs(t[:, :2]) < 0.4).all()
    assert scene.diverged() is None


def test_frames_match_rendering_the_meshes_at_the_ground_truth_poses(scene):
    scene.reset(np.random.default_rng(1))
    frame = scene.render(rgb=True)
    n = len(scene.active)
    assert frame.R_obj2cam.shape == (n, 3, 3) and frame.masks_full.shape == (n, *CAMERA.shape)
    with MeshRenderer([o.mesh for o in scene.objects], CAMERA.width, CAMERA.height) as renderer:
        reference = renderer.render(CAMERA, frame.R_obj2cam, frame.t_obj2cam_m)
    on_objects = frame.labels > 0
    assert on_objects.sum() > 500
    # Same pixels, same instance ids, same depth: the GT poses are what MuJoCo simulated.
    agree = (frame.labels == reference.labels)[on_objects].mean()
    assert agree > 0.99
    np.testing.assert_allclose(frame.depth_m[on_objects], reference.depth_m[on_objects], atol=1e-5)
    assert frame.rgb.shape == (*CAMERA.shape, 3) and frame.rgb.dtype == np.uint8
    for k in range(n):
        visible = frame.mask_visible(k)
        assert not (visible & ~frame.masks_full[k]).any()  # visible ⊆ unoccluded
        expected = visible.sum() / max(frame.masks_full[k].sum(), 1)
        assert frame.visible_fraction[k] == pytest.approx(expected)
    assert (frame.depth_m[~on_objects] > 0).any()  # the table is in the depth, not the labels


def test_same_seed_same_scene_other_seed_other_scene(scene):
    scene.reset(np.random.default_rng(7))
    names, (R, t) = [o.name for o in scene.objects], scene.object_poses()
    depth = scene.render(full_masks=False).depth_m
    scene.reset(np.random.default_rng(8))
    other = scene.object_poses()[1]
    scene.reset(np.random.default_rng(7))
    assert [o.name for o in scene.objects] == names
    np.testing.assert_array_equal(scene.object_poses()[0], R)
    np.testing.assert_array_equal(scene.object_poses()[1], t)
    np.testing.assert_array_equal(scene.render(full_masks=False).depth_m, depth)
    assert other.shape != t.shape or not np.allclose(other, t)


def test_camera_samples_stay_in_range_and_look_at_the_table(scene):
    rng = np.random.default_rng(3)
    for _ in range(20):
        R, eye = scene.sample_camera(rng)
        assert 0.5 <= np.linalg.norm(eye) <= 1.2
        elevation = np.rad2deg(np.arcsin(eye[2] / np.linalg.norm(eye)))
        assert 35 <= elevation <= 80
        np.testing.assert_allclose(R[:, 2], -eye / np.linalg.norm(eye), atol=1e-9)  # optical axis


def test_bad_configs_raise():
    with pytest.raises(ValueError, match="objects_min"):
        SceneConfig(objects_min=5, objects_max=3)
    with pytest.raises(ValueError, match="pool has"):
        ClutterScene([make_object("box", 9)], SceneConfig(objects_min=1, objects_max=3))


@pytest.mark.parametrize("name, value", [
    ("drop_spread_m", -0.1), ("drop_height_m", -0.2), ("settle_max_steps", -1),
    ("settle_speed_m_s", 0.0), ("settle_speed_m_s", -1.0), ("workspace_half_m", 0.3),
    ("tote_height_m", float("nan")), ("drop_spread_m", float("nan")),
    ("workspace_half_m", float("nan")), ("settle_speed_m_s", float("nan"))])
def test_out_of_range_or_nan_scene_configs_raise_naming_the_field(name, value):
    with pytest.raises(ValueError, match=name):
        SceneConfig(**{name: value})


def test_an_object_cut_by_the_border_counts_its_whole_silhouette():
    """The same settled scene through two cameras that differ only in cx: in the second the
    object's image is shifted so that it straddles the left border (BOP's px_count_all and
    bbox_obj include the part outside the image)."""
    pool = [make_object(f, s) for f, s in split_keys("test", 1)[:3]]
    frames = []
    for shift_px in (0, None):
        camera = CAMERA
        if shift_px is None:
            k = int(np.argmax(frames[0].visible_fraction))
            shift_px = round(camera.project(frames[0].t_obj2cam_m[k : k + 1])[0, 0])
            camera = Camera(CAMERA.width, CAMERA.height, CAMERA.fx, CAMERA.fy,
                            CAMERA.cx - shift_px, CAMERA.cy)
        scene = ClutterScene(pool, SceneConfig(objects_min=2, objects_max=2), camera)
        try:
            scene.reset(np.random.default_rng(5))
            frames.append(scene.render())
        finally:
            scene.close()
    whole, cut = frames
    assert 0 < cut.masks_full[k].sum() < 0.75 * whole.masks_full[k].sum()
    assert abs(int(cut.px_count_all[k]) - int(whole.px_count_all[k])) <= 0.01 * whole.px_count_all[k]
    assert whole.px_count_all[k] == whole.masks_full[k].sum()
    x, y, w, h = cut.bbox_obj[k]
    assert x < 0 and abs(x - (whole.bbox_obj[k][0] - shift_px)) <= 1
    assert abs(w - whole.bbox_obj[k][2]) <= 1 and abs(h - whole.bbox_obj[k][3]) <= 1
    assert cut.visible_fraction[k] <= cut.masks_full[k].sum() / cut.px_count_all[k] + 1e-9


@pytest.mark.parametrize("name, scenes", [("dense", 3), ("bin", 2)])
def test_occluding_presets_fill_every_visibility_bin_without_interpenetration(name, scenes):
    from envs.scene import clutter_config
    from ove6d.objects.library import per_family_for

    config = clutter_config(name)
    pool = [make_object(f, s) for f, s in split_keys("test", per_family_for("test",
                                                                            config.objects_max))]
    scene = ClutterScene(pool, config, Camera.linemod())
    fractions = []
    try:
        for s in range(scenes):
            scene.reset(np.random.default_rng([0, s]))
            assert len(scene.active) >= config.objects_min - 3  # few fell out and were dropped
            assert min(scene.data.contact.dist, default=0.0) > -0.005  # resting, not inside
            if config.tote_half_m:
                _, t = scene.object_poses()
                assert (np.abs(t[:, :2]) <= config.tote_half_m).all()
            fraction = scene.render().visible_fraction
            fractions += list(fraction[fraction >= 0.1])
    finally:
        scene.close()
    counts = np.histogram(fractions, [0.1, 0.3, 0.5, 0.7, 0.9, 1.01])[0]
    assert len(fractions) >= 25 and counts.min() >= 0.05 * len(fractions), counts


def test_the_gripper_mask_is_where_the_gripper_hides_the_scene(scene):
    import mujoco

    scene.reset(np.random.default_rng(3))
    scene.gripper.place(np.array([0.0, 0.0, 0.25]), 0.3)  # over the table, in view
    mujoco.mj_forward(scene.model, scene.data)
    seen = scene.render(full_masks=False)
    scene.gripper.place(np.array([0.0, 3.0, 2.0]), 0.0)  # far behind the camera's view
    mujoco.mj_forward(scene.model, scene.data)
    gone = scene.render(full_masks=False)
    changed = np.abs(seen.depth_m - gone.depth_m) > 1e-4
    assert seen.gripper_mask.sum() > 500 and not gone.gripper_mask.any()
    overlap = (changed & seen.gripper_mask).sum() / (changed | seen.gripper_mask).sum()
    assert overlap > 0.97  # the depth changes exactly where the gripper was seen
    assert not (seen.labels[seen.gripper_mask] > 0).any()  # never an object's pixel
