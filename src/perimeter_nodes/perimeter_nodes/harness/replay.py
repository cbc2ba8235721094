"""`perimeter replay`: a bag through the live node graph, outputs recorded and summarised."""
from __future__ import annotations

import json
import os
import random
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import ConfigError, PerimeterError
from ..core.io import messages
from ..core.io import topics as contract
from ..core.io.bag import BagReader
from ..core.io.camera_stream import BagCamera, open_camera
from ..core.io.topics import parse_remaps
from ..core.types import PerimeterEstimate
from ..launch.params import load_params, write_params
from ..launch.supervisor import NODES, NodeProcess, Supervisor, node_argv
from ..ros.base import FRAME_DONE_TOPIC, FrameStatus
from ..ros.perimeter_estimator import STATE_FILE as ESTIMATOR_STATE_FILE

DIAGNOSTICS_WAIT_S = 3.0  # longest wait for the nodes' last /diagnostics (sent every diagnostics_period_s, 1 s)


@dataclass(frozen=True)
class ReplayOptions:
    bag: Path
    out_dir: Path
    rate: float = 0.0              # 0: as fast as the graph takes it (flow control); R: R x recorded rate
    use_depth: bool = True         # False: ignore the bag's depth topic (RGB-only run)
    single_process: bool = False
    params_file: Path | None = None
    window: int = 3                # frames in flight at rate 0
    frame_timeout_s: float = 30.0
    startup_timeout_s: float = 90.0
    domain_id: int | None = None   # None: a random private domain
    remaps: tuple[str, ...] = ()   # 'FROM:=TO': bag topic FROM played as contract topic TO
    world_frame: str = 'map'       # the frame poses are taken in (from TF: to the images' frame)
    clusterer: str | None = None   # None: the params file's perimeter_estimator.clusterer
    floor_z_m: float | None = None  # None: the params file's tsdf_fuser.floor_z_m (NaN there: measured)
    force: bool = False            # replace the recording of an earlier replay into out_dir
    progress: bool = True


@dataclass(frozen=True)
class ReplayResult:
    polygon_n2: np.ndarray | None
    frames_in: int
    frames_fused: int
    frames_dropped: int
    frames_lost: int
    skipped_messages: int
    timings_ms: dict
    json_path: Path | None
    png_path: Path | None
    mcap_path: Path
    frames_skipped: int = 0          # left out at the head while the graph was busy (--rate > 0)
    play_s: float = float('nan')     # wall time from the first frame published to the last one's end
    # per fused frame, in stamp order: wall time from its publication to its end in tsdf_fuser (s)
    latency_s: np.ndarray = field(default_factory=lambda: np.zeros(0))


def graph_requirements(topics: list[str]) -> tuple[dict[str, int], dict[str, int]]:
    """(subscribers wanted per input topic, publishers wanted per output topic) of a graph that is up."""
    single = (contract.IMAGE, contract.COMPRESSED_IMAGE, contract.DEPTH, contract.COMPRESSED_DEPTH)
    wanted_subs = {t: (1 if t in single else 3) for t in topics}
    wanted_pubs = {'/perimeter/depth': 1, '/perimeter/labels': 1, '/perimeter/wall_points': 1,
                   '/perimeter/polygon': 1, FRAME_DONE_TOPIC: len(NODES)}  # every node's flow-control acks
    return wanted_subs, wanted_pubs


