"""Round trips of the message conversions, and CDR compatibility with rclpy's own serializer."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perimeter_nodes.core.errors import InputError
from perimeter_nodes.core.io import messages as m
from perimeter_nodes.core.types import Intrinsics


def roundtrip(msg):
    return m.deserialize(m.serialize(msg), msg.__msgtype__)


def test_rgb_image_roundtrip_and_encodings():
    rgb = np.random.default_rng(0).integers(0, 255, (7, 5, 3), dtype=np.uint8)
    msg = roundtrip(m.rgb_to_image(rgb, 1_500_000_123, 'cam'))
    assert m.stamp_to_ns(msg.header.stamp) == 1_500_000_123 and msg.header.frame_id == 'cam'
    np.testing.assert_array_equal(m.image_to_rgb(msg), rgb)
    bgr = m.T[m.IMAGE](header=msg.header, height=7, width=5, encoding='bgr8', is_bigendian=0, step=16,
                       data=np.concatenate([np.pad(rgb[..., ::-1].reshape(7, 15), ((0, 0), (0, 1)))]).reshape(-1))
    np.testing.assert_array_equal(m.image_to_rgb(bgr), rgb)  # padded rows (step > width*3) handled


@pytest.mark.parametrize('encoding,step,data_len,match', [
    ('yuv422', 10, 70, 'unsupported colour encoding'),
    ('rgb8', 10, 70, 'step 10 is smaller'),
    ('rgb8', 15, 20, 'expected step\\*height'),
])
def test_bad_images_raise_clear_errors(encoding, step, data_len, match):
    msg = m.T[m.IMAGE](header=m.make_header(0, 'c'), height=7, width=5, encoding=encoding, is_bigendian=0,
                       step=step, data=np.zeros(data_len, np.uint8))
    with pytest.raises(InputError, match=match):
        m.image_to_rgb(msg)


def test_empty_image_rejected():
    msg = m.T[m.IMAGE](header=m.make_header(0, 'c'), height=0, width=0, encoding='rgb8', is_bigendian=0,
                       step=0, data=np.zeros(0, np.uint8))
    with pytest.raises(InputError, match='nothing to process'):
        m.image_to_rgb(msg)


def test_depth_32f_and_16u_invalid_values_become_zero():
    d = np.array([[1.5, np.nan, -1.0], [np.inf, 0.0, 4.25]], np.float32)
    out = m.image_to_depth(roundtrip(m.depth_to_image(d, 0, 'c')))
    np.testing.assert_array_equal(out, [[1.5, 0, 0], [0, 0, 4.25]])
    mm = np.array([[1500, 0, 65535]], '<u2')
    msg = m.T[m.IMAGE](header=m.make_header(0, 'c'), height=1, width=3, encoding='16UC1', is_bigendian=0,
                       step=6, data=mm.view(np.uint8).reshape(-1))
    np.testing.assert_allclose(m.image_to_depth(msg), [[1.5, 0, 0]])


def test_compressed_roundtrip_and_corrupt_payload():
    rgb = np.zeros((16, 16, 3), np.uint8)
    rgb[4:12, 4:12] = (200, 30, 60)
    np.testing.assert_array_equal(m.compressed_to_rgb(roundtrip(m.rgb_to_compressed(rgb, 0, 'c', 'png'))), rgb)
    jpg = m.compressed_to_rgb(m.rgb_to_compressed(rgb, 0, 'c', 'jpeg', 95))
    assert np.abs(jpg.astype(int) - rgb).mean() < 5
    bad = m.T[m.COMPRESSED_IMAGE](header=m.make_header(0, 'c'), format='jpeg', data=np.arange(50, dtype=np.uint8))
    with pytest.raises(InputError, match='corrupt'):
        m.compressed_to_rgb(bad)


def test_camera_info_roundtrip_and_zero_K():
    intr = Intrinsics(300.0, 301.0, 159.5, 119.5, 320, 240)
    assert m.camera_info_to_intrinsics(roundtrip(m.intrinsics_to_camera_info(intr, 5, 'c'))) == intr
    msg = m.intrinsics_to_camera_info(intr, 5, 'c')
    msg.k[:] = 0
    with pytest.raises(InputError, match='all zero'):
        m.camera_info_to_intrinsics(msg)


def test_pose_roundtrip_and_bad_quaternions():
    from scipy.spatial.transform import Rotation
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler('xyz', [0.3, -1.2, 2.5]).as_matrix()
    T[:3, 3] = [1.0, -2.0, 1.5]
    np.testing.assert_allclose(m.pose_to_matrix(roundtrip(m.matrix_to_pose(T, 7))), T, atol=1e-12)
    msg = m.matrix_to_pose(T, 7)
    msg.pose.orientation.w = float('nan')
    with pytest.raises(InputError, match='NaN'):
        m.pose_to_matrix(msg)
    msg.pose.orientation.w, msg.pose.orientation.x = 2.0, 0.0
    with pytest.raises(InputError, match='norm'):
        m.pose_to_matrix(msg)


def test_pointcloud_roundtrip_drops_nan_rows():
    pts = np.array([[0, 1, 2], [np.nan, 0, 0], [3.5, -1, 0.25]], np.float64)
    out = m.cloud_to_points(roundtrip(m.points_to_cloud(pts, 3)))
    np.testing.assert_allclose(out, pts[[0, 2]])
    assert m.cloud_to_points(m.points_to_cloud(np.zeros((0, 3)), 0)).shape == (0, 3)


def test_a_cloud_of_visible_walls_says_so_in_a_field_and_keeps_its_points():
    pts = np.array([[0, 1, 2], [3.5, -1, 0.25]], np.float64)
    visible = roundtrip(m.points_to_cloud(pts, 3, visible=True))
    assert [f.name for f in visible.fields] == ['x', 'y', 'z', 'visible'] and visible.point_step == 16
    np.testing.assert_allclose(m.cloud_to_points(visible), pts)
    assert m.cloud_all_visible(visible)
    assert not m.cloud_all_visible(roundtrip(m.points_to_cloud(pts, 3)))
    assert not m.cloud_all_visible(roundtrip(m.points_to_cloud(np.zeros((0, 3)), 3, visible=True)))
    visible.data = visible.data.copy()
    visible.data[16 + 12] = 0                   # one point not visible: the cloud is not
    assert not m.cloud_all_visible(visible)


def test_polygon_roundtrip():
    poly = np.array([[0, 0], [4, 0], [4, 3], [0, 3.5]])
    np.testing.assert_allclose(m.msg_to_polygon(roundtrip(m.polygon_to_msg(poly, 1))), poly, atol=1e-6)


def test_cdr_is_what_rclpy_reads():
    """The bytes the nodes publish raw decode with rclpy's own typesupport, and vice versa."""
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Image, PointCloud2
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    img = deserialize_message(m.serialize(m.rgb_to_image(rgb, 42, 'cam')), Image)
    assert (img.width, img.height, img.encoding, img.header.frame_id) == (3, 2, 'rgb8', 'cam')
    assert bytes(img.data) == rgb.tobytes()
    pc = PointCloud2()
    pc.header.frame_id = 'map'
    back = m.deserialize(serialize_message(pc), m.POINT_CLOUD2)
    assert back.header.frame_id == 'map' and m.cloud_to_points(back).shape == (0, 3)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400), st.sampled_from([m.IMAGE, m.COMPRESSED_IMAGE, m.CAMERA_INFO, m.POSE_STAMPED,
                                                 m.POINT_CLOUD2]))
