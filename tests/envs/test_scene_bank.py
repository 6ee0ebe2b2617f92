import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the ids)
from envs import scene_bank
from envs.scene import ClutterScene, SceneConfig
from envs.scene_bank import SceneBank, bank_key
from ove6d.camera import Camera
from ove6d.objects.library import make_object, split_keys

CAMERA = Camera.from_K(Camera.linemod().K * [[0.5], [0.5], [1]], 320, 240)
CONFIG = SceneConfig(objects_min=4, objects_max=5)


@pytest.fixture(scope="module")
def pool():
    return [make_object(f, s) for f, s in split_keys("test", 1)[:6]]


@pytest.fixture(scope="module")
def scene(pool):
    scene = ClutterScene(pool, CONFIG, CAMERA)
    yield scene
    scene.close()


def test_an_entry_is_the_scene_reset_settles_from_its_seed_and_restores_exactly(scene, tmp_path):
    bank = SceneBank(scene, size=3, seed=5, root=tmp_path)
    settled = bank.get(1)
    assert bank.path(1).exists() and bank.stored() == 1
    scene.reset(np.random.default_rng([5, 1]))
    np.testing.assert_array_equal(scene.settled_state().qpos, settled.qpos)
    camera = scene.sample_camera(np.random.default_rng(0))
    scene.place_camera(*camera)
    fresh = scene.render()
    scene.reset(np.random.default_rng(99))  # something else in between
    assert scene.restore(SceneBank(scene, size=3, seed=5, root=tmp_path).get(1)) \
        == settled.settle_steps
    scene.place_camera(*camera)
    restored = scene.render()
    assert [o.name for o in scene.objects] == [scene.pool[i].name for i in settled.active]
    np.testing.assert_array_equal(restored.depth_m, fresh.depth_m)
    np.testing.assert_array_equal(restored.labels, fresh.labels)
    np.testing.assert_array_equal(restored.visible_fraction, fresh.visible_fraction)
    assert scene.max_speeds()[0] < scene.config.settle_speed_m_s


def test_damaged_or_foreign_entries_are_settled_again(scene, tmp_path):
    bank = SceneBank(scene, size=2, root=tmp_path)
    expected = bank.get(0).qpos
    for damage in (b"not a zip", b""):
        bank.path(0).write_bytes(damage)
        assert bank.stored() == 0
        reader = SceneBank(scene, size=2, root=tmp_path)  # nothing read yet
        np.testing.assert_array_equal(reader.get(0).qpos, expected)
        assert bank.stored() == 1
    np.savez(bank.path(0), active=np.array([0, 1]), qpos=np.zeros(3), qvel=np.zeros(3),
             settle_steps=np.int64(1))  # another model's shapes
    assert bank.stored() == 0
    np.testing.assert_array_equal(SceneBank(scene, size=2, root=tmp_path).get(0).qpos, expected)
    assert bank.fill() == 1 and bank.fill() == 0 and bank.stored() == 2


def test_entries_read_once_are_kept_in_bounded_memory(scene, tmp_path, monkeypatch):
    state_bytes = 8 * (scene.model.nq + scene.model.nv)
    # two entries fit (4-5 objects: 32-40 bytes of indices each), three do not
    monkeypatch.setattr(scene_bank, "MEMORY_BYTES", 2 * (state_bytes + 40))
    bank = SceneBank(scene, size=3, root=tmp_path)
    assert bank.fill() == 3
    first = bank.get(0)
    bank.path(0).unlink()  # a kept entry needs no file
    assert bank.get(0) is first and not first.qpos.flags.writeable
    bank.get(1)
    bank.get(2)  # the oldest kept entry (0) is dropped
    assert len(bank._memory) == 2
    assert bank._memory_bytes == sum(e.qpos.nbytes + e.qvel.nbytes + e.active.nbytes
                                     for e in bank._memory.values()) <= scene_bank.MEMORY_BYTES
    np.testing.assert_array_equal(bank.get(0).qpos, first.qpos)  # settled again
    assert bank.path(0).exists()


def test_the_key_follows_what_settling_depends_on(pool, scene):
    other_config = ClutterScene(pool, SceneConfig(objects_min=4, objects_max=5,
                                                  drop_height_m=0.3), CAMERA)
    other_pool = ClutterScene(pool[::-1], CONFIG, CAMERA)
    same = ClutterScene(pool, CONFIG, CAMERA)
    try:
        assert bank_key(same) == bank_key(scene)
        assert len({bank_key(scene), bank_key(other_config), bank_key(other_pool)}) == 3
    finally:
        for s in (other_config, other_pool, same):
            s.close()


