import json

from ove6d.apps.eval_net import CONDITIONS, EvalNetConfig, evaluate
from ove6d.pretrained import export_run
from ove6d.training.trainer import TrainConfig, train
from ove6d.training.triplets import TripletConfig


def test_eval_net_compares_three_methods_on_the_same_queries(tmp_path):
    run = train(TrainConfig(out_dir=str(tmp_path / "run"), preset="tiny", steps=1,
                            per_family=1, workers=0, threads=1),
                TripletConfig(objects_per_batch=2, views_per_object=4))
    weights = export_run(run, "tiny", tmp_path / "weights")
    results = evaluate(EvalNetConfig(out_dir=str(tmp_path / "eval"), weights=str(weights),
                                     views=60, queries=3, test_per_family=1,
                                     heldout_per_family=1, topk=3))
    rows = results["rows"]
    assert len(rows) == 3 * 2 * len(CONDITIONS)
    for row in rows:
        assert row["queries"] == 3 * (10 if row["objects"] == "test" else 2)
        assert 0.0 <= row["top1_within_10"] <= row["top1_within_15"] <= row["top1_within_20"] <= 1
        assert row["topk_within_15"] >= row["top1_within_15"]
        if row["method"] == "histogram":
            assert row["inplane_within_10"] is None and row["aligned_within_15"] is None
        else:
            assert 0.0 <= row["inplane_within_10"] <= 1.0
            # the aligned pick is one of the top-k views
            assert 0.0 <= row["aligned_within_15"] <= row["topk_within_15"]
    saved = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert saved["rows"] == rows
    assert "| test | clean | histogram |" in (tmp_path / "eval" / "table.md").read_text()
