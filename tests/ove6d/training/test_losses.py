import numpy as np
import pytest
import torch

from ove6d.network import angle_to_cos_sin, build_network
from ove6d.objects.library import make_object
from ove6d.training.losses import (
    inplane_loss,
    verification_loss,
    viewpoint_infonce_loss,
    viewpoint_margin_loss,
)
from ove6d.training.trainer import TrainConfig, compute_losses
from ove6d.training.triplets import TripletConfig, TripletSampler


def test_margin_losses_on_hand_computed_cases():
    a = torch.tensor([[1.0, 0.0]])
    pos = torch.tensor([[1.0, 0.0]])  # S = 1
    neg = torch.tensor([[0.0, 1.0]])  # S = 0
    assert viewpoint_margin_loss(a, pos, neg, 0.1).item() == pytest.approx(0.0)
    assert viewpoint_margin_loss(a, neg, pos, 0.1).item() == pytest.approx(1.1)
    assert verification_loss(torch.tensor([0.5]), torch.tensor([0.45])).item() == pytest.approx(0.05)


def test_infonce_ignores_flagged_pairs():
    q = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])  # views 0 and 2 look alike
    ignore = torch.zeros(3, 3, dtype=torch.bool)
    assert viewpoint_infonce_loss(q, q, ignore).item() > 0.4  # ~log 2 for rows 0 and 2
    ignore[0, 2] = ignore[2, 0] = True
    e = float(np.exp(-10.0))  # logits are cosine / 0.1
    expected = (2 * np.log(1 + e) + np.log(1 + 2 * e)) / 3
    assert viewpoint_infonce_loss(q, q, ignore).item() == pytest.approx(expected, rel=1e-3)


def test_inplane_loss_is_zero_at_the_true_angle():
    images = torch.rand(4, 1, 32, 32)
    true = angle_to_cos_sin(torch.tensor([0.1, 1.0, -2.0, 3.0]))
    assert inplane_loss(images, true, true).item() == pytest.approx(0.0, abs=1e-5)
    wrong = angle_to_cos_sin(torch.tensor([1.6, 2.5, -0.5, 1.4]))
    assert inplane_loss(images, wrong, true).item() > 0.01


def test_each_loss_decreases_on_a_fixed_batch():
    torch.manual_seed(0)
    objects = [make_object("mug", 0), make_object("box", 0), make_object("tool", 0)]
    sampler = TripletSampler(objects, 32, TripletConfig(objects_per_batch=3, views_per_object=6))
    batch = {k: torch.as_tensor(v) for k, v in
             sampler.sample(np.random.default_rng(0)).to_arrays().items()}
    sampler.close()
    model = build_network("tiny")
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    for vp_loss in ("infonce", "margin"):
        config = TrainConfig(vp_loss=vp_loss, bf16=False)
        first = {k: v.item() for k, v in compute_losses(model, batch, config).items()}
        for _ in range(25):
            losses = compute_losses(model, batch, config)
            optimizer.zero_grad()
            losses["loss"].backward()
            optimizer.step()
        last = {k: v.item() for k, v in compute_losses(model, batch, config).items()}
        for name in ("vp", "ior", "ocv"):
            # A hinge already at zero has nothing to lose; it may wake slightly while the
            # others are optimised, but stays far under its 0.1 margin.
            settled = first[name] == 0.0 and last[name] < 0.01
            assert last[name] < first[name] or settled, (vp_loss, name, first, last)
