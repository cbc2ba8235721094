"""`perimeter params [--format yaml|markdown] [--write]`: every parameter of every node, as the
nodes declare them (defaults from the core config dataclasses)."""
from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser('params', help="list the nodes' parameters (the params file, the docs' reference)",
                              description=__doc__)
    p.add_argument('--format', choices=('yaml', 'markdown'), default='yaml',
                   help='yaml: a params file at the values the graph runs (config/perimeter.yaml); markdown: '
                        'the reference table (docs/parameters.md)')
    p.add_argument('--write', action='store_true',
                   help='write both into the source tree: config/perimeter.yaml and docs/parameters.md')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..core.state import write_atomically
    from ..launch.params import default_params_path, node_parameters, params_markdown, params_yaml, reference_path
    parameters = node_parameters()
    if args.write:
        for path, text in ((default_params_path(), params_yaml(parameters)),
                           (reference_path(), params_markdown(parameters))):
            write_atomically(path, text.encode())
            print(path)
        return 0
    print(params_yaml(parameters) if args.format == 'yaml' else params_markdown(parameters), end='')
    return 0