def _set_ros_env(domain_id: int | None) -> None:
    """A replay runs on a random private domain that never leaves this machine (whatever the
    environment says: a replay must not publish onto a robot's network); with an explicit domain
    id the environment's discovery settings are the user's."""
    if domain_id is None:
        os.environ['ROS_DOMAIN_ID'] = str(random.randint(1, 100))
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        os.environ.pop('ROS_STATIC_PEERS', None)
    else:
        os.environ['ROS_DOMAIN_ID'] = str(domain_id)
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def replay(opts: ReplayOptions, log=print) -> ReplayResult:
    camera = open_camera(BagReader(opts.bag), remaps=parse_remaps(list(opts.remaps)), use_depth=opts.use_depth,
                         world_frame=opts.world_frame, log=log)
    opts.out_dir.mkdir(parents=True, exist_ok=True)
    mcap_path = opts.out_dir / 'output.mcap'
    if mcap_path.exists():
        if not opts.force:
            raise ConfigError(f'{opts.out_dir} already holds a replay ({mcap_path.name}): choose another --out, '
                              'or pass --force to replace it')
        mcap_path.unlink()
    # the estimator saves its final perimeter (with the walls' and corners' support) into DIR/state
    state_dir = opts.out_dir / 'state'
    (state_dir / ESTIMATOR_STATE_FILE).unlink(missing_ok=True)  # never a previous run's perimeter
    estimator = {'state_dir': str(state_dir.resolve())}
    if opts.clusterer:
        estimator['clusterer'] = opts.clusterer
    overrides = {'perimeter_estimator': estimator}
    if opts.floor_z_m is not None:
        overrides['tsdf_fuser'] = {'floor_z_m': float(opts.floor_z_m)}
    params_path = write_params(load_params(opts.params_file), opts.out_dir / 'params.yaml', overrides=overrides,
                               common={'sensor_qos_reliability': 'reliable', 'sensor_qos_depth': 100,
                                       'world_frame': opts.world_frame})
    _set_ros_env(opts.domain_id)

    import rclpy
    from rclpy.executors import MultiThreadedExecutor

    from .player import ReplayNode
    context_args = ['--ros-args', '--params-file', str(params_path)]
    rclpy.init(args=context_args)
    executor = MultiThreadedExecutor(num_threads=4)
    player = ReplayNode(camera.topics, mcap_path)
    executor.add_node(player)
    graph_nodes, supervisor = [], None
    if opts.single_process:
        from ..ros.mvs_depth import MvsDepthNode
        from ..ros.perimeter_estimator import PerimeterEstimatorNode
        from ..ros.tsdf_fuser import TsdfFuserNode
        from ..ros.wall_seg import WallSegNode
        graph_nodes = [cls() for cls in (MvsDepthNode, WallSegNode, TsdfFuserNode, PerimeterEstimatorNode)]
        for n in graph_nodes:
            executor.add_node(n)
    else:
        logs = opts.out_dir / 'logs'
        logs.mkdir(exist_ok=True)
        supervisor = Supervisor([NodeProcess(n, node_argv(n, params_path), logs / f'{n}.log') for n in NODES],
                                log=log)
        supervisor.start()
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    try:
        return _play(opts, camera, player, supervisor, mcap_path, log)
    finally:
        if supervisor is not None:
            supervisor.stop()
        player.close_recording()
        executor.shutdown(timeout_sec=5.0)
        spin.join(timeout=5.0)
        for n in graph_nodes + [player]:
            n.destroy_node()
        rclpy.try_shutdown()


