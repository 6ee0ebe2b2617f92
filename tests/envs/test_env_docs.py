"""The environments' documentation pages are their class docstrings (docs/environments/):
their action and observation tables must say what the spaces are."""

import re

import gymnasium as gym
import pytest

import envs  # noqa: F401  (registers the ids)
from envs.grasp_v0 import ClutterGraspEnv
from envs.pick_v0 import ClutterPickEnv


def section(docstring: str, title: str) -> str:
    """The text of the docstring's ``## title`` section."""
    match = re.search(rf"## {title}\n(.*?)(?=\n\s*## |\Z)", docstring, flags=re.S)
    assert match, f"no '## {title}' section"
    return match.group(1)


def documented_action_size(docstring: str) -> int:
    """Action entries covered by the Action Space table's index column ('0-2', '3', ...)."""
    size = 0
    for first, last in re.findall(r"^\s*\| (\d+)(?:-(\d+))? \|", section(docstring, "Action Space"),
                                  flags=re.M):
        size += (int(last) - int(first) + 1) if last else 1
    return size


def documented_observations(docstring: str) -> dict[str, str]:
    """Key -> shape column of the Observation Space table."""
    rows = re.findall(r"^\s*\| ``(\w+)`` \| (\([^|]*\)) \|", section(docstring, "Observation Space"),
                      flags=re.M)
    return dict(rows)


def make(env_id: str) -> gym.Env:
    return gym.make(env_id, image_observations=True).unwrapped


@pytest.mark.parametrize(("env_id", "env_class"), [("OVE6D/ClutterPick-v0", ClutterPickEnv),
                                                   ("OVE6D/ClutterGrasp-v0", ClutterGraspEnv)])
def test_the_action_table_covers_the_action_space(env_id, env_class):
    env = make(env_id)
    try:
        documented = documented_action_size(env_class.__doc__)
        assert f"({env.action_space.shape[0]},)" in section(env_class.__doc__, "Action Space")
        assert documented == env.action_space.shape[0]
    finally:
        env.close()


def test_the_observation_table_lists_every_key_with_its_shape():
    env = make("OVE6D/ClutterPick-v0")
    try:
        documented = documented_observations(ClutterPickEnv.__doc__)
        assert set(documented) == set(env.observation_space.spaces)
        for key, space in env.observation_space.spaces.items():
            if documented[key] == "(H, W)":
                assert len(space.shape) == 2, key
            else:
                assert documented[key] == str(space.shape), key
    finally:
        env.close()


def test_the_grasp_env_documents_the_pick_envs_observations():
    pick, grasp = make("OVE6D/ClutterPick-v0"), make("OVE6D/ClutterGrasp-v0")
    try:
        observations = section(ClutterGraspEnv.__doc__, "Observation Space")
        assert set(grasp.observation_space.spaces) == set(pick.observation_space.spaces)
        for key in grasp.observation_space.spaces:
            assert f"``{key}``" in observations, key
    finally:
        pick.close()
        grasp.close()
