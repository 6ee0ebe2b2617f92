import json
import shutil

import cv2
import numpy as np
import pytest

from envs.bop_export import ExportConfig, export_bop
from ove6d.apps.clutter_bench.config import BenchConfig
from ove6d.apps.clutter_bench.run import run_bench
from ove6d.bop import (
    BopDataset,
    bbox_xywh,
    models_info_entry,
    parse_results_csv_name,
    read_results_csv,
    results_csv_name,
    symmetry_from_bop,
    write_results_csv,
)
from ove6d.mesh import ObjectModel
from ove6d.symmetry import Symmetry

SCENE = {"seed": 3, "per_family": 1, "objects_min": 3, "objects_max": 4}
METHODS = ("ove6d+icp", "centroid+icp")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("bop") / "sim"  # BOP dataset names have no '_' or '-'
    export_bop(ExportConfig(out_dir=str(root), scenes=1, **SCENE))
    return root


def _bench(tmp, **extra):
    return run_bench(BenchConfig(views=300, methods=METHODS, overlays=0, db_dir=str(tmp / "db"),
                                 out_dir=str(tmp / "out"), **extra))


def test_export_has_the_bop_files(exported):
    for name in ("camera.json", "models/models_info.json", "test_targets_bop19.json",
                 "test/000000/scene_camera.json", "test/000000/scene_gt.json",
                 "test/000000/scene_gt_info.json", "test/000000/depth/000000.png",
                 "test/000000/mask/000000_000000.png", "test/000000/mask_visib/000000_000000.png"):
        assert (exported / name).is_file(), name
    depth = cv2.imread(str(exported / "test/000000/depth/000000.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth.shape == (480, 640)
    info = json.loads((exported / "test/000000/scene_gt_info.json").read_text())["0"]
    for entry in info:
        assert entry["px_count_visib"] <= entry["px_count_all"]
        assert entry["visib_fract"] == pytest.approx(
            entry["px_count_visib"] / max(entry["px_count_all"], 1), abs=1e-9)
    dataset = BopDataset(exported)
    assert dataset.images == [(0, 0)]
    assert all(i.visib_fract >= 0.1 for i in dataset.instances(0, 0))


def test_benchmark_from_disk_matches_the_simulated_one(exported, tmp_path):
    simulated = _bench(tmp_path / "sim", scenes=1, **SCENE)
    from_disk = _bench(tmp_path / "bop", bop_root=str(exported))
    assert simulated["targets"] == from_disk["targets"] > 0
    for method in METHODS:
        a, b = simulated["methods"][method]["all"], from_disk["methods"][method]["all"]
        assert a["add_recall"] == b["add_recall"], method
        for key in ("ar_mssd", "ar_mspd", "ar_vsd"):  # one threshold crossing at most
            assert abs(a[key] - b[key]) <= 1.0 / a["targets"] / 2 + 1e-9, (method, key)
        # uint16 depth at 0.1 mm and the PLY round trip move the poses by far less than a mm
        assert abs(a["translation_median_mm"] - b["translation_median_mm"]) < 1.0, method
    csv_path = tmp_path / "bop" / "out" / "ove6d-icp_sim-test.csv"
    rows = read_results_csv(csv_path)
    assert len(rows) == from_disk["targets"]
    assert len({r["time_s"] for r in rows}) == 1  # per image


def test_results_csv_round_trip_in_millimetres(tmp_path):
    R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    estimate = {"scene_id": 2, "im_id": 7, "obj_id": 5, "score": 0.5, "R": R,
                "t_m": np.array([0.01, -0.02, 0.7]), "time_s": 0.25}
    path = write_results_csv(tmp_path / "ove6d-icp_sim-test.csv", [estimate])
    lines = path.read_text().splitlines()
    assert lines[0] == "scene_id,im_id,obj_id,score,R,t,time"
    assert lines[1].split(",")[5] == "10.0000 -20.0000 700.0000"
    back = read_results_csv(path)[0]
    np.testing.assert_allclose(back["R"], R)
    np.testing.assert_allclose(back["t_m"], estimate["t_m"])
    assert (back["scene_id"], back["im_id"], back["obj_id"], back["time_s"]) == (2, 7, 5, 0.25)


def test_bop_symmetries_round_trip():
    for symmetry in (Symmetry.box(), Symmetry.revolution(np.array([0, 0, 1.0]))):
        back = symmetry_from_bop(symmetry.to_bop(), "test")
        np.testing.assert_allclose(back.discrete, symmetry.discrete, atol=1e-9)
        assert (back.continuous_axis is None) == (symmetry.continuous_axis is None)
    assert symmetry_from_bop({}, "test").kind == "none"
    with pytest.raises(ValueError, match="bad symmetries"):
        symmetry_from_bop({"symmetries_discrete": [[1, 2, 3]]}, "models_info.json, object 4")


@pytest.mark.parametrize("method, dataset, split", [
    ("ove6d-icp", "ove6d-sim", "test"), ("ove6d_icp", "lm", "test"), ("ove6d", "lm", "test_a"),
    ("ove6d", "", "test")])
def test_results_names_that_bop_would_misread_are_refused(tmp_path, method, dataset, split):
    with pytest.raises(ValueError, match="METHOD_DATASET-SPLIT"):
        results_csv_name(method, dataset, split)
    with pytest.raises(ValueError, match="METHOD_DATASET-SPLIT"):
        write_results_csv(tmp_path / f"{method}_{dataset}-{split}.csv", [])
    assert not list(tmp_path.iterdir())


def test_results_name_reads_back_as_bop_reads_it():
    name = results_csv_name("ove6d-icp", "ove6dsim", "test")
    assert name == "ove6d-icp_ove6dsim-test.csv"
    assert parse_results_csv_name(name) == ("ove6d-icp", "ove6dsim", "test")


def test_export_refuses_a_dataset_name_bop_would_misread(tmp_path):
    with pytest.raises(ValueError, match="must not contain"):
        ExportConfig(out_dir=str(tmp_path / "ove6d-sim"))


def test_bop_bbox_width_is_max_minus_min():
    mask = np.zeros((10, 12), dtype=bool)
    mask[2:5, 3:7] = True  # rows 2-4, columns 3-6
    assert bbox_xywh(mask) == [3, 2, 3, 2]
    assert bbox_xywh(mask, (5, 1)) == [-2, 1, 3, 2]
    assert bbox_xywh(np.zeros((4, 4), dtype=bool)) == [-1, -1, -1, -1]


def test_models_info_is_in_millimetres():
    import trimesh

    obj = ObjectModel("cube", trimesh.creation.box((0.1, 0.2, 0.3)))
    entry = models_info_entry(obj)
    assert entry["diameter"] == pytest.approx(1000 * np.sqrt(0.01 + 0.04 + 0.09))
    assert (entry["size_x"], entry["size_y"], entry["size_z"]) == pytest.approx((100, 200, 300))
    assert entry["min_x"] == pytest.approx(-50)


@pytest.mark.parametrize("breakage, message", [
    ("missing", "scene_gt.json: missing"),
    ("malformed", "scene_gt.json: malformed JSON"),
    ("depth8", "depth must be a single-channel uint16"),
    ("no_model", "object 99 has no model"),
])
def test_broken_dataset_names_the_file_and_writes_nothing(exported, tmp_path, breakage, message):
    root = tmp_path / "broken"
    shutil.copytree(exported, root)
    scene = root / "test" / "000000"
    if breakage == "missing":
        (scene / "scene_gt.json").unlink()
    elif breakage == "malformed":
        (scene / "scene_gt.json").write_text("{\"0\": [")
    elif breakage == "depth8":
        cv2.imwrite(str(scene / "depth" / "000000.png"), np.zeros((480, 640), np.uint8))
    else:
        gt = json.loads((scene / "scene_gt.json").read_text())
        gt["0"][0]["obj_id"] = 99
        (scene / "scene_gt.json").write_text(json.dumps(gt))
        (root / "test_targets_bop19.json").unlink()  # every instance is a target
    with pytest.raises(ValueError, match=message):
        _bench(tmp_path, bop_root=str(root))
    assert not (tmp_path / "out").exists()


def test_export_refuses_a_used_folder_and_leaves_nothing_when_it_fails(tmp_path):
    used = tmp_path / "used"
    used.mkdir()
    (used / "x").write_text("")
    with pytest.raises(ValueError, match="not empty"):
        export_bop(ExportConfig(out_dir=str(used)))
    with pytest.raises(ValueError, match="does not fit uint16"):  # a failed overwrite keeps it
        export_bop(ExportConfig(out_dir=str(used), overwrite=True, scenes=1, depth_scale=0.001,
                                **SCENE))
    assert (used / "x").is_file()
    with pytest.raises(ValueError, match="does not fit uint16"):  # 0.001 mm steps: 65 mm
        export_bop(ExportConfig(out_dir=str(tmp_path / "new"), scenes=1, depth_scale=0.001, **SCENE))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["used"]


def test_masks_folder_and_targets_file_are_honoured(exported, tmp_path):
    masks = tmp_path / "segmenter" / "000000"
    shutil.copytree(exported / "test" / "000000" / "mask_visib", masks)
    first = BopDataset(exported).instances(0, 0)[0]
    cv2.imwrite(str(masks / f"000000_{first.gt_index:06d}.png"),
                np.zeros((480, 640), np.uint8))
    dataset = BopDataset(exported, masks=str(tmp_path / "segmenter"))
    assert not dataset.mask(first).any()
    assert BopDataset(exported).mask(first).any()
    targets = tmp_path / "targets.json"
    targets.write_text(json.dumps([{"scene_id": 0, "im_id": 0, "obj_id": first.obj_id,
                                    "inst_count": 1}]))
    only = BopDataset(exported, targets=targets).instances(0, 0)
    assert [(i.obj_id, i.gt_index) for i in only] == [(first.obj_id, first.gt_index)]
    targets.write_text(json.dumps([{"scene_id": 0, "im_id": 0}]))
    with pytest.raises(ValueError, match="entry 0 needs integer"):
        BopDataset(exported, targets=targets).instances(0, 0)
    with pytest.raises(ValueError, match="masks must be"):
        BopDataset(exported, masks=str(tmp_path / "nowhere"))
