"""Multi-view-stereo depth benchmark: cost-volume speed and depth accuracy (network and classical
paths) on held-out synthetic rooms and on the real captures.

    .venv/bin/python benchmarks/depth_bench.py [--data DIR] [--frames 30] [--split report|tune]
        [--methods network classical] [--synthetic-rooms 3] [--classical FIELD=VALUE ...]

(a) speed: ms per neighbour pair of `build_cost_volume` at 320x256 with 64 planes, median of 7 runs,
    with torch.set_num_threads(2) (the only place with two threads) and, for comparison on a loaded
    machine, one thread.
(b) accuracy: for each capture, `--frames` reference frames taken evenly over the sequence from one
    half of an even/odd split (`tune` = even, used for choosing parameters; `report` = odd, never
    used for tuning), neighbours chosen from the frames before the reference by the stereo stage, depth at
    320 px width (classical; the network runs at its trained width), scored against the sensor depth
    in 0.5-5 m, without the node's multi-view consistency filter. The synthetic rows are rooms of the
    depth network's test seeds (never used in training or model selection), scored against their
    rendered depth. Prints markdown tables.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import fields, replace
from pathlib import Path

# Threads that spin while waiting for a busy core make two-thread runs on a loaded 2-core machine
# several times slower; sleeping waiters avoid that. Read when torch starts OpenMP, so set it first.
os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from perimeter_nodes.core.depth import ClassicalConfig, NetworkDepthConfig, make_depth_estimator  # noqa: E402
from perimeter_nodes.core.depth.cost_volume import build_cost_volume, inverse_depth_planes  # noqa: E402
from perimeter_nodes.core.depth.evaluation import DepthErrorSums, depth_error_sums, reference_at  # noqa: E402
from perimeter_nodes.core.depth.keyframes import DEFAULT_SCENE_DEPTH_M, NeighbourConfig  # noqa: E402
from perimeter_nodes.core.depth.stereo import StereoConfig, StereoDepth, StereoStatus  # noqa: E402
from perimeter_nodes.core.depth.network_training import TEST_SEED  # noqa: E402
from perimeter_nodes.core.errors import ConfigError  # noqa: E402
from perimeter_nodes.core.io.captures import iter_capture  # noqa: E402
from perimeter_nodes.core.synthetic.recording import sequence_frames  # noqa: E402
from perimeter_nodes.core.synthetic.sequence import SynthConfig, generate  # noqa: E402

CAPTURES = (('hololens_office', 'hololens'), ('7scenes_redkitchen', '7scenes'))
NEIGHBOUR_COUNTS = ('1', '2', 'all')
ALL_NEIGHBOURS = 8  # 'all' = every neighbour the buffer offers, at most this many


def default_data_dir() -> Path:
    return Path(os.environ.get('PERIMETER_SHARED_DATA', Path(__file__).resolve().parents[1].parent / 'shared' / 'data'))


def cost_volume_speed_ms(n_neighbours: int, runs: int = 7) -> tuple[float, float]:
    """Median wall-clock and process-CPU ms per neighbour pair of `build_cost_volume` at 320x256, 64 planes.

    The CPU time (summed over threads) is printed as well because on a shared machine the wall time
    also counts the time the process waits for a core.
    """
    height, width = 256, 320
    rng = np.random.default_rng(0)
    K_33 = np.array([[260.0, 0.0, 159.5], [0.0, 260.0, 127.5], [0.0, 0.0, 1.0]])
    ref_gray_hw = rng.random((height, width), dtype=np.float32)
    nbr_gray_nhw = rng.random((n_neighbours, height, width), dtype=np.float32)
    nbr_world_T_cam_n44 = np.tile(np.eye(4), (n_neighbours, 1, 1))
    nbr_world_T_cam_n44[:, 0, 3] = np.linspace(0.05, 0.2, n_neighbours)
    depths_d = inverse_depth_planes(0.4, 8.0, 64)
    wall_s, cpu_s = [], []
    for _ in range(runs + 1):  # the first run warms up allocators and is not counted
        wall_start, cpu_start = time.perf_counter(), time.process_time()
        build_cost_volume(ref_gray_hw, np.eye(4), nbr_gray_nhw, nbr_world_T_cam_n44, K_33, depths_d)
        wall_s.append(time.perf_counter() - wall_start)
        cpu_s.append(time.process_time() - cpu_start)
    return (1e3 * statistics.median(wall_s[1:]) / n_neighbours, 1e3 * statistics.median(cpu_s[1:]) / n_neighbours)


def reference_indices(n_total: int, n_frames: int, split: str, first_usable: int) -> list[int]:
    """Evenly spread indices of one half (even or odd positions) of the usable frames."""
    parity = 0 if split == 'tune' else 1
    candidates = [i for i in range(first_usable, n_total) if i % 2 == parity]
    picks = np.linspace(0, len(candidates) - 1, min(n_frames, len(candidates))).round().astype(int)
    return [candidates[i] for i in picks]


def evaluate_frames(frames: list, n_frames: int, split: str, estimator, neighbour_config: NeighbourConfig,
                    counts: tuple[str, ...] = NEIGHBOUR_COUNTS) -> dict[str, tuple[DepthErrorSums, float, int]]:
    """Pooled error sums, mean ms per frame and frames scored for each neighbour count. Each reference
    is estimated by the stereo stage (raw, no consistency filter) from a store of the frames before it."""
    results = {}
    refs = reference_indices(len(frames), n_frames, split, first_usable=1)
    for label in counts:
        limit = ALL_NEIGHBOURS if label == 'all' else int(label)
        config = StereoConfig(neighbours=replace(neighbour_config, max_neighbours=limit), consistency=None)
        total, times_ms, scored, depth_m = DepthErrorSums(), [], 0, DEFAULT_SCENE_DEPTH_M
        for index in refs:
            stereo = StereoDepth(config, estimator=estimator)
            stereo.scene_depth_m = depth_m
            for frame in frames[max(0, index - config.neighbours.buffer_size):index]:
                stereo.store.add(frame)
            start = time.perf_counter()
            result = stereo.process(frames[index], keyframe=True)
            if result.status is not StereoStatus.DEPTH:
                continue
            times_ms.append(1e3 * (time.perf_counter() - start))
            depth_m = stereo.scene_depth_m
            reference_hw = reference_at(frames[index].depth_hw, *result.depth_hw.shape)
            total = total + depth_error_sums(result.depth_hw, reference_hw)
            scored += 1
        results[label] = (total, statistics.mean(times_ms) if times_ms else float('nan'), scored)
    return results


def classical_config(assignments: list[str], parser: argparse.ArgumentParser) -> ClassicalConfig:
    """ClassicalConfig with the FIELD=VALUE assignments applied (each value parsed as its field's type)."""
    defaults, names = ClassicalConfig(), [field.name for field in fields(ClassicalConfig)]
    changes = {}
    for assignment in assignments:
        name, _, text = assignment.partition('=')
        if name not in names or not text:
            parser.error(f'--classical {assignment!r}: give FIELD=VALUE with FIELD one of {", ".join(names)}')
        kind = type(getattr(defaults, name))
        try:
            changes[name] = text.lower() in ('1', 'true', 'yes') if kind is bool else kind(text)
        except ValueError:
            parser.error(f'--classical {assignment!r}: {name} takes a {kind.__name__}')
    try:
        return replace(defaults, **changes)
    except ConfigError as err:
        parser.error(f'--classical: {err}')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--data', type=Path, default=default_data_dir(), help='folder holding the captures')
    parser.add_argument('--frames', type=int, default=30, help='reference frames per capture')
    parser.add_argument('--split', choices=('report', 'tune'), default='report')
    parser.add_argument('--skip-speed', action='store_true', help='leave out the cost-volume speed part')
    parser.add_argument('--skip-accuracy', action='store_true', help='leave out the accuracy part')
    parser.add_argument('--methods', nargs='+', choices=('network', 'classical'), default=['network', 'classical'])
    parser.add_argument('--synthetic-rooms', type=int, default=3, help='held-out synthetic rooms (0: none)')
    parser.add_argument('--max-log-error', type=float, default=None,
                        help="network: largest predicted log-depth error kept (default: the node's)")
    parser.add_argument('--neighbour-counts', nargs='+', choices=NEIGHBOUR_COUNTS, default=list(NEIGHBOUR_COUNTS))
    parser.add_argument('--classical', nargs='+', default=[], metavar='FIELD=VALUE',
                        help='classical: ClassicalConfig fields to change, e.g. min_confidence=0.04')
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)

    if not args.skip_speed:
        print('## Cost volume speed (320x256, 64 planes, median of 7)\n')
        print(f'load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n')
        print('| torch threads | neighbours per call | wall ms per neighbour pair | CPU ms per neighbour pair |')
        print('|---|---|---|---|')
        for threads, neighbour_counts in ((2, (1, 2, 4, 8)), (1, (1, 4, 8))):
            torch.set_num_threads(threads)
            for n_neighbours in neighbour_counts:
                wall_ms, cpu_ms = cost_volume_speed_ms(n_neighbours)
                print(f'| {threads} | {n_neighbours} | {wall_ms:.1f} | {cpu_ms:.1f} |', flush=True)
        print()
    torch.set_num_threads(1)
    if args.skip_accuracy:
        return 0
    datasets = [(f'synthetic test rooms ({args.synthetic_rooms})',
                 lambda: [list(sequence_frames(generate(SynthConfig(seed=seed, n_frames=240))))
                          for seed in range(TEST_SEED, TEST_SEED + args.synthetic_rooms)])] \
        if args.synthetic_rooms > 0 else []
    for name, fmt in CAPTURES:
        folder = args.data / name
        datasets.append((name, (lambda fmt=fmt, folder=folder: [list(iter_capture(fmt, folder))]) if folder.is_dir()
                         else None))
    neighbour_config = NeighbourConfig()
    print(f'## Depth accuracy ({args.split} half, {args.frames} reference frames per set, 0.5-5 m, 1 thread)\n')
    print('| data | method | neighbours | Rel | RMSE (m) | kept fraction | ms per frame | frames |')
    print('|---|---|---|---|---|---|---|---|')
    network_config = NetworkDepthConfig() if args.max_log_error is None else NetworkDepthConfig(args.max_log_error)
    estimators = {method: make_depth_estimator(method, network_config if method == 'network'
                                               else classical_config(args.classical, parser))
                  for method in args.methods}
    for name, load in datasets:
        if load is None:
            print(f'| {name} | missing under {args.data} (set PERIMETER_SHARED_DATA or --data) | | | | | | |')
            continue
        sequences = load()      # one list of frames per room / capture: neighbours never cross them
        for method, estimator in estimators.items():
            parts = [evaluate_frames(frames, max(1, args.frames // len(sequences)), args.split, estimator,
                                     neighbour_config, tuple(args.neighbour_counts)) for frames in sequences]
            for label in args.neighbour_counts:
                sums = sum((part[label][0] for part in parts), DepthErrorSums())
                scored = sum(part[label][2] for part in parts)
                ms = sum(part[label][1] * part[label][2] for part in parts if part[label][2]) / max(1, scored)
                metrics = sums.metrics()
                print(f'| {name} | {method} | {label} | {metrics.abs_rel:.3f} | {metrics.rmse_m:.3f} | '
                      f'{metrics.kept_fraction:.2f} | {ms:.0f} | {scored} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
