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
    from perimeter_nodes.core.io.contract import CONTRACT_MSGTYPES, IMAGE_TOPIC
    from perimeter_nodes.ros.replay import plan_topics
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
    image_topic, topics = plan_topics(reader, True, notes.append)
    assert image_topic == IMAGE_TOPIC and set(topics) == {IMAGE_TOPIC, '/camera/camera_info', '/camera/pose'}
    assert len(notes) == 1 and 'skipping 6 of other types' in notes[0] and 'std_msgs/msg/String' in notes[0]
    played = [msg.msgtype for msg in reader.messages([IMAGE_TOPIC], CONTRACT_MSGTYPES)]
    assert played == [m.IMAGE] * 12
    assert len(list(reader.messages([IMAGE_TOPIC]))) == 18


def test_a_replay_stays_on_this_machine_unless_given_a_domain(monkeypatch):
    from perimeter_nodes.ros.replay import _set_ros_env
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    monkeypatch.setenv('ROS_STATIC_PEERS', '192.168.1.10')
    _set_ros_env(None)
    import os
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST' and 'ROS_STATIC_PEERS' not in os.environ
    assert 1 <= int(os.environ['ROS_DOMAIN_ID']) <= 100
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    _set_ros_env(42)                  # an explicit domain: the user's network settings hold
    assert os.environ['ROS_DOMAIN_ID'] == '42' and os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
