"""The OVE6D network: a shared convolutional backbone and three heads.

- viewpoint encoder (OVE): 1 conv, global pooling, FC -> 64-d L2-normalised embedding;
- in-plane orientation regression (IOR): on a pair of feature maps, 1 conv and 2 FC -> a unit
  2-vector ``(cos θ, sin θ)``;
- orientation consistency verification (OCV): a feature map rotated by θ (spatial transformer)
  concatenated with another, 2 conv, pooling, FC -> a score.

Convention: inputs are preprocessed crops (B, 1, S, S) (see :mod:`ove6d.preprocess`);
``θ`` rotates an image about its centre the way ``Rz(θ)`` turns the object about the optical
axis (clockwise on screen, since image y points down): ``query ≈ rotate(codebook_view, θ)``.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ove6d.config import check_fields
from ove6d.devices import module_device, to_numpy


@dataclass(frozen=True)
class NetworkConfig:
    """Architecture. ``preset('paper')`` is the paper's network (128 px, ~3.6M parameters)."""

    input_size: int = field(default=64, metadata={"help": "crop side in pixels"})
    width: int = field(default=32, metadata={"help": "channels of the first conv (paper: 64)"})
    embedding_dim: int = field(default=64, metadata={"help": "viewpoint embedding size"})
    ior_hidden: int = field(default=256, metadata={"help": "hidden FC size of the in-plane head"})

    def __post_init__(self) -> None:
        check_fields(self)
        if self.input_size % 16 or self.input_size < 32:
            raise ValueError(f"input_size must be a multiple of 16 and >= 32, got {self.input_size}")
        if self.width < 4:
            raise ValueError(f"width must be >= 4, got {self.width}")

    def to_json(self) -> dict:
        return asdict(self)


PRESETS = {
    "paper": NetworkConfig(input_size=128, width=64),
    "cpu": NetworkConfig(input_size=64, width=32),
    "tiny": NetworkConfig(input_size=32, width=8, ior_hidden=32),
}


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout),
                         nn.ReLU(inplace=True))


class Backbone(nn.Module):
    """8 conv 3×3 + BN + ReLU layers, residual where input and output shapes match.

    Shapes: (B, 1, S, S) -> (B, 4w, S/8, S/8).
    """

    def __init__(self, width: int) -> None:
        super().__init__()
        w = width
        plan = [(1, w, 2), (w, w, 1), (w, 2 * w, 2), (2 * w, 2 * w, 1), (2 * w, 4 * w, 2),
                (4 * w, 4 * w, 1), (4 * w, 4 * w, 1), (4 * w, 4 * w, 1)]
        self.layers = nn.ModuleList(_conv(cin, cout, s) for cin, cout, s in plan)
        self.residual = [cin == cout and s == 1 for cin, cout, s in plan]
        self.out_channels = 4 * w

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer, residual in zip(self.layers, self.residual):
            x = x + layer(x) if residual else layer(x)
        return x


