import csv
import json

import pytest
import torch
from safetensors.torch import load_file

from ove6d.apps.cli import main
from ove6d.objects.library import HELDOUT_FAMILIES, NETWORK_FAMILIES, TRAIN_FAMILIES, split_of
from ove6d.pretrained import export_run, load_network, weights_id
from ove6d.training.trainer import TrainConfig, train, training_objects
from ove6d.training.triplets import TripletConfig

SMALL = TripletConfig(objects_per_batch=2, views_per_object=4)


def _config(out, steps, **kw):
    kw = {"preset": "tiny", **kw}
    return TrainConfig(out_dir=str(out), steps=steps, per_family=1, workers=0,
                       threads=1, log_every=1, val_every=2, **kw)


def test_resumed_run_equals_an_uninterrupted_one(tmp_path):
    torch.manual_seed(0)
    straight = train(_config(tmp_path / "straight", 4), SMALL)
    train(_config(tmp_path / "resumed", 4, stop_at=2), SMALL)
    assert json.loads((tmp_path / "resumed" / "state.json").read_text())["step"] == 2
    resumed = train(_config(tmp_path / "resumed", 4), SMALL)
    a = load_file(straight / "model.safetensors")
    b = load_file(resumed / "model.safetensors")
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=1e-5, atol=1e-6)
    rows = list(csv.DictReader((resumed / "train_log.csv").open()))
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4]
    assert rows[1]["val_top1"] != ""  # validation every 2 steps
    assert json.loads((resumed / "state.json").read_text())["step"] == 4


def test_export_and_load_weights(tmp_path):
    run = train(_config(tmp_path / "run", 1), SMALL)
    path = export_run(run, "test-weights", tmp_path / "weights")
    model = load_network(path)
    assert model.config.input_size == 32 and not model.training
    assert model.weights_id == weights_id(path) and len(model.weights_id) == 16
    (tmp_path / "weights" / "test-weights.json").write_text("{not json")
    with pytest.raises(ValueError, match="not a network config"):
        load_network(path)


def test_foreign_weights_are_refused(tmp_path):
    run = train(_config(tmp_path / "run", 1), SMALL)
    path = export_run(run, "w", tmp_path / "weights")
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["network"]["width"] = 16
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="do not fit"):
        load_network(path)
    path.with_suffix(".json").unlink()
    with pytest.raises(FileNotFoundError, match="config"):
        load_network(path)


def test_bad_train_options():
    with pytest.raises(ValueError, match="vp_loss"):
        TrainConfig(vp_loss="triplet")
    with pytest.raises(ValueError, match="preset"):
        TrainConfig(preset="giant")
    with pytest.raises(ValueError, match="families"):
        TrainConfig(families="everything")
    with pytest.raises(SystemExit) as info:  # argparse lists the choices
        main(["train", "--preset", "giant"])
    assert info.value.code == 2


def test_training_objects_come_from_the_chosen_family_set_and_never_the_held_out_ones():
    network = training_objects(1, "train", "network")
    tabletop = training_objects(1, "train", "tabletop")
    assert [o.family for o in network] == list(NETWORK_FAMILIES)
    assert [o.family for o in tabletop] == list(TRAIN_FAMILIES)
    assert len(NETWORK_FAMILIES) >= 3 * len(TRAIN_FAMILIES)
    for obj in network + training_objects(1, "val", "network"):
        assert obj.family not in HELDOUT_FAMILIES
        assert split_of(obj.family, obj.seed) in ("train", "val")


def test_fine_tuning_starts_from_the_given_weights(tmp_path):
    base = export_run(train(_config(tmp_path / "base", 2), SMALL), "base", tmp_path / "w")
    frozen = {"lr": 0.0, "lr_min": 0.0, "weight_decay": 0.0}  # one step that moves nothing
    tuned = train(_config(tmp_path / "tuned", 1, init=str(base), **frozen), SMALL)
    fresh = train(_config(tmp_path / "fresh", 1, seed=1, **frozen), SMALL)
    parameters = {name for name, _ in load_network(base).named_parameters()}
    a, b, c = (load_file(p) for p in (base, tuned / "model.safetensors",
                                      fresh / "model.safetensors"))
    for key in parameters:
        torch.testing.assert_close(a[key], b[key])
    assert any(not torch.equal(a[key], c[key]) for key in parameters)
    with pytest.raises(ValueError, match="network"):
        train(_config(tmp_path / "other", 1, init=str(base), preset="cpu"), SMALL)


def test_datagen_shards_train_like_rendered_batches(tmp_path):
    from ove6d.apps.datagen import DatagenConfig, generate
    from ove6d.training.datagen import load_shard

    data = generate(DatagenConfig(out_dir=str(tmp_path / "data"), batches=2, input_size=32,
                                  per_family=1, seed=0), SMALL)
    shards = sorted(data.glob("shard_*.npz"))
    assert len(shards) == 2
    meta = json.loads((data / "dataset.json").read_text())
    assert len(meta["objects"]) == 10 and "mug" not in {o["family"] for o in meta["objects"]}
    arrays = load_shard(shards[0])
    assert arrays["anchors"].shape == (8, 32, 32) and arrays["ignore"].dtype == bool
    # Shard k is batch k of the on-the-fly sampler: the same training either way.
    from_disk = train(_config(tmp_path / "disk", 2, data=str(data)), SMALL)
    rendered = train(_config(tmp_path / "render", 2), SMALL)
    a, b = load_file(from_disk / "model.safetensors"), load_file(rendered / "model.safetensors")
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="px"):
        train(_config(tmp_path / "bad", 2, data=str(data), preset="cpu"), SMALL)
    with pytest.raises(ValueError, match="other settings"):  # no mixing into an old folder
        generate(DatagenConfig(out_dir=str(data), batches=3, input_size=32, per_family=1,
                               seed=1), SMALL)


def test_the_preset_choices_are_the_network_presets():
    from typing import get_type_hints

    from ove6d.config import literal_choices
    from ove6d.network import PRESETS

    assert set(literal_choices(get_type_hints(TrainConfig)["preset"])) == set(PRESETS)
