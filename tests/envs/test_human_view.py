"""``render_mode="human"``: a real window on a virtual display (Xvfb), read back and checked."""

import os
import shutil
import subprocess
import sys

import gymnasium as gym
import pytest

import envs  # noqa: F401  (registers the ids)

WINDOW_CHECK = """
import sys
import gymnasium as gym
import numpy as np
import envs
from envs.scene import SceneConfig
env = gym.make("OVE6D/ClutterPick-v0", render_mode="human", pool_per_family=1,
               scene_config=SceneConfig(objects_min=3, objects_max=4, settle_max_steps=400))
env.reset(seed=0)
window = env.unwrapped._window
first = window.read_pixels()
for _ in range(15):
    env.step(np.array([0.0, 0.0, -1.0, 0.0, 0.0], dtype=np.float32))  # the gripper goes down
last = window.read_pixels()
assert first.shape == (720, 960, 3) and first.std() > 20, first.std()  # a scene, not a blank
assert np.abs(last.astype(int) - first).max() > 50  # redrawn at every step
np.save(sys.argv[1], last)
env.close()
env.close()
print("ok")
"""


@pytest.mark.skipif(shutil.which("Xvfb") is None, reason="needs Xvfb (apt-get install xvfb)")
def test_the_human_window_shows_the_scene_and_follows_the_steps(tmp_path):
    read, write = os.pipe()
    server = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", "1280x1024x24"],
                              pass_fds=(write,), stderr=subprocess.DEVNULL)
    try:
        os.close(write)
        display = os.read(read, 16).decode().strip()
        env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "LP_NUM_THREADS")}
        result = subprocess.run([sys.executable, "-c", WINDOW_CHECK, str(tmp_path / "last.npy")],
                                env={**env, "DISPLAY": f":{display}"}, capture_output=True,
                                text=True, timeout=300)
        assert result.returncode == 0 and result.stdout.strip().endswith("ok"), \
            result.stderr[-2000:]
    finally:
        server.terminate()
        server.wait(timeout=30)


def test_without_a_window_system_human_mode_says_what_it_needs():
    # This test process renders headless (MUJOCO_GL=egl, set before mujoco was imported).
    with pytest.raises(RuntimeError, match="DISPLAY"):
        gym.make("OVE6D/ClutterPick-v0", render_mode="human")
