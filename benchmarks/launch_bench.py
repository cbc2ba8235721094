"""How long `perimeter launch` takes to bring the graph to active: each run starts `perimeter launch`
on a private ROS domain (localhost), reads the supervisor's log until it says how many nodes are
active and after how long (from the first process start to the last node active; per node, from
its own process start, and how long its configure and activate calls took), then stops it with
SIGINT. Prints medians over the runs.

    python benchmarks/launch_bench.py [--runs 5] [--nodes ...] [--json]
"""
from __future__ import annotations

import argparse
import json
import os
import random
import re
import signal
import statistics
import subprocess
import sys
import time

GRAPH = re.compile(r'\[supervisor\] (\d+) of (\d+) nodes active ([\d.]+) s after start')
NODE = re.compile(r'\[supervisor\] (\w+) active \(([\d.]+) s after its start; configure and activate (\d+) ms\)')


def one_run(nodes: list[str] | None, timeout_s: float) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(random.randint(101, 200)), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    argv = [sys.executable, '-m', 'perimeter_nodes.cli', 'launch'] + (['--nodes', *nodes] if nodes else [])
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    per_node, result = {}, None
    deadline = time.monotonic() + timeout_s
    try:
        for line in proc.stdout:
            if m := NODE.search(line):
                per_node[m.group(1)] = (float(m.group(2)), float(m.group(3)))
            if m := GRAPH.search(line):
                result = {'active': int(m.group(1)), 'nodes': int(m.group(2)), 'graph_s': float(m.group(3)),
                          'per_node_s': per_node}
                break
            if time.monotonic() > deadline:
                break
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
    if result is None or result['active'] != result['nodes']:
        raise SystemExit(f'launch did not bring all nodes up: {result}')
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=5)
    ap.add_argument('--nodes', nargs='+', default=None)
    ap.add_argument('--timeout', type=float, default=180.0, help='seconds per run before giving up')
    ap.add_argument('--json', action='store_true')
    args = ap.parse_args()
    load_before = os.getloadavg()[0]
    runs = [one_run(args.nodes, args.timeout) for _ in range(args.runs)]
    graph = [r['graph_s'] for r in runs]
    names = list(runs[0]['per_node_s'])
    summary = {'runs': len(runs), 'load_average_before': round(load_before, 2),
               'graph_active_s': {'median': statistics.median(graph), 'min': min(graph), 'max': max(graph)},
               'node_active_after_its_start_s': {n: statistics.median(r['per_node_s'][n][0] for r in runs)
                                                 for n in names},
               'node_transitions_ms': {n: statistics.median(r['per_node_s'][n][1] for r in runs) for n in names}}
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f'perimeter launch, {len(runs)} runs, load average before {load_before:.2f} on {os.cpu_count()} cores')
    print(f'graph active after: median {summary["graph_active_s"]["median"]:.1f} s '
          f'(min {min(graph):.1f}, max {max(graph):.1f})')
    for n, s in summary['node_active_after_its_start_s'].items():
        print(f'  {n}: active {s:.1f} s after its process started; configure + activate '
              f'{summary["node_transitions_ms"][n]:.0f} ms (medians)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
