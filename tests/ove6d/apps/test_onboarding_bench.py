import numpy as np
import pytest

from ove6d.apps.onboarding_bench import (
    OnboardingBenchConfig,
    format_table,
    hostile_meshes,
    measure_in_own_process,
    measure_mesh,
    write_meshes,
)


def test_the_hostile_meshes_are_what_they_claim():
    meshes = hostile_meshes(huge_subdivisions=3)
    assert len(meshes["huge"].faces) == 20 * 4**3
    assert not meshes["open"].is_watertight
    assert len(meshes["components"].split(only_watertight=False)) == 125
    assert np.ptp(meshes["sheet"].vertices[:, 2]) == 0.0  # flat
    degenerate = meshes["degenerate"]
    assert (degenerate.area_faces == 0).any() and len(degenerate.vertices) > 8
    again = hostile_meshes(huge_subdivisions=3)
    np.testing.assert_array_equal(again["noisy"].vertices, meshes["noisy"].vertices)


def test_config_refuses_unknown_families():
    with pytest.raises(ValueError, match="unknown families"):
        OnboardingBenchConfig(families=("teapot",))


def test_one_mesh_is_measured_step_by_step_with_the_workers_memory(tmp_path):
    config = OnboardingBenchConfig(families=("can",), hostile=("sheet",), views=8)
    can, sheet = write_meshes(config, tmp_path)
    row = measure_mesh(str(can), config)
    assert "error" not in row and row["warnings"] == []
    for step in ("load", "symmetry", "decomposition", "object", "codebook", "estimate"):
        assert row[step]["seconds"] > 0 and row[step]["peak_mb"] > 0
    assert row["decomposition"]["worker_peak_mb"] > 10  # an interpreter with numpy at least
    assert row["symmetry_kind"] == "continuous" and row["pieces"] >= 1
    refused = measure_in_own_process(sheet, config)  # and in a process of its own
    assert refused["error"].startswith("load: ValueError") and "flat" in refused["error"]
    table = format_table([row, refused])
    assert "| can-3 | 768 |" in table and "- sheet: load: ValueError" in table
