"""Clustering of culled wall points (XY of `map`, metres) into wall instances.

Every clusterer implements `WallClusterer.cluster(points_n2, rng) -> labels_n` (int, -1 for
points on no wall) and is built by name through `make_clusterer(name, **kw)`. A learned
clusterer (the paper's ClusterNet) registers itself with `register_clusterer('clusternet', cls)`
and becomes selectable by the same `clusterer` parameter as the default 'ransac'.
"""
from __future__ import annotations

import importlib
from typing import Callable, Protocol

import numpy as np

from ..errors import ConfigError
from .lines import fit_line


class WallClusterer(Protocol):
    """Assigns each 2D wall point to a wall instance."""

    def cluster(self, points_n2: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Labels (n,) int: 0..k-1 for the k walls found, -1 for points on no wall."""


_REGISTRY: dict[str, Callable[..., WallClusterer]] = {}

# Clusterers living in modules too heavy to import up front (torch): imported on first use.
_PLUGIN_MODULES = {'clusternet': 'perimeter_nodes.core.clusternet'}


def register_clusterer(name: str, factory: Callable[..., WallClusterer]) -> None:
    """Make `factory(**kw)` available as `make_clusterer(name, **kw)`."""
    if name in _REGISTRY and _REGISTRY[name] is not factory:
        raise ConfigError(f'a clusterer named {name!r} is already registered; pick another name')
    _REGISTRY[name] = factory


def available_clusterers() -> tuple[str, ...]:
    """Names make_clusterer accepts (registered, or registered by a plugin module on first use)."""
    return tuple(sorted(set(_REGISTRY) | set(_PLUGIN_MODULES)))


def make_clusterer(name: str, **kw) -> WallClusterer:
    """The clusterer registered as `name`, built with keyword parameters `kw`."""
    if name not in _REGISTRY and name in _PLUGIN_MODULES:
        importlib.import_module(_PLUGIN_MODULES[name])
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise ConfigError(f'unknown clusterer {name!r}; available: {", ".join(available_clusterers())} '
                          '(a clusterer of another module registers itself when that module is imported)') from None
    try:
        return factory(**kw)
    except TypeError as err:
        raise ConfigError(f'bad parameters for clusterer {name!r}: {err}') from err


class RansacLineClusterer:
    """Sequential RANSAC of 2D lines, each line's inliers split into contiguous segments.

    inlier_m: point-to-line tolerance; min_points / min_length_m: smallest wall kept;
    gap_m: an along-line gap wider than this splits a line into two walls (collinear walls
    of a U room, or one wall interrupted by a door, which the polygon stage merges again);
    min_run_m / bridge_m: a run of a line shorter than min_length_m is kept too, down to
    min_run_m, where the line's runs at most bridge_m apart are together min_length_m long (the
    wall either side of a door, a wall seen only near its corners), and those runs are one wall;
    n_hypotheses: line hypotheses per round, scored on score_sample random points; max_walls:
    rounds at most.
    """

    def __init__(self, inlier_m: float = 0.06, min_points: int = 15, min_length_m: float = 0.4,
                 gap_m: float = 0.4, n_hypotheses: int = 256, score_sample: int = 320,
                 max_walls: int = 40, min_run_m: float = 0.15, bridge_m: float = 1.2) -> None:
        if inlier_m <= 0 or min_length_m < 0 or gap_m <= 0 or min_run_m < 0 or bridge_m < 0:
            raise ConfigError(f'RANSAC clusterer needs inlier_m > 0, gap_m > 0, min_length_m, min_run_m and '
                              f'bridge_m >= 0; got inlier_m={inlier_m}, gap_m={gap_m}, min_length_m={min_length_m}, '
                              f'min_run_m={min_run_m}, bridge_m={bridge_m}')
        if min_points < 2 or n_hypotheses < 1 or score_sample < 2 or max_walls < 1:
            raise ConfigError(f'RANSAC clusterer needs min_points >= 2, n_hypotheses >= 1, score_sample >= 2, '
                              f'max_walls >= 1; got {min_points}, {n_hypotheses}, {score_sample}, {max_walls}')
        self.inlier_m = inlier_m
        self.min_points = min_points
        self.min_length_m = min_length_m
        self.gap_m = gap_m
        self.min_run_m = min_run_m
        self.bridge_m = bridge_m
        self.n_hypotheses = n_hypotheses
        self.score_sample = score_sample
        self.max_walls = max_walls

    def _best_line_inliers(self, points_m2: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Boolean inliers of the line hypothesis (through two random points) with most support.

        Hypotheses are scored on a random sample of at most `score_sample` points, and the
        winner's inliers, refined by a least-squares fit, are taken among all points.
        """
        m = len(points_m2)
        i_h = rng.integers(0, m, self.n_hypotheses)
        j_h = rng.integers(0, m, self.n_hypotheses)
        d_h2 = points_m2[j_h] - points_m2[i_h]
        length_h = np.linalg.norm(d_h2, axis=1)
        valid = length_h > 1e-6
        if not valid.any():
            return np.zeros(m, dtype=bool)
        normal_h2 = np.stack([-d_h2[valid, 1], d_h2[valid, 0]], axis=1) / length_h[valid, None]
        offset_h = np.einsum('hd,hd->h', normal_h2, points_m2[i_h[valid]])
        scored_s2 = points_m2 if m <= self.score_sample else points_m2[rng.choice(m, self.score_sample, replace=False)]
        support_h = (np.abs(normal_h2 @ scored_s2.T - offset_h[:, None]) <= self.inlier_m).sum(axis=1)
        best = int(np.argmax(support_h))
        inliers = np.abs(points_m2 @ normal_h2[best] - offset_h[best]) <= self.inlier_m
        if inliers.sum() < 2:
            return inliers
        return fit_line(points_m2[inliers]).distances_m(points_m2) <= self.inlier_m

    def _walls_of_line(self, points_k2: np.ndarray) -> list[np.ndarray]:
        """Index arrays of the walls among one line's inliers: its runs of points whose along-line
        gaps are <= gap_m, of min_points, at least min_length_m long, or at least min_run_m long
        where the runs at most bridge_m apart on the line are together min_length_m long; such a
        chain of runs is one wall."""
        t_k = fit_line(points_k2).project_m(points_k2)
        order = np.argsort(t_k)
        runs = [run for run in np.split(order, np.flatnonzero(np.diff(t_k[order]) > self.gap_m) + 1)
                if len(run) >= self.min_points]
        if not runs:
            return []
        extents_m = np.array([np.ptp(fit_line(points_k2[run]).project_m(points_k2[run])) for run in runs])
        gaps_m = np.array([t_k[b].min() - t_k[a].max() for a, b in zip(runs, runs[1:])])
        chain_r = np.concatenate([[0], np.cumsum(gaps_m > self.bridge_m)]).astype(np.int64)
        chain_long_r = (np.bincount(chain_r, weights=extents_m) >= self.min_length_m)[chain_r]
        long_r = extents_m >= self.min_length_m
        short_r = ~long_r & chain_long_r & (extents_m >= self.min_run_m)
        # a chain with short runs is one wall: a short run's own line is too uncertain to stand alone
        joined = set(chain_r[short_r].tolist())
        walls = [run for run, keep, chain in zip(runs, long_r, chain_r) if keep and chain not in joined]
        for chain in sorted(joined):
            walls.append(np.concatenate([run for run, c, keep in zip(runs, chain_r, long_r | short_r)
                                         if c == chain and keep]))
        return walls

    def cluster(self, points_n2: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        labels_n = np.full(len(points_n2), -1, dtype=np.int64)
        remaining = np.arange(len(points_n2))
        n_walls = 0
        for _ in range(self.max_walls):
            if len(remaining) < self.min_points:
                break
            inliers = self._best_line_inliers(points_n2[remaining], rng)
            if inliers.sum() < self.min_points:
                break
            members = remaining[inliers]
            for run in self._walls_of_line(points_n2[members]):
                labels_n[members[run]] = n_walls
                n_walls += 1
            remaining = remaining[~inliers]
        return labels_n


register_clusterer('ransac', RansacLineClusterer)
register_clusterer('classic', RansacLineClusterer)  # the name for the non-learned clusterer
