import json

import pytest

from ove6d.apps.seg_eval import SegEvalConfig, evaluate


def test_seg_eval_scores_every_method_on_the_bench_frames(tmp_path):
    config = SegEvalConfig(out_dir=str(tmp_path), clutters=("light",), scenes=2, pictures=1,
                           methods=("learned", "learned-planes-kept", "learned-uncut", "classical"))
    results = evaluate(config)
    assert json.loads((tmp_path / "results.json").read_text())["presets"] == results["presets"]
    assert (tmp_path / "segmentation_light.png").stat().st_size > 1000
    light = results["presets"]["light"]
    assert set(light) == {"learned", "learned-planes-kept", "learned-uncut", "classical"}
    objects = {s["objects"] for s in light.values()}
    assert len(objects) == 1 and objects.pop() >= 6  # the same true objects for every method
    for summary in light.values():
        for key in ("overlap_f", "boundary_f", "detected_share"):
            assert 0.0 <= summary[key] <= 1.0
        assert sum(b["objects"] for b in summary["bins"]) == summary["objects"]
        assert summary["ms"]["median"] > 0
    assert set(light["learned"]["stage_ms"]) == {"network", "grouping", "support", "regions"}
    assert light["classical"]["stage_ms"] == {}
    assert light["learned"]["overlap_f"] > 0.7  # the shipped weights on light clutter
    uncut, cut = (light[m]["stage_ms"]["regions"]["median"] for m in ("learned-uncut", "learned"))
    assert uncut < cut  # cutting at depth jumps is skipped
    table = (tmp_path / "table.md").read_text()
    assert "| light | learned-planes-kept |" in table and "- light, learned: grouping" in table


def test_seg_eval_refuses_unknown_methods():
    with pytest.raises(ValueError, match="methods"):
        SegEvalConfig(methods=("learned", "magic"))
