import json

from ove6d.apps.database_scale import main
from ove6d.codebook_db import CodebookDatabase
from ove6d.objects.library import make_object, split_keys
from ove6d.pretrained import load_pretrained


def test_a_large_and_a_small_database_answer_the_same_queries(tmp_path):
    network = load_pretrained()
    db = CodebookDatabase(tmp_path / "db")
    for family, seed in split_keys("test", 2)[:6]:  # three families, two objects each
        db.add(network, make_object(family, seed), views=40)
    out = tmp_path / "out"
    assert main(["--db-dir", str(db.root), "--small", "3", "--scenes", "2",
                 "--out-dir", str(out)]) == 0
    report = json.loads((out / "results.json").read_text())
    assert report["disk"]["objects"] == 6 and report["opening"]["objects"] == 6
    assert report["opening"]["opened_mb"] >= report["opening"]["base_mb"] > 0
    small, large = report["queries"]["small"], report["queries"]["large"]
    assert small["objects"] == 3 and large["objects"] == 6
    assert small["targets"] == large["targets"] >= 2
    # The same codebooks answer the same frames: the same poses, whatever else is loaded.
    assert small["add_recall"] == large["add_recall"]
    assert "large / small" in (out / "table.md").read_text()
