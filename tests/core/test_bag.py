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
