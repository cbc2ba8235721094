"""The 'clusternet' wall clusterer: ClusterNet labels, split into contiguous runs along each wall.

ClusterNet's loss leaves collinear walls (the two top walls of a U, a wall interrupted by a door)
free to share one cluster, because they lie in one plane. A cluster is therefore split where its
points, projected on the cluster's line, leave a gap wider than `gap_m`, as the RANSAC clusterer
does; runs smaller than `min_points` become -1. The perimeter stage then merges what belongs
together (over-segmentation is harmless there).
"""
from __future__ import annotations

import numpy as np
import torch

from ..errors import ConfigError, InputError
from ..perimeter.lines import fit_line
from .clusternet import labels_from_logits, normalise_points
from .weights import load_clusternet, model_files


def split_contiguous(points_n2: np.ndarray, labels_n: np.ndarray, gap_m: float, min_points: int) -> np.ndarray:
    """Relabelled copy (0..m-1, -1 kept) of `labels_n` with each cluster cut at gaps > gap_m.

    Args:
        points_n2: (n, 2) metres. labels_n: (n,) int, -1 for no cluster.
        gap_m: largest along-line gap inside one run. min_points: smaller runs become -1.
    """
    out_n = np.full(len(labels_n), -1, dtype=np.int64)
    n_runs = 0
    for label in np.unique(labels_n[labels_n >= 0]):
        members_k = np.flatnonzero(labels_n == label)
        if len(members_k) < min_points:
            continue
        t_k = fit_line(points_n2[members_k]).project_m(points_n2[members_k])
        order_k = np.argsort(t_k)
        for run in np.split(members_k[order_k], np.flatnonzero(np.diff(t_k[order_k]) > gap_m) + 1):
            if len(run) >= min_points:
                out_n[run] = n_runs
                n_runs += 1
    return out_n


def native_bf16(device: str) -> bool:
    """Whether bfloat16 matrix products are fast on `device` (cuda, or a CPU with AMX / AVX512-BF16)."""
    if torch.device(device).type == 'cuda':
        return True
    return bool(torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported())


class ClusterNetClusterer:
    """WallClusterer backed by the shipped ClusterNet.

    Args:
        model_dir: folder with clusternet.pt and its manifest (default: see weights.model_files).
        gap_m: along-line gap (metres) that splits a cluster. min_points: smallest run kept.
        device: torch device of the forward pass.
        bf16: forward pass under bfloat16 autocast (as trained); None: when the CPU has native bf16
            matrix units (AMX / AVX512-BF16) or on cuda, about 2x faster, same labels in practice.
    """

    def __init__(self, model_dir: str | None = None, gap_m: float = 0.4, min_points: int = 10,
                 device: str = 'cpu', bf16: bool | None = None) -> None:
        if gap_m <= 0 or min_points < 2:
            raise ConfigError(f'ClusterNet clusterer needs gap_m > 0 and min_points >= 2, got gap_m={gap_m}, '
                              f'min_points={min_points}')
        self.model = load_clusternet(model_files(model_dir), device)
        self.device = device
        self.bf16 = native_bf16(device) if bf16 is None else bool(bf16)
        self.gap_m = gap_m
        self.min_points = min_points

    def cluster(self, points_n2: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Labels (n,) int: 0..m-1 per wall run, -1 for points on no wall (rng is unused: deterministic)."""
        points_n2 = np.asarray(points_n2, dtype=np.float64)
        if points_n2.ndim != 2 or points_n2.shape[1] != 2 or len(points_n2) < 2 or not np.isfinite(points_n2).all():
            raise InputError(f'ClusterNet needs finite (n >= 2, 2) wall points in metres, got shape {points_n2.shape}')
        with torch.inference_mode(), torch.autocast(torch.device(self.device).type, dtype=torch.bfloat16,
                                                    enabled=self.bf16):
            inputs_1n3 = normalise_points(torch.from_numpy(points_n2[None]).float().to(self.device))
            logits_nc = self.model(inputs_1n3)[0].float()
        return split_contiguous(points_n2, labels_from_logits(logits_nc), self.gap_m, self.min_points)
