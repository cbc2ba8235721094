"""The one module that knows ROS message layouts.

Messages are built and read with the pure-Python `rosbags` type store (ROS 2 Jazzy definitions),
so the same code serves bags, live topics (nodes subscribe and publish serialized CDR) and tests,
without rclpy. Everything here converts between CDR bytes / message objects and numpy arrays
with units: depth in metres, poses as 4x4 `world_T_cam`, points as (N, 3) float metres.
"""
from __future__ import annotations

import struct
from typing import Any

import cv2
import numpy as np
from rosbags.typesys import Stores, get_typestore

from ..camera import Distortion
from ..errors import InputError
from ..geometry import matrix_to_quaternion, pose_matrix, quaternion_to_matrix
from ..types import (LABEL_CEILING, LABEL_CLASS_MASK, LABEL_FLOOR, LABEL_OTHER, LABEL_WALL,  # noqa: F401 (re-exported)
                     LAYOUT_FLAG, LAYOUT_FLOOR_FLAG, Intrinsics)

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
T = TYPESTORE.types

IMAGE = 'sensor_msgs/msg/Image'
COMPRESSED_IMAGE = 'sensor_msgs/msg/CompressedImage'
CAMERA_INFO = 'sensor_msgs/msg/CameraInfo'
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
POINT_CLOUD2 = 'sensor_msgs/msg/PointCloud2'
POLYGON_STAMPED = 'geometry_msgs/msg/PolygonStamped'
POLYGON_INSTANCE_STAMPED = 'geometry_msgs/msg/PolygonInstanceStamped'
MARKER_ARRAY = 'visualization_msgs/msg/MarkerArray'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
OCCUPANCY_GRID = 'nav_msgs/msg/OccupancyGrid'
HEADER = 'std_msgs/msg/Header'
BOOL = 'std_msgs/msg/Bool'
TF_MESSAGE = 'tf2_msgs/msg/TFMessage'
ODOMETRY = 'nav_msgs/msg/Odometry'
POSE_WITH_COVARIANCE_STAMPED = 'geometry_msgs/msg/PoseWithCovarianceStamped'
POSE_MSGTYPES = (POSE_STAMPED, POSE_WITH_COVARIANCE_STAMPED, ODOMETRY)   # the pose topics the graph takes


_COLOR_ENCODINGS = {'rgb8': 3, 'bgr8': 3, 'mono8': 1, 'rgba8': 4, 'bgra8': 4}
_DEPTH_ENCODINGS = {'32FC1': np.dtype('<f4'), '16UC1': np.dtype('<u2'), 'mono16': np.dtype('<u2')}


def serialize(msg: Any) -> bytes:
    """Message object -> CDR bytes (what rclpy publishes raw and bags store)."""
    return bytes(TYPESTORE.serialize_cdr(msg, msg.__msgtype__))


def deserialize(raw: bytes, msgtype: str) -> Any:
    """CDR bytes -> message object; InputError when the bytes do not parse as `msgtype`."""
    try:
        return TYPESTORE.deserialize_cdr(memoryview(raw), msgtype)
    except Exception as err:  # rosbags raises several error types on truncated CDR
        raise InputError(f'cannot decode a {msgtype} message ({len(raw)} bytes): {err}') from err


def msgdef(msgtype: str) -> str:
    """The ros2msg definition text of `msgtype` (for MCAP schemas): ROS 2 field types
    (`builtin_interfaces/Time stamp`), as mcap-ros2-support and Foxglove parse them."""
    return TYPESTORE.generate_msgdef(msgtype, ros_version=2)[0]


def stamp_to_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def make_header(stamp_ns: int, frame_id: str) -> Any:
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return T[HEADER](stamp=T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=frame_id)


def bool_message(value: bool) -> Any:
    return T[BOOL](data=bool(value))


def restamp(raw: bytes, msgtype: str, stamp_ns: int) -> bytes:
    """A stamped message (CDR) with its header stamp set to `stamp_ns`."""
    msg = deserialize(raw, msgtype)
    msg.header = make_header(stamp_ns, msg.header.frame_id)
    return serialize(msg)


# ---------------------------------------------------------------------------------------- images
def _check_image_layout(msg: Any, bytes_per_pixel: int) -> None:
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise InputError(f'image has size {w}x{h}: nothing to process')
    if step < w * bytes_per_pixel:
        raise InputError(f'image step {step} is smaller than width*bytes_per_pixel = {w * bytes_per_pixel}')
    if len(msg.data) < step * h:
        raise InputError(f'image data has {len(msg.data)} bytes, expected step*height = {step * h}')


def _rows(msg: Any, dtype: np.dtype, channels: int) -> np.ndarray:
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    buf = np.frombuffer(np.asarray(msg.data, dtype=np.uint8).tobytes()[:step * h], dtype=np.uint8).reshape(h, step)
    row_bytes = w * channels * dtype.itemsize
    arr = np.ascontiguousarray(buf[:, :row_bytes]).view(dtype).reshape(h, w, channels)
    if msg.is_bigendian and dtype.itemsize > 1:
        arr = arr.byteswap()
    return arr


