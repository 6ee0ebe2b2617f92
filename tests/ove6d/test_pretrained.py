import numpy as np
import pytest

from ove6d.network import encode
from ove6d.objects.library import make_object
from ove6d.pretrained import DEFAULT_WEIGHTS, load_pretrained, weights_id, weights_path
from ove6d.training.triplets import TripletSampler
from ove6d.transforms import fibonacci_sphere, random_rotations, viewpoint_rotations


def test_shipped_weights_load_small_and_identified():
    path = weights_path(DEFAULT_WEIGHTS)
    assert path.stat().st_size < 20 * 2**20
    model = load_pretrained()
    assert not model.training and model.weights_id == weights_id(path)
    with pytest.raises(FileNotFoundError, match="shipped"):
        load_pretrained("no-such-weights")


def test_truncated_or_non_finite_weights_are_refused_naming_the_file(tmp_path):
    import shutil

    import torch
    from safetensors.torch import load_file, save_file

    from ove6d.pretrained import load_network

    source = weights_path(DEFAULT_WEIGHTS)
    shutil.copyfile(source.with_suffix(".json"), tmp_path / "w.json")
    data = source.read_bytes()
    for size in (0, 7, 1000, len(data) // 2):
        (tmp_path / "w.safetensors").write_bytes(data[:size])
        with pytest.raises(ValueError, match="w.safetensors: not a readable .safetensors"):
            load_network(tmp_path / "w.safetensors")
    tensors = load_file(source)
    name = next(k for k, v in tensors.items() if v.is_floating_point())
    tensors[name] = torch.full_like(tensors[name], float("nan"))
    save_file(tensors, tmp_path / "w.safetensors")
    with pytest.raises(ValueError, match="NaN or inf"):
        load_network(tmp_path / "w.safetensors")


def test_shipped_weights_retrieve_viewpoints_of_an_unseen_object():
    """A regression test of the weights themselves: clean views of a test-split object find a
    codebook view within 20° far more often than chance (~3 % for 20° on 300 views)."""
    model = load_pretrained()
    obj = make_object("box", 9)  # test split: never trained on
    sampler = TripletSampler([obj, make_object("can", 9)], model.config.input_size)
    cb_crops, cb_R = sampler.render_crops(0, viewpoint_rotations(fibonacci_sphere(300)),
                                          5 * obj.diameter_m)
    R = random_rotations(np.random.default_rng(0), 20)
    q_crops, q_R = sampler.render_crops(0, R, 6 * obj.diameter_m)
    sampler.close()
    cb_e, _ = encode(model, cb_crops)
    q_e, _ = encode(model, q_crops)
    best = np.argmax(q_e @ cb_e.T, axis=1)
    errors = np.degrees([obj.symmetry.viewpoint_angles(q_R[i], cb_R[best[i]])[0, 0]
                         for i in range(len(R))])
    assert np.mean(errors <= 20) >= 0.6
