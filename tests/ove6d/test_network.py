import numpy as np
import pytest
import torch

from ove6d.camera import Camera
from ove6d.network import (
    PRESETS,
    NetworkConfig,
    angle_to_cos_sin,
    build_network,
    cos_sin_to_angle,
    count_parameters,
    encode,
    rotate_images,
)
from ove6d.transforms import inplane_rotation


@pytest.mark.parametrize("name", ["tiny", "cpu"])
def test_shapes(name):
    model = build_network(name).eval()
    size = PRESETS[name].input_size
    x = torch.rand(3, 1, size, size)
    f = model.features(x)
    assert f.shape == (3, 4 * PRESETS[name].width, size // 8, size // 8)
    e = model.embed(f)
    assert e.shape == (3, 64)
    torch.testing.assert_close(e.norm(dim=1), torch.ones(3))
    cs = model.inplane(f, f)
    assert cs.shape == (3, 2)
    torch.testing.assert_close(cs.norm(dim=1), torch.ones(3))
    assert model.verify(f, f).shape == (3,)


def test_parameter_counts():
    paper = count_parameters(build_network("paper"))
    assert 3.0e6 < paper < 4.0e6  # the paper: 3.78M
    assert count_parameters(build_network("cpu")) < 1.0e6


def test_rotate_images_matches_inplane_rotation_convention():
    # A point right of the principal point: Rz(90°) moves it below (image y points down).
    size = 33
    image = torch.zeros(1, 1, size, size)
    image[0, 0, 16, 26] = 1.0  # row 16 (centre), column 26 (right of centre)
    turned = rotate_images(image, angle_to_cos_sin(torch.tensor([np.pi / 2])))
    row, col = np.unravel_index(int(turned.argmax()), (size, size))
    camera = Camera(size, size, 100.0, 100.0, 16.0, 16.0)
    point = camera.pixel_rays(np.array([[26.0, 16.0]]))
    u, v = camera.project((inplane_rotation(np.pi / 2) @ point.T).T)[0]
    assert (row, col) == (round(v), round(u)) == (26, 16)


def test_rotation_round_trip_and_angle_helpers():
    yy, xx = torch.meshgrid(torch.arange(32.0), torch.arange(32.0), indexing="ij")
    blob = torch.exp(-((yy - 12.0) ** 2 + (xx - 19.0) ** 2) / 20.0)  # smooth, off-centre
    image = blob.expand(2, 3, 32, 32)
    cs = angle_to_cos_sin(torch.tensor([0.7, -2.0]))
    torch.testing.assert_close(cos_sin_to_angle(cs), torch.tensor([0.7, -2.0]))
    turned = rotate_images(image, cs)
    assert (turned - image).abs().max() > 0.5  # it moved
    back = rotate_images(turned, angle_to_cos_sin(-cos_sin_to_angle(cs)))
    assert (back - image).abs().max() < 0.05  # bilinear resampling twice


def test_encode_numpy_batches():
    model = build_network("tiny")
    crops = np.random.default_rng(0).random((5, 32, 32), dtype=np.float32)
    emb, feat = encode(model, crops, batch_size=2, keep_features=True)
    assert emb.shape == (5, 64) and feat.shape == (5, 32, 4, 4)
    emb1, _ = encode(model, crops[:1])
    np.testing.assert_allclose(emb1, emb[:1], atol=1e-5)


def test_bad_configs():
    with pytest.raises(ValueError, match="multiple of 16"):
        NetworkConfig(input_size=40)
    with pytest.raises(ValueError, match="unknown network preset"):
        build_network("huge")


def test_the_inference_copy_computes_the_same_network_and_leaves_the_original_trainable():
    from ove6d.network import for_inference

    model = build_network("cpu")
    model.train()
    images = torch.randn(6, 1, model.config.input_size, model.config.input_size)
    model.features(images)  # the batch norms leave their initial statistics
    model.eval()
    fast = for_inference(model)
    with torch.no_grad():
        f, g = model.features(images), fast.features(images)
        np.testing.assert_allclose(g.numpy(), f.numpy(), atol=1e-5)
        np.testing.assert_allclose(fast.embed(g).numpy(), model.embed(f).numpy(), atol=1e-5)
        np.testing.assert_allclose(fast.verify(g, g).numpy(), model.verify(f, f).numpy(),
                                   atol=1e-5)
        flipped = torch.flip(g, dims=[0]), torch.flip(f, dims=[0])
        np.testing.assert_allclose(fast.inplane(g, flipped[0]).numpy(),
                                   model.inplane(f, flipped[1]).numpy(), atol=1e-5)
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())  # untouched
    assert sum(isinstance(m, torch.nn.BatchNorm2d) for m in fast.modules()) == 1  # the IOR head
    assert g.is_contiguous(memory_format=torch.channels_last)
    again = for_inference(fast)
    with torch.no_grad():
        np.testing.assert_array_equal(again.features(images).numpy(), g.numpy())
