"""Benchmark of the learned wall clusterer (ClusterNet) against the non-learned one (RANSAC).

Clusterers: ransac, clusternet (with the recovery of walls among its unclustered points, the
default) and clusternet without that recovery; --models-dir adds a candidate model (e.g. a
training run's export) with and without recovery.
Speed: median forward-pass time of ClusterNet on N = 1280 points with 2 torch threads (>= 20
timed runs after warm-up; also 1 thread, which suffers less from a shared CPU), in float32 and,
where the CPU has native bf16, bfloat16 autocast, and of each whole clusterer call; the load
average is printed because the CPU may be shared.
Clustering quality: on the perimeter benchmark's held-out rooms (seeds 100000+, disjoint from the
training seeds 0..19999 and 40000+ and the validation seeds 20000+ and 60000+; 'chain' rooms
included; --seed-start 30000 gives a disjoint validation set of the same kind for tuning the
post-processing), each cloud culled and subsampled exactly
as `estimate_perimeter` does, both clusterers label the same points; per-wall dominant-cluster
purity, coverage, and the fractions of walls merged with another or missed (core.clusternet.quality).
Perimeter: the perimeter benchmark's table (IoU, corner error, ...) of the same rooms with each
clusterer, per room kind, and split by rooms with furniture (faces 0.3-0.7 m in front of and
parallel to a wall: the close-parallel-walls case) or without (two_rooms, whose partitions are
also off-wall points, is in neither split).

    .venv/bin/python benchmarks/clusternet_bench.py [--rooms-per-kind 15] [--runs 30] [--models-dir DIR]
        [--seed-start 100000] [--kinds ...] [--no-speed] [--variants NAME ...]
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import replace

import numpy as np
import torch

import perimeter_nodes.core.clusternet  # noqa: F401  (registers 'clusternet')
from perimeter_bench import HEADER, HELD_OUT_SEED, RoomResult, held_out_rooms, print_table, run_config, _row
from perimeter_nodes.core.clusternet.clusterer import native_bf16
from perimeter_nodes.core.clusternet.clusternet import normalise_points
from perimeter_nodes.core.clusternet.data import culled_subsample
from perimeter_nodes.core.clusternet.quality import clustering_quality
from perimeter_nodes.core.clusternet.weights import load_clusternet
from perimeter_nodes.core.perimeter.clustering import make_clusterer
from perimeter_nodes.core.perimeter.estimator import PerimeterConfig
from perimeter_nodes.core.synthetic.clouds import RoomCloud
from perimeter_nodes.core.synthetic.rooms import FLOORPLAN_KINDS

N_POINTS = 1280


def clusterer_variants(models_dir: str | None) -> dict[str, tuple[str, tuple]]:
    """Name -> (registered clusterer, clusterer_params) of every compared clusterer."""
    variants = {'ransac': ('ransac', ()), 'clusternet': ('clusternet', ()),
                'clusternet, no recovery': ('clusternet', (('recover', False),))}
    if models_dir is not None:
        variants['candidate'] = ('clusternet', (('model_dir', models_dir),))
        variants['candidate, no recovery'] = ('clusternet', (('model_dir', models_dir), ('recover', False)))
    return variants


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


def speed(clouds: list[RoomCloud], n_runs: int, variants: dict[str, tuple[str, tuple]]) -> None:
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
    for n_threads in (2, 1):
        torch.set_num_threads(n_threads)
        for name, (registered, params) in variants.items():
            clusterer = make_clusterer(registered, **dict(params))
            clusterer.cluster(points_n2, np.random.default_rng(0))
            times_ms = []
            for i in range(n_runs):
                start = time.perf_counter()
                clusterer.cluster(points_n2, np.random.default_rng(i))
                times_ms.append((time.perf_counter() - start) * 1e3)
            rows[f'{name} clusterer call, {n_threads} thread(s)'] = times_ms
    torch.set_num_threads(2)
    load_1m = os.getloadavg()[0]
    print(f'\n### speed (N = {len(points_n2)} points, {n_runs} runs, '
          f'{os.cpu_count()} CPUs, load average {load_1m:.1f})\n')
    print('| step | median ms | min ms | max ms |\n|---|---|---|---|')
    for name, times in rows.items():
        print(f'| {name} | {statistics.median(times):.1f} | {min(times):.1f} | {max(times):.1f} |')


def quality(clouds: list[RoomCloud], variants: dict[str, tuple[str, tuple]]) -> None:
    config = PerimeterConfig()
    labels = {name: [] for name in variants}
    wall_ids = []
    clusterers = {name: make_clusterer(registered, **dict(params)) for name, (registered, params) in variants.items()}
    for index, cloud in enumerate(clouds):
        rng = np.random.default_rng(index)
        keep_k = culled_subsample(cloud.points_n3, config, rng)
        wall_ids.append(cloud.wall_ids_n[keep_k])
        for name, clusterer in clusterers.items():
            labels[name].append(clusterer.cluster(cloud.points_n3[keep_k, :2], np.random.default_rng(index)))
    print(f'\n### clustering quality ({len(clouds)} held-out clouds of {N_POINTS} culled points; '
          'walls with >= 20 points)\n')
    print('| rooms | clusterer | walls | purity | coverage | merged with another | missed |\n'
          '|---|---|---|---|---|---|---|')
    kinds = [c.plan.kind for c in clouds]
    for subset in ('all', *dict.fromkeys(kinds)):
        keep = [subset == 'all' or kind == subset for kind in kinds]
        for name in variants:
            q = clustering_quality([lab for lab, k in zip(labels[name], keep) if k],
                                   [ids for ids, k in zip(wall_ids, keep) if k])
            print(f'| {subset} | {name} | {q.n_walls} | {q.purity:.3f} | {q.coverage:.3f} | {q.merged_fraction:.3f} | '
                  f'{q.missed_fraction:.3f} |')


def _has_furniture(cloud: RoomCloud) -> bool:
    return len(cloud.plan.interior_walls_k22) == 0 and bool((cloud.wall_ids_n < 0).any())


def _iou_f1(results: list[RoomResult]) -> str:
    """'IoU / F1@0.3 m' of rooms (a refused room counts 0), with the refusals."""
    ok = [r.metrics for r in results if r.metrics is not None]
    iou = sum(m.iou for m in ok) / len(results)
    f1 = sum(m.f1_03 for m in ok) / len(results)
    refused = len(results) - len(ok)
    return f'{iou:.3f} / {f1:.3f}' + (f' ({refused} refused)' if refused else '')


def perimeter(clouds: list[RoomCloud], variants: dict[str, tuple[str, tuple]]) -> None:
    default = PerimeterConfig()
    splits = {'with furniture': [_has_furniture(c) and c.plan.kind != 'two_rooms' for c in clouds],
              'without furniture': [not _has_furniture(c) and c.plan.kind != 'two_rooms' for c in clouds]}
    results = {}
    for name, (registered, params) in variants.items():
        results[name] = run_config(clouds, replace(default, clusterer=registered, clusterer_params=params))
        print_table(f'perimeter with clusterer {name}', results[name], per_kind=True)
    print(f'\n### perimeter by furniture (close parallel faces)\n\n{HEADER}')
    for split, mask in splits.items():
        for name in variants:
            print(_row(f'{split}, {name}', [r for r, keep in zip(results[name], mask) if keep]))
    names = list(variants)
    print('\n### side by side: IoU / F1@0.3 m\n\n| rooms | ' + ' | '.join(names) + ' |\n|---|'
          + '---|' * len(names))
    kinds = [c.plan.kind for c in clouds]
    for subset in (*dict.fromkeys(kinds), *splits, 'mean'):
        mask = splits.get(subset, [subset == 'mean' or kind == subset for kind in kinds])
        print(f'| {subset} | ' + ' | '.join(_iou_f1([r for r, keep in zip(results[name], mask) if keep])
                                           for name in names) + ' |')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rooms-per-kind', type=int, default=15, help='held-out rooms per floor-plan kind')
    parser.add_argument('--kinds', nargs='+', choices=FLOORPLAN_KINDS, default=FLOORPLAN_KINDS,
                        help='floor-plan kinds (default: all, chain included)')
    parser.add_argument('--seed-start', type=int, default=HELD_OUT_SEED,
                        help='first room seed (default: the held-out benchmark; 30000: validation rooms for tuning)')
    parser.add_argument('--models-dir', default=None,
                        help='also compare the clusternet.pt of this folder (a candidate)')
    parser.add_argument('--runs', type=int, default=30, help='timed forward passes (>= 20)')
    parser.add_argument('--no-speed', action='store_true', help='skip the timings')
    parser.add_argument('--variants', nargs='+', default=None,
                        help='compare only these clusterers (names as printed; default: all)')
    args = parser.parse_args()
    variants = clusterer_variants(args.models_dir)
    if args.variants is not None:
        unknown = set(args.variants) - set(variants)
        if unknown:
            parser.error(f'unknown variants {sorted(unknown)}: choose from {list(variants)}')
        variants = {name: variants[name] for name in args.variants}
    clouds = held_out_rooms(args.rooms_per_kind, tuple(args.kinds), args.seed_start)
    print(f'room set: {len(clouds)} rooms, seeds {args.seed_start}+')
    if not args.no_speed:
        speed(clouds, max(args.runs, 20), variants)
    quality(clouds, variants)
    perimeter(clouds, variants)


if __name__ == '__main__':
    main()
