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


def _walls(*centres_xy, extents=(0.03, 0.03, 0.12)):
    """Surface points of upright posts standing at ``centres_xy`` (table frame)."""
    posts = [trimesh.creation.box(extents=extents) for _ in centres_xy]
    t = np.array([[x, y, extents[2] / 2] for x, y in centres_xy])
    return obstacle_points(posts, np.repeat(np.eye(3)[None], len(posts), axis=0), t)


def test_the_pads_slide_along_a_long_object_to_where_its_neighbours_leave_room():
    R, t = _upright(xy=(0.0, 0.0))  # BOX: 16 cm along x, 5 cm across y
    posts = _walls((0.0, 0.06), (0.0, -0.06))  # beside its middle, in the fingers' way
    central = plan_top_down_grasp(BOX, R, t, posts)
    assert central.collisions > 0
    slid = plan_top_down_grasp(BOX, R, t, posts, slide_step_m=0.01)
    assert slid.collisions == 0 and abs(slid.width_m - 0.05) < 2e-3  # still across y
    assert 0.02 <= abs(slid.position_m[0]) <= 0.05 + 1e-9  # moved along x, pads on the box
    assert abs(slid.position_m[1]) < 1e-3
    free = plan_top_down_grasp(BOX, R, t, slide_step_m=0.01)  # nothing in the way: the middle
    np.testing.assert_allclose(free.position_m[:2], t[:2], atol=1e-3)


def test_a_short_object_is_not_grasped_past_its_ends():
    cube = trimesh.creation.box(extents=[0.03, 0.05, 0.08])  # pads (2.4 cm) barely fit along x
    R, t = _upright(xy=(0.0, 0.0))
    posts = _walls((0.0, 0.075), (0.0, -0.075), (0.075, 0.0), (-0.075, 0.0))
    grasp = plan_top_down_grasp(cube, R, t, posts, slide_step_m=0.01)
    assert abs(grasp.position_m[0]) < 1e-3 and abs(grasp.position_m[1]) < 1e-3


def test_a_preshaped_hand_checks_each_side_at_its_own_opening():
    cube = trimesh.creation.box(extents=[0.06, 0.04, 0.08])  # narrow across y
    R, t = _upright(xy=(0.0, 0.0))
    posts = _walls((0.0, 0.07), (0.0, -0.07), extents=(0.03, 0.03, 0.08))  # under the palm,
    # in a fully open pad's path (6 cm out), not in a pre-opened one's (3 cm out)
    wide_open = plan_top_down_grasp(cube, R, t, posts)
    assert abs(wide_open.width_m - 0.06) < 2e-3  # turned to the wide side to miss them
    preshaped = plan_top_down_grasp(cube, R, t, posts, preshape_margin_m=0.02)
    assert preshaped.collisions == 0 and abs(preshaped.width_m - 0.04) < 2e-3
