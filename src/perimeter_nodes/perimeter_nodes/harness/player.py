"""Replay of a bag's camera (its contract frames, core.io.camera_stream) onto the live contract
topics with flow control, and recording of the graph's outputs. Used by `perimeter replay`; the
node graph itself runs in other processes or, with --single-process, in the same executor.
`stream_frames` and `stream_bag` play a bag as a live camera would (fixed frame rate, no flow
control; looped back and forth with stamps that go on): used by `perimeter stream`, the live tests
and the live benchmarks (see harness/live.py)."""
from __future__ import annotations

import threading
import time
from collections import Counter, OrderedDict, deque
from dataclasses import dataclass, field
from typing import Callable, Iterable

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonInstanceStamped, PolygonStamped, PoseStamped
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from ..core.io import messages
from ..core.io import topics as contract
from ..core.io.bag import BagWriter
from ..core.io.camera_stream import BagCamera, StreamFrame
from ..ros.base import FRAME_DONE_HISTORY, FRAME_DONE_TOPIC, FrameStatus, parse_frame_done
from ..ros.qos import ROOMS_HISTORY, latched_qos, sensor_qos, stream_qos

# contract input topic -> its rclpy type
INPUT_TOPICS = {
    contract.IMAGE: Image,
    contract.COMPRESSED_IMAGE: CompressedImage,
    contract.CAMERA_INFO: CameraInfo,
    contract.POSE: PoseStamped,
    contract.DEPTH: Image,
    contract.COMPRESSED_DEPTH: CompressedImage,
}
# topic -> (rclpy type, msgtype, subscription QoS) of what the graph publishes
OUTPUT_TOPICS = {
    '/perimeter/depth': (Image, messages.IMAGE, stream_qos(200)),
    '/perimeter/labels': (Image, messages.IMAGE, stream_qos(200)),
    '/perimeter/wall_points': (PointCloud2, messages.POINT_CLOUD2, latched_qos()),
    '/perimeter/viewpoints': (PointCloud2, messages.POINT_CLOUD2, latched_qos()),
    '/perimeter/polygon': (PolygonStamped, messages.POLYGON_STAMPED, latched_qos()),
    '/perimeter/rooms': (PolygonInstanceStamped, messages.POLYGON_INSTANCE_STAMPED, latched_qos(ROOMS_HISTORY)),
    '/perimeter/markers': (MarkerArray, messages.MARKER_ARRAY, latched_qos()),
    '/perimeter/grid': (OccupancyGrid, messages.OCCUPANCY_GRID, latched_qos()),
    '/perimeter/keepout_mask': (OccupancyGrid, messages.OCCUPANCY_GRID, latched_qos()),
    FRAME_DONE_TOPIC: (Header, messages.HEADER, latched_qos(FRAME_DONE_HISTORY)),
    '/diagnostics': (DiagnosticArray, messages.DIAGNOSTIC_ARRAY, 200),  # volatile, as diagnostics are
}


@dataclass
class GraphOutputs:
    """What the player saw of the graph: the latest polygon and cloud (raw CDR), per-node diagnostics."""

    polygon_raw: bytes | None = None
    polygon_stamp_ns: int = -1
    wall_points_raw: bytes | None = None
    diagnostics: dict = field(default_factory=dict)
    estimator_failures: dict = field(default_factory=dict)
    grid_raw: bytes | None = None
    ack_counts: Counter = field(default_factory=Counter)  # (node, status) -> frame_done messages seen
    diagnostics_at: dict = field(default_factory=dict)  # node -> monotonic s of its latest /diagnostics
    # time lines for live runs, bounded (monotonic arrival seconds first):
    polygons: deque = field(default_factory=lambda: deque(maxlen=5000))      # (t_s, stamp_ns, polygon_n2)
    frame_events: deque = field(default_factory=lambda: deque(maxlen=200_000))  # (t_s, node, status, stamp_ns)


DONE_KEPT = 10_000      # frames whose status is kept by stamp (later statuses of older frames are rare)


