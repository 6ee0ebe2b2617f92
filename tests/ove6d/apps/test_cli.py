import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
import trimesh

from ove6d.apps.cli import main
from ove6d.codebook_db import CodebookDatabase
from ove6d.objects.library import split_keys


def test_help_lists_subcommands(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "demo" in out and "objects" in out


def test_console_script_runs():
    result = subprocess.run([sys.executable, "-m", "ove6d.apps.cli", "--help"], capture_output=True,
                            text=True, check=True)
    assert "usage: ove6d" in result.stdout


def test_help_and_version_import_nothing_heavy():
    code = ("import sys\nfrom ove6d.apps.cli import main\n"
            "for argv in (['--help'], ['--version']):\n"
            "    try:\n        main(argv)\n    except SystemExit:\n        pass\n"
            "heavy = {'torch', 'mujoco', 'gymnasium', 'trimesh', 'cv2', 'open3d'} & set(sys.modules)\n"
            "print(sorted(heavy))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True)
    assert result.stdout.strip().endswith("[]"), result.stdout
    from ove6d import __version__

    assert f"ove6d {__version__}" in result.stdout


def test_no_command_is_a_usage_error(capsys):
    assert main([]) == 2
    assert "usage: ove6d" in capsys.readouterr().err


def test_choices_are_shown_and_enforced(capsys):
    with pytest.raises(SystemExit):
        main(["estimate", "--help"])
    assert "{off,before,after}" in capsys.readouterr().out
    with pytest.raises(SystemExit) as info:
        main(["bench", "--icp", "after"])  # the bench's methods decide ICP
    assert info.value.code == 2
    with pytest.raises(SystemExit) as info:
        main(["bench", "--methods", "ove6d", "magic"])
    assert info.value.code == 2 and "invalid choice: 'magic'" in capsys.readouterr().err


def test_demo_estimates_poses_reuses_codebooks_and_is_deterministic(tmp_path, capsys):
    options = ["--db-dir", str(tmp_path / "db"), "--objects-max", "2", "--views", "300",
               "--clutter", "light"]
    for run in ("a", "b"):
        assert main(["demo", "--out-dir", str(tmp_path / run), *options]) == 0
    out = capsys.readouterr().out
    assert "ADD(-S) < 0.1·d: 2/2 objects" in out
    image = cv2.imread(str(tmp_path / "a" / "montage.png"))
    assert image is not None and image.shape[1] > 1280
    assert cv2.imread(str(tmp_path / "a" / "overlay.png")).shape == (480, 640, 3)
    a = json.loads((tmp_path / "a" / "results.json").read_text())
    b = json.loads((tmp_path / "b" / "results.json").read_text())
    assert len(a["objects"]) == 2 and all(o["status"] == "ok" for o in a["objects"])
    assert all(o["add_m"] < 0.1 * o["diameter_m"] for o in a["objects"])
    for key in ("t_obj2cam_m_gt", "t_obj2cam_m"):
        np.testing.assert_allclose([o[key] for o in a["objects"]], [o[key] for o in b["objects"]],
                                   atol=1e-9)
    assert [m["object_id"] for m in CodebookDatabase(tmp_path / "db").list()] == sorted(
        o["name"] for o in a["objects"])


def test_codebook_add_then_estimate_from_files(tmp_path, capsys):
    from ove6d.camera import Camera
    from ove6d.metrics import add_or_adds_error
    from ove6d.objects.library import make_object
    from ove6d.render import MeshRenderer

    db = str(tmp_path / "db")
    assert main(["codebook", "add", "--db-dir", db, "--family", "blob", "--seed", "9",
                 "--views", "300"]) == 0
    obj, camera = make_object("blob", 9), Camera.linemod()
    R = np.array([[0.0, -1, 0], [0.6, 0, -0.8], [0.8, 0, 0.6]])
    t = np.array([0.05, -0.02, 0.7])
    with MeshRenderer([obj.mesh]) as renderer:
        frame = renderer.render(camera, R[None], t[None])
    cv2.imwrite(str(tmp_path / "depth.png"), np.rint(frame.depth_m * 1000).astype(np.uint16))
    cv2.imwrite(str(tmp_path / "mask.png"), frame.mask(0).astype(np.uint8) * 255)
    K = f"{camera.fx},{camera.fy},{camera.cx},{camera.cy}"
    args = ["estimate", "--db-dir", db, "--object-id", obj.name, "--depth", str(tmp_path / "depth.png"),
            "--mask", str(tmp_path / "mask.png"), "--icp", "after"]
    capsys.readouterr()
    assert main([*args, "--K", K, "--out-file", str(tmp_path / "pose.json")]) == 0
    pose = json.loads(capsys.readouterr().out)
    assert pose == json.loads((tmp_path / "pose.json").read_text())
    assert pose["status"] == "ok"
    error = add_or_adds_error(np.array(pose["R_obj2cam"]), np.array(pose["t_obj2cam_m"]), R, t,
                              obj.mesh.vertices, obj.symmetry)
    assert error < 0.1 * obj.diameter_m
    assert main([*args, "--K", "0,573.6,325.3,242.0"]) == 2
    assert "singular" in capsys.readouterr().err
    assert main([*args, "--K", K, "--depth-scale", "1"]) == 1  # millimetres read as metres
    out = capsys.readouterr()
    assert json.loads(out.out)["status"] == "implausible_depth"
    assert "millimetres read as metres" in out.out and "implausible_depth" in out.err
    assert main([*args, "--K", K, "--out-file", str(tmp_path)]) == 2
    assert "--out-file" in capsys.readouterr().err
    (tmp_path / "K.json").write_text(json.dumps({"fx": [572.4], "fy": 1, "cx": 1, "cy": 1}))
    assert main([*args, "--K", str(tmp_path / "K.json")]) == 2
    assert "K.json: field 'fx' must be a number" in capsys.readouterr().err
    (tmp_path / "empty.npy").write_bytes(b"")
    assert main([*args[:-4], "--mask", str(tmp_path / "empty.npy"), "--K", K]) == 2
    assert "empty.npy: not a plain .npy array" in capsys.readouterr().err
    args[args.index(obj.name)] = "nope"
    assert main([*args, "--K", K]) == 2
    assert "unknown object id 'nope'" in capsys.readouterr().err
    assert main([*args, "--K", K, "--db-dir", str(tmp_path / "missing")]) == 2
    assert "missing does not exist" in capsys.readouterr().err


def test_codebook_list_and_check_name_damaged_entries(tmp_path, capsys):
    db = str(tmp_path / "db")
    for family in ("blob", "box"):
        assert main(["codebook", "add", "--db-dir", db, "--family", family, "--seed", "9",
                     "--views", "20"]) == 0
    assert main(["codebook", "check", "--db-dir", db]) == 0
    terms = next((tmp_path / "db" / "box-00009").glob("v-*")) / "inplane_terms.npy"
    terms.write_bytes(terms.read_bytes()[:-4] + b"\x00\x7c\x00\x7c")  # bytes changed
    capsys.readouterr()
    assert main(["codebook", "list", "--db-dir", db]) == 0  # the quick check reads no terms
    assert "blob-00009" in capsys.readouterr().out
    assert main(["codebook", "check", "--db-dir", db]) == 1
    out = capsys.readouterr()
    assert "blob-00009               ok" in out.out
    assert "box-00009" in out.err and "inplane_terms.npy: checksum mismatch" in out.err
    (next((tmp_path / "db" / "blob-00009").glob("v-*")) / "meta.json").write_text("{}")
    assert main(["codebook", "list", "--db-dir", db]) == 0
    out = capsys.readouterr()
    assert "blob" not in out.out and "blob-00009               UNUSABLE: " in out.err
    assert main(["codebook", "list", "--db-dir", str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_an_uncaught_error_has_an_exit_status_of_its_own(monkeypatch, capsys):
    import ove6d.apps.cli as cli

    def broken(args):
        raise RuntimeError("a defect")

    monkeypatch.setitem(cli.COMMANDS, "objects", ("list", lambda parser: broken))
    assert main(["objects"]) == cli.EXIT_INTERNAL == 3
    err = capsys.readouterr().err
    assert "RuntimeError: a defect" in err and "internal error" in err


def test_demo_bad_option_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["demo", "--out-dir", str(tmp_path), "--objects", "nope"])
    assert info.value.code == 2 and "invalid choice: 'nope'" in capsys.readouterr().err
    assert main(["demo", "--out-dir", str(tmp_path), "--objects-max", "0"]) == 2
    assert "objects_max must be >= 1" in capsys.readouterr().err


def test_objects_export(tmp_path):
    assert main(["objects", "export", "--family", "mug", "--seed", "4",
                 "--out-dir", str(tmp_path)]) == 0
    meta = json.loads((tmp_path / "mug-00004.json").read_text())
    mesh = trimesh.load(tmp_path / "mug-00004.ply", force="mesh")
    np.testing.assert_allclose(mesh.extents, np.array(meta["extents_m"]) * 1000, rtol=1e-6)
    assert (tmp_path / "mug-00004.obj").is_file()


def test_objects_symmetry_prints_bop_fields_and_codebook_add_uses_them(tmp_path, capsys,
                                                                       monkeypatch):
    monkeypatch.setenv("OVE6D_CACHE", str(tmp_path / "cache"))
    assert main(["objects", "export", "--family", "tool", "--seed", "2",
                 "--out-dir", str(tmp_path)]) == 0
    capsys.readouterr()
    mesh = str(tmp_path / "tool-00002.ply")
    assert main(["objects", "symmetry", mesh]) == 0
    info = json.loads(capsys.readouterr().out)
    assert len(info["symmetries_discrete"]) == 1 and "symmetries_continuous" not in info
    db = str(tmp_path / "db")
    for choice, count in (("auto", 2), ("none", 1)):
        assert main(["codebook", "add", "--db-dir", db, "--mesh", mesh, "--views", "20",
                     "--object-id", f"tool-{choice}", "--symmetry", choice]) == 0
        meta = CodebookDatabase(db).open(f"tool-{choice}").meta
        assert len(meta["symmetry"]["discrete"]) == count
    assert main(["codebook", "add", "--db-dir", db, "--mesh", mesh, "--symmetry", "maybe"]) == 2
    assert "not auto, none or a JSON file" in capsys.readouterr().err


def _mesh_folder(tmp_path):
    folder = tmp_path / "meshes"
    folder.mkdir()
    trimesh.creation.box((60.0, 40.0, 20.0)).export(folder / "brick.stl")
    trimesh.creation.cylinder(radius=25.0, height=70.0, sections=32).export(folder / "can.ply")
    (folder / "notes.txt").write_text("not a mesh")
    return folder


def test_codebook_add_builds_a_folder_or_a_pool_and_resumes(tmp_path, capsys):
    db = str(tmp_path / "db")
    meshes = str(_mesh_folder(tmp_path))
    assert main(["codebook", "add", "--db-dir", db, "--meshes", meshes, "--views", "20"]) == 0
    assert "2 codebooks built, 0 already up to date" in capsys.readouterr().out
    by_id = {m["object_id"]: m for m in CodebookDatabase(db).list()}
    assert set(by_id) == {"brick", "can"}
    assert by_id["can"]["symmetry"]["continuous_axis"] is not None  # detected, not none
    assert main(["codebook", "add", "--db-dir", db, "--meshes", meshes, "--views", "20"]) == 0
    assert "0 codebooks built, 2 already up to date" in capsys.readouterr().out
    assert main(["codebook", "add", "--db-dir", db, "--pool", "test", "--views", "20"]) == 0
    assert len(CodebookDatabase(db).list()) == 2 + 10  # one object of each test family
    assert main(["codebook", "add", "--db-dir", db, "--meshes", meshes, "--pool", "test"]) == 2
    assert "give one of --mesh, --meshes, --family or --pool" in capsys.readouterr().err
    assert main(["codebook", "add", "--db-dir", db, "--meshes", str(tmp_path / "db")]) == 2
    assert "no mesh files" in capsys.readouterr().err


def test_codebooks_built_by_ray_tasks_are_the_serial_ones(tmp_path, ray_workers):
    meshes = str(_mesh_folder(tmp_path))
    ray = ["--ray-workers", str(ray_workers.ray_workers)]
    for name, extra in (("serial", []), ("ray", ray)):
        assert main(["codebook", "add", "--db-dir", str(tmp_path / name), "--meshes", meshes,
                     "--views", "30", *extra]) == 0
    for object_id in ("brick", "can"):
        a, b = (CodebookDatabase(tmp_path / name).open(object_id) for name in ("serial", "ray"))
        assert a.meta["symmetry"] == b.meta["symmetry"]
        np.testing.assert_allclose(b.embeddings, a.embeddings, atol=1e-4)
        np.testing.assert_array_equal(b.crops.rows(np.arange(30)), a.crops.rows(np.arange(30)))


def test_a_pool_is_built_family_by_family_in_turn():
    import argparse

    from ove6d.apps.cli import _objects_to_add

    args = argparse.Namespace(family=None, pool="test", per_family=3, mesh=None, meshes=None)
    order = [make.args for make in _objects_to_add(args)]
    assert len(order) == 30 and len({family for family, _ in order[:10]}) == 10
    assert sorted(order) == sorted(split_keys("test", 3))


def test_segment_writes_labels_and_instances_and_refuses_millimetres(tmp_path, capsys):
    from envs.scene import ClutterScene, clutter_config
    from ove6d.camera import Camera
    from ove6d.objects.library import make_object

    objects = [make_object(f, s) for f, s in split_keys("test", 1)]
    scene = ClutterScene(objects, clutter_config("light", pool_size=len(objects)),
                         Camera.linemod())
    try:
        scene.reset(np.random.default_rng(5))
        frame = scene.render(full_masks=False)
    finally:
        scene.close()
    np.save(tmp_path / "depth.npy", frame.depth_m)
    K = "572.4114,573.57043,325.2611,242.04899"
    out = tmp_path / "labels.png"
    code = main(["segment", "--depth", str(tmp_path / "depth.npy"), "--K", K,
                 "--out-file", str(out)])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["status"] == "ok" and len(summary["instances"]) >= 3
    labels = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert labels.dtype == np.uint16 and labels.max() == len(summary["instances"])
    assert json.loads(out.with_suffix(".json").read_text()) == summary
    np.save(tmp_path / "depth_mm.npy", frame.depth_m * 1000)
    assert main(["segment", "--depth", str(tmp_path / "depth_mm.npy"), "--K", K]) == 2
    assert "millimetres" in capsys.readouterr().err


def test_seg_eval_doc_holds_the_table_under_its_command_line(tmp_path, capsys):
    doc = tmp_path / "tables" / "seg.md"
    argv = ["seg-eval", "--clutters", "light", "--scenes", "1", "--methods", "classical",
            "--pictures", "0", "--out-dir", str(tmp_path / "out"), "--doc", str(doc)]
    assert main(argv) == 0
    table = (tmp_path / "out" / "table.md").read_text()
    assert doc.read_text() == f"```text\nove6d {' '.join(argv)}\n```\n\n{table}"
    assert "| light | classical | 1 |" in table
