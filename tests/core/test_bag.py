import numpy as np
import pytest

from perimeter_nodes.core.errors import BagError
from perimeter_nodes.core.io import messages as m
from perimeter_nodes.core.io.bag import BagReader, BagWriter


def _write(path, storage, n=5):
    with BagWriter(path, storage) as w:
        for i in range(n):
            t = 1_000_000_000 + i * 66_000_000
            w.write_msg('/camera/image_raw', t, m.rgb_to_image(np.full((4, 6, 3), i, np.uint8), t, 'cam'))
            w.write_msg('/camera/pose', t, m.matrix_to_pose(np.eye(4), t))


@pytest.mark.parametrize('name,storage', [('bare.mcap', 'mcap'), ('dir_mcap', 'mcap'), ('dir_sqlite', 'sqlite3')])
def test_write_read_roundtrip(tmp_path, name, storage):
    _write(tmp_path / name, storage)
    r = BagReader(tmp_path / name)
    assert r.topics == {'/camera/image_raw': (m.IMAGE, 5), '/camera/pose': (m.POSE_STAMPED, 5)}
    msgs = list(r.messages(['/camera/image_raw']))
    assert [x.log_time_ns for x in msgs] == sorted(x.log_time_ns for x in msgs)
    assert m.image_to_rgb(m.deserialize(msgs[3].raw, msgs[3].msgtype))[0, 0, 0] == 3


def test_missing_and_garbage_bags(tmp_path):
    with pytest.raises(BagError, match='does not exist'):
        BagReader(tmp_path / 'nope.mcap')
    (tmp_path / 'junk.mcap').write_bytes(b'not an mcap file at all')
    with pytest.raises(BagError, match='not an MCAP'):
        BagReader(tmp_path / 'junk.mcap')
    (tmp_path / 'plain').mkdir()
    with pytest.raises(BagError, match='metadata.yaml'):
        BagReader(tmp_path / 'plain')


def test_truncated_mcap_yields_what_it_holds(tmp_path):
    path = tmp_path / 'full.mcap'
    with BagWriter(path) as w:
        for i in range(40):  # enough data for several chunks
            t = i * 1_000_000
            w.write_msg('/camera/image_raw', t, m.rgb_to_image(
                np.random.default_rng(i).integers(0, 255, (256, 256, 3), dtype=np.uint8), t, 'cam'))
    data = path.read_bytes()
    (tmp_path / 'cut.mcap').write_bytes(data[: int(len(data) * 0.6)])
    r = BagReader(tmp_path / 'cut.mcap')
    got = list(r.messages())
    assert r.truncated and 0 < len(got) < 40


def test_writer_refuses_to_overwrite(tmp_path):
    _write(tmp_path / 'a.mcap', 'mcap')
    with pytest.raises(BagError, match='exists'):
        BagWriter(tmp_path / 'a.mcap')


@pytest.mark.parametrize('name, storage', [('merged.mcap', 'mcap'), ('merged', 'sqlite3')])
def test_a_topic_with_connections_of_two_types_plays_the_contract_type(tmp_path, name, storage):
    """A merged or mis-recorded bag: beside its Images, /camera/image_raw has 5 std_msgs/String
    messages. The reader counts both; asked for the contract types it yields the Images only."""
    from perimeter_nodes.core.io.camera_stream import open_camera
    from perimeter_nodes.core.io.contract import IMAGE_TOPIC
    path = tmp_path / name
    with BagWriter(path, storage=storage) as w:
        for i in range(12):
            stamp = i * 66_000_000
            w.write_msg(IMAGE_TOPIC, stamp, m.rgb_to_image(np.zeros((4, 6, 3), np.uint8), stamp, 'cam'))
            w.write_msg('/camera/camera_info', stamp, m.intrinsics_to_camera_info(
                m.Intrinsics(5.0, 5.0, 2.5, 1.5, 6, 4), stamp, 'cam'))
            w.write_msg('/camera/pose', stamp, m.matrix_to_pose(np.eye(4), stamp))
            if i % 2:
                w.write_msg(IMAGE_TOPIC, stamp + 1, m.T['std_msgs/msg/String'](data='not an image'))
    reader = BagReader(path)
    assert reader.type_counts[IMAGE_TOPIC] == {m.IMAGE: 12, 'std_msgs/msg/String': 6}
    assert reader.count(IMAGE_TOPIC) == 18 and reader.count(IMAGE_TOPIC, m.IMAGE) == 12
    notes = []
    camera = open_camera(reader, log=notes.append)
    assert camera.plan.image.topic == IMAGE_TOPIC and set(camera.topics) == {IMAGE_TOPIC, '/camera/camera_info',
                                                                            '/camera/pose'}
    skips = [n for n in notes if 'skipping' in n]
    assert len(skips) == 1 and 'skipping 6 of other types' in skips[0] and 'std_msgs/msg/String' in skips[0]
    played = [f.messages[2][1] for f in camera.frames()]
    assert played == [m.IMAGE] * 12
    assert len(list(reader.messages([IMAGE_TOPIC]))) == 18


