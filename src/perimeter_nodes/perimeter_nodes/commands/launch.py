"""`perimeter launch`: the node graph on live topics, each node in its own supervised process,
brought up in pipeline order through the nodes' lifecycle services."""
from __future__ import annotations

import argparse
import signal
import time
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('launch', help='run the node graph on live topics (supervised)',
                       description='Starts mvs_depth, wall_seg, tsdf_fuser and perimeter_estimator, each in its '
                                   'own process with autostart:=false, configures and activates them one by one '
                                   'in that order, restarts (and brings up again) a node that dies, and stops '
                                   'all on Ctrl-C / SIGTERM.')
    p.add_argument('--params', type=Path, action='append', default=None,
                   help='params file (default: config/perimeter.yaml); repeatable, a later file overriding an '
                        'earlier one (e.g. --params config/perimeter.yaml --params config/realsense.yaml)')
    p.add_argument('--nodes', nargs='+', default=None, help='subset of nodes to run')
    p.add_argument('--floor-z', type=float, default=None, metavar='Z',
                   help="the floor's height in the world frame (m; 0 for a robot's map on the floor), for the RGB-only "
                        'walls from the floor contact (default: the params file)')
    p.add_argument('--no-restart', action='store_true', help='do not restart nodes that die')
    p.add_argument('--startup-timeout', type=float, default=90.0,
                   help='seconds to wait for a node\'s lifecycle services to appear (default 90)')
    p.add_argument('--transition-timeout', type=float, default=60.0,
                   help='seconds to wait for a configure or activate to finish (default 60)')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..core.errors import ConfigError
    from ..launch.params import default_params_path
    from ..launch.supervisor import NODES, LifecycleManager, NodeProcess, Supervisor, node_argv
    requested = args.nodes or list(NODES)
    unknown = sorted(set(requested) - set(NODES))
    if unknown:
        raise ConfigError(f'unknown nodes {unknown}; the graph has {list(NODES)}')
    if min(args.startup_timeout, args.transition_timeout) <= 0:
        raise ConfigError('--startup-timeout and --transition-timeout must be positive seconds')
    params = args.params or [default_params_path()]
    missing = [str(p) for p in params if not Path(p).is_file()]
    if missing:
        raise ConfigError(f'params file {", ".join(missing)} does not exist')
    nodes = [n for n in NODES if n in requested]  # pipeline order
    lifecycle = LifecycleManager(args.startup_timeout, args.transition_timeout)

    def ros_args(node: str) -> list[str]:
        floor = node == 'tsdf_fuser' and args.floor_z is not None
        return ['-p', 'autostart:=false', *(['-p', f'floor_z_m:={float(args.floor_z)!r}'] if floor else [])]

    sup = Supervisor([NodeProcess(n, node_argv(n, [Path(p) for p in params], ros_args(n)), die_with_parent=True)
                      for n in nodes],
                     restart=not args.no_restart, log=lambda m: print(m, flush=True), lifecycle=lifecycle)
    stop = {'signal': None}

    def on_signal(signum, _frame):
        stop['signal'] = signum
        sup.stopping = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        sup.start()
        while stop['signal'] is None:
            sup.poll()
            if args.no_restart and not any(p.alive() for p in sup.processes):
                print('[supervisor] all nodes exited', flush=True)
                break
            time.sleep(0.2)
    finally:
        print('[supervisor] shutting down', flush=True)
        sup.stop()
        lifecycle.close()
    return 0