def image_to_rgb(msg: Any) -> np.ndarray:
    """sensor_msgs/Image (rgb8, bgr8, mono8, rgba8, bgra8) -> (H, W, 3) uint8 RGB."""
    enc = str(msg.encoding)
    if enc not in _COLOR_ENCODINGS:
        raise InputError(f"unsupported colour encoding '{enc}': publish one of {sorted(_COLOR_ENCODINGS)}")
    ch = _COLOR_ENCODINGS[enc]
    _check_image_layout(msg, ch)
    arr = _rows(msg, np.dtype(np.uint8), ch)
    if enc == 'rgb8':
        return arr
    if enc == 'bgr8':
        return np.ascontiguousarray(arr[..., ::-1])
    if enc == 'mono8':
        return np.repeat(arr, 3, axis=2)
    if enc == 'rgba8':
        return np.ascontiguousarray(arr[..., :3])
    return np.ascontiguousarray(arr[..., 2::-1])  # bgra8


def rgb_to_image(rgb_hw3: np.ndarray, stamp_ns: int, frame_id: str) -> Any:
    """(H, W, 3) uint8 RGB -> sensor_msgs/Image rgb8."""
    rgb = np.ascontiguousarray(rgb_hw3, dtype=np.uint8)
    h, w = rgb.shape[:2]
    return T[IMAGE](header=make_header(stamp_ns, frame_id), height=h, width=w, encoding='rgb8',
                    is_bigendian=0, step=w * 3, data=rgb.reshape(-1))


def image_to_depth(msg: Any) -> np.ndarray:
    """sensor_msgs/Image 32FC1 (metres) or 16UC1/mono16 (millimetres) -> (H, W) float32 metres.

    Invalid values (NaN, inf, negative, 0, and 65535 for 16-bit) become 0 ("no measurement").
    """
    enc = str(msg.encoding)
    if enc not in _DEPTH_ENCODINGS:
        raise InputError(f"unsupported depth encoding '{enc}': publish 32FC1 metres or 16UC1 millimetres")
    dtype = _DEPTH_ENCODINGS[enc]
    _check_image_layout(msg, dtype.itemsize)
    raw = _rows(msg, dtype, 1)[..., 0]
    if dtype.kind == 'u':
        depth = raw.astype(np.float32) * np.float32(0.001)
        depth[raw == np.iinfo(np.uint16).max] = 0.0
    else:
        depth = raw.astype(np.float32)
        depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth


def depth_to_image(depth_hw: np.ndarray, stamp_ns: int, frame_id: str) -> Any:
    """(H, W) float metres -> sensor_msgs/Image 32FC1 (0 = no depth)."""
    d = np.ascontiguousarray(depth_hw, dtype='<f4')
    h, w = d.shape
    return T[IMAGE](header=make_header(stamp_ns, frame_id), height=h, width=w, encoding='32FC1',
                    is_bigendian=0, step=w * 4, data=d.view(np.uint8).reshape(-1))


def depth_mm_to_image(depth_hw: np.ndarray, stamp_ns: int, frame_id: str) -> Any:
    """(H, W) float metres -> sensor_msgs/Image 16UC1 millimetres (0 = no depth, clipped at 65.534 m)."""
    mm = np.clip(np.round(np.nan_to_num(depth_hw, nan=0.0) * 1000.0), 0, 65534).astype('<u2')
    h, w = mm.shape
    return T[IMAGE](header=make_header(stamp_ns, frame_id), height=h, width=w, encoding='16UC1',
                    is_bigendian=0, step=w * 2, data=mm.view(np.uint8).reshape(-1))


def labels_to_image(labels_hw: np.ndarray, stamp_ns: int, frame_id: str,
                    layout_floor_hw: np.ndarray | None = None) -> Any:
    """(H, W) uint8 label codes [+ (H, W) bool empty room's floor, in the high bits: core.types
    LAYOUT_FLAG] -> sensor_msgs/Image mono8."""
    lab = np.ascontiguousarray(labels_hw, dtype=np.uint8)
    if layout_floor_hw is not None:
        if layout_floor_hw.shape != lab.shape:
            raise InputError(f'layout {layout_floor_hw.shape} and labels {lab.shape} differ in size')
        lab = lab | np.where(layout_floor_hw, LAYOUT_FLAG | LAYOUT_FLOOR_FLAG, LAYOUT_FLAG).astype(np.uint8)
    h, w = lab.shape
    return T[IMAGE](header=make_header(stamp_ns, frame_id), height=h, width=w, encoding='mono8',
                    is_bigendian=0, step=w, data=lab.reshape(-1))


def image_to_labels(msg: Any) -> np.ndarray:
    """sensor_msgs/Image mono8 of label codes -> (H, W) uint8 codes (any layout bits dropped)."""
    return image_to_labels_and_layout(msg)[0]


