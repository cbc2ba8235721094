"""Held-out benchmark of the perimeter stage (alpha culling + wall clustering + polygon).

Accuracy: >= 100 synthetic rooms (every floor-plan kind, 'chain' included, random rotation, noise, cylindrical
deletions, clutter, partitions; seeds 100000+, never used for training), one markdown table per
configuration in the paper's columns (IoU, corner error, spurious corners) plus corner F1 at
0.3 / 0.5 m and wall angle error, with the ablation without alpha culling and each orientation mode.
Speed (--speed): median wall-clock time of the whole stage on 100k wall points.

    .venv/bin/python benchmarks/perimeter_bench.py [--rooms-per-kind 15] [--kinds chain ...] [--speed]
        [--n-points 2560] [--n-trials 9]
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import dataclass, replace

import numpy as np

from perimeter_nodes.core.errors import InputError
from perimeter_nodes.core.evaluation.metrics import PolygonMetrics, evaluate_polygon, mean_metrics
from perimeter_nodes.core.perimeter.estimator import PerimeterConfig, estimate_perimeter
from perimeter_nodes.core.synthetic.clouds import RoomCloud, sample_room_cloud
from perimeter_nodes.core.synthetic.rooms import FLOORPLAN_KINDS, sample_floorplan

HELD_OUT_SEED = 100_000
N_POINTS = 100_000
DIAGONAL_TOL_DEG = 3.0


@dataclass(frozen=True)
class RoomResult:
    kind: str
    metrics: PolygonMetrics | None     # None: the estimator refused the room
    diagonals_gt: int
    diagonals_kept: int


def held_out_rooms(rooms_per_kind: int, kinds: tuple[str, ...] = FLOORPLAN_KINDS,
                   seed_start: int = HELD_OUT_SEED) -> list[RoomCloud]:
    """The fixed held-out set: room j of kind FLOORPLAN_KINDS[i] uses seed seed_start + i * 1000 + j
    (whatever subset of kinds is asked for; another seed_start gives a disjoint set, e.g. for tuning)."""
    clouds = []
    for kind in kinds:
        i = FLOORPLAN_KINDS.index(kind)
        for j in range(rooms_per_kind):
            rng = np.random.default_rng(seed_start + i * 1000 + j)
            plan = sample_floorplan(rng, kind=kind, rotate=True)
            clouds.append(sample_room_cloud(plan, rng, n_points=N_POINTS, noise_m=float(rng.uniform(0.005, 0.03)),
                                            n_cylinder_deletions=int(rng.integers(0, 5)),
                                            clutter=bool(rng.random() < 0.6), interior_walls=True))
    return clouds


def _diagonal_edges(polygon_n2: np.ndarray, rotation_rad: float) -> list[np.ndarray]:
    """Edges (2, 2) at 45 degrees to the room's own axes."""
    edges = []
    for i in range(len(polygon_n2)):
        d = polygon_n2[(i + 1) % len(polygon_n2)] - polygon_n2[i]
        rel_deg = np.degrees(np.arctan2(d[1], d[0]) - rotation_rad) % 90.0
        if abs(rel_deg - 45.0) < DIAGONAL_TOL_DEG:
            edges.append(np.stack([polygon_n2[i], polygon_n2[(i + 1) % len(polygon_n2)]]))
    return edges


def _edge_kept(gt_22: np.ndarray, pred_n2: np.ndarray) -> bool:
    """A predicted edge within DIAGONAL_TOL_DEG of the GT edge's angle, midpoint within 0.3 m of it."""
    d_gt = gt_22[1] - gt_22[0]
    normal = np.array([-d_gt[1], d_gt[0]]) / np.linalg.norm(d_gt)
    for i in range(len(pred_n2)):
        a, b = pred_n2[i], pred_n2[(i + 1) % len(pred_n2)]
        d = b - a
        diff = abs(np.arctan2(d[1], d[0]) - np.arctan2(d_gt[1], d_gt[0])) % np.pi
        if np.degrees(min(diff, np.pi - diff)) < DIAGONAL_TOL_DEG and abs((0.5 * (a + b) - gt_22[0]) @ normal) < 0.3:
            return True
    return False


def run_config(clouds: list[RoomCloud], config: PerimeterConfig) -> list[RoomResult]:
    results = []
    for index, cloud in enumerate(clouds):
        plan = cloud.plan
        diagonals = _diagonal_edges(plan.polygon_n2, plan.rotation_rad) if plan.kind == 'angled45' else []
        try:
            estimate = estimate_perimeter(cloud.points_n3, config, np.random.default_rng(index))
        except InputError:
            results.append(RoomResult(plan.kind, None, len(diagonals), 0))
            continue
        kept = sum(_edge_kept(edge, estimate.polygon_n2) for edge in diagonals)
        results.append(RoomResult(plan.kind, evaluate_polygon(estimate.polygon_n2, plan.polygon_n2),
                                  len(diagonals), kept))
    return results


