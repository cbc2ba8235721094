"""`perimeter from-cloud` and `perimeter eval` through the CLI, and read_cloud (with a fuzz test)."""
import json

import numpy as np
import open3d as o3d
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from perimeter_nodes.cli import main
from perimeter_nodes.core.errors import InputError
from perimeter_nodes.core.io.clouds import read_cloud
from perimeter_nodes.core.synthetic.clouds import sample_room_cloud
from perimeter_nodes.core.synthetic.rooms import sample_floorplan


@pytest.fixture(scope='module')
def room():
    rng = np.random.default_rng(11)
    plan = sample_floorplan(rng, kind='L')
    return sample_room_cloud(plan, rng, n_points=30_000, noise_m=0.01, n_cylinder_deletions=2, clutter=True)


def _gt_file(tmp_path, plan):
    path = tmp_path / 'gt.json'
    path.write_text(json.dumps({'frame_id': 'map', 'polygon': plan.polygon_n2.tolist(), 'height': plan.height_m}))
    return path


def test_from_cloud_npy_writes_json_and_png_and_eval_scores_it(tmp_path, room, capsys):
    cloud = tmp_path / 'room.npy'
    np.save(cloud, room.points_n3.astype(np.float32))
    out = tmp_path / 'out'
    assert main(['from-cloud', str(cloud), '--out', str(out)]) == 0
    doc = json.loads((out / 'perimeter.json').read_text())
    assert doc['frame_id'] == 'map' and len(doc['polygon']) == len(room.plan.polygon_n2)
    assert set(doc['timings_ms']) == {'culling', 'clustering', 'polygon', 'rooms'}
    assert len(doc['rooms']) == 1 and doc['wall_height_m'] > 2.0
    assert (out / 'perimeter.png').read_bytes()[:4] == b'\x89PNG'
    capsys.readouterr()
    assert main(['eval', str(out / 'perimeter.json'), str(_gt_file(tmp_path, room.plan)), '--json']) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics['iou'] > 0.97 and metrics['f1_05'] == 1.0
    assert main(['eval', str(out / 'perimeter.json'), str(_gt_file(tmp_path, room.plan))]) == 0
    assert '2D IoU' in capsys.readouterr().out


def test_from_cloud_reads_ply_pcd_and_yup_bin_with_colours(tmp_path, room):
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(room.points_n3)
    polygons = []
    for name in ('room.ply', 'room.pcd'):
        o3d.io.write_point_cloud(str(tmp_path / name), pcd)
        assert main(['from-cloud', str(tmp_path / name), '--out', str(tmp_path / name[-3:])]) == 0
        polygons.append(json.loads((tmp_path / name[-3:] / 'perimeter.json').read_text())['polygon'])
    yup_n3 = np.column_stack([room.points_n3[:, 0], room.points_n3[:, 2], -room.points_n3[:, 1]])
    rgb_n3 = np.random.default_rng(0).integers(0, 256, (len(yup_n3), 3))
    np.column_stack([yup_n3, rgb_n3]).astype('<f4').tofile(tmp_path / 'room.bin')
    assert main(['from-cloud', str(tmp_path / 'room.bin'), '--up', 'y', '--orientation', 'manhattan',
                 '--out', str(tmp_path / 'bin')]) == 0
    polygons.append(json.loads((tmp_path / 'bin' / 'perimeter.json').read_text())['polygon'])
    for polygon in polygons:
        assert len(polygon) == len(room.plan.polygon_n2)
        assert np.abs(np.array(polygon).mean(axis=0) - np.array(polygons[0]).mean(axis=0)).max() < 0.05


def test_nan_rows_are_dropped(tmp_path, room):
    points_n3 = room.points_n3.copy()
    points_n3[::7, 1] = np.nan
    np.save(tmp_path / 'nan.npy', points_n3)
    loaded = read_cloud(tmp_path / 'nan.npy')
    assert np.isfinite(loaded).all() and len(loaded) == len(points_n3) - len(points_n3[::7])
    assert main(['from-cloud', str(tmp_path / 'nan.npy'), '--out', str(tmp_path / 'o')]) == 0


def _line_cloud(n=5000):
    rng = np.random.default_rng(1)
    return np.column_stack([rng.uniform(0, 5, n), rng.normal(0, 0.01, n), rng.uniform(0.2, 2.2, n)])


def _floor_cloud(n=5000):
    rng = np.random.default_rng(2)
    return np.column_stack([rng.uniform(0, 5, n), rng.uniform(0, 4, n), rng.normal(0, 0.005, n)])


@pytest.mark.parametrize('make, extra, message', [
    (lambda p: p.write_bytes(b''), [], 'empty'),
    (lambda p: np.save(p, np.zeros((0, 3))), [], 'no finite point'),
    (lambda p: np.save(p, _line_cloud()), [], 'one line|one wall'),
    (lambda p: np.save(p, np.full((10, 3), np.nan)), [], 'no finite point'),
    (lambda p: np.save(p, np.zeros((10, 4))), [], r'shape \(n, 3\)'),
    (lambda p: np.save(p, _line_cloud()), ['--max-bytes', '100'], 'over the limit'),
    (lambda p: np.save(p, _floor_cloud()), [], 'no point lies on a vertical surface'),
    (lambda p: np.save(p, 1000.0 * _line_cloud()), [], r'span \d+ m in height.*--scale'),
    (lambda p: np.save(p, _line_cloud()), ['--scale', '0'], 'positive factor'),
])
def test_bad_clouds_exit_non_zero_with_a_message(tmp_path, capsys, make, extra, message):
    path = tmp_path / 'bad.npy'
    make(path)
    assert main(['from-cloud', str(path), '--out', str(tmp_path / 'out'), *extra]) == 2
    err = capsys.readouterr().err
    assert 'perimeter from-cloud: error:' in err
    assert __import__('re').search(message, err)
    assert not (tmp_path / 'out' / 'perimeter.json').exists()