def test_fuzz_decoding_raises_input_error_only(raw, msgtype):
    """Random bytes never crash a decoder: they decode or raise InputError."""
    decode = {m.IMAGE: m.image_to_rgb, m.COMPRESSED_IMAGE: m.compressed_to_rgb,
              m.CAMERA_INFO: m.camera_info_to_intrinsics, m.POSE_STAMPED: m.pose_to_matrix,
              m.POINT_CLOUD2: m.cloud_to_points}[msgtype]
    try:
        decode(m.deserialize(raw, msgtype))
    except InputError:
        pass


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 6), st.integers(1, 6), st.integers(0, 8), st.sampled_from(['rgb8', 'bgr8', 'mono8', '32FC1', '16UC1']),
       st.integers(0, 200))
def test_fuzz_image_layouts(h, w, pad, encoding, data_len):
    msg = m.T[m.IMAGE](header=m.make_header(0, 'c'), height=h, width=w, encoding=encoding, is_bigendian=0,
                       step=w * {'rgb8': 3, 'bgr8': 3, 'mono8': 1, '32FC1': 4, '16UC1': 2}[encoding] + pad - 4,
                       data=np.zeros(data_len, np.uint8))
    try:
        out = m.image_to_depth(msg) if encoding in ('32FC1', '16UC1') else m.image_to_rgb(msg)
        assert out.shape[:2] == (h, w)
    except InputError:
        pass


