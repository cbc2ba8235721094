"""Harness for live runs against `perimeter launch`: the supervised graph as a child process
(node pids parsed from its log, resident memory read from /proc), and a watcher/publisher node
in this process (the replay player, publishing without flow control). Used by `perimeter
stream`, tests/ros/test_live.py, tests/ros/test_faults.py, benchmarks/live_bench.py and
benchmarks/soak.py."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import PerimeterError
from ..core.io import messages
from ..launch.supervisor import NODES
from ..ros.base import FrameStatus

_STARTED = re.compile(r'started (\w+) \(pid (\d+)\)')


def synthetic_bag(folder: Path, kind: str, seed: int, frames: int, width: int, height: int) -> tuple[Path, np.ndarray]:
    """`folder/<kind>_<seed>_<W>x<H>.mcap`, synthesised on first use, and its ground-truth polygon (n, 2) metres."""
    from ..core.io.report import read_polygon_json
    from ..core.synthetic.recording import gt_path_for, write_sequence_bag
    from ..core.synthetic.sequence import SynthConfig, generate
    bag = Path(folder) / f'{kind}_{seed}_{width}x{height}.mcap'
    if not bag.exists():        # as `perimeter synth BAG --kind --seed --frames --width --height` writes it
        write_sequence_bag(generate(SynthConfig(seed=seed, kind=kind, n_frames=frames, width=width, height=height)),
                           bag)
    return bag, read_polygon_json(gt_path_for(bag))


def rss_mb(pid: int) -> float:
    """Resident memory (VmRSS of /proc/<pid>/status) of a process in MiB; nan when it is gone."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return float('nan')