def test_missing_file_and_unknown_suffix(tmp_path, capsys):
    assert main(['from-cloud', str(tmp_path / 'nope.ply'), '--out', str(tmp_path)]) == 2
    assert 'no such file' in capsys.readouterr().err
    (tmp_path / 'cloud.xyz').write_text('1 2 3\n')
    assert main(['from-cloud', str(tmp_path / 'cloud.xyz'), '--out', str(tmp_path)]) == 2
    assert 'unknown point-cloud format' in capsys.readouterr().err


def test_one_wall_only_cloud_is_refused(tmp_path, capsys):
    rng = np.random.default_rng(2)
    wall_n3 = np.column_stack([rng.uniform(0, 5, 8000), rng.normal(0, 0.01, 8000), rng.uniform(0, 2.5, 8000)])
    stub_n3 = np.column_stack([rng.normal(0, 0.01, 300), rng.uniform(0, 0.3, 300), rng.uniform(0, 2.5, 300)])
    np.save(tmp_path / 'wall.npy', np.vstack([wall_n3, stub_n3]))
    assert main(['from-cloud', str(tmp_path / 'wall.npy'), '--out', str(tmp_path / 'o')]) == 2
    assert 'wall' in capsys.readouterr().err


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(payload=st.binary(max_size=600), suffix=st.sampled_from(['.ply', '.pcd', '.npy', '.bin']))
def test_fuzz_read_cloud_random_bytes_raise_input_error_or_return_finite_points(tmp_path, payload, suffix):
    path = tmp_path / f'fuzz{suffix}'
    path.write_bytes(payload)
    try:
        points_n3 = read_cloud(path)
    except InputError:
        return
    assert points_n3.ndim == 2 and points_n3.shape[1] == 3 and len(points_n3) > 0
    assert np.isfinite(points_n3).all()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(shape=st.lists(st.integers(0, 7), min_size=0, max_size=3),
       dtype=st.sampled_from(['<f4', '<f8', '<i4', '|u1', '|b1', '<c8', '<U3']))
def test_fuzz_read_cloud_npy_of_any_shape_and_dtype(tmp_path, shape, dtype):
    path = tmp_path / 'fuzz.npy'
    np.save(path, np.zeros(shape, dtype=dtype))
    try:
        points_n3 = read_cloud(path)
    except InputError:
        return
    assert points_n3.shape[1] == 3 and len(points_n3) > 0


def test_from_cloud_viewpoints_place_a_wall_the_cloud_misses(tmp_path, capsys):
    rng = np.random.default_rng(5)
    segments = [((0, 0), (3.0, 0)), ((0, 4.0), (3.0, 4.0)), ((0, 0), (0, 4.0))]   # a 6 x 4 m room, x < 3 seen
    points_n3 = np.concatenate([np.column_stack([np.asarray(a) + rng.random((1500, 1)) * (np.asarray(b) - np.asarray(a)),
                                                 rng.uniform(0.0, 2.5, 1500)]) for a, b in segments])
    np.save(tmp_path / 'walls.npy', points_n3.astype(np.float32))
    np.save(tmp_path / 'cameras.npy', np.array([[1.0, 2.0, 1.5], [3.0, 2.2, 1.5], [5.0, 1.8, 1.5]], np.float32))
    for name, extra in (('plain', []), ('viewpoints', ['--viewpoints', str(tmp_path / 'cameras.npy')])):
        assert main(['from-cloud', str(tmp_path / 'walls.npy'), '--out', str(tmp_path / name), *extra]) == 0
    right_x = {name: max(x for x, _ in json.loads((tmp_path / name / 'perimeter.json').read_text())['polygon'])
               for name in ('plain', 'viewpoints')}
    assert right_x['plain'] < 3.3 and right_x['viewpoints'] == pytest.approx(5.3, abs=0.08)
    assert main(['from-cloud', str(tmp_path / 'walls.npy'), '--out', str(tmp_path / 'bad'),
                 '--viewpoints', str(tmp_path / 'missing.npy')]) != 0
    assert 'missing.npy: no such file' in capsys.readouterr().err


def test_a_cloud_in_millimetres_reads_with_scale(tmp_path, room, capsys):
    np.save(tmp_path / 'mm.npy', (1000.0 * room.points_n3).astype(np.float32))
    assert main(['from-cloud', str(tmp_path / 'mm.npy'), '--out', str(tmp_path / 'out'), '--scale', '0.001',
                 '--no-rooms']) == 0
    doc = json.loads((tmp_path / 'out' / 'perimeter.json').read_text())
    assert len(doc['polygon']) == len(room.plan.polygon_n2)
    assert np.abs(np.asarray(doc['polygon'])).max() < 100      # metres