def image_to_labels_and_layout(msg: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """sensor_msgs/Image mono8 -> ((H, W) uint8 label codes, (H, W) bool empty room's floor, or
    None where the image carries no layout)."""
    if str(msg.encoding) != 'mono8':
        raise InputError(f"label image must be mono8, got '{msg.encoding}'")
    _check_image_layout(msg, 1)
    raw_hw = _rows(msg, np.dtype(np.uint8), 1)[..., 0]
    if not raw_hw.size or not ((raw_hw & LAYOUT_FLAG) != 0).all():      # plain codes
        return raw_hw.copy(), None
    return raw_hw & np.uint8(LABEL_CLASS_MASK), (raw_hw & LAYOUT_FLOOR_FLAG) != 0


def rgb_to_compressed(rgb_hw3: np.ndarray, stamp_ns: int, frame_id: str, fmt: str = 'jpeg',
                      quality: int = 90) -> Any:
    """(H, W, 3) uint8 RGB -> sensor_msgs/CompressedImage (jpeg or png)."""
    bgr = np.ascontiguousarray(rgb_hw3[..., ::-1])
    if fmt == 'jpeg':
        ok, buf = cv2.imencode('.jpg', bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    elif fmt == 'png':
        ok, buf = cv2.imencode('.png', bgr)
    else:
        raise InputError(f"unknown compressed format '{fmt}': use jpeg or png")
    if not ok:
        raise InputError('OpenCV failed to encode the image')
    return T[COMPRESSED_IMAGE](header=make_header(stamp_ns, frame_id), format=fmt, data=buf.reshape(-1))


MAX_COMPRESSED_PIXELS = 25_000_000     # larger than any camera's frame (a decompression bomb, a bad camera_info)
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def compressed_image_size(data: bytes | np.ndarray) -> tuple[str, int, int]:
    """(format 'jpeg' | 'png', width, height) read from the file header, without decoding.
    InputError for any other format or a header that does not parse."""
    head = data.tobytes() if isinstance(data, np.ndarray) else bytes(data)
    if head.startswith(b'\x89PNG\r\n\x1a\n') and len(head) >= 24 and head[12:16] == b'IHDR':
        return 'png', int.from_bytes(head[16:20], 'big'), int.from_bytes(head[20:24], 'big')
    if head.startswith(b'\xff\xd8'):
        i = 2
        while i + 9 <= len(head):
            if head[i] != 0xFF:
                break
            marker = head[i + 1]
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
                i += 2
                continue
            length = int.from_bytes(head[i + 2:i + 4], 'big')
            if marker in _JPEG_SOF:
                return 'jpeg', int.from_bytes(head[i + 7:i + 9], 'big'), int.from_bytes(head[i + 5:i + 7], 'big')
            i += 2 + length
        raise InputError('compressed image is a JPEG whose header gives no frame size (corrupt or truncated)')
    raise InputError(f'compressed image is corrupt or neither JPEG nor PNG (starts with {head[:8].hex()}): only jpeg and '
                     'png are decoded')


def compressed_to_rgb(msg: Any, max_pixels: int = MAX_COMPRESSED_PIXELS) -> np.ndarray:
    """sensor_msgs/CompressedImage (jpeg/png) -> (H, W, 3) uint8 RGB. The size is read from the
    header first: an image over max_pixels (a decompression bomb) or of another format than the
    message's `format` names is refused before anything is decoded."""
    data = np.asarray(msg.data, dtype=np.uint8)
    if data.size == 0:
        raise InputError('compressed image has no data')
    kind, width, height = compressed_image_size(data)
    named = str(msg.format).lower()
    if named and not (kind in named or (kind == 'jpeg' and 'jpg' in named)):
        raise InputError(f"compressed image says format '{msg.format}' but holds {kind}: refused")
    if width * height > max_pixels or width <= 0 or height <= 0:
        raise InputError(f'compressed image is {width}x{height} ({width * height / 1e6:.0f} Mpixel) in '
                         f'{data.size} bytes: refused before decoding (limit {max_pixels / 1e6:.0f} Mpixel)')
    bgr = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(f"compressed image ({data.size} bytes, format '{msg.format}') is corrupt or not jpeg/png")
    return np.ascontiguousarray(bgr[..., ::-1])


# image_transport's compressedDepth: a 12-byte ConfigHeader (int32 format, float32 depthQuantA and
# depthQuantB) then a PNG; 16UC1 holds millimetres, 32FC1 quantised inverse depth.
_COMPRESSED_DEPTH_HEADER = struct.Struct('<iff')


def is_compressed_depth(msg: Any) -> bool:
    return 'compresseddepth' in str(msg.format).lower()


def compressed_depth_to_depth(msg: Any, max_pixels: int = MAX_COMPRESSED_PIXELS) -> np.ndarray:
    """sensor_msgs/CompressedImage of the compressedDepth transport ('16UC1; compressedDepth png'
    or '32FC1; ...') -> (H, W) float32 metres, 0 = no depth. The size is checked before decoding."""
    fmt = str(msg.format)
    encoding = fmt.split(';')[0].strip()
    if encoding not in ('16UC1', '32FC1') or not is_compressed_depth(msg):
        raise InputError(f"compressedDepth format '{fmt}' unknown: expected '16UC1; compressedDepth png' or "
                         "'32FC1; compressedDepth png'")
    if 'rvl' in fmt.lower():
        raise InputError(f"compressedDepth '{fmt}' uses RVL, which is not decoded here: set the publisher's "
                         "compressedDepth format to png, or record the raw depth topic")
    data = bytes(msg.data)
    start = data.find(b'\x89PNG', 0, 64)
    if start < 0:
        raise InputError(f"compressedDepth message ({len(data)} bytes, '{fmt}') holds no PNG")
    png = np.frombuffer(data, np.uint8, offset=start)
    _, width, height = compressed_image_size(png)
    if width * height > max_pixels or width <= 0 or height <= 0:
        raise InputError(f'compressedDepth image is {width}x{height}: refused before decoding')
    raw = cv2.imdecode(png, cv2.IMREAD_UNCHANGED)
    if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
        raise InputError(f"compressedDepth PNG ({len(png)} bytes, '{fmt}') is corrupt or not 16-bit grey")
    if encoding == '16UC1':
        depth = raw.astype(np.float32) * np.float32(0.001)
        depth[raw == np.iinfo(np.uint16).max] = 0.0
        return depth
    if start < _COMPRESSED_DEPTH_HEADER.size:
        raise InputError('32FC1 compressedDepth message lacks its quantisation header')
    _, quant_a, quant_b = _COMPRESSED_DEPTH_HEADER.unpack_from(data, start - _COMPRESSED_DEPTH_HEADER.size)
    with np.errstate(divide='ignore', invalid='ignore'):
        depth = (np.float32(quant_a) / (raw.astype(np.float32) - np.float32(quant_b))).astype(np.float32)
    depth[(raw == 0) | ~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth


def depth_to_compressed_depth(depth_hw: np.ndarray, stamp_ns: int, frame_id: str, encoding: str = '16UC1',
                              depth_max_m: float = 10.0, quantization: float = 100.0) -> Any:
    """(H, W) float metres -> compressedDepth CompressedImage as image_transport writes it (16UC1
    millimetres, or 32FC1 as inverse depth quantised with its depth_max and depth_quantization)."""
    d = np.nan_to_num(np.asarray(depth_hw, np.float64), nan=0.0)
    if encoding == '16UC1':
        raw, quant_a, quant_b = np.clip(np.round(d * 1000.0), 0, 65534).astype(np.uint16), 0.0, 0.0
    elif encoding == '32FC1':
        quant_a = quantization * (quantization + 1.0)
        quant_b = 1.0 - quant_a / depth_max_m
        valid = (d > 0) & (d < depth_max_m)
        raw = np.zeros(d.shape, np.uint16)
        raw[valid] = np.clip(np.round(quant_a / d[valid] + quant_b), 1, 65535).astype(np.uint16)
    else:
        raise InputError(f"compressedDepth encoding '{encoding}' unknown: use 16UC1 or 32FC1")
    ok, png = cv2.imencode('.png', raw)
    if not ok:
        raise InputError('OpenCV failed to encode the depth PNG')
    data = _COMPRESSED_DEPTH_HEADER.pack(0, quant_a, quant_b) + png.tobytes()
    return T[COMPRESSED_IMAGE](header=make_header(stamp_ns, frame_id), format=f'{encoding}; compressedDepth png',
                               data=np.frombuffer(data, np.uint8))


# ------------------------------------------------------------------------------ camera info, pose
def camera_info_to_intrinsics(msg: Any) -> Intrinsics:
    """sensor_msgs/CameraInfo -> Intrinsics (validated: non-zero focal lengths, positive size of at
    most MAX_COMPRESSED_PIXELS, the largest frame any input may have)."""
    K = np.asarray(msg.k, dtype=np.float64)
    if K.size != 9:
        raise InputError(f'camera_info K has {K.size} entries, expected 9')
    if int(msg.width) * int(msg.height) > MAX_COMPRESSED_PIXELS:
        raise InputError(f'camera_info says {msg.width}x{msg.height}: more than '
                         f'{MAX_COMPRESSED_PIXELS / 1e6:.0f} Mpixel, no camera this graph takes')
    return Intrinsics.from_K(K.reshape(3, 3), int(msg.width), int(msg.height))


def camera_info_distortion(msg: Any) -> Distortion | None:
    """The lens distortion camera_info describes, or None when its coefficients are all zero (or
    absent). InputError for a model this graph cannot undistort."""
    coeffs = np.asarray(msg.d, dtype=np.float64)
    if coeffs.size == 0 or not np.any(coeffs):
        return None
    return Distortion(str(msg.distortion_model), tuple(float(c) for c in coeffs))


def intrinsics_to_camera_info(intr: Intrinsics, stamp_ns: int, frame_id: str,
                              distortion: Distortion | None = None) -> Any:
    K = intr.K_33
    P = np.zeros((3, 4))
    P[:, :3] = K
    model, coeffs = ('plumb_bob', np.zeros(5)) if distortion is None else \
        (distortion.model, np.asarray(distortion.coeffs, np.float64))
    return T[CAMERA_INFO](
        header=make_header(stamp_ns, frame_id), height=intr.height, width=intr.width,
        distortion_model=model, d=coeffs, k=K.reshape(-1), r=np.eye(3).reshape(-1),
        p=P.reshape(-1), binning_x=0, binning_y=0,
        roi=T['sensor_msgs/msg/RegionOfInterest'](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def _rigid(position: Any, orientation: Any) -> np.ndarray:
    """A Point/Vector3 and a Quaternion -> 4x4 (InputError on NaN or a non-unit quaternion)."""
    t = np.array([position.x, position.y, position.z], dtype=np.float64)
    if not np.all(np.isfinite(t)):
        raise InputError(f'pose position {t.tolist()} is not finite')
    q = orientation
    return pose_matrix(quaternion_to_matrix([q.x, q.y, q.z, q.w]), t)


def pose_to_matrix(msg: Any) -> np.ndarray:
    """geometry_msgs/PoseStamped -> 4x4 world_T_cam (InputError on NaN or non-unit quaternion)."""
    return _rigid(msg.pose.position, msg.pose.orientation)


def pose_message(msg: Any) -> tuple[str, str, int, np.ndarray]:
    """A pose topic's message (PoseStamped, PoseWithCovarianceStamped or Odometry) ->
    (frame_id, child_frame_id, stamp_ns, frame_T_child). child_frame_id is Odometry's; '' for the
    other two, whose pose is of the camera itself."""
    pose = msg.pose.pose if msg.__msgtype__ in (ODOMETRY, POSE_WITH_COVARIANCE_STAMPED) else msg.pose
    child = str(msg.child_frame_id).lstrip('/') if msg.__msgtype__ == ODOMETRY else ''
    return (str(msg.header.frame_id).lstrip('/'), child, stamp_to_ns(msg.header.stamp),
            _rigid(pose.position, pose.orientation))


def tf_transforms(msg: Any) -> tuple[list[tuple[str, str, int, np.ndarray]], list[str]]:
    """tf2_msgs/TFMessage -> ([(parent, child, stamp_ns, parent_T_child), ...], [problems]): a
    transform with NaN, a non-unit quaternion or an unnamed frame is left out and described."""
    good, bad = [], []
    for tr in msg.transforms:
        parent, child = str(tr.header.frame_id).lstrip('/'), str(tr.child_frame_id).lstrip('/')
        try:
            if not parent or not child:
                raise InputError('a frame id is empty')
            good.append((parent, child, stamp_to_ns(tr.header.stamp),
                         _rigid(tr.transform.translation, tr.transform.rotation)))
        except InputError as err:
            bad.append(f"'{parent}' -> '{child}': {err}")
    return good, bad


def transforms_to_tf(transforms: list[tuple[str, str, int, np.ndarray]]) -> Any:
    """[(parent, child, stamp_ns, parent_T_child), ...] -> tf2_msgs/TFMessage."""
    G = 'geometry_msgs/msg/'
    out = []
    for parent, child, stamp_ns, T_44 in transforms:
        q, t = matrix_to_quaternion(T_44[:3, :3]), T_44[:3, 3]
        out.append(T[G + 'TransformStamped'](
            header=make_header(stamp_ns, parent), child_frame_id=child,
            transform=T[G + 'Transform'](translation=T[G + 'Vector3'](x=float(t[0]), y=float(t[1]), z=float(t[2])),
                                         rotation=T[G + 'Quaternion'](x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                                                      w=float(q[3])))))
    return T[TF_MESSAGE](transforms=out)


def matrix_to_odometry(world_T_body: np.ndarray, stamp_ns: int, frame_id: str, child_frame_id: str) -> Any:
    """4x4 -> nav_msgs/Odometry (pose only; zero twist and covariances)."""
    pose = matrix_to_pose(world_T_body, stamp_ns, frame_id).pose
    G = 'geometry_msgs/msg/'
    zero = T[G + 'Vector3'](x=0.0, y=0.0, z=0.0)
    return T[ODOMETRY](header=make_header(stamp_ns, frame_id), child_frame_id=child_frame_id,
                       pose=T[G + 'PoseWithCovariance'](pose=pose, covariance=np.zeros(36)),
                       twist=T[G + 'TwistWithCovariance'](twist=T[G + 'Twist'](linear=zero, angular=zero),
                                                          covariance=np.zeros(36)))


def matrix_to_pose_with_covariance(world_T_cam: np.ndarray, stamp_ns: int, frame_id: str = 'map') -> Any:
    """4x4 -> geometry_msgs/PoseWithCovarianceStamped (zero covariance)."""
    pose = matrix_to_pose(world_T_cam, stamp_ns, frame_id).pose
    return T[POSE_WITH_COVARIANCE_STAMPED](
        header=make_header(stamp_ns, frame_id),
        pose=T['geometry_msgs/msg/PoseWithCovariance'](pose=pose, covariance=np.zeros(36)))


def matrix_to_pose(world_T_cam: np.ndarray, stamp_ns: int, frame_id: str = 'map') -> Any:
    q = matrix_to_quaternion(world_T_cam[:3, :3])
    t = world_T_cam[:3, 3]
    G = 'geometry_msgs/msg/'
    pose = T[G + 'Pose'](position=T[G + 'Point'](x=float(t[0]), y=float(t[1]), z=float(t[2])),
                         orientation=T[G + 'Quaternion'](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))
    return T[POSE_STAMPED](header=make_header(stamp_ns, frame_id), pose=pose)


# ---------------------------------------------------------------------------------- point clouds
_PF = 'sensor_msgs/msg/PointField'
VISIBLE_FIELD = 'visible'
_PF_DTYPES = {1: 'i1', 2: 'u1', 3: 'i2', 4: 'u2', 5: 'i4', 6: 'u4', 7: 'f4', 8: 'f8'}


def points_to_cloud(points_n3: np.ndarray, stamp_ns: int, frame_id: str = 'map', visible: bool = False) -> Any:
    """(N, 3) metres -> sensor_msgs/PointCloud2 with float32 x, y, z (dense, little-endian). visible:
    every point was seen from a camera centre unhidden by nearer walls (the RGB-only floor scan's
    walls): a uint8 field `visible` of 1s is added (`cloud_all_visible`)."""
    pts = np.ascontiguousarray(np.asarray(points_n3, dtype='<f4').reshape(-1, 3))
    fields = [T[_PF](name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate('xyz')]
    rows_nb = pts.view(np.uint8).reshape(len(pts), 12)
    if visible:     # a uint8 after x, y, z, padded to 16 bytes a point
        fields.append(T[_PF](name=VISIBLE_FIELD, offset=12, datatype=2, count=1))
        rows_nb = np.concatenate([rows_nb, np.tile(np.array([1, 0, 0, 0], np.uint8), (len(pts), 1))], axis=1)
    step = rows_nb.shape[1]
    return T[POINT_CLOUD2](header=make_header(stamp_ns, frame_id), height=1, width=len(pts), fields=fields,
                           is_bigendian=False, point_step=step, row_step=step * len(pts),
                           data=np.ascontiguousarray(rows_nb).reshape(-1), is_dense=True)


def cloud_all_visible(msg: Any) -> bool:
    """Whether a PointCloud2 has a `visible` field that is non-zero on every point (see points_to_cloud)."""
    field = next((f for f in msg.fields if f.name == VISIBLE_FIELD), None)
    n, step = int(msg.width) * int(msg.height), int(msg.point_step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if field is None or n == 0 or field.datatype != 2 or field.offset >= step or data.size < n * step:
        return False
    return bool(np.all(data[:n * step].reshape(n, step)[:, field.offset]))


def cloud_to_points(msg: Any) -> np.ndarray:
    """sensor_msgs/PointCloud2 with x, y, z fields of any numeric type -> (N, 3) float64 metres.

    Rows with NaN or inf coordinates are dropped.
    """
    n = int(msg.width) * int(msg.height)
    if n == 0:
        return np.zeros((0, 3))
    names = {f.name: f for f in msg.fields}
    missing = [c for c in 'xyz' if c not in names]
    if missing:
        raise InputError(f'PointCloud2 lacks fields {missing}; it has {sorted(names)}')
    step = int(msg.point_step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if step <= 0 or data.size < n * step:
        raise InputError(f'PointCloud2 data has {data.size} bytes, expected {n} points x {step} bytes')
    order = '>' if msg.is_bigendian else '<'
    cols = []
    for name in 'xyz':
        f = names[name]
        if f.datatype not in _PF_DTYPES:
            raise InputError(f'PointCloud2 field {name} has unknown datatype {f.datatype}')
        dt = np.dtype(order + _PF_DTYPES[f.datatype])
        if f.offset + dt.itemsize > step:
            raise InputError(f'PointCloud2 field {name} at offset {f.offset} overruns point_step {step}')
        rows = data[:n * step].reshape(n, step)[:, f.offset:f.offset + dt.itemsize]
        cols.append(np.ascontiguousarray(rows).view(dt).reshape(n).astype(np.float64))
    pts = np.stack(cols, axis=1)
    return pts[np.all(np.isfinite(pts), axis=1)]


# ------------------------------------------------------------------------------- outputs
def polygon_to_msg(polygon_n2: np.ndarray, stamp_ns: int, frame_id: str = 'map', z_m: float = 0.0) -> Any:
    """(N, 2) counter-clockwise vertices in metres -> geometry_msgs/PolygonStamped."""
    pts = [T['geometry_msgs/msg/Point32'](x=float(x), y=float(y), z=float(z_m)) for x, y in polygon_n2]
    return T[POLYGON_STAMPED](header=make_header(stamp_ns, frame_id), polygon=T['geometry_msgs/msg/Polygon'](points=pts))


def room_to_msg(polygon_n2: np.ndarray, room_id: int, stamp_ns: int, frame_id: str = 'map') -> Any:
    """A room's (N, 2) counter-clockwise floor polygon (metres; N = 0: the room is gone) and its id ->
    geometry_msgs/PolygonInstanceStamped."""
    pts = [T['geometry_msgs/msg/Point32'](x=float(x), y=float(y), z=0.0) for x, y in np.asarray(polygon_n2).reshape(-1, 2)]
    instance = T['geometry_msgs/msg/PolygonInstance'](polygon=T['geometry_msgs/msg/Polygon'](points=pts), id=int(room_id))
    return T[POLYGON_INSTANCE_STAMPED](header=make_header(stamp_ns, frame_id), polygon=instance)


def msg_to_polygon(msg: Any) -> np.ndarray:
    return np.array([[p.x, p.y] for p in msg.polygon.points], dtype=np.float64).reshape(-1, 2)


def _color(r: float, g: float, b: float, a: float = 1.0) -> Any:
    return T['std_msgs/msg/ColorRGBA'](r=r, g=g, b=b, a=a)


def _point(x: float, y: float, z: float) -> Any:
    return T['geometry_msgs/msg/Point'](x=float(x), y=float(y), z=float(z))


def _marker(ns: str, mid: int, mtype: int, stamp_ns: int, frame_id: str, scale: float, color: Any,
            points: list) -> Any:
    G = 'geometry_msgs/msg/'
    identity = T[G + 'Pose'](position=_point(0, 0, 0), orientation=T[G + 'Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0))
    return T['visualization_msgs/msg/Marker'](
        header=make_header(stamp_ns, frame_id), ns=ns, id=mid, type=mtype, action=0, pose=identity,
        scale=T[G + 'Vector3'](x=scale, y=scale, z=scale), color=color,
        lifetime=T['builtin_interfaces/msg/Duration'](sec=0, nanosec=0), frame_locked=False, points=points,
        colors=[], texture_resource='', texture=T['sensor_msgs/msg/CompressedImage'](
            header=make_header(0, ''), format='', data=np.zeros(0, np.uint8)),
        uv_coordinates=[], text='', mesh_resource='',
        mesh_file=T['visualization_msgs/msg/MeshFile'](filename='', data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False)


MARKER_LINE_LIST, MARKER_SPHERE_LIST, MARKER_POINTS = 5, 7, 8


MARKER_TEXT_VIEW_FACING, MARKER_DELETEALL = 9, 3


def dashed_segments(start_2: np.ndarray, end_2: np.ndarray, dash_m: float = 0.2,
                    gap_m: float = 0.15) -> list[tuple[np.ndarray, np.ndarray]]:
    """The dashes (start, end) of a dashed line from start_2 to end_2 (metres): dash_m drawn,
    gap_m left out, the last dash cut at the end."""
    start_2, end_2 = np.asarray(start_2, float), np.asarray(end_2, float)
    length_m = float(np.linalg.norm(end_2 - start_2))
    if length_m == 0:
        return []
    direction_2 = (end_2 - start_2) / length_m
    t0 = np.arange(0.0, length_m, dash_m + gap_m)
    return [(start_2 + a * direction_2, start_2 + min(a + dash_m, length_m) * direction_2) for a in t0]


def support_markers(polygon_n2: np.ndarray, measured_n: np.ndarray, wall_texts: list[str],
                    corner_measured_n: np.ndarray, wall_points_n3: np.ndarray | None, stamp_ns: int,
                    frame_id: str = 'map', height_m: float = 0.0, text_height_m: float = 0.15,
                    viewpoints_n2: np.ndarray | None = None, layout: Any = None) -> Any:
    """MarkerArray of a perimeter with its support, and the rooms and openings of `layout`
    (`layout_markers`) where given, replacing all earlier markers (DELETEALL
    first): measured walls as solid green lines, inferred walls dashed orange (LINE_LIST dashes),
    corners as spheres (red measured, orange inferred), one text per wall (wall_texts[i] at the
    middle of edge i -> i+1, namespace 'wall_support', id i), a subsample of the wall points, and
    the viewpoints (XY (m, 2) of the camera centres the room was made to contain; namespace
    'viewpoints', grey points at height_m). An empty polygon gives only the DELETEALL (clears the
    display)."""
    polygon_n2 = np.asarray(polygon_n2, float).reshape(-1, 2)
    n = len(polygon_n2)
    clear = _marker('', 0, 0, stamp_ns, frame_id, 1.0, _color(0, 0, 0, 0), [])
    clear.action = MARKER_DELETEALL
    markers = [clear]
    if n == 0:
        return T[MARKER_ARRAY](markers=markers)
    measured = np.asarray(measured_n, bool)
    solid, dashed = [], []
    for i in range(n):
        a, b = polygon_n2[i], polygon_n2[(i + 1) % n]
        for p, q in ([(a, b)] if measured[i] else dashed_segments(a, b)):
            (solid if measured[i] else dashed).extend([_point(p[0], p[1], height_m), _point(q[0], q[1], height_m)])
    markers.append(_marker('walls_measured', 0, MARKER_LINE_LIST, stamp_ns, frame_id, 0.05, _color(0.1, 0.8, 0.2),
                           solid))
    markers.append(_marker('walls_inferred', 1, MARKER_LINE_LIST, stamp_ns, frame_id, 0.05, _color(1.0, 0.6, 0.0),
                           dashed))
    corners = np.asarray(corner_measured_n, bool)
    for mid, (ns, flag, color) in enumerate((('corners_measured', True, _color(0.9, 0.1, 0.1)),
                                             ('corners_inferred', False, _color(1.0, 0.6, 0.0)))):
        markers.append(_marker(ns, 2 + mid, MARKER_SPHERE_LIST, stamp_ns, frame_id, 0.15, color,
                               [_point(x, y, height_m) for x, y in polygon_n2[corners == flag]]))
    for i, text in enumerate(wall_texts):
        mid_2 = 0.5 * (polygon_n2[i] + polygon_n2[(i + 1) % n])
        label = _marker('wall_support', i, MARKER_TEXT_VIEW_FACING, stamp_ns, frame_id, text_height_m,
                        _color(1.0, 1.0, 1.0), [])
        label.pose.position = _point(mid_2[0], mid_2[1], height_m + 0.3)
        label.text = str(text)
        markers.append(label)
    if wall_points_n3 is not None and len(wall_points_n3):
        sub = wall_points_n3[:: max(1, len(wall_points_n3) // 5000)]
        markers.append(_marker('wall_points', 4, MARKER_POINTS, stamp_ns, frame_id, 0.03,
                               _color(0.3, 0.5, 1.0, 0.8), [_point(*p) for p in sub]))
    if viewpoints_n2 is not None and len(viewpoints_n2):
        markers.append(_marker('viewpoints', 5, MARKER_POINTS, stamp_ns, frame_id, 0.05, _color(0.8, 0.8, 0.8, 0.9),
                               [_point(x, y, height_m) for x, y in np.asarray(viewpoints_n2, float)[:, :2]]))
    if layout is not None:
        markers += layout_markers(layout, stamp_ns, frame_id)
    return T[MARKER_ARRAY](markers=markers)


OPENING_COLOURS = {'door': (0.9, 0.45, 0.1), 'window': (0.2, 0.7, 0.95), 'opening': (0.6, 0.3, 0.8)}


def layout_markers(layout: Any, stamp_ns: int, frame_id: str = 'map', text_height_m: float = 0.3) -> list:
    """Markers of a room layout (core.rooms.layout.RoomLayout), to add to a MarkerArray: each room's
    outline (namespace 'rooms', id = room id) and name ('room_names'), each opening a thick line of
    its kind's colour at its mid height ('openings')."""
    markers = []
    for room in layout.rooms:
        ring = np.vstack([room.polygon_n2, room.polygon_n2[:1]])
        points = [_point(x, y, 0.02) for a, b in zip(ring[:-1], ring[1:]) for x, y in (a, b)]
        markers.append(_marker('rooms', int(room.id), MARKER_LINE_LIST, stamp_ns, frame_id, 0.03,
                               _color(0.95, 0.95, 0.3), points))
        label = _marker('room_names', int(room.id), MARKER_TEXT_VIEW_FACING, stamp_ns, frame_id, text_height_m,
                        _color(1.0, 1.0, 0.6), [])
        centre_2 = np.mean(room.polygon_n2, axis=0)
        label.pose.position = _point(centre_2[0], centre_2[1], 1.0)
        label.text = f'room {room.id} ({room.area_m2:.1f} m2)'
        markers.append(label)
    for i, o in enumerate(layout.openings):
        z = 0.5 * (o.bottom_m + o.top_m)
        markers.append(_marker('openings', i, MARKER_LINE_LIST, stamp_ns, frame_id, 0.12,
                               _color(*OPENING_COLOURS[o.kind]), [_point(*o.p0_2, z), _point(*o.p1_2, z)]))
    return markers


def grid_to_msg(cells_hw: np.ndarray, resolution_m: float, origin_xy_m: tuple[float, float], stamp_ns: int,
                frame_id: str = 'map') -> Any:
    """int8 cells (rows = y from origin, 100 occupied, 0 free, -1 unknown) -> nav_msgs/OccupancyGrid."""
    G = 'geometry_msgs/msg/'
    h, w = cells_hw.shape
    origin = T[G + 'Pose'](position=_point(origin_xy_m[0], origin_xy_m[1], 0.0),
                           orientation=T[G + 'Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0))
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    info = T['nav_msgs/msg/MapMetaData'](map_load_time=T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
                                         resolution=float(resolution_m), width=w, height=h, origin=origin)
    return T[OCCUPANCY_GRID](header=make_header(stamp_ns, frame_id), info=info,
                             data=np.ascontiguousarray(cells_hw, dtype=np.int8).reshape(-1))


def diagnostic_array(stamp_ns: int, node: str, level: int, message: str, values: dict) -> Any:
    """diagnostic_msgs/DiagnosticArray with one status `node` and key/value pairs (str())."""
    D = 'diagnostic_msgs/msg/'
    status = T[D + 'DiagnosticStatus'](
        level=int(level), name=node, message=message, hardware_id='perimeter',
        values=[T[D + 'KeyValue'](key=str(k), value=str(v)) for k, v in values.items()])
    return T[DIAGNOSTIC_ARRAY](header=make_header(stamp_ns, ''), status=[status])
