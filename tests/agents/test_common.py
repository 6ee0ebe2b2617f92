import pytest

from agents.common import make_env
from envs.scene import capped_clutter_config, clutter_config


def test_objects_max_zero_keeps_the_presets_counts_as_in_training():
    env = make_env("OVE6D/ClutterPick-v0", "gt", views=100, objects_max=0, clutter="dense")
    assert env.unwrapped.scene.config == clutter_config("dense")
    env.close()
    env = make_env("OVE6D/ClutterPick-v0", "gt", views=100, objects_max=4, clutter="dense")
    assert env.unwrapped.scene.config == capped_clutter_config("dense", 4)
    assert env.unwrapped.scene.config.objects_max == 4
    env.close()
    with pytest.raises(ValueError, match="objects_max must be >= 0, got -1"):
        make_env("OVE6D/ClutterPick-v0", "gt", views=100, objects_max=-1)
