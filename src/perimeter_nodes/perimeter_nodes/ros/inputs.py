"""Camera-stream subscriptions shared by the nodes: image (raw or compressed), camera_info,
pose and depth, each decoded through core.io.messages, with bad messages counted and skipped."""
from __future__ import annotations

from typing import Callable

from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from ..core.errors import InputError
from ..core.io import messages
from ..core.types import Intrinsics
from .base import FrameRejected, GraphNode
from .qos import sensor_qos, stream_qos


class CameraInputs:
    """Decodes the contract's camera topics for `node` and hands numpy payloads to callbacks.

    on_pose(stamp_ns, world_T_cam), on_image(stamp_ns, rgb_hw3), on_depth(stamp_ns, depth_hw):
    any may be None (not subscribed). camera_info is kept as `intrinsics` (latest valid).
    image_wanted(): when given, colour images arriving while it returns False are not decoded.
    on_info(): when given, called after each valid camera_info."""

    def __init__(self, node: GraphNode, *, on_pose: Callable | None = None, on_image: Callable | None = None,
                 on_depth: Callable | None = None, depth_topic_param: str = 'depth_topic',
                 depth_topic_default: str = '/camera/depth/image_raw', depth_is_sensor: bool = True,
                 image_wanted: Callable[[], bool] | None = None, on_info: Callable[[], None] | None = None):
        self.node = node
        self.intrinsics: Intrinsics | None = None
        self.camera_frame = 'camera'  # frame_id of the latest colour image
        self.world_frame = node.param('world_frame', 'map', 'frame id that poses must be expressed in')
        reliability = node.param('sensor_qos_reliability', 'best_effort',
                                 'reliability of camera subscriptions', choices=('best_effort', 'reliable'))
        qos = sensor_qos(reliability, node.param('sensor_qos_depth', 5, 'queue depth of camera subscriptions',
                                                 (1, 1000)))
        topic = node.param('camera_info_topic', '/camera/camera_info', 'sensor_msgs/CameraInfo topic')
        node.subscribe(CameraInfo, topic, self._on_info, qos)
        self._on_pose, self._on_image, self._on_depth = on_pose, on_image, on_depth
        self._image_wanted = image_wanted
        self._on_info_cb = on_info
        if on_pose is not None:
            topic = node.param('pose_topic', '/camera/pose', 'geometry_msgs/PoseStamped: optical frame in map')
            node.subscribe(PoseStamped, topic, self._pose_cb, qos)
        if on_image is not None:
            topic = node.param('image_topic', '/camera/image_raw', 'sensor_msgs/Image colour topic')
            node.subscribe(Image, topic, self._image_cb, qos)
            topic = node.param('compressed_image_topic', '/camera/image_raw/compressed',
                               'sensor_msgs/CompressedImage colour topic')
            node.subscribe(CompressedImage, topic, self._compressed_cb, qos)
        self.depth_topic: str | None = None
        if on_depth is not None:
            topic = node.param(depth_topic_param, depth_topic_default, 'depth image topic (32FC1 m or 16UC1 mm)')
            node.subscribe(Image, topic, self._depth_cb, qos if depth_is_sensor else stream_qos())
            self.depth_topic = topic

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
        decoded = self._decode(raw, messages.CAMERA_INFO, messages.camera_info_to_intrinsics, 'bad_camera_info',
                               'camera_info')
        if decoded is None:
            return
        intr = decoded[1]
        if self.intrinsics is not None and intr != self.intrinsics:
            self.node.warn('camera_info_changed', f'camera_info changed mid-stream to {intr}: using the new one')
        self.intrinsics = intr
        if self._on_info_cb is not None:
            self._on_info_cb()

    def _pose_cb(self, raw: bytes) -> None:
        decoded = self._decode(raw, messages.POSE_STAMPED, messages.pose_to_matrix, 'bad_pose', 'pose')
        if decoded is None:
            return
        msg, world_T_cam = decoded
        if msg.header.frame_id not in (self.world_frame, ''):
            self.node.warn('pose_wrong_frame', f"pose in frame '{msg.header.frame_id}', expected "
                                               f"'{self.world_frame}': skipped (no tf here to transform it)")
            return
        self._on_pose(messages.stamp_to_ns(msg.header.stamp), world_T_cam)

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
        self.camera_frame = msg.header.frame_id or self.camera_frame
        self._on_image(messages.stamp_to_ns(msg.header.stamp), rgb_hw3)

    def _depth_cb(self, raw: bytes) -> None:
        decoded = self._decode(raw, messages.IMAGE, messages.image_to_depth, 'bad_depth', 'depth image')
        if decoded is None:
            return
        msg, depth_hw = decoded
        self.camera_frame = msg.header.frame_id or self.camera_frame
        self._on_depth(messages.stamp_to_ns(msg.header.stamp), depth_hw)
