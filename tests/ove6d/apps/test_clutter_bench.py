import csv
import json

import numpy as np
import pytest

from ove6d.apps.clutter_bench.config import METHODS, BenchConfig
from ove6d.apps.clutter_bench.predicted import holds_only
from ove6d.apps.clutter_bench.report import format_summary
from ove6d.apps.clutter_bench.run import run_bench
from ove6d.apps.clutter_bench.scoring import time_summary


def test_quick_bench_on_two_scenes_writes_every_output(tmp_path):
    config = BenchConfig(out_dir=str(tmp_path / "out"), db_dir=str(tmp_path / "db"), quick=True,
                         scenes=2, per_family=1, overlays=1)
    results = run_bench(config)
    out = tmp_path / "out"
    assert json.loads((out / "results.json").read_text())["targets"] == results["targets"]
    assert results["targets"] >= 4
    for name in ("recall_vs_visibility.png", "error_cdf.png", "overlay_0.png"):
        assert (out / name).stat().st_size > 1000
    rows = list(csv.DictReader(open(out / "targets.csv")))
    assert len(rows) == results["targets"] * len(METHODS)
    assert set(results["methods"]) == set(METHODS)
    ours = results["methods"]["ove6d+icp"]["all"]
    assert 0.0 <= ours["add_recall"] <= 1.0 and ours["ms_median"] > 0
    assert set(results["methods"]["ove6d"]["bins"]) == {"0.1-0.3", "0.3-0.5", "0.5-0.7",
                                                        "0.7-0.9", "0.9-1.0"}
    for method in METHODS:  # BOP'19's average recalls and their mean, overall and per bin
        for summary in [results["methods"][method]["all"],
                        *results["methods"][method]["bins"].values()]:
            if summary["targets"]:
                parts = [summary[k] for k in ("ar_vsd", "ar_mssd", "ar_mspd")]
                assert all(0.0 <= p <= 1.0 for p in parts)
                assert summary["ar"] == pytest.approx(sum(parts) / 3)
    assert "inplane" in results["methods"]["ove6d"]["stage_ms_median"]
    means = results["methods"]["ove6d+icp"]["stage_ms_mean"]  # where the mean time goes
    staged = sum(v for k, v in means.items() if k != "total")
    assert 0.9 * means["total"] <= staged <= means["total"] * (1 + 1e-9)
    assert means["total"] == pytest.approx(ours["ms_mean"])
    for summary in [ours, *results["methods"]["ove6d+icp"]["bins"].values()]:
        if summary["targets"]:
            assert 0 < summary["ms_median"] <= summary["ms_p90"] <= summary["ms_max"]
            assert summary["ms_mean"] <= summary["ms_max"]
    assert "Time per object (ms median / mean / p90 / max) per visible-fraction bin" in \
        format_summary(results)
    assert "| ove6d+icp |" in format_summary(results)
    assert (out / "table.md").read_text() == format_summary(results) + "\n"  # for the docs


def test_time_summary_by_hand():
    times = time_summary(np.array([10.0, 20.0, 30.0, 40.0, 400.0]))
    assert times == {"ms_median": 30.0, "ms_mean": 100.0, "ms_p90": pytest.approx(256.0),
                     "ms_max": 400.0}  # p90: 40 + 0.6 * (400 - 40), numpy's linear rule


def test_bad_bench_options_raise(tmp_path):
    with pytest.raises(ValueError, match="methods must be one of"):
        BenchConfig(methods=("ove6d", "magic"))
    with pytest.raises(ValueError, match="must be a split"):
        run_bench(BenchConfig(objects=str(tmp_path / "no-such-folder")))
    with pytest.raises(ValueError, match="depth_noise must be one of"):
        BenchConfig(depth_noise="awful")


def test_the_bench_on_ray_scores_what_the_serial_bench_scores(tmp_path, ray_workers):
    """Codebooks built and frames scored in Ray tasks: the same targets, statuses and errors
    (to float rounding: the tasks run one thread each)."""
    import dataclasses

    import numpy as np

    config = BenchConfig(out_dir=str(tmp_path / "serial"), db_dir=str(tmp_path / "db"),
                         quick=True, scenes=3, per_family=1, overlays=0,
                         methods=("ove6d", "centroid+icp"))
    serial = run_bench(config)
    remote = run_bench(dataclasses.replace(config, out_dir=str(tmp_path / "ray"),
                                           db_dir=str(tmp_path / "db-ray"),
                                           parallel=ray_workers))
    assert remote["targets"] == serial["targets"] >= 4
    a, b = (list(csv.DictReader(open(tmp_path / run / "targets.csv"))) for run in ("serial", "ray"))
    for row_a, row_b in zip(a, b, strict=True):
        assert [row_a[k] for k in ("scene", "object", "method", "status")] == \
               [row_b[k] for k in ("scene", "object", "method", "status")]
        for key in ("add_d", "mssd_d", "vsd_ar", "rotation_deg", "translation_mm"):
            np.testing.assert_allclose(float(row_b[key]), float(row_a[key]), rtol=1e-3,
                                       atol=1e-4, err_msg=f"{row_a['object']} {key}")