def test_bad_bank_arguments_raise(scene, tmp_path):
    with pytest.raises(ValueError, match="size"):
        SceneBank(scene, size=0, root=tmp_path)
    with pytest.raises(TypeError, match="size"):
        SceneBank(scene, size=2.5, root=tmp_path)
    with pytest.raises(ValueError, match="seed"):
        SceneBank(scene, size=2, seed=-1, root=tmp_path)
    with pytest.raises(ValueError, match="index"):
        SceneBank(scene, size=2, root=tmp_path).get(2)
    with pytest.raises(TypeError, match="scene bank size"):
        gym.make("OVE6D/ClutterPick-v0", scene_bank=True)
    with pytest.raises(ValueError, match="scene bank size"):
        gym.make("OVE6D/ClutterPick-v0", scene_bank=-3)


def test_bank_resets_are_reproducible_warm_or_cold(tmp_path, monkeypatch):
    monkeypatch.setenv("OVE6D_CACHE", str(tmp_path / "cache"))
    kwargs = dict(scene_config=CONFIG, pool_per_family=1, scene_bank=4)
    cold = gym.make("OVE6D/ClutterPick-v0", **kwargs)
    first, info = cold.reset(seed=3)
    cold.action_space.seed(0)
    actions = [cold.action_space.sample() for _ in range(5)]
    after = [cold.step(a)[0] for a in actions]
    assert cold.unwrapped.bank.stored() >= 1
    for _ in range(3):
        cold.reset()  # other scenes in between
    warm = gym.make("OVE6D/ClutterPick-v0", **kwargs)
    for env in (cold, warm):
        obs, other = env.reset(seed=3)
        assert other["target_name"] == info["target_name"]
        np.testing.assert_array_equal(other["visible_fraction"], info["visible_fraction"])
        for key in first:
            np.testing.assert_array_equal(obs[key], first[key])
        for action, expected in zip(actions, after):
            np.testing.assert_array_equal(env.step(action)[0]["gripper"], expected["gripper"])
    cold.close()
    warm.close()


def test_settled_objects_sleep_and_the_gripper_wakes_what_it_touches(scene):
    import mujoco

    scene.reset(np.random.default_rng(2))
    data = scene.data
    assert (data.tree_asleep >= 0).sum() == 0  # settling runs awake
    mujoco.mj_step(scene.model, data, nstep=25)
    asleep = data.tree_asleep >= 0
    assert asleep.sum() >= len(scene.active)  # then the pile (and the parked objects) sleep
    R, t = scene.object_poses()
    top = int(np.argmax(t[:, 2]))
    body = scene.model.body(f"object{scene.active[top]}").id
    tree = scene.model.body_treeid[body]
    assert data.tree_asleep[tree] >= 0
    above = t[top] + np.array([0.0, 0.0, 0.2])
    scene.gripper.place(above, 0.0)
    scene.gripper.move(t[top] - np.array([0.0, 0.0, 0.05]), 0.0, speed_m_s=0.5)
    assert data.tree_asleep[tree] < 0  # pushed by the fingers: awake, moving


def test_the_fill_command_settles_then_finds_the_bank_full(tmp_path, monkeypatch, capsys):
    from envs.scene_bank import main

    monkeypatch.setenv("OVE6D_CACHE", str(tmp_path / "cache"))
    assert main(["--size", "2", "--objects", "test"]) == 0
    assert "(2 settled now, 0 already stored)" in capsys.readouterr().out
    assert main(["--size", "3", "--objects", "test"]) == 0
    assert "(1 settled now, 2 already stored)" in capsys.readouterr().out
    with pytest.raises(SystemExit) as info:
        main(["--size", "0"])
    assert info.value.code == 2


def test_settling_is_the_same_with_sleeping_enabled_or_not(pool, scene):
    import mujoco

    awake = ClutterScene(pool, CONFIG, CAMERA)
    awake.model.opt.enableflags &= ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    try:
        for seed in (0, 1):
            assert scene.reset(np.random.default_rng(seed)) == \
                awake.reset(np.random.default_rng(seed))
            np.testing.assert_array_equal(scene.data.qpos, awake.data.qpos)
    finally:
        awake.close()
