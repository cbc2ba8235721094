"""perimeter.json schema, polygon files of both schemas, top-down plot."""
import json

import numpy as np
import pytest

from perimeter_nodes.core.errors import InputError
from perimeter_nodes.core.io.report import perimeter_json, plot_topdown, read_polygon_json, write_perimeter_json
from perimeter_nodes.core.types import PerimeterEstimate, WallSupport

POLYGON_N2 = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 2.0], [0.0, 2.0]])
ESTIMATE = PerimeterEstimate(POLYGON_N2, walls=tuple(WallSupport(10, 2.5, i != 2) for i in range(4)),
                             timings_ms={'culling': 5.0})


def test_perimeter_json_follows_the_schema():
    doc = perimeter_json(ESTIMATE, stamp_ns=123, frames_in=40, keyframes_used=12,
                         timings_ms={'culling': 5.0, 'polygon': 1.5})
    assert {'frame_id', 'stamp_ns', 'polygon', 'area_m2', 'perimeter_m', 'frames_in', 'keyframes_used',
            'timings_ms'} <= set(doc)
    assert doc['frame_id'] == 'map' and doc['stamp_ns'] == 123 and isinstance(doc['stamp_ns'], int)
    assert doc['polygon'] == POLYGON_N2.tolist() and doc['polygon'][0] != doc['polygon'][-1]
    assert doc['area_m2'] == pytest.approx(6.0) and doc['perimeter_m'] == pytest.approx(10.0)
    assert doc['timings_ms'] == {'culling': 5.0, 'polygon': 1.5}
    assert [w['measured'] for w in doc['walls']] == [True, True, False, True]
    json.dumps(doc)     # plain JSON types only


def test_write_then_read_round_trip_and_ground_truth_schema(tmp_path):
    path = tmp_path / 'sub' / 'perimeter.json'
    write_perimeter_json(path, ESTIMATE, stamp_ns=1, frames_in=2, keyframes_used=1, timings_ms={})
    np.testing.assert_allclose(read_polygon_json(path), POLYGON_N2)
    gt = tmp_path / 'gt.json'
    gt.write_text(json.dumps({'frame_id': 'map', 'polygon': POLYGON_N2.tolist(), 'height': 2.6}))
    np.testing.assert_allclose(read_polygon_json(gt), POLYGON_N2)


@pytest.mark.parametrize('content, message', [
    ('not json', 'not readable JSON'),
    ('[1, 2]', 'no "polygon"'),
    ('{"polygon": [[0, 0], [1, 1]]}', '>= 3 finite'),
    ('{"polygon": [["a", 0], [1, 1], [2, 2]]}', 'not a list'),
    ('{"frame_id": "odom", "polygon": [[0, 0], [1, 0], [1, 1]]}', 'frame'),
])
def test_bad_polygon_files_raise_input_error(tmp_path, content, message):
    path = tmp_path / 'bad.json'
    path.write_text(content)
    with pytest.raises(InputError, match=message):
        read_polygon_json(path)
    with pytest.raises(InputError, match='no such file'):
        read_polygon_json(tmp_path / 'missing.json')


def test_plot_topdown_writes_a_png(tmp_path):
    rng = np.random.default_rng(0)
    path = tmp_path / 'top.png'
    plot_topdown(path, wall_points_n3=rng.random((500, 3)) * 3, polygon_n2=POLYGON_N2,
                 camera_xyz_n3=rng.random((20, 3)), gt_polygon_n2=POLYGON_N2 + 0.1, title='test')
    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    plot_topdown(tmp_path / 'empty.png')
    assert (tmp_path / 'empty.png').stat().st_size > 0