class ReplayNode(Node):
    """Publishes bag messages raw; tracks frames in flight via /perimeter/frame_done; records outputs."""

    def __init__(self, input_topics: list[str], record_path=None, name: str = 'perimeter_replay', **kwargs):
        super().__init__(name, **kwargs)
        self._pubs = {t: self.create_publisher(INPUT_TOPICS[t], t, sensor_qos('reliable', 100))
                      for t in input_topics}
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._end_pending: set[int] = set()     # in flight, no end reported yet
        self._depth_pending: set[int] = set()   # in flight, stereo not reported done yet
        self.done: OrderedDict = OrderedDict()  # stamp_ns -> 'node:status' of the latest frames (bounded)
        self._done_folded: Counter = Counter()  # final 'node:status' of the frames folded out of `done`
        self.fused_stamps: deque = deque(maxlen=10)
        self.outputs = GraphOutputs()
        self.published_at: OrderedDict = OrderedDict()  # stamp_ns -> monotonic s of publication (live streams)
        self.frames_published = 0
        self.last_stamp_ns = 0  # newest stamp published (live streams)
        self._writer = BagWriter(record_path) if record_path is not None else None
        for topic, (rtype, msgtype, qos) in OUTPUT_TOPICS.items():
            self.create_subscription(rtype, topic, lambda raw, t=topic, m=msgtype: self._on_output(t, m, raw),
                                     qos, raw=True)
        self.flush_client = self.create_client(Trigger, '/tsdf_fuser/flush')

    # ------------------------------------------------------------------ outputs
    def _on_output(self, topic: str, msgtype: str, raw: bytes) -> None:
        now = self.get_clock().now().nanoseconds
        with self._cond:
            if self._writer is not None:
                self._writer.write(topic, msgtype, now, raw)
            if topic == FRAME_DONE_TOPIC:
                node, status, stamp = parse_frame_done(raw)
                self.outputs.frame_events.append((time.monotonic(), node, status, stamp))
                self.outputs.ack_counts[(node, status)] += 1
                if node == 'perimeter_estimator':
                    self.outputs.estimator_failures[stamp] = status
                    while len(self.outputs.estimator_failures) > DONE_KEPT:
                        del self.outputs.estimator_failures[next(iter(self.outputs.estimator_failures))]
                elif status == FrameStatus.DEPTH_DONE:
                    self._depth_pending.discard(stamp)
                else:
                    self.done[stamp] = f'{node}:{status}'
                    while len(self.done) > DONE_KEPT:       # a live stream runs for hours: fold the oldest
                        self._done_folded[self.done.popitem(last=False)[1]] += 1
                    self._end_pending.discard(stamp)
                    if status == FrameStatus.FUSED:
                        self.fused_stamps.append(stamp)
            elif topic == '/perimeter/polygon':
                msg = messages.deserialize(raw, msgtype)
                self.outputs.polygon_raw = raw
                self.outputs.polygon_stamp_ns = messages.stamp_to_ns(msg.header.stamp)
                self.outputs.polygons.append((time.monotonic(), self.outputs.polygon_stamp_ns,
                                              messages.msg_to_polygon(msg)))
            elif topic == '/perimeter/grid':
                self.outputs.grid_raw = raw
            elif topic == '/perimeter/wall_points':
                self.outputs.wall_points_raw = raw
            elif topic == '/diagnostics':
                for status in messages.deserialize(raw, msgtype).status:
                    self.outputs.diagnostics[status.name] = {kv.key: kv.value for kv in status.values}
                    self.outputs.diagnostics_at[status.name] = time.monotonic()
            self._cond.notify_all()

    def status_counts(self) -> Counter:
        """How many frames ended with each 'node:status' (the last status a node gave a frame)."""
        with self._lock:
            return self._done_folded + Counter(self.done.values())

    def close_recording(self) -> None:
        with self._lock:
            if self._writer is not None:
                self._writer.close()
                self._writer = None

    # ------------------------------------------------------------------ inputs
    def publish(self, topic: str, raw: bytes) -> None:
        self._pubs[topic].publish(raw)

    def mark_published(self, stamp_ns: int, keep: int = 20_000) -> None:
        """Note the wall-clock (monotonic) publication of a live frame, for lag and latency."""
        with self._lock:
            self.published_at[stamp_ns] = time.monotonic()
            self.frames_published += 1
            self.last_stamp_ns = max(self.last_stamp_ns, stamp_ns)
            while len(self.published_at) > keep:
                self.published_at.popitem(last=False)

    def publication_times(self) -> dict[int, float]:
        """stamp_ns -> monotonic s of publication of the latest live frames (a copy)."""
        with self._lock:
            return dict(self.published_at)

    def mark_in_flight(self, stamp_ns: int, wait_for_depth: bool = False) -> None:
        """A frame is in flight until a node reports its end and, with wait_for_depth (an RGB-only
        stream), until mvs_depth reports its stereo done (FrameStatus.DEPTH_DONE)."""
        with self._lock:
            self._end_pending.add(stamp_ns)
            if wait_for_depth:
                self._depth_pending.add(stamp_ns)

    @property
    def in_flight(self) -> set[int]:
        """Stamps of the frames in flight: an end or (RGB-only) the stereo's report still to come."""
        return self._end_pending | self._depth_pending

    def wait_in_flight_below(self, limit: int, timeout_s: float) -> bool:
        """Block until fewer than `limit` frames are in flight; False on timeout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while len(self.in_flight) >= limit:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    def forget_in_flight(self) -> int:
        with self._lock:
            n = len(self.in_flight)
            self._end_pending.clear()
            self._depth_pending.clear()
            return n

    def wait_until(self, predicate, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.2))
        return True

    def graph_ready(self, wanted_subscribers: dict[str, int], wanted_publishers: dict[str, int]) -> bool:
        """True once each input topic has its subscribers and each output topic its publishers."""
        return (all(self._pubs[t].get_subscription_count() >= n for t, n in wanted_subscribers.items())
                and all(self.count_publishers(t) >= n for t, n in wanted_publishers.items())
                and self.flush_client.service_is_ready())


# ---------------------------------------------------------------------------------------- live streams
def stream_frames(player: ReplayNode, frames: Iterable[StreamFrame], rate_hz: float, *,
                  stamps_from_ns: int | None = None, stamp_period_ns: int = 0,
                  stop: threading.Event | None = None, on_frame: Callable[[int], None] | None = None) -> int:
    """Publish `frames` at `rate_hz` frames per second as a live camera does: no flow control,
    a frame is due at t0 + i / rate; a publisher that falls behind by more than a frame restarts
    its clock instead of bursting. With `stamps_from_ns`, frame i is restamped to
    stamps_from_ns + i * stamp_period_ns. `on_frame(i)` after each. Returns frames published."""
    if rate_hz <= 0:
        raise ValueError(f'rate must be > 0 Hz, got {rate_hz}')
    period_s = 1.0 / rate_hz
    due = time.monotonic()
    n = 0
    for frame in frames:
        if stop is not None and stop.is_set():
            break
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        elif wait < -period_s:
            due = time.monotonic()
        stamp = frame.stamp_ns if stamps_from_ns is None else stamps_from_ns + n * stamp_period_ns
        for topic, msgtype, raw in frame.messages:
            player.publish(topic, raw if stamp == frame.stamp_ns else messages.restamp(raw, msgtype, stamp))
        player.mark_published(stamp)
        n += 1
        if on_frame is not None:
            on_frame(n)
        due += period_s
    return n


def frame_period_ns(frames: list[StreamFrame]) -> int:
    """The median stamp step of a recorded stream (ns)."""
    steps = [abs(b.stamp_ns - a.stamp_ns) for a, b in zip(frames, frames[1:])]
    return int(sorted(steps)[len(steps) // 2]) if steps else int(1e9 / 15)


def stream_bag(player: ReplayNode, camera: BagCamera, rate_hz: float, *, passes: int = 1,
               seconds: float | None = None, stop: threading.Event | None = None,
               on_frame: Callable[[int], None] | None = None) -> int:
    """Stream the bag `passes` times (or, with `seconds`, loop until that much wall time has
    passed), back and forth: every second pass plays the trajectory in reverse, so that the
    camera moves on continuously (a jump back to the start would look like a relocalisation), with
    stamps continuing at the recorded frame period. `on_frame(total)` after each frame. The first
    pass streams from the bag; looping keeps its frames in memory. Returns frames published."""
    deadline = None if seconds is None else time.monotonic() + seconds
    own_stop = stop or threading.Event()
    kept: list[StreamFrame] = []

    def first_pass():
        for f in camera.frames():
            if deadline is not None and time.monotonic() >= deadline:
                own_stop.set()
                return
            if passes > 1 or deadline is not None:
                kept.append(f)
            yield f

    def timed(frames):
        for f in frames:
            if deadline is not None and time.monotonic() >= deadline:
                own_stop.set()
                return
            yield f
    total = stream_frames(player, first_pass(), rate_hz, stop=own_stop, on_frame=on_frame)
    period_ns = frame_period_ns(kept)
    done_passes = 1
    while kept and (deadline is not None or done_passes < passes) and not own_stop.is_set():
        order = kept[::-1] if done_passes % 2 else kept
        total += stream_frames(player, timed(order), rate_hz, stamps_from_ns=player.last_stamp_ns + period_ns,
                               stamp_period_ns=period_ns, stop=own_stop,
                               on_frame=None if on_frame is None else (lambda i, t=total: on_frame(t + i)))
        done_passes += 1
    return total
