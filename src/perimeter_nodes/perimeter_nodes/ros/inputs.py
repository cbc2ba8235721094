"""Camera-stream subscriptions shared by the nodes: image (raw or compressed), camera_info,
pose (PoseStamped, PoseWithCovarianceStamped or Odometry) and depth (raw 16UC1 / 32FC1 or
compressedDepth), each decoded through core.io.messages, with bad messages counted and skipped.
A camera_info with lens distortion makes images and depth undistorted onto its K (core.camera).
With `pose_source: tf` the camera pose is looked up on /tf and /tf_static instead (world_frame to
the camera_info's frame at its stamp, core.transforms), once the transforms after the stamp have
come or `tf_wait_s` of stream time has passed."""
from __future__ import annotations

from typing import Callable

from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from ..core.camera import Undistorter
from ..core.errors import ConfigError, InputError
from ..core.io import messages
from ..core.transforms import TransformBuffer, TransformError
from ..core.types import Intrinsics
from .base import FrameRejected, GraphNode
from .qos import latched_qos, sensor_qos, stream_qos


def sensor_depth_published(node, depth_topic: str) -> bool:
    """The camera publishes depth of its own: raw on `depth_topic`, or its compressedDepth. The
    one test of RGB-D against RGB-only that every node makes."""
    return node.count_publishers(depth_topic) + node.count_publishers(depth_topic + '/compressedDepth') > 0


# pose_type parameter -> (rclpy type, msgtype)
POSE_TYPES = {'PoseStamped': (PoseStamped, messages.POSE_STAMPED),
              'PoseWithCovarianceStamped': (PoseWithCovarianceStamped, messages.POSE_WITH_COVARIANCE_STAMPED),
              'Odometry': (Odometry, messages.ODOMETRY)}