def _play(opts: ReplayOptions, camera: BagCamera, player, supervisor: Supervisor | None, mcap_path: Path,
          log) -> ReplayResult:
    wanted_subs, wanted_pubs = graph_requirements(camera.topics)
    deadline = time.monotonic() + opts.startup_timeout_s
    while not player.wait_until(lambda: player.graph_ready(wanted_subs, wanted_pubs), 1.0):
        if supervisor is not None:
            supervisor.poll()
            broken = [p for p in supervisor.processes if p.restarts >= 3]
            if broken:
                tail = broken[0].log_path.read_text(errors='replace').strip().splitlines()[-3:]
                raise PerimeterError(f'node {broken[0].name} keeps dying at start-up; its log ends with:\n  '
                                     + '\n  '.join(tail))
        if time.monotonic() > deadline:
            raise PerimeterError(f'the node graph did not come up within {opts.startup_timeout_s:.0f} s '
                                 f'(see {opts.out_dir / "logs"})')
    time.sleep(0.5)  # let the reliable QoS handshakes settle before the first message
    progress = None
    if opts.progress:
        from tqdm import tqdm
        progress = tqdm(total=camera.n_images, unit='frame', desc='replay', smoothing=0.1)
    camera_xyz, frames_in, lost = [], 0, 0
    t0_wall = t0_log = t_first = None
    last_poll = time.monotonic()
    reader = camera.reader
    for frame in camera.frames():
        if opts.rate > 0:
            if t0_wall is None:
                t0_wall, t0_log = time.monotonic(), frame.log_time_ns
            delay = t0_wall + (frame.log_time_ns - t0_log) / 1e9 / opts.rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        if opts.rate == 0 and not player.wait_in_flight_below(opts.window, opts.frame_timeout_s):
            lost += player.forget_in_flight()
        # RGB-only: a frame ends in tsdf_fuser, and waits for mvs_depth's stereo too (DEPTH_DONE)
        player.mark_in_flight(frame.stamp_ns, wait_for_depth=camera.rgb_only)
        player.mark_published(frame.stamp_ns)
        t_first = time.monotonic() if t_first is None else t_first
        frames_in += 1
        camera_xyz.append(frame.world_T_cam[:3, 3])
        for topic, _, raw in frame.messages:
            player.publish(topic, raw)
        if progress is not None:
            progress.update(1)
        if supervisor is not None and time.monotonic() - last_poll > 1.0:
            supervisor.poll()
            last_poll = time.monotonic()
    if progress is not None:
        progress.close()
    skipped = reader.skipped + sum(camera.assembler.undecodable.values())
    for topic, n in sorted(camera.assembler.undecodable.items()):
        log(f'[replay] skipping {n} undecodable {topic} message(s)')
    for reason, n in sorted(camera.assembler.dropped.items()):
        log(f'[replay] {n} image(s) not played: {reason}')
    if camera.assembler.without_depth:
        log(f'[replay] {camera.assembler.without_depth} image(s) played without depth: none within '
            f'{camera.assembler.tolerance_ns / 1e6:.0f} ms of their stamp')
    if reader.damaged_chunks:
        log(f'[replay] {reader.path}: skipped {reader.damaged_chunks} damaged chunk(s) holding '
            f'{reader.skipped} messages; replayed the rest')
    if reader.truncated:
        log(f'[replay] {reader.path} is truncated: replayed the {frames_in} frames it holds')
    if not player.wait_until(lambda: not player.in_flight, opts.frame_timeout_s):
        lost += player.forget_in_flight()
    published_at = player.publication_times()
    fused_at = {}   # stamp -> the first 'fused' report (an RGB-only frame can have two: scan and TSDF)
    for t, _, status, stamp in list(player.outputs.frame_events):
        if status == FrameStatus.FUSED and stamp in published_at:
            fused_at.setdefault(stamp, t)
    latency_s = np.array([fused_at[stamp] - published_at[stamp] for stamp in sorted(fused_at)])
    play_s = (max(fused_at.values()) - t_first) if fused_at else float('nan')
    _flush_and_wait(player, opts.frame_timeout_s * 2)
    finished_at = time.monotonic()
    saved = _saved_perimeter(player, opts.out_dir / 'state' / ESTIMATOR_STATE_FILE, opts.frame_timeout_s, log)
    tracked, layout = saved if saved is not None else (None, None)
    # perimeter.json's per-stage timings come from each node's /diagnostics (one a second): wait for one
    # sent after the last frame, so that the estimator's stages are in it even for a short bag.
    player.wait_until(lambda: all(player.outputs.diagnostics_at.get(node, 0.0) > finished_at for node in NODES),
                      DIAGNOSTICS_WAIT_S)
    return _summarise(opts, player, frames_in, lost, skipped, np.asarray(camera_xyz).reshape(-1, 3), mcap_path,
                      tracked, play_s, latency_s, layout)


def _flush_and_wait(player, timeout_s: float) -> None:
    """Ask the fuser for its final cloud and wait for the estimator's answer to it."""
    from std_srvs.srv import Trigger
    last_fused = max(player.fused_stamps) if player.fused_stamps else None
    if last_fused is None:
        return
    future = player.flush_client.call_async(Trigger.Request())
    player.wait_until(lambda: future.done(), timeout_s)
    player.wait_until(lambda: player.outputs.polygon_stamp_ns >= last_fused
                      or last_fused in player.outputs.estimator_failures, timeout_s)


