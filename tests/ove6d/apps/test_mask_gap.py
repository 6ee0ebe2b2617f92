import json

import numpy as np

from ove6d.apps.mask_gap import VARIANTS, main, mask_shares, target_masks


def test_the_five_masks_of_a_target_by_hand():
    true = np.zeros((6, 6), dtype=bool)
    true[1:4, 1:4] = True  # 9 pixels
    labels = np.zeros((6, 6), dtype=np.int32)
    labels[2:5, 2:5] = 2  # overlaps the object (4 pixels), bleeds 5, misses 5
    labels[0, 5] = 1  # another instance, not overlapping
    masks = target_masks(true, labels, np.zeros_like(labels))
    assert list(masks) == list(VARIANTS)
    assert (masks["predicted"] == (labels == 2)).all()
    assert not masks["planes-kept"].any()  # nothing overlaps: no instance
    assert (masks["no-bleed"] == ((labels == 2) & true)).all()
    assert (masks["no-miss"] == ((labels == 2) | true)).all()
    assert mask_shares(masks["predicted"], true) == {"iou": 4 / 14, "bleed": 5 / 9, "miss": 5 / 9}
    assert mask_shares(true, true) == {"iou": 1.0, "bleed": 0.0, "miss": 0.0}


def test_mask_gap_on_one_scene_writes_its_table(tmp_path):
    doc = tmp_path / "doc.md"
    assert main(["--scenes", "1", "--views", "300", "--db-dir", str(tmp_path / "db"),
                 "--out-dir", str(tmp_path), "--doc", str(doc)]) == 0
    rows = json.loads((tmp_path / "results.json").read_text())
    assert len(rows) >= 4 and set(VARIANTS) <= set(rows[0])
    assert all(r["gt"]["iou"] == 1.0 for r in rows)
    table = doc.read_text()
    assert table == (tmp_path / "table.md").read_text()
    assert "| no-bleed |" in table and "python -m ove6d.apps.mask_gap --scenes 1 --views 300" in table
