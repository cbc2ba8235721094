import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from perimeter_nodes.cli import main as cli
from perimeter_nodes.core.errors import InputError
from perimeter_nodes.core.io.export import export
from perimeter_nodes.core.navigation.grid import FREE, OCCUPIED, UNKNOWN, polygon_to_grid

L_ROOM = np.array([[0, 0], [6, 0], [6, 3], [3, 3], [3, 5], [0, 5]], float)


def test_grid_walls_interior_outside():
    grid = polygon_to_grid(L_ROOM, resolution_m=0.05, margin_m=1.0, wall_thickness_m=0.1)
    cell = lambda x, y: grid.cells_hw[tuple(grid.world_to_cell(np.array([[x, y]]))[0])]
    assert cell(1.0, 1.0) == FREE and cell(4.5, 1.5) == FREE
    assert cell(4.5, 4.0) == UNKNOWN and cell(-0.5, 2.0) == UNKNOWN  # the L's notch and outside
    assert cell(3.0, 4.0) == OCCUPIED and cell(6.0, 1.5) == OCCUPIED and cell(1.0, 0.0) == OCCUPIED
    free_area = (grid.cells_hw == FREE).sum() * 0.05 ** 2
    assert abs(free_area - (24.0 - 22.0 * 0.05)) < 0.6  # 24 m2 less half the 0.1 m wall along 22 m
    with pytest.raises(InputError):
        polygon_to_grid(L_ROOM[:2])


def test_a_grid_too_large_at_its_resolution_is_made_coarser_not_refused():
    hall = np.array([[0, 0], [70, 0], [70, 70], [0, 70]], float)     # 72 m x 72 m at 1 cm: 52 M cells
    grid = polygon_to_grid(hall, resolution_m=0.01, margin_m=1.0, wall_thickness_m=0.1)
    assert grid.cells_hw.size <= 20_000_000 and 0.016 <= grid.resolution_m <= 0.03
    cell = lambda x, y: grid.cells_hw[tuple(grid.world_to_cell(np.array([[x, y]]))[0])]
    assert cell(35.0, 35.0) == FREE and cell(70.0, 20.0) == OCCUPIED and cell(-0.5, 3.0) == UNKNOWN
    assert polygon_to_grid(L_ROOM, resolution_m=0.05).resolution_m == 0.05     # unchanged when it fits


def test_exports_parse(tmp_path):
    gj = json.loads(export(L_ROOM, 'geojson', {'area_m2': 24.0}))
    ring = gj['features'][0]['geometry']['coordinates'][0]
    assert ring[0] == ring[-1] and len(ring) == 7
    svg = ET.fromstring(export(L_ROOM, 'svg'))
    assert svg.tag.endswith('svg') and len(svg[0][0].attrib['points'].split()) == 6   # PERIMETER group
    import io
    import ezdxf
    dxf = ezdxf.read(io.StringIO(export(L_ROOM, 'dxf')))
    outline = dxf.modelspace().query('LWPOLYLINE[layer=="PERIMETER"]')
    assert len(outline) == 1 and outline[0].closed and np.allclose([p[:2] for p in outline[0].get_points()], L_ROOM)
    with pytest.raises(InputError, match='unknown export format'):
        export(L_ROOM, 'kml')


def test_export_command(tmp_path):
    src = tmp_path / 'perimeter.json'
    src.write_text(json.dumps({'frame_id': 'map', 'polygon': L_ROOM.tolist(), 'area_m2': 24.0}))
    for fmt in ('geojson', 'svg', 'dxf'):
        assert cli(['export', str(src), '--format', fmt]) == 0
        assert (tmp_path / f'perimeter.{fmt}').stat().st_size > 100


def test_the_keepout_mask_frees_the_room_and_occupies_the_rest():
    from perimeter_nodes.core.navigation.grid import keepout_mask
    L = np.array([[0, 0], [4, 0], [4, 2], [2, 2], [2, 4], [0, 4.0]])
    grid = polygon_to_grid(L, 0.05, wall_thickness_m=0.1)
    mask = keepout_mask(grid)
    assert mask.origin_xy_m == grid.origin_xy_m and mask.cells_hw.shape == grid.cells_hw.shape
    assert set(np.unique(mask.cells_hw).tolist()) == {FREE, OCCUPIED}
    r, c = mask.world_to_cell(np.array([[1.0, 1.0], [3.0, 3.0], [3.0, 1.0]])).T
    assert mask.cells_hw[r, c].tolist() == [FREE, OCCUPIED, FREE]    # inside, the L's missing corner, inside
    free_m2 = (mask.cells_hw == FREE).sum() * 0.05 ** 2      # 12 m2, less the inner half of 16 m of wall
    assert 12.0 - 16 * 0.1 < free_m2 < 12.0 - 16 * 0.03, free_m2


def test_nav2_vector_objects_are_one_free_polygon_per_room(tmp_path):
    import yaml
    square = np.array([[0, 0], [3, 0], [3, 2], [0, 2.0]])
    doc = yaml.safe_load(export(square, 'nav2-vo', {'frame_id': 'map'}))
    server = doc['vector_object_server']['ros__parameters']
    assert server['shapes'] == ['room_0'] and server['default_value'] == 100
    room = server['room_0']
    assert room['type'] == 'polygon' and room['closed'] is True and room['value'] == 0 and room['frame_id'] == 'map'
    assert np.allclose(np.reshape(room['points'], (-1, 2)), square)
    assert doc['costmap_filter_info_server']['ros__parameters']['mask_topic'] == server['map_topic']
    path = tmp_path / 'perimeter.json'
    path.write_text(json.dumps({'frame_id': 'map', 'polygon': square.tolist()}))
    assert cli(['export', str(path), '--format', 'nav2-vo']) == 0
    assert yaml.safe_load((tmp_path / 'perimeter.yaml').read_text())['vector_object_server']
