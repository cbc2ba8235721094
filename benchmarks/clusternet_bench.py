"""Benchmark of the learned wall clusterer (ClusterNet) against the non-learned one (RANSAC).

Speed: median forward-pass time of ClusterNet on N = 1280 points with 2 torch threads (>= 20
timed runs after warm-up; also 1 thread, which suffers less from a shared CPU), in float32 and,
where the CPU has native bf16, bfloat16 autocast, and of each whole clusterer call; the load
average is printed because the CPU may be shared.
Clustering quality: on the perimeter benchmark's held-out rooms (seeds 100000+, disjoint from the
training seeds 0..19999 and the validation seeds 20000+), each cloud culled and subsampled exactly
as `estimate_perimeter` does, both clusterers label the same points; per-wall dominant-cluster
purity, coverage, and the fractions of walls merged with another or missed (core.clustering.quality).
Perimeter: the perimeter benchmark's table (IoU, corner error, ...) of the same rooms with each
clusterer, per room kind, and split by rooms with furniture (faces 0.3-0.7 m in front of and
parallel to a wall: the close-parallel-walls case) or without (two_rooms, whose partitions are
also off-wall points, is in neither split).

    .venv/bin/python benchmarks/clusternet_bench.py [--rooms-per-kind 15] [--runs 30]
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import replace

import numpy as np
import torch

import perimeter_nodes.core.clustering  # noqa: F401  (registers 'clusternet')
from perimeter_bench import HEADER, held_out_rooms, print_table, run_config, _row
from perimeter_nodes.core.clustering.clusterer import native_bf16
from perimeter_nodes.core.clustering.clusternet import normalise_points
from perimeter_nodes.core.clustering.data import culled_subsample
from perimeter_nodes.core.clustering.quality import clustering_quality
from perimeter_nodes.core.clustering.weights import load_clusternet
from perimeter_nodes.core.perimeter.clustering import make_clusterer
from perimeter_nodes.core.perimeter.estimator import PerimeterConfig
from perimeter_nodes.core.synthetic.clouds import RoomCloud

CLUSTERERS = ('ransac', 'clusternet')
N_POINTS = 1280


def _median_forward_ms(model, inputs_1n3: torch.Tensor, n_runs: int, bf16: bool) -> list[float]:
    times_ms = []
    with torch.inference_mode(), torch.autocast('cpu', dtype=torch.bfloat16, enabled=bf16):
        for _ in range(5):
            model(inputs_1n3)
        for _ in range(n_runs):
            start = time.perf_counter()
            model(inputs_1n3)
            times_ms.append((time.perf_counter() - start) * 1e3)
    return times_ms


def speed(clouds: list[RoomCloud], n_runs: int) -> None:
    torch.set_num_threads(2)
    config = PerimeterConfig()
    points_n2 = clouds[0].points_n3[culled_subsample(clouds[0].points_n3, config, np.random.default_rng(0)), :2]
    model = load_clusternet()
    inputs_1n3 = normalise_points(torch.from_numpy(points_n2[None]).float())
    rows = {}
    for n_threads in (2, 1):
        torch.set_num_threads(n_threads)
        rows[f'ClusterNet forward, float32, {n_threads} thread(s)'] = _median_forward_ms(model, inputs_1n3, n_runs,
                                                                                       bf16=False)
        if native_bf16('cpu'):
            rows[f'ClusterNet forward, bfloat16 autocast (the default here), {n_threads} thread(s)'] = \
                _median_forward_ms(model, inputs_1n3, n_runs, bf16=True)
    torch.set_num_threads(2)
    for name in CLUSTERERS:
        clusterer = make_clusterer(name)
        clusterer.cluster(points_n2, np.random.default_rng(0))
        times_ms = []
        for i in range(n_runs):
            start = time.perf_counter()
            clusterer.cluster(points_n2, np.random.default_rng(i))
            times_ms.append((time.perf_counter() - start) * 1e3)
        rows[f'{name} clusterer call' + (' (forward + trim + split)' if name == 'clusternet' else '')] = times_ms
    load_1m = os.getloadavg()[0]
    print(f'\n### speed (N = {len(points_n2)} points, clusterer calls with 2 torch threads, {n_runs} runs, '
          f'{os.cpu_count()} CPUs, load average {load_1m:.1f})\n')
    print('| step | median ms | min ms | max ms |\n|---|---|---|---|')
    for name, times in rows.items():
        print(f'| {name} | {statistics.median(times):.1f} | {min(times):.1f} | {max(times):.1f} |')


def quality(clouds: list[RoomCloud]) -> None:
    config = PerimeterConfig()
    labels = {name: [] for name in CLUSTERERS}
    wall_ids = []
    clusterers = {name: make_clusterer(name) for name in CLUSTERERS}
    for index, cloud in enumerate(clouds):
        rng = np.random.default_rng(index)
        keep_k = culled_subsample(cloud.points_n3, config, rng)
        wall_ids.append(cloud.wall_ids_n[keep_k])
        for name, clusterer in clusterers.items():
            labels[name].append(clusterer.cluster(cloud.points_n3[keep_k, :2], np.random.default_rng(index)))
    print(f'\n### clustering quality ({len(clouds)} held-out clouds of {N_POINTS} culled points; '
          'walls with >= 20 points)\n')
    print('| clusterer | walls | purity | coverage | merged with another | missed |\n|---|---|---|---|---|---|')
    for name in CLUSTERERS:
        q = clustering_quality(labels[name], wall_ids)
        print(f'| {name} | {q.n_walls} | {q.purity:.3f} | {q.coverage:.3f} | {q.merged_fraction:.3f} | '
              f'{q.missed_fraction:.3f} |')


def _has_furniture(cloud: RoomCloud) -> bool:
    return len(cloud.plan.interior_walls_k22) == 0 and bool((cloud.wall_ids_n < 0).any())


def perimeter(clouds: list[RoomCloud]) -> None:
    default = PerimeterConfig()
    splits = {'with furniture': [_has_furniture(c) and c.plan.kind != 'two_rooms' for c in clouds],
              'without furniture': [not _has_furniture(c) and c.plan.kind != 'two_rooms' for c in clouds]}
    results = {}
    for name in CLUSTERERS:
        results[name] = run_config(clouds, replace(default, clusterer=name))
        print_table(f'perimeter with clusterer {name}', results[name], per_kind=True)
    print(f'\n### perimeter by furniture (close parallel faces)\n\n{HEADER}')
    for split, mask in splits.items():
        for name in CLUSTERERS:
            print(_row(f'{split}, {name}', [r for r, keep in zip(results[name], mask) if keep]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rooms-per-kind', type=int, default=15, help='held-out rooms per floor-plan kind (7 kinds)')
    parser.add_argument('--runs', type=int, default=30, help='timed forward passes (>= 20)')
    args = parser.parse_args()
    clouds = held_out_rooms(args.rooms_per_kind)
    print(f'held-out set: {len(clouds)} rooms, seeds 100000+')
    speed(clouds, max(args.runs, 20))
    quality(clouds)
    perimeter(clouds)


if __name__ == '__main__':
    main()
