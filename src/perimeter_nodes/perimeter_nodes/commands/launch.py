"""`perimeter launch`: the node graph on live topics, each node in its own supervised process."""
from __future__ import annotations

import argparse
import signal
import time
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('launch', help='run the node graph on live topics (supervised)',
                       description='Starts mvs_depth, wall_seg, tsdf_fuser and perimeter_estimator, each in its '
                                   'own process, restarts a node that dies, and stops all on Ctrl-C / SIGTERM.')
    p.add_argument('--params', type=Path, default=None, help='params file (default: config/perimeter.yaml)')
    p.add_argument('--nodes', nargs='+', default=None, help='subset of nodes to run')
    p.add_argument('--no-restart', action='store_true', help='do not restart nodes that die')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..core.errors import ConfigError
    from ..params import default_params_path
    from ..supervisor import NODES, NodeProcess, Supervisor, node_argv
    nodes = args.nodes or list(NODES)
    unknown = sorted(set(nodes) - set(NODES))
    if unknown:
        raise ConfigError(f'unknown nodes {unknown}; the graph has {list(NODES)}')
    params = args.params or default_params_path()
    if not Path(params).is_file():
        raise ConfigError(f'params file {params} does not exist')
    sup = Supervisor([NodeProcess(n, node_argv(n, Path(params)), die_with_parent=True) for n in nodes],
                     restart=not args.no_restart,
                     log=lambda m: print(m, flush=True))
    stop = {'signal': None}

    def on_signal(signum, _frame):
        stop['signal'] = signum

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    sup.start()
    try:
        while stop['signal'] is None:
            sup.poll()
            if args.no_restart and not any(p.alive() for p in sup.processes):
                print('[supervisor] all nodes exited', flush=True)
                break
            time.sleep(0.2)
    finally:
        print('[supervisor] shutting down', flush=True)
        sup.stop()
    return 0