def _saved_perimeter(player, path: Path, timeout_s: float, log):
    """The estimator's final perimeter with its per-wall and per-corner support, and its rooms
    (a RoomLayout or None): asks `/perimeter_estimator/save` (into the replay's state_dir) and reads
    the file back. None, said in the log, when the estimator has no perimeter or does not answer."""
    from std_srvs.srv import Trigger

    from ..core.perimeter.tracking import TrackedPerimeter
    from ..core.rooms.layout import RoomLayout
    from ..core.state import StateError
    if player.outputs.polygon_raw is None:
        return None
    client = player.create_client(Trigger, '/perimeter_estimator/save')
    try:
        future = client.call_async(Trigger.Request()) if client.wait_for_service(timeout_sec=timeout_s) else None
        if future is None or not player.wait_until(future.done, timeout_s) or future.result() is None:
            log('[replay] /perimeter_estimator/save did not answer: perimeter.json has no wall support')
            return None
        if not future.result().success:
            log(f'[replay] /perimeter_estimator/save failed ({future.result().message}): '
                'perimeter.json has no wall support')
            return None
        try:
            doc = json.loads(path.read_text())
            return TrackedPerimeter.from_json(doc, str(path)), (RoomLayout.from_json(doc['layout'])
                                                                 if 'layout' in doc else None)
        except (OSError, ValueError, KeyError, TypeError, StateError) as err:
            log(f'[replay] cannot read the saved perimeter {path} ({err}): perimeter.json has no wall support')
            return None
    finally:
        player.destroy_client(client)


def _count(statuses: dict, status: FrameStatus) -> int:
    """Frames whose last report ('node:status' -> count) has this status, from any node."""
    return sum(n for key, n in statuses.items() if key.partition(':')[2] == status)


def _summarise(opts: ReplayOptions, player, frames_in: int, lost: int, skipped: int, camera_xyz_n3: np.ndarray,
               mcap_path: Path, tracked=None, play_s: float = float('nan'),
               latency_s: np.ndarray | None = None, layout=None) -> ReplayResult:
    """Writes perimeter.json and perimeter.png. With the estimator's saved perimeter (`tracked`,
    a TrackedPerimeter) perimeter.json is that perimeter with its support: the last polygon
    published, or one its estimator computed after it and did not publish because it moved less
    than `change_tolerance_m`; without, the last /perimeter/polygon without support."""
    from ..core.io.report import plot_topdown, read_polygon_json, write_perimeter_json
    out = player.outputs
    statuses = player.status_counts()
    fused = _count(statuses, FrameStatus.FUSED)
    dropped = _count(statuses, FrameStatus.DROPPED)
    skipped_busy = _count(statuses, FrameStatus.SKIPPED_BUSY)
    by_node = {node: {k[:-len('_ms_median')]: float(v) for k, v in values.items() if k.endswith('_ms_median')}
               for node, values in sorted(out.diagnostics.items())}
    timings = {}  # a stage timed by several nodes (conversion): the slowest node's median
    for stages in by_node.values():
        for stage, ms in stages.items():
            timings[stage] = max(ms, timings.get(stage, ms))
    polygon = wall_points = None
    if out.wall_points_raw is not None:
        wall_points = messages.cloud_to_points(messages.deserialize(out.wall_points_raw, messages.POINT_CLOUD2))
    json_path = png_path = None
    if out.polygon_raw is not None:
        msg = messages.deserialize(out.polygon_raw, messages.POLYGON_STAMPED)
        polygon, stamp_ns, perimeter = messages.msg_to_polygon(msg), messages.stamp_to_ns(msg.header.stamp), None
        if tracked is not None and tracked.stamp_ns >= stamp_ns:
            polygon, stamp_ns, perimeter = tracked.polygon_n2, tracked.stamp_ns, tracked
        json_path = opts.out_dir / 'perimeter.json'
        write_perimeter_json(json_path, perimeter or PerimeterEstimate(polygon), stamp_ns=stamp_ns,
                             frames_in=frames_in, keyframes_used=fused, timings_ms=timings,
                             timings_ms_by_node={n: t for n, t in by_node.items() if t}, layout=layout)
    gt_path = Path(str(opts.bag).removesuffix('.mcap') + '.gt.json')
    gt = read_polygon_json(gt_path) if gt_path.is_file() else None
    png_path = opts.out_dir / 'perimeter.png'
    plot_topdown(png_path, wall_points_n3=wall_points, polygon_n2=polygon, camera_xyz_n3=camera_xyz_n3,
                 gt_polygon_n2=gt, title=f'{opts.bag.name}: {frames_in} frames, {fused} fused', layout=layout)
    return ReplayResult(polygon, frames_in, fused, dropped, lost, skipped, timings, json_path, png_path, mcap_path,
                        skipped_busy, play_s, np.zeros(0) if latency_s is None else latency_s)
