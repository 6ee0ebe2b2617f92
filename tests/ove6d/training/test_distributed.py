import csv
import subprocess
import sys

import numpy as np
import pytest

from ove6d.objects.library import make_object
from ove6d.training.distributed import World, world_from_env
from ove6d.training.triplets import TripletConfig, TripletSampler

TINY_RUN = ["train", "--preset", "tiny", "--steps", "6", "--per-family", "2",
            "--objects-per-batch", "4", "--views-per-object", "4", "--workers", "0",
            "--no-bf16", "--log-every", "1", "--val-every", "1000", "--seed", "3"]


def _train(out_dir, *extra, ranks=1):
    launcher = ([sys.executable, "-m", "torch.distributed.run", "--standalone",
                 "--nproc-per-node", str(ranks)] if ranks > 1 else [sys.executable])
    command = [*launcher, "-m", "ove6d.apps.cli", *TINY_RUN, "--out-dir", str(out_dir), *extra]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]


def _losses(out_dir):
    with open(out_dir / "train_log.csv") as f:
        return np.array([[float(row[k]) for k in ("loss", "vp", "ocv", "ior")]
                         for row in csv.DictReader(f)])


def test_two_ranks_with_half_batches_train_what_one_process_trains(tmp_path):
    """2 × B/2 under torchrun (gloo, synced batch norm, InfoNCE over the whole batch) gives
    the loss curve of 1 × B, also across a pause and a resume."""
    _train(tmp_path / "one")
    _train(tmp_path / "two", "--stop-at", "3", ranks=2)
    assert len(_losses(tmp_path / "two")) == 3
    _train(tmp_path / "two", ranks=2)  # resumes at step 3
    one, two = _losses(tmp_path / "one"), _losses(tmp_path / "two")
    assert one.shape == two.shape == (6, 4)
    np.testing.assert_allclose(two, one, rtol=5e-3, atol=1e-3)


def test_a_batch_is_the_union_of_its_parts():
    objects = [make_object("mug", 2), make_object("can", 2), make_object("box", 2)]
    sampler = TripletSampler(objects, 32, TripletConfig(objects_per_batch=4, views_per_object=3))
    try:
        whole = sampler.sample(np.random.default_rng([7, 1]))
        parts = [sampler.sample(np.random.default_rng([7, 1]), part, 2) for part in range(2)]
        with pytest.raises(ValueError, match="split the 4 objects"):
            sampler.sample(np.random.default_rng(0), 0, 3)
    finally:
        sampler.close()
    for key in ("anchors", "queries", "theta_rad", "object_index"):
        np.testing.assert_array_equal(
            np.concatenate([getattr(p, key) for p in parts]), getattr(whole, key))
    n = len(parts[0].anchors)
    np.testing.assert_array_equal(parts[1].ignore, whole.ignore[n:, n:])
    np.testing.assert_array_equal(parts[1].negative + n, whole.negative[n:])


def test_the_world_comes_from_torchrun_variables(monkeypatch):
    for name in ("RANK", "WORLD_SIZE", "LOCAL_WORLD_SIZE"):
        monkeypatch.delenv(name, raising=False)
    assert world_from_env() == World(0, 1, 1)
    monkeypatch.setenv("WORLD_SIZE", "4")
    monkeypatch.setenv("RANK", "3")
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "2")
    assert world_from_env() == World(3, 4, 2) and not world_from_env().main
    monkeypatch.setenv("RANK", "4")
    with pytest.raises(ValueError, match="rank 4 of 4"):
        world_from_env()
    monkeypatch.setenv("RANK", "two")
    with pytest.raises(ValueError, match="not integers"):
        world_from_env()


def test_ranks_that_cannot_share_a_batch_are_refused_before_joining(tmp_path, monkeypatch):
    from ove6d.training.trainer import TrainConfig, train

    monkeypatch.setenv("WORLD_SIZE", "3")
    monkeypatch.setenv("RANK", "0")
    with pytest.raises(ValueError, match="3 ranks cannot share the 4 objects"):
        train(TrainConfig(out_dir=str(tmp_path), preset="tiny"),
              TripletConfig(objects_per_batch=4))