class OVE6DNet(nn.Module):
    """Backbone + viewpoint encoder + in-plane regression + verification heads."""

    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        self.config = config
        self.backbone = Backbone(config.width)
        c = self.backbone.out_channels
        side = config.input_size // 16  # after the heads' stride-2 conv
        self.ove_conv = _conv(c, c // 2, 2)
        self.ove_fc = nn.Linear(c // 2, config.embedding_dim)
        self.ior_conv = _conv(2 * c, c // 8, 2)
        self.ior_fc = nn.Sequential(nn.Linear(c // 8 * side * side, config.ior_hidden),
                                    nn.ReLU(inplace=True), nn.Linear(config.ior_hidden, 2))
        self.ocv_conv = nn.Sequential(_conv(2 * c, c // 4, 2), _conv(c // 4, c // 4))
        self.ocv_fc = nn.Linear(c // 4, 1)

    def features(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 1, S, S) crops -> (B, C, S/8, S/8) feature maps (channels-last when the
        network's weights are, see :func:`for_inference`)."""
        if self.backbone.layers[0][0].weight.is_contiguous(memory_format=torch.channels_last):
            images = images.contiguous(memory_format=torch.channels_last)
        return self.backbone(images)

    def embed(self, features: torch.Tensor) -> torch.Tensor:
        """Feature maps -> (B, D) unit viewpoint embeddings."""
        pooled = self.ove_conv(features).mean(dim=(2, 3))
        return F.normalize(self.ove_fc(pooled), dim=1)

    def inplane(self, query_features: torch.Tensor, view_features: torch.Tensor) -> torch.Tensor:
        """(B, 2) unit ``(cos θ, sin θ)`` with ``query ≈ rotate(view, θ)``."""
        return self.inplane_from_terms(query_features, self.inplane_view_terms(view_features))

    def inplane_view_terms(self, view_features: torch.Tensor) -> torch.Tensor:
        """The view's share of the in-plane head's first convolution: (B, C, S/8, S/8) ->
        (B, C/8, S/16, S/16). That convolution reads the concatenated pair and has no bias, so
        it is the sum of a query term and this view term; a codebook stores the view terms."""
        conv = self.ior_conv[0]
        c = view_features.shape[1]
        return F.conv2d(view_features, conv.weight[:, c:], stride=conv.stride,
                        padding=conv.padding)

    def inplane_from_terms(self, query_features: torch.Tensor, view_terms: torch.Tensor
                           ) -> torch.Tensor:
        """(B, 2) unit ``(cos θ, sin θ)`` from query feature maps (B or 1, C, S/8, S/8) and
        view terms (B, C/8, S/16, S/16) of :meth:`inplane_view_terms`."""
        conv = self.ior_conv[0]
        c = query_features.shape[1]
        query_terms = F.conv2d(query_features, conv.weight[:, :c], stride=conv.stride,
                               padding=conv.padding)
        x = self.ior_conv[1:](query_terms + view_terms.to(query_terms.dtype))
        return F.normalize(self.ior_fc(x.flatten(1)), dim=1)

    def verify(self, query_features: torch.Tensor, rotated_view_features: torch.Tensor
               ) -> torch.Tensor:
        """(B,) consistency scores of a query with a view already rotated into alignment."""
        x = self.ocv_conv(torch.cat([rotated_view_features, query_features], dim=1))
        return self.ocv_fc(x.mean(dim=(2, 3))).squeeze(1)


def rotate_images(images: torch.Tensor, cos_sin: torch.Tensor) -> torch.Tensor:
    """Rotate (B, C, H, W) images or feature maps about their centres by θ given as (B, 2)
    ``(cos θ, sin θ)`` (spatial transformer, bilinear, zeros outside).

    Convention: an image content point at offset p from the centre moves to ``Rot(θ) p``.
    """
    cos, sin = cos_sin[:, 0], cos_sin[:, 1]
    # affine_grid maps output coordinates to input ones: the inverse rotation Rot(-θ).
    theta = torch.stack([torch.stack([cos, sin, torch.zeros_like(cos)], 1),
                         torch.stack([-sin, cos, torch.zeros_like(cos)], 1)], 1)
    grid = F.affine_grid(theta.to(images.dtype), list(images.shape), align_corners=False)
    return F.grid_sample(images, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


def angle_to_cos_sin(theta_rad: torch.Tensor) -> torch.Tensor:
    return torch.stack([torch.cos(theta_rad), torch.sin(theta_rad)], dim=1)


def cos_sin_to_angle(cos_sin: torch.Tensor) -> torch.Tensor:
    return torch.atan2(cos_sin[:, 1], cos_sin[:, 0])


@torch.no_grad()
def encode(model: OVE6DNet, crops: np.ndarray, batch_size: int = 256,
           keep_features: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """Embed crops (N, S, S) float32 in eval mode, on the device of the model's parameters:
    embeddings (N, D) float32 and, when asked, feature maps (N, C, S/8, S/8) float32 (NumPy, on
    the CPU)."""
    model.eval()
    device = module_device(model)
    embeddings, features = [], []
    for start in range(0, len(crops), batch_size):
        x = torch.from_numpy(np.ascontiguousarray(crops[start : start + batch_size]))[:, None]
        f = model.features(x.to(device, torch.float32))
        embeddings.append(to_numpy(model.embed(f)))
        if keep_features:
            features.append(to_numpy(f))
    emb = np.concatenate(embeddings) if embeddings else np.zeros((0, model.config.embedding_dim))
    return emb.astype(np.float32), (np.concatenate(features) if keep_features else None)


def for_inference(model: OVE6DNet) -> OVE6DNet:
    """An eval-mode copy of ``model`` for estimation and codebooks: each convolution of the
    backbone, the viewpoint encoder and the verification head folded with its batch norm into
    one, and the weights channels-last. The same function to float rounding (embeddings within
    ~2e-7), about twice as fast on CPU; not for training (no batch norm left). The in-plane
    head stays as it is: codebooks store its first convolution's view terms, which a folded
    convolution would change. A copy made from a copy is the same network."""
    fused = copy.deepcopy(model).eval()
    for block in [*fused.backbone.layers, fused.ove_conv, *fused.ocv_conv]:
        if isinstance(block[1], nn.BatchNorm2d):
            block[0] = nn.utils.fusion.fuse_conv_bn_eval(block[0], block[1])
            block[1] = nn.Identity()
    return fused.to(memory_format=torch.channels_last)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def _check_preset(name: str) -> NetworkConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown network preset {name!r}; choose from {sorted(PRESETS)}")
    return PRESETS[name]


def build_network(preset: str | NetworkConfig = "cpu") -> OVE6DNet:
    """A freshly initialised network from a preset name or a config."""
    config = _check_preset(preset) if isinstance(preset, str) else preset
    return OVE6DNet(config)

