"""Replay of a contract bag onto live topics with flow control, and recording of the graph's
outputs. Used by `perimeter replay`; the node graph itself runs in other processes or, with
--single-process, in the same executor."""
from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped, PoseStamped
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from ..core.io import messages
from ..core.io.bag import BagWriter
from ..core.io.contract import (CAMERA_INFO_TOPIC, COMPRESSED_TOPIC, DEPTH_TOPIC, IMAGE_TOPIC,
                                POSE_TOPIC)
from .base import FRAME_DONE_HISTORY, FRAME_DONE_TOPIC
from .qos import latched_qos, sensor_qos, stream_qos

# topic -> (rclpy type, msgtype) of the contract's inputs
INPUT_TOPICS = {
    IMAGE_TOPIC: (Image, messages.IMAGE),
    COMPRESSED_TOPIC: (CompressedImage, messages.COMPRESSED_IMAGE),
    CAMERA_INFO_TOPIC: (CameraInfo, messages.CAMERA_INFO),
    POSE_TOPIC: (PoseStamped, messages.POSE_STAMPED),
    DEPTH_TOPIC: (Image, messages.IMAGE),
}
# topic -> (rclpy type, msgtype, subscription QoS) of what the graph publishes
OUTPUT_TOPICS = {
    '/perimeter/depth': (Image, messages.IMAGE, stream_qos(200)),
    '/perimeter/labels': (Image, messages.IMAGE, stream_qos(200)),
    '/perimeter/wall_points': (PointCloud2, messages.POINT_CLOUD2, latched_qos()),
    '/perimeter/polygon': (PolygonStamped, messages.POLYGON_STAMPED, latched_qos()),
    '/perimeter/markers': (MarkerArray, messages.MARKER_ARRAY, latched_qos()),
    '/perimeter/grid': (OccupancyGrid, messages.OCCUPANCY_GRID, latched_qos()),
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


class ReplayNode(Node):
    """Publishes bag messages raw; tracks frames in flight via /perimeter/frame_done; records outputs."""

    def __init__(self, input_topics: list[str], record_path=None):
        super().__init__('perimeter_replay')
        self._pubs = {t: self.create_publisher(INPUT_TOPICS[t][0], t, sensor_qos('reliable', 100))
                      for t in input_topics}
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self.in_flight: set[int] = set()
        self.done: dict[int, str] = {}
        self.fused_stamps: deque = deque(maxlen=10)
        self.outputs = GraphOutputs()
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
                h = messages.deserialize(raw, msgtype)
                stamp = messages.stamp_to_ns(h.stamp)
                node, _, status = h.frame_id.partition(':')
                if node == 'perimeter_estimator':
                    self.outputs.estimator_failures[stamp] = status
                else:
                    self.done[stamp] = f'{node}:{status}'
                    self.in_flight.discard(stamp)
                    if status == 'fused':
                        self.fused_stamps.append(stamp)
            elif topic == '/perimeter/polygon':
                msg = messages.deserialize(raw, msgtype)
                self.outputs.polygon_raw = raw
                self.outputs.polygon_stamp_ns = messages.stamp_to_ns(msg.header.stamp)
            elif topic == '/perimeter/wall_points':
                self.outputs.wall_points_raw = raw
            elif topic == '/diagnostics':
                for status in messages.deserialize(raw, msgtype).status:
                    self.outputs.diagnostics[status.name] = {kv.key: kv.value for kv in status.values}
            self._cond.notify_all()

    def close_recording(self) -> None:
        with self._lock:
            if self._writer is not None:
                self._writer.close()
                self._writer = None

    # ------------------------------------------------------------------ inputs
    def publish(self, topic: str, raw: bytes) -> None:
        self._pubs[topic].publish(raw)

    def mark_in_flight(self, stamp_ns: int) -> None:
        with self._lock:
            self.in_flight.add(stamp_ns)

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
            self.in_flight.clear()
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
