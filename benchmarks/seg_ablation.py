"""The paper's ablation "with and without segmentation", end to end on synthetic RGB-D bags the tests
never see: each bag's frames go through the offline pipeline (core.pipeline.Pipeline: labels ->
wall-masked TSDF -> perimeter, the same core calls as the node graph) once per segmenter, and the
polygons are scored against <name>.gt.json. Spurious corners are the paper's measure:
max(0, predicted - true corners) / true corners.

    python benchmarks/seg_ablation.py [--kinds rectangle L T U] [--seeds 5001 5002] [--workdir DIR]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from perimeter_nodes.core.errors import PerimeterError
from perimeter_nodes.core.evaluation.metrics import evaluate_polygon
from perimeter_nodes.core.io.contract import read_frames
from perimeter_nodes.core.io.report import read_polygon_json
from perimeter_nodes.core.pipeline import Pipeline, PipelineConfig
from perimeter_nodes.core.segmentation.labeller import LabellerConfig


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--kinds', nargs='+', default=['rectangle', 'L', 'T', 'U'])
    ap.add_argument('--seeds', nargs='+', type=int, default=[5001, 5002])
    ap.add_argument('--frames', type=int, default=240)
    ap.add_argument('--segmenters', nargs='+', choices=('all_wall', 'geometric', 'gated'),
                    default=['all_wall', 'geometric', 'gated'])
    ap.add_argument('--workdir', type=Path, default=None, help='bags are synthesised here once and reused')
    ap.add_argument('--json', type=Path, default=None, help='also write the rows here')
    args = ap.parse_args()
    torch.set_num_threads(1)
    work = args.workdir or Path(tempfile.mkdtemp(prefix='seg_ablation_'))
    rows = []
    for kind in args.kinds:
        for seed in args.seeds:
            bag = work / f'{kind}_{seed}.mcap'
            if not bag.exists():
                subprocess.run([sys.executable, '-m', 'perimeter_nodes.cli', 'synth', str(bag), '--kind', kind,
                                '--seed', str(seed), '--frames', str(args.frames)], check=True, capture_output=True)
            gt_n2 = read_polygon_json(work / f'{kind}_{seed}.gt.json')
            for segmenter in args.segmenters:
                start = time.perf_counter()
                pipeline = Pipeline(PipelineConfig(labeller=LabellerConfig(segmenter=segmenter)))
                for frame in read_frames(bag):
                    pipeline.add(frame)
                try:
                    metrics = evaluate_polygon(pipeline.estimate().polygon_n2, gt_n2).as_dict()
                except PerimeterError as err:      # no closed polygon: scored as an empty one
                    print(f'{kind} {seed} {segmenter}: {err}', file=sys.stderr)
                    metrics = {'iou': 0.0, 'corner_error_m': float('nan'), 'spurious_corners': float('nan'),
                               'f1_05': 0.0}
                rows.append({'kind': kind, 'seed': seed, 'segmenter': segmenter, 'seconds': time.perf_counter() - start,
                             **metrics})
                print(f"{kind:>9} {seed} {segmenter:>9}: IoU {metrics['iou']:.3f}  corner error "
                      f"{metrics['corner_error_m']:.3f} m  spurious {metrics['spurious_corners']:.3f}", flush=True)
    print('\n| segmentation | mean IoU | corner error (m) | spurious corners | F1@0.5 | bags |')
    print('|---|---|---|---|---|---|')
    for segmenter in args.segmenters:
        mine = [r for r in rows if r['segmenter'] == segmenter]
        mean = {k: float(np.nanmean([r[k] for r in mine])) for k in ('iou', 'corner_error_m', 'spurious_corners', 'f1_05')}
        print(f"| {segmenter} | {mean['iou']:.3f} | {mean['corner_error_m']:.3f} | {mean['spurious_corners']:.3f} | "
              f"{mean['f1_05']:.3f} | {len(mine)} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