def _row(name: str, results: list[RoomResult]) -> str:
    ok = [r.metrics for r in results if r.metrics is not None]
    n_failed = len(results) - len(ok)
    means = mean_metrics(ok)
    # A refused room counts as IoU 0 and F1 0; the corner errors average the estimated rooms.
    iou = means['iou'] * len(ok) / len(results) if ok else 0.0
    f1_03 = means['f1_03'] * len(ok) / len(results) if ok else 0.0
    f1_05 = means['f1_05'] * len(ok) / len(results) if ok else 0.0
    n_diag = sum(r.diagonals_gt for r in results)
    diag = f'{sum(r.diagonals_kept for r in results)}/{n_diag}' if n_diag else '-'
    return (f'| {name} | {len(results)} | {n_failed} | {iou:.3f} | {means["corner_error_m"]:.3f} | '
            f'{means["spurious_corners"]:.3f} | {f1_03:.3f} | {f1_05:.3f} | {means["angle_error_deg"]:.2f} | {diag} |')


HEADER = ('| rooms | n | failed | IoU | corner error (m) | spurious corners | F1@0.3 m | F1@0.5 m | '
          'angle error (deg) | 45° walls kept |\n|---|---|---|---|---|---|---|---|---|---|')


def print_table(title: str, results: list[RoomResult], per_kind: bool) -> None:
    print(f'\n### {title}\n\n{HEADER}')
    if per_kind:
        for kind in FLOORPLAN_KINDS:
            if any(r.kind == kind for r in results):
                print(_row(kind, [r for r in results if r.kind == kind]))
    print(_row('**mean**', results))


def accuracy(rooms_per_kind: int, kinds: tuple[str, ...], default: PerimeterConfig) -> None:
    clouds = held_out_rooms(rooms_per_kind, kinds)
    print(f'held-out set: {len(clouds)} rooms x {N_POINTS} points, seeds {HELD_OUT_SEED}+; '
          f'N = {default.n_points}, {default.n_trials} clustering trials')
    print_table('default (alpha culling, auto orientation)', run_config(clouds, default), per_kind=True)
    ablations = (  # (title, config, one row per kind)
        ('ablation: without alpha culling', replace(default, use_culling=False), True),
        ('ablation: one clustering trial, N = 1280 (paper)', replace(default, n_trials=1, n_points=1280), False),
        ('ablation: single-scale alpha (paper culling, alpha_fine off)',
         replace(default, alpha_fine_per_m=None), False),
        ('ablation: tour through medians (paper)', replace(default, tour_through='medians'), False),
    )
    for title, config, per_kind in ablations:
        print_table(title, run_config(clouds, config), per_kind=per_kind)
    print(f'\n### orientation modes (all rooms)\n\n{HEADER}')
    for mode in ('auto', 'manhattan', 'common_angles', 'free'):
        print(_row(mode, run_config(clouds, replace(default, orientation=mode))))


def speed(n_runs: int, config: PerimeterConfig) -> None:
    rng = np.random.default_rng(HELD_OUT_SEED - 1)
    cloud = sample_room_cloud(sample_floorplan(rng, kind='L'), rng, n_points=N_POINTS, noise_m=0.01,
                              n_cylinder_deletions=3, clutter=True)
    points_n3 = cloud.points_n3
    estimate_perimeter(points_n3, config)              # warm-up (imports, caches)
    wall_ms, cpu_ms, stages = [], [], {}
    for i in range(n_runs):
        start, start_cpu = time.perf_counter(), time.process_time()
        estimate = estimate_perimeter(points_n3, config, rng=np.random.default_rng(i))
        wall_ms.append((time.perf_counter() - start) * 1e3)
        cpu_ms.append((time.process_time() - start_cpu) * 1e3)
        for stage, ms in estimate.timings_ms.items():
            stages.setdefault(stage, []).append(ms)
    per_stage = ', '.join(f'{k} {statistics.median(v):.1f}' for k, v in stages.items())
    # CPU time is printed too: on a shared machine the wall-clock time includes waiting for a core.
    print(f'speed: {len(points_n3)} wall points, N = {config.n_points}, {config.n_trials} trials, {n_runs} runs: '
          f'median wall-clock {statistics.median(wall_ms):.1f} ms '
          f'(min {min(wall_ms):.1f}, max {max(wall_ms):.1f}), median CPU {statistics.median(cpu_ms):.1f} ms; '
          f'median wall-clock per stage (ms): {per_stage}; load average {os.getloadavg()[0]:.1f}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rooms-per-kind', type=int, default=15, help='rooms per floor-plan kind')
    parser.add_argument('--kinds', nargs='+', choices=FLOORPLAN_KINDS, default=FLOORPLAN_KINDS,
                        help='floor-plan kinds of the held-out set (default: all)')
    parser.add_argument('--speed', action='store_true', help='time the stage on 100k points instead')
    parser.add_argument('--runs', type=int, default=9, help='timed runs of --speed (>= 7)')
    parser.add_argument('--n-points', type=int, default=PerimeterConfig.n_points,
                        help='points kept after culling (the core default; the graph\'s config/perimeter.yaml uses 2560)')
    parser.add_argument('--n-trials', type=int, default=PerimeterConfig.n_trials, help='clustering trials')
    args = parser.parse_args()
    config = PerimeterConfig(n_points=args.n_points, n_trials=args.n_trials)
    if args.speed:
        speed(max(args.runs, 7), config)
    else:
        accuracy(args.rooms_per_kind, tuple(args.kinds), config)


if __name__ == '__main__':
    main()