@pytest.mark.parametrize("identity", ["verify", "overlap"])
def test_the_bench_runs_on_predicted_masks_and_says_how_targets_were_identified(tmp_path,
                                                                               identity):
    config = BenchConfig(out_dir=str(tmp_path / "out"), db_dir=str(tmp_path.parent / "db"),
                         quick=True, scenes=2, per_family=1, overlays=0, masks="predicted",
                         identity=identity, methods=("ove6d", "ove6d+icp", "centroid+icp"))
    results = run_bench(config)
    masks = results["masks"]
    assert masks["source"] == "predicted" and masks["identity"] == identity
    identifying = ["ove6d", "ove6d+icp"] if identity == "verify" else ["overlap"]
    assert list(masks["identity_rows"]) == identifying
    summary = masks["identity_rows"][identifying[0]]
    assert all(s["targets"] == results["targets"] >= 4
               for s in masks["identity_rows"].values())
    if identity == "overlap":  # the right instance by definition, wherever one overlaps
        assert summary["correct_of_segmented"] == 1.0
    else:  # each OVE6D method identified with itself; the peer, on ove6d's instances, is
        # charged ove6d's identification
        for method in ("ove6d", "ove6d+icp", "centroid+icp"):
            assert results["methods"][method]["stage_ms_median"]["identify"] > 0
        ove6d, peer = (results["methods"][m]["stage_ms_median"]["identify"]
                       for m in ("ove6d", "centroid+icp"))
        assert peer == pytest.approx(ove6d)
    assert summary["segmented"] >= 0.75 * summary["targets"]
    assert masks["segment_ms"]["median"] > 0
    recall = results["methods"]["ove6d"]["all"]["add_recall"]
    assert 0.0 <= recall <= 1.0
    with open(tmp_path / "out" / "identity.csv") as f:
        identity_rows = list(csv.DictReader(f))
    assert len(identity_rows) == len(identifying) * results["targets"]
    for by, summary in masks["identity_rows"].items():
        share = np.mean([row["correct"] == "True" for row in identity_rows
                         if row["identified_by"] == by])
        assert share == pytest.approx(summary["correct"])
    assert all(row["correct"] == "False" or str(row["right_instance"]) in
               row["instances"].split("+") for row in identity_rows)


def test_identity_by_verification_needs_an_ove6d_method():
    with pytest.raises(ValueError, match="OVE6D method"):
        BenchConfig(masks="predicted", methods=("centroid+icp",))


def test_two_runs_of_one_bench_write_the_same_targets_but_the_times(tmp_path):
    """Reproducible: a second run of the same bench writes the same ``targets.csv`` in every
    column but the time per object, to the last digit (ICP from many starts and RANSAC run on
    Open3D, whose parallel reductions would differ run to run)."""
    import dataclasses

    config = BenchConfig(out_dir=str(tmp_path / "first"), db_dir=str(tmp_path / "db"),
                         quick=True, clutter="dense", scenes=1, per_family=1, overlays=0,
                         methods=("ove6d+icp", "fpfh+ransac+icp", "ppf+icp"))
    run_bench(config)
    run_bench(dataclasses.replace(config, out_dir=str(tmp_path / "second")))
    first, second = ([{k: v for k, v in row.items() if k != "ms"}
                      for row in csv.DictReader(open(tmp_path / run / "targets.csv"))]
                     for run in ("first", "second"))
    assert len(first) >= 8
    assert first == second


def test_a_mask_is_right_when_each_instance_share_in_it_is_the_targets_by_hand():
    labels = np.array([[1, 1, 1, 2],
                       [1, 1, 1, 2]])
    cup = np.array([[1, 0, 0, 0],
                    [1, 0, 0, 0]], dtype=bool)  # the segmenter merged cup and box in 1
    box = np.array([[0, 1, 1, 0],
                    [0, 1, 1, 0]], dtype=bool)
    bottle = labels == 2
    trues = [cup, box, bottle]
    assert holds_only(labels, cup, trues, 0)  # the part of instance 1 split off for the cup
    assert holds_only(labels, box, trues, 1)  # what the box kept of it
    assert not holds_only(labels, labels == 1, trues, 0)  # the whole instance is the box's
    assert not holds_only(labels, cup | bottle, trues, 0)  # the bottle's instance joined
    assert holds_only(labels, bottle, trues, 2)