class LaunchedGraph:
    """`perimeter launch [--params P]` in a child process; `pids` maps each node to its current
    process (restarts update it), `lines` the latest lines of its output."""

    def __init__(self, params_file: Path | None = None, log_path: Path | None = None):
        argv = [sys.executable, '-m', 'perimeter_nodes.cli', 'launch']
        if params_file is not None:
            argv += ['--params', str(params_file)]
        self.lines: deque = deque(maxlen=5000)  # the latest lines of the supervisor's (and nodes') output
        self.pids: dict[str, int] = {}
        self.starts: Counter = Counter()
        self._log = log_path.open('w') if log_path is not None else None
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)
            if self._log is not None:
                self._log.write(line)
                self._log.flush()
            m = _STARTED.search(line)
            if m:
                self.pids[m.group(1)] = int(m.group(2))
                self.starts[m.group(1)] += 1

    def restarts(self) -> int:
        """Node processes started beyond the first of each node (the supervisor's restarts)."""
        return sum(self.starts.values()) - len(self.starts)

    def rss_mb(self) -> dict[str, float]:
        """node -> resident MiB of its current process."""
        return {name: rss_mb(pid) for name, pid in sorted(self.pids.items())}

    def stop(self, timeout_s: float = 30.0) -> int:
        """SIGINT (the supervisor stops its nodes), then kill; returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self._reader.join(timeout=5)
        if self._log is not None:
            self._log.close()
        return self.proc.returncode

    def __enter__(self) -> 'LaunchedGraph':
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


class LiveSession:
    """A ReplayNode (publishes the contract topics, records the graph's outputs with arrival
    times) spun in its own rclpy context in a background thread."""

    def __init__(self, input_topics: list[str]):
        import rclpy
        from rclpy.executors import MultiThreadedExecutor

        from .player import ReplayNode
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.player = ReplayNode(input_topics, context=self.context)
        self.topics = list(input_topics)
        self._executor = MultiThreadedExecutor(num_threads=2, context=self.context)
        self._executor.add_node(self.player)
        self._thread = threading.Thread(target=self._executor.spin, daemon=True)
        self._thread.start()

    def wait_for_graph(self, timeout_s: float = 240.0, graph: LaunchedGraph | None = None) -> None:
        """Block until every node subscribes to its inputs and publishes its outputs; a
        PerimeterError (with the supervisor's output) when that does not happen in time."""
        from .replay import graph_requirements
        subs, pubs = graph_requirements(self.topics)
        deadline = time.monotonic() + timeout_s
        tail = (lambda: ''.join(list(graph.lines)[-20:])) if graph is not None else (lambda: '')
        if not self.player.wait_until(lambda: self.player.graph_ready(subs, pubs), timeout_s):
            raise PerimeterError(f'the node graph did not come up within {timeout_s:.0f} s\n{tail()}')
        for node in NODES:
            state = self.lifecycle_state(node, max(1.0, deadline - time.monotonic()))
            if state not in ('active', None):
                raise PerimeterError(f'{node} is {state}, not active, {timeout_s:.0f} s after start\n{tail()}')
        time.sleep(0.5)  # let the discovery of the last endpoints settle

    def lifecycle_state(self, node: str, timeout_s: float) -> str | None:
        """Wait until `node` is active (its lifecycle `get_state` service); its last state on
        timeout, None for a node without the lifecycle services."""
        from lifecycle_msgs.srv import GetState
        client = self.player.create_client(GetState, f'/{node}/get_state')
        try:
            deadline = time.monotonic() + timeout_s
            if not client.wait_for_service(timeout_sec=min(5.0, timeout_s)):
                return None
            state = None
            while time.monotonic() < deadline:
                future = client.call_async(GetState.Request())
                if self.player.wait_until(future.done, 5.0) and future.result() is not None:
                    state = future.result().current_state.label
                    if state == 'active':
                        break
                time.sleep(0.2)
            return state
        finally:
            self.player.destroy_client(client)

    def set_parameter(self, node: str, name: str, value, timeout_s: float = 10.0) -> None:
        """Set a runtime parameter of a running node (its parameter service); a PerimeterError with
        the node's reason when it refuses or does not answer."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        client = self.player.create_client(SetParameters, f'/{node}/set_parameters')
        try:
            if not client.wait_for_service(timeout_sec=timeout_s):
                raise PerimeterError(f'{node} offers no parameter service within {timeout_s:.0f} s: is the graph up?')
            future = client.call_async(SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()]))
            if not self.player.wait_until(future.done, timeout_s) or future.result() is None:
                raise PerimeterError(f'{node} did not answer setting {name} within {timeout_s:.0f} s')
            result = future.result().results[0]
            if not result.successful:
                raise PerimeterError(f'{node} refused {name} = {value!r}: {result.reason}')
        finally:
            self.player.destroy_client(client)

    def wait_for_diagnostics(self, nodes=NODES, timeout_s: float = 30.0) -> bool:
        return self.player.wait_until(lambda: set(nodes) <= set(self.player.outputs.diagnostics), timeout_s)

    def latest_polygon(self) -> np.ndarray | None:
        polygons = self.player.outputs.polygons
        return polygons[-1][2] if polygons else None

    def latest_grid(self):
        raw = self.player.outputs.grid_raw
        return None if raw is None else messages.deserialize(raw, messages.OCCUPANCY_GRID)

    def close(self) -> None:
        import rclpy
        self.player.close_recording()
        self._executor.shutdown(timeout_sec=5.0)
        self._thread.join(timeout=5.0)
        self.player.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> 'LiveSession':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------------------- soak
@dataclass(frozen=True)
class SoakPoint:
    """One sample of a soak run: seconds since streaming began, frames published and fused so
    far, resident MiB per node process, IoU of the latest polygon against the ground truth, the
    machine's 1-minute load average."""

    t_s: float
    frames_published: int
    frames_fused: int
    rss_mb: dict
    iou: float
    load_1m: float = float('nan')


@dataclass(frozen=True)
class SoakResult:
    points: list          # SoakPoint, in time order; [0] after the first pass over the bag
    restarts: int
    frames_published: int
    frames_fused: int
    diagnostics: dict     # node -> its last /diagnostics values

    def at(self, fraction: float) -> SoakPoint:
        """The sample nearest `fraction` (0 start, 0.5 middle, 1 end) of the run."""
        end = self.points[-1].t_s
        return min(self.points, key=lambda p: abs(p.t_s - fraction * end))


def fused_count(player) -> int:
    """Frames the fuser has reported fused (its frame_done acks)."""
    return player.outputs.ack_counts[('tsdf_fuser', FrameStatus.FUSED)]


def soak(bag: Path, gt_polygon_n2: np.ndarray, seconds: float, rate_hz: float, *, samples: int = 10,
         params_file: Path | None = None, log_path: Path | None = None, use_depth: bool = True, log=None) -> SoakResult:
    """Loop the bag through `perimeter launch` at `rate_hz` for `seconds`, sampling resident
    memory of every node process and the polygon's IoU: once after the first pass over the bag
    (the start), then evenly, `samples` samples in all up to the end (2 s after the stream ends)."""
    from ..core.evaluation.metrics import polygon_iou
    from ..core.io.camera_stream import open_camera
    from .player import stream_bag
    camera = open_camera(bag, use_depth=use_depth)
    n_frames = camera.n_images
    with LaunchedGraph(params_file, log_path) as graph, LiveSession(camera.topics) as live:
        live.wait_for_graph(graph=graph)
        player = live.player
        stop = threading.Event()
        streamer = threading.Thread(target=stream_bag, args=(player, camera, rate_hz),
                                    kwargs={'seconds': seconds, 'stop': stop}, daemon=True)
        t0 = time.monotonic()
        streamer.start()

        def sample() -> SoakPoint:
            polygon = live.latest_polygon()
            point = SoakPoint(time.monotonic() - t0, player.frames_published, fused_count(player), graph.rss_mb(),
                              float('nan') if polygon is None else polygon_iou(polygon, gt_polygon_n2),
                              os.getloadavg()[0])
            if log is not None:
                log(f'[soak] {point.t_s:7.1f} s: {point.frames_published} frames in, {point.frames_fused} fused, '
                    f'IoU {point.iou:.3f}, load {point.load_1m:.1f}, RSS MiB '
                    + ', '.join(f'{k} {v:.0f}' for k, v in point.rss_mb.items()))
            return point
        try:
            player.wait_until(lambda: player.frames_published >= n_frames, seconds + 60)
            player.wait_until(lambda: live.latest_polygon() is not None, 30)
            points = [sample()]
            start_s = points[0].t_s
            for i in range(1, samples):
                due = start_s + i * (seconds - start_s) / samples
                while time.monotonic() - t0 < due and streamer.is_alive():
                    time.sleep(0.2)
                if not streamer.is_alive():
                    break
                points.append(sample())
            streamer.join(timeout=seconds + 30)
            time.sleep(2.0)  # the last frames through the graph
            points.append(sample())
        finally:
            stop.set()
        return SoakResult(points, graph.restarts(), player.frames_published, fused_count(player),
                          dict(player.outputs.diagnostics))
