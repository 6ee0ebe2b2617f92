import json

from ove6d.apps.estimator_profile import VARIANTS, main


def test_bench_runs_on_a_tiny_database_and_reports_every_variant(tmp_path, capsys):
    args = ["--db-dir", str(tmp_path / "db"), "--out-dir", str(tmp_path / "out"), "--views", "60",
            "--per-family", "1", "--scenes", "1", "--objects-max", "2"]
    assert main(args) == 0
    report = json.loads((tmp_path / "out" / "results.json").read_text())
    assert report["codebooks"]["objects"] == 10 and report["memory"]["objects"] == 10
    assert set(report["estimation"]) == set(VARIANTS)
    for variant in report["estimation"].values():
        assert variant["targets"] == 2 and 0.0 <= variant["add_recall"] <= 1.0
        assert variant["ms_median"]["total"] > 0
    assert report["estimation"]["ours"]["ms_median"]["icp"] == 0.0
    assert report["estimation"]["ours+icp"]["ms_median"]["icp"] > 0.0
    assert "| ours+icp |" in capsys.readouterr().out
