import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
import trimesh

from ove6d.cli import main


def test_help_lists_subcommands(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "demo" in out and "objects" in out


def test_console_script_runs():
    result = subprocess.run([sys.executable, "-m", "ove6d.cli", "--help"], capture_output=True,
                            text=True, check=True)
    assert "usage: ove6d" in result.stdout


def test_demo_writes_montage_and_is_deterministic(tmp_path):
    for run in ("a", "b"):
        assert main(["demo", "--out-dir", str(tmp_path / run), "--num-objects", "4"]) == 0
    image = cv2.imread(str(tmp_path / "a" / "montage.png"))
    assert image is not None and image.shape[1] > 1280
    a = json.loads((tmp_path / "a" / "scene.json").read_text())
    b = json.loads((tmp_path / "b" / "scene.json").read_text())
    assert len(a["objects"]) == 4
    assert all(o["visible_px"] > 100 for o in a["objects"])
    assert [o["t_obj2cam_m"] for o in a["objects"]] == [o["t_obj2cam_m"] for o in b["objects"]]


def test_demo_bad_option_is_a_clear_error(tmp_path, capsys):
    assert main(["demo", "--out-dir", str(tmp_path), "--split", "nope"]) == 2
    assert "unknown split" in capsys.readouterr().err


def test_objects_export(tmp_path):
    assert main(["objects", "export", "--family", "mug", "--seed", "4", "--out", str(tmp_path)]) == 0
    meta = json.loads((tmp_path / "mug-00004.json").read_text())
    mesh = trimesh.load(tmp_path / "mug-00004.ply", force="mesh")
    np.testing.assert_allclose(mesh.extents, np.array(meta["extents_m"]) * 1000, rtol=1e-6)
    assert (tmp_path / "mug-00004.obj").is_file()
