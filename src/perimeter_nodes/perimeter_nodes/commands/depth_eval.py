"""`perimeter depth-eval BAG`: accuracy of the multi-view-stereo depth of a bag's colour frames
against the bag's own depth topic.

Frames are read in order; every frame is offered to the keyframe store exactly as mvs_depth does, and
every `--stride`-th frame is a reference whose depth is estimated from the stored past frames that
pass the neighbour policy (rotation, translation and parallax at the scene depth of the previous
estimate, never the reference depth) and, as mvs_depth publishes it, kept only where the depth map of
one of the last references confirms it (`--no-consistency` scores the raw estimate). Scored on the reference pixels with sensor depth in 0.5-5 m:
Rel (mean |d - d_ref| / d_ref) and RMSE (metres) on the kept (non-empty) pixels, and the fraction of
those reference pixels that were kept."""
from __future__ import annotations

import argparse
import itertools
import json
import math
import time
from pathlib import Path

NEIGHBOUR_CHOICES = ('1', '2', 'all')


def register(subparsers: argparse._SubParsersAction) -> None:
    from ..core.depth import DEFAULT_DEPTH_MODEL, METHODS

    p = subparsers.add_parser('depth-eval', help="score multi-view-stereo depth against the bag's depth topic",
                              description=__doc__)
    p.add_argument('bag', type=Path, help='rosbag2 directory or bare .mcap with colour, pose and depth topics')
    p.add_argument('--method', choices=METHODS, default='classical', help='depth method (default: classical)')
    p.add_argument('--model', default=DEFAULT_DEPTH_MODEL, help='--method network: models/<MODEL>.pt')
    p.add_argument('--max-log-error', type=float, default=None,
                   help='--method network: largest predicted log-depth error kept (default: the node\'s)')
    p.add_argument('--neighbours', choices=NEIGHBOUR_CHOICES, default='all',
                   help="neighbours per reference: 1, 2 or all that the policy offers (default: all, "
                        "at most the node's max_neighbours)")
    p.add_argument('--frames', type=int, default=None, help='read only the first N frames of the bag')
    p.add_argument('--stride', type=int, default=4, help='every S-th frame is a reference (default: 4)')
    p.add_argument('--no-consistency', action='store_true',
                   help='score the raw estimate, without the multi-view consistency filter of mvs_depth')
    p.add_argument('--working-width', type=int, default=None,
                   help="--method classical: MVS image width in pixels (default: the node's, 320)")
    p.add_argument('--threads', type=int, default=1, help='torch CPU threads (default: 1)')
    p.add_argument('--json', action='store_true', help='print one JSON object instead of a table')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import torch

    from dataclasses import replace

    from ..core.depth import NetworkDepthConfig
    from ..core.depth.classical import ClassicalConfig
    from ..core.depth.evaluation import EVAL_MAX_DEPTH_M, EVAL_MIN_DEPTH_M, DepthErrorSums, depth_error_sums, \
        reference_at
    from ..core.depth.keyframes import NeighbourConfig
    from ..core.depth.stereo import StereoConfig, StereoStatus
    from ..core.errors import BagError, InputError
    from ..core.io.bag import BagReader
    from ..core.io.contract import DEPTH_TOPIC, read_frames
    from ..core.pipeline import Pipeline, PipelineConfig

    if args.stride < 1 or (args.frames is not None and args.frames < 1) or args.threads < 1:
        raise InputError(f'--stride ({args.stride}), --frames ({args.frames}) and --threads ({args.threads}) '
                         'must be >= 1')
    if DEPTH_TOPIC not in BagReader(args.bag).topics:
        raise BagError(f'{args.bag} has no {DEPTH_TOPIC}: depth-eval scores against the bag\'s own depth, '
                       'so use a bag recorded or synthesised with depth')
    torch.set_num_threads(args.threads)
    if args.method == 'network':
        config = NetworkDepthConfig() if args.max_log_error is None else NetworkDepthConfig(max_log_error=args.max_log_error)
    else:
        config = ClassicalConfig() if args.working_width is None else ClassicalConfig(working_width=args.working_width)
    neighbours = NeighbourConfig()
    if args.neighbours != 'all':
        neighbours = replace(neighbours, max_neighbours=int(args.neighbours))
    defaults = StereoConfig()
    stereo = Pipeline(PipelineConfig(stereo=StereoConfig(
        method=args.method, model_name=args.model, **{'network' if args.method == 'network' else 'classical': config},
        neighbours=neighbours, consistency=None if args.no_consistency else defaults.consistency))).stereo
    total = DepthErrorSums()
    frames_read = evaluated = without_neighbours = 0
    neighbours_used = 0
    estimate_s = 0.0
    for index, frame in enumerate(itertools.islice(read_frames(args.bag, use_depth=True), args.frames)):
        frames_read += 1
        start_s = time.perf_counter()
        result = stereo.process(frame, keyframe=index % args.stride == 0)
        if result.status is StereoStatus.NO_NEIGHBOURS:
            without_neighbours += 1
        if result.status is not StereoStatus.DEPTH:
            continue
        estimate_s += time.perf_counter() - start_s
        total = total + depth_error_sums(result.depth_hw, reference_at(frame.depth_hw, *result.depth_hw.shape))
        evaluated += 1
        neighbours_used += result.neighbours
    if frames_read == 0:
        raise BagError(f'{args.bag} has no frame with matching image, pose, camera_info and depth stamps')
    if evaluated == 0:
        raise InputError(f'none of the {without_neighbours} reference frames of {args.bag} had a stored neighbour '
                         'with enough parallax: read more --frames, or use a bag whose camera translates')
    metrics = total.metrics()
    result = {'bag': str(args.bag), 'method': args.method, 'neighbours': args.neighbours,
              'consistency': not args.no_consistency,
              'rel': metrics.abs_rel, 'rmse_m': metrics.rmse_m, 'kept_fraction': metrics.kept_fraction,
              'frames_read': frames_read, 'frames_evaluated': evaluated,
              'frames_without_neighbours': without_neighbours, 'mean_neighbours': neighbours_used / evaluated,
              'n_reference_px': metrics.n_reference, 'n_kept_px': metrics.n_kept,
              'ms_per_frame': 1e3 * estimate_s / evaluated,
              'min_depth_m': EVAL_MIN_DEPTH_M, 'max_depth_m': EVAL_MAX_DEPTH_M}
    if args.json:
        print(json.dumps({k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in result.items()}))
        return 0
    print(f'{args.bag}: {args.method} depth{" (no consistency filter)" if args.no_consistency else ""}, neighbours '
          f'{args.neighbours}, {evaluated} reference frames '
          f'({without_neighbours} without neighbours) of {frames_read}, scored in '
          f'{EVAL_MIN_DEPTH_M:g}-{EVAL_MAX_DEPTH_M:g} m\n')
    print('| Rel | RMSE (m) | kept fraction | neighbours per frame | ms per frame |')
    print('|---|---|---|---|---|')
    print(f"| {result['rel']:.3f} | {result['rmse_m']:.3f} | {result['kept_fraction']:.2f} | "
          f"{result['mean_neighbours']:.1f} | {result['ms_per_frame']:.0f} |")
    return 0
