import numpy as np
import trimesh

from agents.grasping import obstacle_points, plan_top_down_grasp
from envs.gripper import MAX_OPENING_M
from ove6d.transforms import axis_angle_matrix

BOX = trimesh.creation.box(extents=[0.16, 0.05, 0.08])  # narrow along y


def _upright(yaw=0.0, xy=(0.1, -0.05)):
    return axis_angle_matrix(np.array([0.0, 0.0, 1.0]), yaw), np.array([*xy, 0.04])


def test_grasps_a_box_across_its_narrow_side_at_its_centre():
    R, t = _upright(yaw=0.4)
    grasp = plan_top_down_grasp(BOX, R, t)
    assert abs(grasp.width_m - 0.05) < 2e-3  # 1° direction steps
    np.testing.assert_allclose(grasp.position_m[:2], t[:2], atol=1e-3)
    assert abs(grasp.position_m[2] - 0.05) < 1e-6  # 3 cm below the top
    # The fingers close along the wrist's y axis, which must be the box's (rotated) y axis.
    closing = np.array([-np.sin(grasp.yaw_rad), np.cos(grasp.yaw_rad)])
    assert abs(abs(closing @ R[:2, 1]) - 1) < 1e-3


def test_flat_objects_keep_the_pads_above_the_table():
    flat = trimesh.creation.box(extents=[0.1, 0.06, 0.02])
    grasp = plan_top_down_grasp(flat, np.eye(3), np.array([0.0, 0.0, 0.01]))
    assert grasp.position_m[2] - 0.04 >= 0.003


def test_too_wide_objects_are_not_grasped():
    wide = trimesh.creation.box(extents=[0.2, 0.2, 0.05])
    assert plan_top_down_grasp(wide, np.eye(3), np.array([0.0, 0.0, 0.025])) is None
    assert MAX_OPENING_M < 0.2


def test_an_obstacle_beside_the_narrow_grasp_turns_the_grasp():
    cube = trimesh.creation.box(extents=[0.06, 0.05, 0.08])  # two nearly equal sides
    R, t = _upright(xy=(0.0, 0.0))
    free = plan_top_down_grasp(cube, R, t)
    assert abs(free.width_m - 0.05) < 1e-3  # across y when nothing is in the way
    wall = trimesh.creation.box(extents=[0.1, 0.02, 0.12])
    wall.apply_translation([0.0, 0.075, 0.06])  # where a finger would go down
    obstacles = obstacle_points([wall], np.eye(3)[None], np.zeros((1, 3)))
    blocked = plan_top_down_grasp(cube, R, t, obstacles)
    assert blocked.collisions == 0 and abs(blocked.width_m - 0.06) < 2e-3  # across x instead
