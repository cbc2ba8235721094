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

    from ..core.depth import NetworkDepthConfig, make_depth_estimator
    from ..core.depth.classical import ClassicalConfig
    from ..core.depth.consistency import ConsistencyFilter
    from ..core.depth.evaluation import EVAL_MAX_DEPTH_M, EVAL_MIN_DEPTH_M, DepthErrorSums, depth_error_sums, \
        reference_at
    from ..core.depth.keyframes import DEFAULT_SCENE_DEPTH_M, NeighbourStore, NeighbourConfig, scene_depth_m
    from ..core.errors import BagError, InputError
    from ..core.io.bag import BagReader
    from ..core.io.contract import DEPTH_TOPIC, read_frames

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
    estimator = make_depth_estimator(args.method, config, args.model)
    neighbour_config = NeighbourConfig()
    limit = neighbour_config.max_neighbours if args.neighbours == 'all' else int(args.neighbours)
    store = NeighbourStore(neighbour_config)
    consistency = None if args.no_consistency else ConsistencyFilter()
    total = DepthErrorSums()
    depth_m = DEFAULT_SCENE_DEPTH_M
    frames_read = evaluated = without_neighbours = 0
    neighbours_used = 0
    estimate_s = 0.0
    for index, frame in enumerate(itertools.islice(read_frames(args.bag, use_depth=True), args.frames)):
        frames_read += 1
        is_reference = index % args.stride == 0
        neighbours = store.neighbours(frame, depth_m)[:limit] if is_reference else []
        store.add(frame)
        if not is_reference:
            continue
        if not neighbours:
            without_neighbours += 1
            continue
        start_s = time.perf_counter()
        estimate = estimator(frame, neighbours)
        estimate_s += time.perf_counter() - start_s
        depth_m = scene_depth_m(estimate.depth_hw, depth_m)
        depth_hw = estimate.depth_hw if consistency is None else \
            consistency.filter(estimate.depth_hw, estimate.intrinsics.K_33, frame.world_T_cam)
        total = total + depth_error_sums(depth_hw, reference_at(frame.depth_hw, *depth_hw.shape))
        evaluated += 1
        neighbours_used += len(neighbours)
    if frames_read == 0:
        raise BagError(f'{args.bag} has no frame with matching image, pose, camera_info and depth stamps')
    if evaluated == 0:
        raise InputError(f'none of the {without_neighbours} reference frames of {args.bag} had a stored neighbour '
                         'with enough parallax: read more --frames, or use a bag whose camera translates')
    metrics = total.metrics()
    result = {'bag': str(args.bag), 'method': args.method, 'neighbours': args.neighbours,
              'consistency': consistency is not None,
              'rel': metrics.abs_rel, 'rmse_m': metrics.rmse_m, 'kept_fraction': metrics.kept_fraction,
              'frames_read': frames_read, 'frames_evaluated': evaluated,
              'frames_without_neighbours': without_neighbours, 'mean_neighbours': neighbours_used / evaluated,
              'n_reference_px': metrics.n_reference, 'n_kept_px': metrics.n_kept,
              'ms_per_frame': 1e3 * estimate_s / evaluated,
              'min_depth_m': EVAL_MIN_DEPTH_M, 'max_depth_m': EVAL_MAX_DEPTH_M}
    if args.json:
        print(json.dumps({k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in result.items()}))
        return 0
    print(f'{args.bag}: {args.method} depth{"" if consistency is not None else " (no consistency filter)"}, neighbours '
          f'{args.neighbours}, {evaluated} reference frames '
          f'({without_neighbours} without neighbours) of {frames_read}, scored in '
          f'{EVAL_MIN_DEPTH_M:g}-{EVAL_MAX_DEPTH_M:g} m\n')
    print('| Rel | RMSE (m) | kept fraction | neighbours per frame | ms per frame |')
    print('|---|---|---|---|---|')
    print(f"| {result['rel']:.3f} | {result['rmse_m']:.3f} | {result['kept_fraction']:.2f} | "
          f"{result['mean_neighbours']:.1f} | {result['ms_per_frame']:.0f} |")
    return 0