class CameraInputs:
    """Decodes the contract's camera topics for `node` and hands numpy payloads to callbacks.

    on_pose(stamp_ns, world_T_cam), on_image(stamp_ns, rgb_hw3), on_depth(stamp_ns, depth_hw):
    any may be None (not subscribed). camera_info is kept as `intrinsics` (latest valid).
    image_wanted(): when given, colour images arriving while it returns False are not decoded.
    on_info(): when given, called after each valid camera_info. The parameters are declared when
    this is made (the node's __init__); the subscriptions by `subscribe()` (its configure)."""

    def __init__(self, node: GraphNode, *, on_pose: Callable | None = None, on_image: Callable | None = None,
                 on_depth: Callable | None = None, depth_topic_param: str = 'depth_topic',
                 depth_topic_default: str = '/camera/depth/image_raw', depth_is_sensor: bool = True,
                 image_wanted: Callable[[], bool] | None = None, on_info: Callable[[], None] | None = None):
        self.node = node
        self.world_frame = node.param('world_frame', 'map', 'frame id that poses must be expressed in')
        self._reliability = node.param('sensor_qos_reliability', 'best_effort',
                                       'reliability of camera subscriptions', choices=('best_effort', 'reliable'))
        self._qos_depth = node.param('sensor_qos_depth', 5, 'queue depth of camera subscriptions', (1, 1000))
        self._info_topic = node.param('camera_info_topic', '/camera/camera_info', 'sensor_msgs/CameraInfo topic')
        self._on_pose, self._on_image, self._on_depth = on_pose, on_image, on_depth
        self._image_wanted = image_wanted
        self._on_info_cb = on_info
        self._depth_is_sensor = depth_is_sensor
        self._pose_source = None if on_pose is None else node.param(
            'pose_source', 'topic', 'topic: the pose_topic; tf: /tf and /tf_static from world_frame to the camera '
            'frame', choices=('topic', 'tf'))
        if self._pose_source == 'tf':
            self.tf_wait_ns = int(1e9 * node.param('tf_wait_s', 0.2, 'pose_source tf: stream time to wait for the '
                                                   'transforms after a frame before holding the latest (s)',
                                                   (0.0, 5.0)))
            self.tf_keep_ns = int(1e9 * node.param('tf_keep_s', 2.0, 'pose_source tf: a frame whose transforms '
                                                   'have not come after this much stream time is dropped (s)',
                                                   (0.1, 60.0)))
        elif self._pose_source == 'topic':
            self._pose_topic = node.param('pose_topic', '/camera/pose',
                                          'the camera (optical frame) pose in world_frame')
            self._pose_type = node.param('pose_type', 'PoseStamped',
                                         "the pose topic's type (Odometry: of the camera's frame)",
                                         choices=tuple(POSE_TYPES))
        if on_image is not None:
            self._image_topic = node.param('image_topic', '/camera/image_raw', 'sensor_msgs/Image colour topic')
            self._compressed_topic = node.param('compressed_image_topic', '/camera/image_raw/compressed',
                                                'sensor_msgs/CompressedImage colour topic')
        self.depth_topic: str | None = None
        if on_depth is not None:
            self.depth_topic = node.param(depth_topic_param, depth_topic_default,
                                          'depth image topic (32FC1 m or 16UC1 mm)')
        self._reset()

    def _reset(self) -> None:
        self.intrinsics: Intrinsics | None = None
        self.undistorter: Undistorter | None = None   # when camera_info has lens distortion
        self.camera_frame = 'camera'  # frame_id of the latest colour image
        self._frame_known = False     # a colour image has named the camera frame
        self.tf: TransformBuffer | None = None
        self._tf_pending: list[tuple[int, str]] = []     # (stamp_ns, camera frame) waiting for TF
        self._newest_ns = 0

    def subscribe(self) -> None:
        """Subscribe to the camera topics (from a fresh start: no camera_info, no transforms yet)."""
        node = self.node
        self._reset()
        qos = sensor_qos(self._reliability, self._qos_depth)
        node.subscribe(CameraInfo, self._info_topic, self._on_info, qos)
        if self._pose_source == 'tf':
            self._subscribe_tf(sensor_qos(self._reliability, 100))     # TF comes in bursts of small messages
        elif self._pose_source == 'topic':
            pose_type, msgtype = POSE_TYPES[self._pose_type]
            node.subscribe(pose_type, self._pose_topic, lambda raw, m=msgtype: self._pose_cb(raw, m), qos)
        if self._on_image is not None:
            node.subscribe(Image, self._image_topic, self._image_cb, qos)
            node.subscribe(CompressedImage, self._compressed_topic, self._compressed_cb, qos)
        if self._on_depth is not None:
            node.subscribe(Image, self.depth_topic, self._depth_cb, qos if self._depth_is_sensor else stream_qos())
            if self._depth_is_sensor:
                node.subscribe(CompressedImage, self.depth_topic + '/compressedDepth', self._compressed_depth_cb, qos)

    def _subscribe_tf(self, qos) -> None:
        try:
            from tf2_msgs.msg import TFMessage
        except ImportError as err:
            raise ConfigError('pose_source tf needs the tf2_msgs interface: `make install` builds it into the '
                              'virtual environment, or source a ROS 2 install that has it') from err
        self.tf = TransformBuffer()
        self.node.subscribe(TFMessage, '/tf', lambda raw: self._on_tf(raw, static=False), qos)
        self.node.subscribe(TFMessage, '/tf_static', lambda raw: self._on_tf(raw, static=True), latched_qos(100))

    def _on_tf(self, raw: bytes, static: bool) -> None:
        decoded = self._decode(raw, messages.TF_MESSAGE, messages.tf_transforms, 'bad_tf', 'TF message')
        if decoded is None:
            return
        good, bad = decoded[1]
        for problem in bad:
            self.node.warn('bad_transform', f'skipping a transform: {problem}')
        for parent, child, stamp_ns, T in good:
            try:
                self.tf.add(parent, child, stamp_ns, T, static=static)
            except InputError as err:
                self.node.warn('bad_transform', f'skipping a transform: {err}')
        self._resolve_poses()

    def _want_pose(self, stamp_ns: int, frame: str) -> None:
        if self.tf is None or not frame:
            return
        self._newest_ns = max(self._newest_ns, stamp_ns)
        if all(s != stamp_ns for s, _ in self._tf_pending):
            self._tf_pending.append((stamp_ns, frame))
            del self._tf_pending[:-100]
        self._resolve_poses()

    def _resolve_poses(self) -> None:
        """Hand on the poses TF now gives: interpolated once a later transform came, held after
        the last one when tf_wait_s has passed; dropped (with a warning) after tf_keep_s."""
        waiting = []
        for stamp_ns, frame in self._tf_pending:
            age_ns = self._newest_ns - stamp_ns
            try:
                world_T_cam = self.tf.lookup(self.world_frame, frame, stamp_ns, hold=age_ns >= self.tf_wait_ns)
            except TransformError as err:
                if age_ns < self.tf_keep_ns:
                    waiting.append((stamp_ns, frame))
                else:
                    self.node.warn('no_tf', f'no camera pose for the frame at {stamp_ns} ns: {err}')
                continue
            self._on_pose(stamp_ns, world_T_cam)
        self._tf_pending = waiting

    def intrinsics_for(self, shape_hw: tuple, what: str, resampled: bool = False) -> Intrinsics:
        """The camera_info intrinsics for an image of `shape_hw`; FrameRejected if none or if the size
        differs. resampled: the graph's own streams (depth, labels) may be the camera image resampled
        to another size of the same aspect (within a pixel): the intrinsics are scaled to it."""
        intr = self.intrinsics
        if intr is None:
            raise FrameRejected('no_camera_info', 'no valid camera_info received yet')
        h, w = shape_hw[:2]
        if (h, w) == (intr.height, intr.width):
            return intr
        if resampled and abs(round(w * intr.height / intr.width) - h) <= 1:
            return intr.scaled(w, h)
        raise FrameRejected(f'{what}_size_mismatch', f'{what} is {w}x{h} but camera_info says '
                                                     f'{intr.width}x{intr.height}')

    def _decode(self, raw: bytes, msgtype: str, convert: Callable, key: str, what: str):
        """(message, converted payload), or None after a counted warning when either step fails."""
        try:
            with self.node.timed('conversion'):
                msg = messages.deserialize(raw, msgtype)
                return msg, convert(msg)
        except InputError as err:
            self.node.warn(key, f'skipping {what}: {err}')
            return None

    def _on_info(self, raw: bytes) -> None:
        decoded = self._decode(raw, messages.CAMERA_INFO, lambda m: (messages.camera_info_to_intrinsics(m),
                                                                     messages.camera_info_distortion(m)),
                               'bad_camera_info', 'camera_info')
        if decoded is None:
            return
        intr, distortion = decoded[1]
        if self.intrinsics is not None and intr != self.intrinsics:
            self.node.warn('camera_info_changed', f'camera_info changed mid-stream to {intr}: using the new one')
        if distortion is None:
            self.undistorter = None
        elif self.undistorter is None or (self.undistorter.intrinsics, self.undistorter.distortion) != \
                (intr, distortion):
            self.undistorter = Undistorter(intr, distortion)
            self.node.get_logger().info(f'camera_info has {distortion.model} distortion: undistorting images '
                                        'and depth onto its K')
        self.node.diagnostic_values['undistortion'] = 'none' if distortion is None else distortion.model
        self.intrinsics = intr
        self._want_pose(messages.stamp_to_ns(decoded[0].header.stamp), str(decoded[0].header.frame_id).lstrip('/'))
        if self._on_info_cb is not None:
            self._on_info_cb()

    def _pose_cb(self, raw: bytes, msgtype: str) -> None:
        decoded = self._decode(raw, msgtype, messages.pose_message, 'bad_pose', 'pose')
        if decoded is None:
            return
        frame, child, stamp_ns, world_T_cam = decoded[1]
        if frame not in (self.world_frame, ''):
            self.node.warn('pose_wrong_frame', f"pose in frame '{frame}', expected '{self.world_frame}': skipped "
                                               '(the graph takes the camera pose in world_frame; replay a bag to '
                                               'take it from TF)')
            return
        if child and self._frame_known and child != self.camera_frame:
            self.node.warn('pose_wrong_child', f"Odometry of '{child}', not of the camera frame '{self.camera_frame}'"
                                               ": skipped (publish the camera's own pose, or replay a bag to join "
                                               'them through TF)')
            return
        self._on_pose(stamp_ns, world_T_cam)

    def _image_cb(self, raw: bytes) -> None:
        if self._image_wanted is None or self._image_wanted():
            self._emit_image(self._decode(raw, messages.IMAGE, messages.image_to_rgb, 'bad_image', 'image'))

    def _compressed_cb(self, raw: bytes) -> None:
        if self._image_wanted is None or self._image_wanted():
            self._emit_image(self._decode(raw, messages.COMPRESSED_IMAGE, messages.compressed_to_rgb,
                                          'bad_compressed_image', 'compressed image'))

    def _emit_image(self, decoded: tuple | None) -> None:
        if decoded is None:
            return
        msg, rgb_hw3 = decoded
        intr = self.intrinsics
        if intr is not None and rgb_hw3.shape[:2] != (intr.height, intr.width):
            self.node.warn('image_size_mismatch', f'image is {rgb_hw3.shape[1]}x{rgb_hw3.shape[0]} but '
                                                  f'camera_info says {intr.width}x{intr.height}: skipped')
            return
        if self.undistorter is not None:
            with self.node.timed('conversion'):
                rgb_hw3 = self.undistorter.image(rgb_hw3)
        self.camera_frame = msg.header.frame_id or self.camera_frame
        self._frame_known = self._frame_known or bool(msg.header.frame_id)
        self._on_image(messages.stamp_to_ns(msg.header.stamp), rgb_hw3)

    def _depth_cb(self, raw: bytes) -> None:
        self._emit_depth(self._decode(raw, messages.IMAGE, messages.image_to_depth, 'bad_depth', 'depth image'))

    def _compressed_depth_cb(self, raw: bytes) -> None:
        self._emit_depth(self._decode(raw, messages.COMPRESSED_IMAGE, messages.compressed_depth_to_depth,
                                      'bad_compressed_depth', 'compressedDepth image'))

    def _emit_depth(self, decoded: tuple | None) -> None:
        if decoded is None:
            return
        msg, depth_hw = decoded
        if self.undistorter is not None:
            if depth_hw.shape[:2] == (self.undistorter.intrinsics.height, self.undistorter.intrinsics.width):
                with self.node.timed('conversion'):
                    depth_hw = self.undistorter.depth(depth_hw)
            else:
                self.node.warn('depth_not_undistorted', f'depth {depth_hw.shape[1]}x{depth_hw.shape[0]} is not '
                                                        'the colour size: used without undistortion')
        self.camera_frame = msg.header.frame_id or self.camera_frame
        self._on_depth(messages.stamp_to_ns(msg.header.stamp), depth_hw)
