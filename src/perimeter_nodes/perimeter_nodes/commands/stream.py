"""`perimeter stream BAG --rate 15`: play a bag onto the live contract topics as a camera would."""
from __future__ import annotations

import argparse
import time
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    from .replay import add_camera_arguments
    p = sub.add_parser('stream', help='publish a bag on the live camera topics at a fixed frame rate',
                       description='Publishes the camera of a bag (found as `perimeter replay` finds it) on the '
                                   'contract topics (image, camera_info, pose, '
                                   'depth) at RATE frames per second, without flow control, as a live camera '
                                   'does: for testing a graph started with `perimeter launch` (same '
                                   'ROS_DOMAIN_ID). Looped passes get stamps after the previous pass.')
    p.add_argument('bag', type=Path)
    p.add_argument('--rate', type=float, default=15.0, help='frames per second (default 15)')
    p.add_argument('--loop', type=int, default=1, help='passes over the bag (default 1)')
    p.add_argument('--minutes', type=float, default=None, help='loop for this long instead of --loop passes')
    p.add_argument('--no-depth', action='store_true', help="leave out the bag's depth topic (RGB-only stream)")
    add_camera_arguments(p)
    p.add_argument('--floor-z', type=float, default=None, metavar='Z',
                   help="tell the graph's tsdf_fuser the floor's height in the world frame (m; its runtime parameter "
                        'floor_z_m) before streaming; needs the graph up (not with --wait-s 0)')
    p.add_argument('--wait-s', type=float, default=60.0,
                   help='wait up to this long for the graph to subscribe before streaming (0: do not wait)')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..core.errors import ConfigError, PerimeterError
    from ..core.io.camera_stream import open_camera
    from ..core.io.topics import parse_remaps
    from ..harness.live import LiveSession, fused_count
    from ..harness.player import stream_bag
    if args.rate <= 0 or args.loop < 1 or (args.minutes is not None and args.minutes <= 0):
        raise ConfigError('need --rate > 0, --loop >= 1 and --minutes > 0')
    if args.floor_z is not None and args.wait_s <= 0:
        raise ConfigError('--floor-z sets a parameter of the running graph: give --wait-s > 0 so that it is up')
    camera = open_camera(args.bag, remaps=parse_remaps(args.remap), use_depth=not args.no_depth,
                         world_frame=args.world_frame, log=print)
    topics = camera.topics
    with LiveSession(topics) as live:
        if args.wait_s > 0:
            try:
                live.wait_for_graph(args.wait_s)
            except PerimeterError:
                raise PerimeterError(f'no graph subscribed to {topics} within {args.wait_s:.0f} s: start '
                                     '`perimeter launch` with the same ROS_DOMAIN_ID, or pass --wait-s 0') from None
        if args.floor_z is not None:
            live.set_parameter('tsdf_fuser', 'floor_z_m', float(args.floor_z))
            print(f'tsdf_fuser: floor_z_m = {args.floor_z}')
        start = time.monotonic()
        n = stream_bag(live.player, camera, args.rate, passes=args.loop,
                       seconds=None if args.minutes is None else 60.0 * args.minutes)
        took = time.monotonic() - start
        time.sleep(1.0)  # let the last frames leave before the publishers go away
        fused = fused_count(live.player)
    print(f'streamed {n} frames in {took:.1f} s ({n / max(took, 1e-9):.1f} Hz); {fused} fused by the graph '
          f'(acks seen); {camera.reader.skipped + sum(camera.assembler.undecodable.values())} unreadable '
          'messages skipped')
    for reason, count in sorted(camera.assembler.dropped.items()):
        print(f'{count} image(s) not streamed: {reason}')
    if camera.assembler.without_depth:
        print(f'{camera.assembler.without_depth} image(s) streamed without depth (none within 20 ms)')
    return 0
