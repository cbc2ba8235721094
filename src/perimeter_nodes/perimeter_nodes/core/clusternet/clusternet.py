"""ClusterNet (DeepPerimeter, Phalak et al.): unsupervised PointNet clustering of wall points.

PointNet segmentation network: a shared per-point MLP 3-64-128-1024, the max-pooled 1024-d global
feature concatenated to each point's 64-d feature, a head 1088-256-128, the paper's two additional
128->128 layers, and a final layer to k + 1 logits per point; channel k (the last) is for points
that fit no plane. Every layer is a 1x1 convolution (shared over points) with batch norm and ReLU,
except the last; the layers are written as linear maps on channels-last (b, n, c) tensors, which
run faster on CPU than 1x1 Conv1d. The head's first layer is computed as W_local f_i + W_global g: the same linear
map as a 1x1 convolution of the concatenation [f_i; g], with the global part evaluated once per
cloud instead of once per point (it dominates the cost otherwise).

Input: normalised (x, y, 0) of the culled 2D wall points, see `normalise_points`; the perimeter
stage clusters XY only and every wall is vertical, so height carries no information on which wall
a point belongs to, and the third channel of the paper's 3D input is kept at zero.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ..errors import ConfigError


class _PointLayer(nn.Module):
    """Shared per-point linear map + batch norm + ReLU: (m, in) -> (m, out) for m = b * n points."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.linear = nn.Linear(in_channels, out_channels, bias=False)
        self.norm = nn.BatchNorm1d(out_channels)

    def forward(self, features_mi: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.norm(self.linear(features_mi)))


class ClusterNet(nn.Module):
    """Per-point cluster logits of a point cloud.

    Args:
        n_clusters: k, the number of plane clusters; the output has k + 1 channels.

    Shape:
        forward: points_bn3 (b, n, 3) normalised coordinates -> logits_bnc (b, n, k + 1).
    """

    def __init__(self, n_clusters: int = 16) -> None:
        super().__init__()
        if n_clusters < 2:
            raise ConfigError(f'ClusterNet needs n_clusters >= 2, got {n_clusters}')
        self.n_clusters = n_clusters
        self.local = _PointLayer(3, 64)
        self.encoder = nn.Sequential(_PointLayer(64, 128), _PointLayer(128, 1024))
        self.head_local = nn.Linear(64, 256, bias=False)
        self.head_global = nn.Linear(1024, 256, bias=False)
        self.head_norm = nn.BatchNorm1d(256)
        self.head = nn.Sequential(_PointLayer(256, 128), _PointLayer(128, 128), _PointLayer(128, 128),
                                  nn.Linear(128, n_clusters + 1))

    def forward(self, points_bn3: torch.Tensor) -> torch.Tensor:
        b, n, _ = points_bn3.shape
        local_m64 = self.local(points_bn3.reshape(b * n, 3))
        global_b1024 = self.encoder(local_m64).reshape(b, n, -1).amax(dim=1)
        hidden_bn256 = self.head_local(local_m64).reshape(b, n, -1) + self.head_global(global_b1024)[:, None, :]
        hidden_m256 = torch.relu(self.head_norm(hidden_bn256.reshape(b * n, -1)))
        return self.head(hidden_m256).reshape(b, n, -1)


def normalise_points(points_bn2: torch.Tensor) -> torch.Tensor:
    """Network input of 2D wall points: each cloud centred on its mean and divided by its largest
    distance to it (the room fills the unit disc whatever its position and size), z channel zero.

    Args:
        points_bn2: (b, n, 2) XY in metres.

    Returns:
        (b, n, 3) (x, y, 0), unitless, same dtype and device.
    """
    centred_bn2 = points_bn2 - points_bn2.mean(dim=1, keepdim=True)
    radius_b11 = centred_bn2.norm(dim=2).amax(dim=1)[:, None, None].clamp(min=1e-6)
    return torch.nn.functional.pad(centred_bn2 / radius_b11, (0, 1))


def labels_from_logits(logits_nc: torch.Tensor) -> np.ndarray:
    """Hard labels (n,) int64: argmax over the first k channels, -1 where the no-plane channel wins.

    Args:
        logits_nc: (n, k + 1) logits of one cloud.
    """
    best_n = logits_nc.argmax(dim=1)
    no_plane = best_n == logits_nc.shape[1] - 1
    return torch.where(no_plane, -1, best_n).cpu().numpy().astype(np.int64)
