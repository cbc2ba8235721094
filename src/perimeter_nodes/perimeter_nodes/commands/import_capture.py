"""`perimeter import FORMAT DIR --out BAG`: a recorded RGB-D folder as a contract bag (z-up map)."""
from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    from ..core.io.captures import FORMATS
    p = sub.add_parser('import', help='turn a capture folder (hololens, 7scenes, scannet) into a bag',
                       description='Reads colour, depth, poses and intrinsics of a capture folder, rotates its '
                                   'world to z up, and writes them on the contract topics.')
    p.add_argument('format', choices=FORMATS)
    p.add_argument('folder', type=Path)
    p.add_argument('--out', type=Path, required=True, help='bag path: NAME.mcap or a directory')
    p.add_argument('--stride', type=int, default=1, help='keep every n-th frame')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    p.add_argument('--compressed', action='store_true', help='JPEG colour on /camera/image_raw/compressed')
    p.add_argument('--no-depth', action='store_true', help='leave the depth out (an RGB-only bag)')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..core.errors import ConfigError
    from ..core.io.captures import iter_capture
    from ..core.io.contract import write_frames
    if args.stride < 1:
        raise ConfigError(f'--stride must be >= 1, got {args.stride}')
    with tqdm(unit='frame', desc='import') as bar:
        n = write_frames(iter_capture(args.format, args.folder, args.stride), args.out, storage=args.storage,
                         compressed=args.compressed, depth_encoding=None if args.no_depth else '16UC1', progress=bar)
    print(f'{n} frames from {args.folder} ({args.format}) written to {args.out}')
    return 0
