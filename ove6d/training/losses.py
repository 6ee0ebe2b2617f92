"""OVE6D training losses.

Shapes: embeddings (N, D) unit-norm; images (N, 1, S, S); angles as (N, 2) ``(cos, sin)``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ove6d.network import rotate_images


def viewpoint_margin_loss(anchor: torch.Tensor, positive: torch.Tensor, negative: torch.Tensor,
                          margin: float = 0.1) -> torch.Tensor:
    """The paper's ranking loss ``max(S(v, v_γ) - S(v, v_θ) + m, 0)``, mean over the batch."""
    s_pos = (anchor * positive).sum(dim=1)
    s_neg = (anchor * negative).sum(dim=1)
    return F.relu(s_neg - s_pos + margin).mean()


def viewpoint_infonce_loss(queries: torch.Tensor, anchors: torch.Tensor, ignore: torch.Tensor,
                           temperature: float = 0.1) -> torch.Tensor:
    """In-batch contrastive loss: query i must match anchor i against every other anchor, except
    pairs flagged in ``ignore`` (N, N) (same viewpoint up to symmetry). Both directions."""
    logits = queries @ anchors.T / temperature
    logits = logits.masked_fill(ignore, float("-inf"))
    target = torch.arange(len(queries), device=queries.device)
    return 0.5 * (F.cross_entropy(logits, target) + F.cross_entropy(logits.T, target))


def inplane_loss(images: torch.Tensor, predicted: torch.Tensor, true: torch.Tensor) -> torch.Tensor:
    """``-log((1 + S) / 2)`` with S the cosine similarity of the images rotated by the predicted
    and by the true in-plane angle (the paper's image-space loss: symmetric objects are not
    penalised for an angle that looks the same)."""
    a = rotate_images(images, predicted).flatten(1)
    b = rotate_images(images, true).flatten(1)
    cos = F.cosine_similarity(a, b, dim=1, eps=1e-6)
    return -torch.log((1.0 + cos).clamp_min(1e-6) / 2.0).mean()


def verification_loss(score_positive: torch.Tensor, score_negative: torch.Tensor,
                      margin: float = 0.1) -> torch.Tensor:
    """The paper's ranking loss ``max(s_γ - s_θ + m, 0)``."""
    return F.relu(score_negative - score_positive + margin).mean()
