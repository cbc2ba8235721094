"""The unsupervised ClusterNet loss L = L_cluster + beta * L_reg (DeepPerimeter, beta = 1).

L_cluster = sum over pairs i < j of P(x_i, x_j) * D(x_i, x_j), with P = <p_i[:k], p_j[:k]> the
probability that both points are in the same plane cluster, and D a plane-distance that is zero
for two points of one plane. L_reg = sum over points of -log(sum_c<k p_i[c]), which stops the
network from sending every point to the no-plane channel k.

D: the paper prints D = (x_i - x_j).n_i + (x_j - x_i).n_j, which is negative for pairs on
different walls: for two opposite walls d metres apart whose normals face each other (into the
room, as in every closed room) it is -2d, i.e. it would reward merging them. We use the absolute
point-to-plane distances instead, each saturated at `cap_m`:

    D_ij = min(|(x_i - x_j).n_i|, cap_m) + min(|(x_j - x_i).n_j|, cap_m)

zero on one plane, positive across planes. The cap keeps the pairs of far-apart walls (easy to
tell apart) from outweighing close parallel walls (the hard case): without it, two opposite walls
8 m apart weigh 16 times more than two faces 0.5 m apart.

Normalisation: the sums are replaced by means (over the n(n-1)/2 pairs and over the n points), so
that beta = 1 weighs the two terms the same whatever n; the sums' ratio grows with n / 2.
Over-segmentation is not penalised: the perimeter stage merges clusters of one wall again.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

DEFAULT_CAP_M = 1.0


@dataclass(frozen=True)
class ClusterLoss:
    """Batch means of the loss terms (scalar tensors): total = cluster + beta * reg."""

    total: torch.Tensor
    cluster: torch.Tensor
    reg: torch.Tensor


def plane_distances(points_bn3: torch.Tensor, normals_bn3: torch.Tensor, cap_m: float = DEFAULT_CAP_M) -> torch.Tensor:
    """Symmetric pairwise plane distances D (see the module docstring), vectorised.

    Args:
        points_bn3: (b, n, 3) positions in metres (any origin). normals_bn3: (b, n, 3) unit normals.
        cap_m: saturation of each point-to-plane term, metres.

    Returns:
        (b, n, n) D in metres, zero on the diagonal.
    """
    # offset_bn[i] = x_i . n_i ; along_bnn[i, j] = x_j . n_i ; |(x_i - x_j) . n_i| = |offset_i - along_ij|.
    offset_bn = (points_bn3 * normals_bn3).sum(dim=2)
    along_bnn = normals_bn3 @ points_bn3.transpose(1, 2)
    to_plane_bnn = (offset_bn[:, :, None] - along_bnn).abs().clamp(max=cap_m)
    return to_plane_bnn + to_plane_bnn.transpose(1, 2)


def clusternet_loss(logits_bnc: torch.Tensor, points_bn3: torch.Tensor, normals_bn3: torch.Tensor,
                    beta: float = 1.0, cap_m: float = DEFAULT_CAP_M) -> ClusterLoss:
    """L_cluster + beta * L_reg of a batch of clouds.

    Args:
        logits_bnc: (b, n, k + 1) network logits; channel k is the no-plane channel.
        points_bn3: (b, n, 3) positions in metres. normals_bn3: (b, n, 3) unit normals (labels).
        beta: weight of L_reg. cap_m: see `plane_distances`.

    Returns:
        ClusterLoss of batch means of the per-pair mean of P * D and the per-point mean of -log.
    """
    n = logits_bnc.shape[1]
    log_probs_bnc = torch.log_softmax(logits_bnc, dim=2)
    plane_probs_bnk = log_probs_bnc[:, :, :-1].exp()
    same_bnn = plane_probs_bnk @ plane_probs_bnk.transpose(1, 2)
    distance_bnn = plane_distances(points_bn3, normals_bn3, cap_m)
    # D is symmetric with a zero diagonal: the sum over i < j is half the full sum.
    cluster_b = 0.5 * (same_bnn * distance_bnn).sum(dim=(1, 2)) / (n * (n - 1) / 2)
    reg_b = -torch.logsumexp(log_probs_bnc[:, :, :-1], dim=2).mean(dim=1)
    cluster, reg = cluster_b.mean(), reg_b.mean()
    return ClusterLoss(total=cluster + beta * reg, cluster=cluster, reg=reg)
