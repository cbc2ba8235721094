"""The pipeline in one process (core.pipeline.Pipeline, no DDS): accuracy and per-frame cost of
the RGB-only path (or RGB-D with --depth) on synthetic rooms rendered in memory.

    python benchmarks/pipeline_bench.py [--paths spin walk] [--kinds rectangle L T U small] [--split report|tune]
        [--frames 240] [--width 320 --height 240] [--floor-z 0 | --measure-floor] [--depth] [--threads 1]
        [--seg-input WxH] [--labels network|true]

Each room is rendered frame by frame and fed to one Pipeline in stream order, as a camera streams
it; the polygon is estimated once at the end and scored against the room's outline. Seeds: the
`report` split (9001, 9002, ...) is never used for choosing anything; `tune` (8001, ...) is.
Per-stage times are medians over the frames of each stage's calls (the 'per frame' column is the
median of each frame's sum of stages; stereo runs on keyframes only, so its median may be 0 ms of
a frame that was not one). Prints a markdown table and the machine's load.

`--labels true` is the geometry's own bound: the renderer's exact labels go to the floor scan in
place of the network's (no layout, no stereo, the floor given), so the gap between the two runs is
what the segmentation costs.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time

import numpy as np
import torch

from perimeter_nodes.core.errors import PerimeterError
from perimeter_nodes.core.evaluation.metrics import evaluate_polygon
from perimeter_nodes.core.pipeline import Pipeline, PipelineConfig
from perimeter_nodes.core.synthetic.recording import sequence_frames
from perimeter_nodes.core.synthetic.sequence import SynthConfig, generate

SPLIT_SEEDS = {'tune': 8001, 'report': 9001}
FRAME_STAGES = ('depth', 'labels', 'fusion', 'floor_scan')


def run_room(kind: str, seed: int, path: str, args: argparse.Namespace) -> dict:
    sequence = generate(SynthConfig(seed=seed, kind=kind, n_frames=args.frames, path_kind=path, width=args.width,
                                    height=args.height))
    defaults = PipelineConfig()
    floor_z_m = float('nan') if args.measure_floor else args.floor_z
    labeller = dataclasses.replace(defaults.labeller, network=dataclasses.replace(defaults.labeller.network,
                                                                                  input_wh=args.seg_input))
    pipeline = Pipeline(dataclasses.replace(defaults, labeller=labeller,
                                            fusion=dataclasses.replace(defaults.fusion, floor_z_m=floor_z_m)),
                        camera_depth=False if args.labels == 'true' else None)
    frame_ms = []
    for frame in sequence_frames(sequence):
        before = {stage: len(pipeline.timings_ms[stage]) for stage in FRAME_STAGES}
        if args.labels == 'true':
            start = time.perf_counter()
            pipeline.fusion.fuse_scan(frame.stamp_ns, frame.labels_hw, frame.intrinsics.K_33, frame.world_T_cam)
            pipeline.timings_ms['floor_scan'].append(1e3 * (time.perf_counter() - start))
        else:
            pipeline.add(frame if args.depth else dataclasses.replace(frame, depth_hw=None, labels_hw=None))
        frame_ms.append(sum(sum(pipeline.timings_ms[stage][before[stage]:]) for stage in FRAME_STAGES))
    start = time.perf_counter()
    try:
        metrics = evaluate_polygon(pipeline.estimate().polygon_n2, sequence.plan.polygon_n2).as_dict()
    except PerimeterError as err:
        print(f'{kind} {seed} {path}: no polygon ({err})', file=sys.stderr)
        metrics = {'iou': 0.0, 'corner_error_m': float('nan'), 'f1_05': 0.0}
    estimate_s = time.perf_counter() - start
    stage_ms = {stage: statistics.median(pipeline.timings_ms[stage]) if pipeline.timings_ms[stage] else 0.0
                for stage in FRAME_STAGES}
    return {'kind': kind, 'seed': seed, 'path': path, 'frame_ms': statistics.median(frame_ms), **stage_ms,
            'estimate_s': estimate_s, **metrics}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--paths', nargs='+', default=['spin', 'walk'])
    ap.add_argument('--kinds', nargs='+', default=['rectangle', 'L', 'T', 'U', 'small'])
    ap.add_argument('--split', choices=tuple(SPLIT_SEEDS), default='report')
    ap.add_argument('--seeds-per-kind', type=int, default=2)
    ap.add_argument('--frames', type=int, default=240)
    ap.add_argument('--width', type=int, default=320)
    ap.add_argument('--height', type=int, default=240)
    floor = ap.add_mutually_exclusive_group()
    floor.add_argument('--floor-z', type=float, default=0.0, help='the floor height given (the synthetic floor: 0)')
    floor.add_argument('--measure-floor', action='store_true', help='measure the floor from stereo instead')
    ap.add_argument('--depth', action='store_true', help='feed the rendered depth too (the RGB-D path)')
    ap.add_argument('--threads', type=int, default=1, help='torch threads (default 1: one core of two)')
    ap.add_argument('--seg-input', type=lambda text: tuple(int(v) for v in text.split('x')),
                    default=PipelineConfig().labeller.network.input_wh, help="the segmentation network's input WxH")
    ap.add_argument('--labels', choices=('network', 'true'), default='network',
                    help="true: the renderer's labels in place of the network's, straight to the floor scan "
                         '(RGB-only, the floor given): what the geometry alone reads')
    args = ap.parse_args(argv)
    if args.labels == 'true' and (args.depth or args.measure_floor):
        ap.error('--labels true reads the floor scan alone: it takes neither --depth nor --measure-floor')
    torch.set_num_threads(args.threads)
    seeds = [SPLIT_SEEDS[args.split] + i for i in range(args.seeds_per_kind)]
    print(f'load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; torch threads {args.threads}; '
          f'{args.width}x{args.height}, {args.frames} frames, {"RGB-D" if args.depth else "RGB-only"}, floor '
          f'{"measured" if args.measure_floor else f"given ({args.floor_z:g} m)"}, split {args.split}, '
          + ('true labels\n' if args.labels == 'true' else
             f'segmentation input {args.seg_input[0]}x{args.seg_input[1]}\n'))
    print('| path | room | seed | IoU | corner error (m) | F1@0.5 | per frame ms | stereo ms | labels ms '
          '| TSDF ms | floor scan ms | estimate s |')
    print('|---|---|---|---|---|---|---|---|---|---|---|---|')
    rows = []
    for path in args.paths:
        for kind in args.kinds:
            for seed in seeds:
                r = run_room(kind, seed, path, args)
                rows.append(r)
                print(f"| {path} | {kind} | {seed} | {r['iou']:.3f} | {r['corner_error_m']:.3f} | {r['f1_05']:.2f} | "
                      f"{r['frame_ms']:.1f} | {r['depth']:.1f} | {r['labels']:.1f} | {r['fusion']:.1f} | "
                      f"{r['floor_scan']:.1f} | {r['estimate_s']:.2f} |", flush=True)
        mine = [r for r in rows if r['path'] == path]
        print(f"| **{path}, mean** | | | **{np.mean([r['iou'] for r in mine]):.3f}** | "
              f"{np.nanmean([r['corner_error_m'] for r in mine]):.3f} | {np.mean([r['f1_05'] for r in mine]):.2f} | "
              f"{np.median([r['frame_ms'] for r in mine]):.1f} | | | | | |", flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
