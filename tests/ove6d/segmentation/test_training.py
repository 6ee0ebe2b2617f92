"""The segmenter's trainer on a small synthetic shard folder: it learns, checkpoints and
resumes exactly where an uninterrupted run would be."""

import csv
import json
from functools import partial

import numpy as np
import pytest
from safetensors.torch import load_file

from ove6d.files import write_atomically
from ove6d.segmentation.features import resample_labels, to_working
from ove6d.segmentation.network import SegNetConfig
from ove6d.segmentation.shards import shard_paths
from ove6d.segmentation.training import SegTrainConfig, train

from .scenes import boxes_on_a_table

TINY = SegNetConfig(width_px=64, channels=(4, 6, 8, 8))


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    """Three shards of two views: random boxes on a table, kept at 64 px."""
    folder = tmp_path_factory.mktemp("segdata")
    (folder / "dataset.json").write_text(json.dumps({"datagen": {"width_px": 64}}))
    rng = np.random.default_rng(0)
    for k in range(3):
        depth, labels, K = [], [], []
        for _ in range(2):
            boxes = []
            for _ in range(3):
                r, c = rng.integers(40, 380), rng.integers(40, 520)
                boxes.append((r, r + rng.integers(40, 90), c, c + rng.integers(40, 110)))
            d, lab, camera = boxes_on_a_table(boxes)
            work = to_working(d, camera, 64)
            depth.append(work.depth_m)
            labels.append(resample_labels(lab, work.depth_m.shape).astype(np.uint8))
            K.append(work.camera.K)
        write_atomically(folder / f"shard_{k:06d}.npz", partial(
            np.savez_compressed, depth_m=np.stack(depth), labels=np.stack(labels), K=np.stack(K)))
    return folder


def _config(shards, out, steps, **kw):
    settings = {"batch": 2, "val_shards": 1, "val_every": 4, "log_every": 2, "network": TINY,
                **kw}
    return SegTrainConfig(out_dir=str(out), data=str(shards), steps=steps, **settings)


def test_training_lowers_the_loss_and_logs_validation(shards, tmp_path):
    train(_config(shards, tmp_path / "run", 12, lr=5e-3))
    rows = list(csv.DictReader(open(tmp_path / "run" / "train_log.csv")))
    assert [int(r["step"]) for r in rows] == [2, 4, 6, 8, 10, 12]
    assert float(rows[-1]["loss"]) < float(rows[0]["loss"])
    assert rows[1]["val_overlap_f"] != "" and 0.0 <= float(rows[1]["val_overlap_f"]) <= 1.0
    state = json.loads((tmp_path / "run" / "state.json").read_text())
    assert state["step"] == 12 and state["network"]["width_px"] == 64


def test_a_paused_run_resumes_to_the_same_weights(shards, tmp_path):
    train(_config(shards, tmp_path / "whole", 6))
    train(_config(shards, tmp_path / "paused", 6, max_minutes=1e-9))  # stops after one step
    assert json.loads((tmp_path / "paused" / "state.json").read_text())["step"] == 1
    train(_config(shards, tmp_path / "paused", 6))
    whole = load_file(tmp_path / "whole" / "model.safetensors")
    resumed = load_file(tmp_path / "paused" / "model.safetensors")
    for name, tensor in whole.items():
        assert np.allclose(tensor.numpy(), resumed[name].numpy(), atol=1e-5), name


def test_shards_of_another_width_or_network_are_refused(shards, tmp_path):
    with pytest.raises(ValueError, match="64 px wide"):
        shard_paths(shards, 160)
    train(_config(shards, tmp_path / "run", 1))
    other = SegNetConfig(width_px=64, channels=(4, 6, 8, 12))
    with pytest.raises(ValueError, match="another network"):
        train(SegTrainConfig(out_dir=str(tmp_path / "run"), data=str(shards), steps=2,
                             val_shards=1, network=other))
    with pytest.raises(ValueError, match="held out"):
        train(_config(shards, tmp_path / "few", 1, val_shards=3))
