"""`perimeter` command line. Each subcommand lives in `perimeter_nodes.commands.<name>` and
exposes `register(subparsers)`, which adds its parser and sets `func(args) -> int`."""
from __future__ import annotations

import argparse
import importlib
import os
import sys

# Subcommand modules, in the order `perimeter --help` lists them.
COMMANDS = ('synth', 'replay', 'launch', 'stream', 'from_cloud', 'eval', 'export', 'import_capture', 'depth_eval',
            'train_clusternet', 'train_seg', 'train_depth', 'seg_eval', 'params')


def _ensure_ament_prefix() -> None:
    """The ROS wheels find their ament index only through AMENT_PREFIX_PATH=$VIRTUAL_ENV."""
    prefix = sys.prefix
    current = os.environ.get('AMENT_PREFIX_PATH', '')
    if prefix not in current.split(os.pathsep):
        os.environ['AMENT_PREFIX_PATH'] = os.pathsep.join(p for p in (prefix, current) if p)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='perimeter', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f'perimeter_nodes.commands.{name}')
        except ModuleNotFoundError as err:
            if err.name != f'perimeter_nodes.commands.{name}':
                raise
            continue
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    _ensure_ament_prefix()
    args = build_parser().parse_args(argv)
    from perimeter_nodes.core.errors import PerimeterError
    try:
        return int(args.func(args) or 0)
    except PerimeterError as err:
        print(f'perimeter {args.command}: error: {err}', file=sys.stderr)
        return 2
    except OSError as err:      # a full disk, a folder that cannot be written: no traceback, nothing torn
        print(f'perimeter {args.command}: error: {err}; check that the path exists, is writable and has space',
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