def test_a_replay_stays_on_this_machine_unless_given_a_domain(monkeypatch):
    from perimeter_nodes.harness.replay import _set_ros_env
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    monkeypatch.setenv('ROS_STATIC_PEERS', '192.168.1.10')
    _set_ros_env(None)
    import os
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST' and 'ROS_STATIC_PEERS' not in os.environ
    assert 1 <= int(os.environ['ROS_DOMAIN_ID']) <= 100
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    _set_ros_env(42)                  # an explicit domain: the user's network settings hold
    assert os.environ['ROS_DOMAIN_ID'] == '42' and os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'


def _schemas(path) -> dict:
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    return {s.name: s.data.decode() for s in summary.schemas.values()}


def _every_type_written(tmp_path):
    """A bare MCAP and a rosbag2 directory holding one message of every type the graph records."""
    samples = [('/camera/image_raw', m.rgb_to_image(np.zeros((4, 6, 3), np.uint8), 5, 'c')),
               ('/camera/camera_info', m.intrinsics_to_camera_info(m.Intrinsics(5.0, 5.0, 2.5, 1.5, 6, 4), 5, 'c')),
               ('/camera/pose', m.matrix_to_pose(np.eye(4), 5)),
               ('/perimeter/wall_points', m.points_to_cloud(np.zeros((3, 3)), 5)),
               ('/perimeter/polygon', m.polygon_to_msg(np.array([[0, 0], [1, 0], [0, 1.0]]), 5)),
               ('/perimeter/markers', m.support_markers(np.array([[0, 0], [1, 0], [0, 1.0]]), [True] * 3,
                                                        ['a', 'b', 'c'], [True] * 3, None, 5, 'map')),
               ('/perimeter/grid', m.grid_to_msg(np.zeros((2, 3), np.int8), 0.05, (0.0, 0.0), 5)),
               ('/perimeter/frame_done', m.make_header(5, 'tsdf_fuser:fused')),
               ('/diagnostics', m.diagnostic_array(5, 'n', 0, 'ok', {'a': 1})),
               ('/tf', m.transforms_to_tf([('map', 'odom', 5, np.eye(4))]))]
    paths = [tmp_path / 'all.mcap', tmp_path / 'all_dir']
    for path in paths:
        with BagWriter(path) as w:
            for topic, msg in samples:
                w.write_msg(topic, 5, msg)
    return paths, {t for t, _ in samples}


def test_every_recording_reads_with_mcap_ros2_support_and_rosbags(tmp_path):
    """mcap-ros2-support (the MCAP project's reader) parses the schemas we write (ROS 2 definitions,
    `builtin_interfaces/Time stamp`) and decodes every message; rosbags reads the directories."""
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.rosbag2 import Reader
    (bare, directory), topics = _every_type_written(tmp_path)
    decoded = {msg.channel.topic: msg.ros_msg for msg in read_ros2_messages(str(bare))}
    assert set(decoded) == topics and decoded['/camera/pose'].header.stamp.nanosec == 5
    with Reader(directory) as reader:
        seen = {c.topic for c, _, raw in reader.messages() if m.deserialize(raw, c.msgtype) is not None}
    assert seen == topics


def test_recordings_open_in_foxglove_schema_parser(tmp_path):
    """@foxglove/rosmsg, the parser Foxglove opens recordings with, parses every schema we write
    (installed by `make install` where npm is)."""
    import json
    import os
    import shutil
    import subprocess
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    node = shutil.which('node')
    if node is None or not (root / '.venv' / 'node' / 'node_modules' / '@foxglove' / 'rosmsg').is_dir():
        pytest.skip('node or @foxglove/rosmsg absent (make install installs it where npm is)')
    (bare, _), _ = _every_type_written(tmp_path)
    for path in (bare, root / 'bags' / 'demo_room.mcap'):
        run = subprocess.run([node, str(root / 'tests' / 'tools' / 'foxglove_parse.js')],
                             input=json.dumps(_schemas(path)), capture_output=True, text=True, timeout=60,
                             env={**os.environ, 'NODE_PATH': str(root / '.venv' / 'node' / 'node_modules')})
        assert run.returncode == 0, run.stdout + run.stderr
