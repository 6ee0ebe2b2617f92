import numpy as np

from ove6d.apps.stage_failures import format_table, target_row
from ove6d.estimator import Hypothesis, PoseEstimate
from ove6d.mesh import ObjectModel
from ove6d.transforms import axis_angle_matrix


def _box():
    import trimesh

    return ObjectModel("box", trimesh.creation.box((0.1, 0.06, 0.04)))


def test_a_right_hypothesis_the_selection_missed_is_counted_as_best_of_p_only():
    obj = _box()
    R_gt, t_gt = np.eye(3), np.array([0.0, 0.0, 0.8])
    wrong = Hypothesis(axis_angle_matrix(np.array([1.0, 0, 0]), 1.0), t_gt + [0.0, 0, 0.05],
                       0, 0.9, 0.5, 0.1)
    right = Hypothesis(R_gt, t_gt + [0.002, 0, 0], 1, 0.8, 0.4, 0.2)
    estimate = PoseEstimate("box", "ok", wrong.R_obj2cam, wrong.t_obj2cam_m, 0.9,
                            (wrong, right), t_gt + [0.0, 0, -0.05], {"total": 1.0})
    row = target_row(estimate, obj, R_gt, t_gt, 0.4)
    assert row["t_in_p"] and row["rot_in_p"] and row["best_of_p"]
    assert not row["selected"] and not row["icp"]
    assert abs(row["t_init_error_d"] - 0.05 / obj.diameter_m) < 1e-9
    failed = target_row(PoseEstimate("box", "mask_too_small"), obj, R_gt, t_gt, 0.15)
    assert not any(failed[c] for c in ("t_in_p", "rot_in_p", "best_of_p", "selected", "icp"))
    table = format_table([row, failed])
    assert "| all | 2 |" in table and "| 0.3-0.5 | 1 |" in table and "| 0.1-0.3 | 1 |" in table


def test_cli_takes_the_cascade_settings_but_not_icp():
    import pytest

    from ove6d.apps.stage_failures import main

    with pytest.raises(SystemExit) as info:
        main(["--icp", "off"])  # always ICP after selection: no option that would do nothing
    assert info.value.code == 2
    with pytest.raises(SystemExit) as info:
        main(["--location", "nowhere"])
    assert info.value.code == 2