def test_compressed_images_are_sized_from_their_header_and_bombs_refused_before_decoding():
    import cv2
    for fmt in ('jpeg', 'png'):
        msg = m.rgb_to_compressed(np.zeros((37, 53, 3), np.uint8), 0, 'cam', fmt)
        assert m.compressed_image_size(np.asarray(msg.data)) == (fmt, 53, 37)
        assert m.compressed_to_rgb(msg).shape == (37, 53, 3)
    # a JPEG with a large APP segment before its frame header, and a progressive one
    ok, exif = cv2.imencode('.jpg', np.zeros((20, 30, 3), np.uint8))
    app1 = b'\xff\xe1' + (40002).to_bytes(2, 'big') + bytes(40000)
    padded = exif.tobytes()[:2] + app1 + exif.tobytes()[2:]
    assert m.compressed_image_size(padded) == ('jpeg', 30, 20)
    ok, progressive = cv2.imencode('.jpg', np.zeros((21, 31, 3), np.uint8), [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
    assert m.compressed_image_size(progressive.tobytes()) == ('jpeg', 31, 21)

    ok, bomb = cv2.imencode('.png', np.zeros((12000, 12000), np.uint8))   # ~0.4 MB, 144 Mpixel decoded
    bomb_msg = m.T[m.COMPRESSED_IMAGE](header=m.make_header(0, 'cam'), format='png', data=bomb.reshape(-1))
    with pytest.raises(InputError, match='12000x12000.*refused before decoding'):
        m.compressed_to_rgb(bomb_msg)
    ok, tiff = cv2.imencode('.tiff', np.zeros((8, 8, 3), np.uint8))
    tiff_msg = m.T[m.COMPRESSED_IMAGE](header=m.make_header(0, 'cam'), format='tiff', data=tiff.reshape(-1))
    with pytest.raises(InputError, match='neither JPEG nor PNG'):
        m.compressed_to_rgb(tiff_msg)
    png = m.rgb_to_compressed(np.zeros((8, 8, 3), np.uint8), 0, 'cam', 'png')
    mislabelled = m.T[m.COMPRESSED_IMAGE](header=png.header, format='jpeg', data=png.data)
    with pytest.raises(InputError, match="says format 'jpeg' but holds png"):
        m.compressed_to_rgb(mislabelled)
    with pytest.raises(InputError, match='no frame size'):
        m.compressed_image_size(b'\xff\xd8\xff\xe0\x00\x10JFIF')


def test_camera_info_of_an_impossible_size_is_refused():
    info = m.intrinsics_to_camera_info(Intrinsics(500.0, 500.0, 320.0, 240.0, 640, 480), 0, 'cam')
    info.width, info.height = 100_000, 100_000
    with pytest.raises(InputError, match='100000x100000'):
        m.camera_info_to_intrinsics(info)


def test_labels_carry_the_layout_in_their_high_bits_and_plain_labels_stay_as_they_are():
    labels_hw = np.array([[0, 1, 2, 3], [3, 2, 1, 0]], np.uint8)
    layout_hw = np.array([[False, True, False, True], [True, False, False, False]])
    msg = m.labels_to_image(labels_hw, 5, 'cam', layout_hw)
    back, back_layout = m.image_to_labels_and_layout(m.deserialize(m.serialize(msg), m.IMAGE))
    assert np.array_equal(back, labels_hw) and np.array_equal(back_layout, layout_hw)
    assert np.array_equal(m.image_to_labels(msg), labels_hw)
    plain = m.labels_to_image(np.array([[0, 255], [2, 3]], np.uint8), 5, 'cam')     # 255: codes of another tool
    codes, layout = m.image_to_labels_and_layout(plain)
    assert layout is None and np.array_equal(codes, [[0, 255], [2, 3]])
    with pytest.raises(InputError, match='differ in size'):
        m.labels_to_image(labels_hw, 5, 'cam', layout_hw[:1])
