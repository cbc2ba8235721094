"""The 'clusternet' wall clusterer: ClusterNet labels, trimmed to their lines and split into
contiguous runs along each wall.

Each network cluster keeps only the points within `inlier_m` of its trimmed line (a cluster that
reaches round a corner loses the few points of the other wall, which would tilt its line).
ClusterNet's loss leaves collinear walls (the two top walls of a U, a wall interrupted by a door)
free to share one cluster, because they lie in one plane, so a cluster is then split where its
points, projected on the cluster's line, leave a gap wider than `gap_m`, as the RANSAC clusterer
does; runs with fewer than `min_points` points or shorter than `min_length_m` become -1.
With `recover` on, the points left on no cluster then get a second chance: sequential RANSAC
lines among them only (the non-learned clusterer's own algorithm), which finds the short walls
the network folded into a neighbouring wall's cluster and the trimming took away again (the
walls of the notches of L, T and U rooms). The perimeter stage then merges what belongs
together (over-segmentation is harmless there).
The defaults were chosen on validation rooms (seeds 20000+), not on the benchmark's rooms.
"""
from __future__ import annotations

import numpy as np
import torch

from ..errors import ConfigError, InputError
from ..perimeter.clustering import RansacLineClusterer
from ..perimeter.lines import fit_line, fit_line_trimmed
from .clusternet import labels_from_logits, normalise_points
from .weights import load_clusternet, model_files


def trim_to_lines(points_n2: np.ndarray, labels_n: np.ndarray, inlier_m: float, trim_m: float) -> np.ndarray:
    """Copy of `labels_n` where each cluster keeps only the points within `inlier_m` of its
    trimmed least-squares line (see lines.fit_line_trimmed; trim_m: its refit tolerance); the
    others, e.g. the few points of a neighbouring wall at a corner, become -1.

    Args:
        points_n2: (n, 2) metres. labels_n: (n,) int, -1 for no cluster.
    """
    out_n = labels_n.copy()
    for label in np.unique(labels_n[labels_n >= 0]):
        members_k = np.flatnonzero(labels_n == label)
        if len(members_k) < 2:
            continue
        line = fit_line_trimmed(points_n2[members_k], trim_m, n_rounds=3)
        out_n[members_k[line.distances_m(points_n2[members_k]) > inlier_m]] = -1
    return out_n


def split_contiguous(points_n2: np.ndarray, labels_n: np.ndarray, gap_m: float, min_points: int,
                     min_length_m: float = 0.0) -> np.ndarray:
    """Relabelled copy (0..m-1, -1 kept) of `labels_n` with each cluster cut at gaps > gap_m.

    Args:
        points_n2: (n, 2) metres. labels_n: (n,) int, -1 for no cluster.
        gap_m: largest along-line gap inside one run. min_points / min_length_m: runs with fewer
            points or a shorter extent along the line (metres) become -1.
    """
    out_n = np.full(len(labels_n), -1, dtype=np.int64)
    n_runs = 0
    for label in np.unique(labels_n[labels_n >= 0]):
        members_k = np.flatnonzero(labels_n == label)
        if len(members_k) < min_points:
            continue
        t_k = fit_line(points_n2[members_k]).project_m(points_n2[members_k])
        order_k = np.argsort(t_k)
        t_sorted_k = t_k[order_k]
        breaks = np.flatnonzero(np.diff(t_sorted_k) > gap_m) + 1
        for run, t_run in zip(np.split(members_k[order_k], breaks), np.split(t_sorted_k, breaks)):
            if len(run) >= min_points and t_run[-1] - t_run[0] >= min_length_m:
                out_n[run] = n_runs
                n_runs += 1
    return out_n


def recover_leftovers(points_n2: np.ndarray, labels_n: np.ndarray, clusterer: RansacLineClusterer,
                      rng: np.random.Generator) -> np.ndarray:
    """Copy of `labels_n` where the walls `clusterer` finds among the unlabelled points (-1) become
    new clusters, numbered after the existing ones.

    Args:
        points_n2: (n, 2) metres. labels_n: (n,) int, -1 for no cluster. rng: the clusterer's draws.
    """
    leftover_k = np.flatnonzero(labels_n < 0)
    if len(leftover_k) < clusterer.min_points:
        return labels_n
    found_k = clusterer.cluster(points_n2[leftover_k], rng)
    out_n = labels_n.copy()
    out_n[leftover_k[found_k >= 0]] = labels_n.max(initial=-1) + 1 + found_k[found_k >= 0]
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
        inlier_m: points farther from their cluster's line become -1 (metres); trim_m: tolerance
            of the trimmed line refit (metres). gap_m: along-line gap (metres) that splits a
            cluster. min_points / min_length_m: smallest run kept (points / metres).
        device: torch device of the forward pass.
        bf16: forward pass under bfloat16 autocast (as trained); None: when the CPU has native bf16
            matrix units (AMX / AVX512-BF16) or on cuda, about 2x faster, same labels in practice.
        recover: look for walls among the points left on no cluster (see recover_leftovers), with
            the same inlier_m, gap_m, min_points and min_length_m.
    """

    def __init__(self, model_dir: str | None = None, inlier_m: float = 0.06, trim_m: float = 0.1,
                 gap_m: float = 0.4, min_points: int = 20, min_length_m: float = 0.6, device: str = 'cpu',
                 bf16: bool | None = None, recover: bool = True) -> None:
        if min(inlier_m, trim_m, gap_m) <= 0 or min_points < 2 or min_length_m < 0:
            raise ConfigError(f'ClusterNet clusterer needs inlier_m, trim_m, gap_m > 0, min_points >= 2 and '
                              f'min_length_m >= 0; got inlier_m={inlier_m}, trim_m={trim_m}, gap_m={gap_m}, '
                              f'min_points={min_points}, min_length_m={min_length_m}')
        self.model = load_clusternet(model_files(model_dir), device)
        self.device = device
        self.bf16 = native_bf16(device) if bf16 is None else bool(bf16)
        self.gap_m = gap_m
        self.min_points = min_points
        self.min_length_m = min_length_m
        self.inlier_m = inlier_m
        self.trim_m = trim_m
        self.recover = (RansacLineClusterer(inlier_m=inlier_m, min_points=min_points, min_length_m=min_length_m,
                                            gap_m=gap_m) if recover else None)

    def cluster(self, points_n2: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Labels (n,) int: 0..m-1 per wall run, -1 for points on no wall (rng: draws of the recovery only)."""
        points_n2 = np.asarray(points_n2, dtype=np.float64)
        if points_n2.ndim != 2 or points_n2.shape[1] != 2 or len(points_n2) < 2 or not np.isfinite(points_n2).all():
            raise InputError(f'ClusterNet needs finite (n >= 2, 2) wall points in metres, got shape {points_n2.shape}')
        with torch.inference_mode(), torch.autocast(torch.device(self.device).type, dtype=torch.bfloat16,
                                                    enabled=self.bf16):
            inputs_1n3 = normalise_points(torch.from_numpy(points_n2[None]).float().to(self.device))
            logits_nc = self.model(inputs_1n3)[0].float()
        labels_n = trim_to_lines(points_n2, labels_from_logits(logits_nc), self.inlier_m, self.trim_m)
        labels_n = split_contiguous(points_n2, labels_n, self.gap_m, self.min_points, self.min_length_m)
        return labels_n if self.recover is None else recover_leftovers(points_n2, labels_n, self.recover, rng)
