"""Rooms, doors, windows and passages from wall clouds (core/rooms), on synthetic apartments and
houses."""
import io
import json

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from perimeter_nodes.core.errors import InputError
from perimeter_nodes.core.rooms.evaluation import OpeningTruth, score_layout
from perimeter_nodes.core.rooms.layout import RoomLayout
from perimeter_nodes.core.rooms.segmentation import RoomsConfig, find_rooms
from perimeter_nodes.core.synthetic.apartment import sample_apartment, sample_apartment_cloud
from perimeter_nodes.core.synthetic.clouds import sample_room_cloud
from perimeter_nodes.core.synthetic.house import sample_house
from perimeter_nodes.core.synthetic.rooms import sample_floorplan


def _truth(apartment):
    return ([r.polygon_n2 for r in apartment.rooms],
            [OpeningTruth(o.kind, o.p0_2, o.p1_2) for o in apartment.openings])


@pytest.fixture(scope='module')
def apartment_and_layout():
    apartment = sample_apartment(np.random.default_rng(21))
    cloud = sample_apartment_cloud(apartment, np.random.default_rng(22))
    return apartment, find_rooms(cloud.points_n3)


def test_the_apartment_generator_makes_joined_rooms_with_openings():
    for seed in range(6):
        apartment = sample_apartment(np.random.default_rng(seed))
        assert 4 <= len(apartment.rooms) <= 8
        shapes = [Polygon(r.polygon_n2) for r in apartment.rooms]
        assert all(s.is_valid and s.exterior.is_ccw for s in shapes)
        for i in range(len(shapes)):
            for j in range(i + 1, len(shapes)):
                assert shapes[i].intersection(shapes[j]).area < 1e-6      # rooms do not overlap
        kinds = {o.kind for o in apartment.openings}
        assert {'door', 'window', 'opening'} <= kinds
        doors = [o for o in apartment.openings if o.kind in ('door', 'opening')]
        assert all(1 <= len(o.rooms) <= 2 for o in apartment.openings)
        # Every room is reachable from the living space through doors and passages.
        reached, frontier = set(), {next(r.id for r in apartment.rooms if r.name == 'living')}
        while frontier:
            reached |= frontier
            frontier = {i for o in doors if set(o.rooms) & reached for i in o.rooms} - reached
        assert reached == {r.id for r in apartment.rooms}
    a, b = sample_apartment(np.random.default_rng(3)), sample_apartment(np.random.default_rng(3))
    assert np.array_equal(a.outline_n2, b.outline_n2)                  # deterministic


def _outside_rooms_and_doorways(floor, xy_n2: np.ndarray) -> np.ndarray:
    """(n,) bool: the points of xy_n2 that are in no room and no doorway (in a wall)."""
    rooms = shapely.union_all([Polygon(r.polygon_n2) for r in floor.rooms]).buffer(0.02)
    doors = shapely.union_all([shapely.LineString([o.p0_2, o.p1_2]).buffer(0.3) for o in floor.openings
                               if o.kind != 'window'])
    return ~shapely.contains_xy(rooms, xy_n2[:, 0], xy_n2[:, 1]) & ~shapely.contains_xy(doors, xy_n2[:, 0], xy_n2[:, 1])


def test_the_house_generator_makes_a_floor_of_many_joined_rooms():
    for seed in range(4):
        house = sample_house(np.random.default_rng(seed))
        assert 10 <= len(house.rooms) <= 17
        names = [r.name for r in house.rooms]
        assert names.count('garage') == names.count('living') == 1 and 'bathroom' in names and 'bedroom' in names
        shapes = [Polygon(r.polygon_n2) for r in house.rooms]
        assert all(s.is_valid and s.exterior.is_ccw for s in shapes)
        for i in range(len(shapes)):
            for j in range(i + 1, len(shapes)):
                assert shapes[i].intersection(shapes[j]).area < 1e-6
        outline = Polygon(house.outline_n2)
        assert sum(s.area for s in shapes) == pytest.approx(outline.area, rel=0.15)   # the rooms fill the floor
        garage = names.index('garage')
        assert any(o.kind == 'door' and o.rooms == (garage,) and o.width_m >= 2.4 for o in house.openings)
        for o in house.openings:        # each opening lies on its wall, between its ends
            wall = house.walls[o.wall]
            for p in (o.p0_2, o.p1_2):
                along = np.dot(p - wall.start_2, wall.end_2 - wall.start_2) / wall.length_m
                assert -1e-6 <= along <= wall.length_m + 1e-6
        doors = [set(o.rooms) for o in house.openings if o.kind != 'window' and len(o.rooms) == 2]
        reached, frontier = set(), {names.index('living')}
        while frontier:
            reached |= frontier
            frontier = {i for d in doors if d & reached for i in d} - reached
        assert reached == set(range(len(house.rooms)))


def test_every_room_of_a_house_is_found_with_its_doors_and_windows():
    """A house (an L-shaped footprint, a double garage door, an open plan of several arms, halls,
    closets; not a corridor with rooms beside it), sampled sparse and noisy: its rooms, doors and
    windows."""
    house = sample_house(np.random.default_rng(42))
    living = next(r for r in house.rooms if r.name == 'living')
    garage = next(r.id for r in house.rooms if r.name == 'garage')
    garage_door = next(o for o in house.openings if o.rooms == (garage,) and o.kind == 'door')
    assert len(house.outline_n2) == 6 and len(living.polygon_n2) >= 8 and garage_door.width_m > 4.0
    cloud = sample_apartment_cloud(house, np.random.default_rng(32), n_points=150_000, noise_m=0.02,
                                   outlier_fraction=0.03)
    layout = find_rooms(cloud.points_n3)
    metrics = score_layout(layout, *_truth(house))
    assert metrics.n_rooms == metrics.n_true_rooms == metrics.rooms_found
    assert min(metrics.best_iou_per_room) >= 0.9 and metrics.mean_best_iou >= 0.97, metrics.best_iou_per_room
    for kind, least in (('door', 0.9), ('window', 0.8)):       # a small high bathroom window may be missed
        assert metrics.openings[kind]['precision'] >= least and metrics.openings[kind]['recall'] >= least, metrics
    assert any(o.kind == 'door' and np.linalg.norm(o.midpoint_2 - garage_door.midpoint_2) < 0.3
               and abs(o.width_m - garage_door.width_m) < 0.3 for o in layout.openings)


def test_every_room_door_window_and_passage_of_an_apartment_is_found(apartment_and_layout):
    apartment, layout = apartment_and_layout
    metrics = score_layout(layout, *_truth(apartment))
    assert metrics.n_rooms == metrics.n_true_rooms == metrics.rooms_found
    assert metrics.mean_best_iou >= 0.95, metrics.best_iou_per_room
    for kind in ('door', 'window', 'opening'):
        assert metrics.openings[kind]['precision'] >= 0.9 and metrics.openings[kind]['recall'] >= 0.9, (kind, metrics)
    shapes = [Polygon(r.polygon_n2) for r in layout.rooms]
    assert all(s.is_valid and s.exterior.is_ccw for s in shapes)
    assert all(shapes[i].intersection(shapes[j]).area < 0.01 for i in range(len(shapes))
               for j in range(i + 1, len(shapes)))
    doors = [o for o in layout.openings if o.kind == 'door']
    assert all(0.0 <= o.bottom_m < 0.05 and 1.8 < o.top_m < 2.3 for o in doors)
    assert sum(len(o.rooms) == 2 for o in doors) >= len(doors) - 1     # all but the front door join two rooms
    windows = [o for o in layout.openings if o.kind == 'window']
    assert all(0.6 < o.bottom_m < 1.2 and 1.7 < o.top_m < 2.4 for o in windows)
    # Interior walls are seen from both sides: the rooms across them, and their thickness.
    shared = [w for r in layout.rooms for w in r.walls if w.room is not None]
    assert len(shared) >= len(layout.rooms)
    true_thickness = min(w.thickness_m for w in apartment.walls if not w.exterior)
    assert all(abs(w.thickness_m - true_thickness) < 0.06 for w in shared)


def test_a_sparse_noisy_cluttered_cloud_still_splits_into_its_rooms():
    apartment = sample_apartment(np.random.default_rng(31))
    cloud = sample_apartment_cloud(apartment, np.random.default_rng(32), n_points=120_000, noise_m=0.02,
                                   outlier_fraction=0.03)
    metrics = score_layout(find_rooms(cloud.points_n3), *_truth(apartment))
    assert metrics.rooms_found >= metrics.n_true_rooms - 1 and metrics.mean_best_iou >= 0.85, metrics
    assert metrics.openings['door']['recall'] >= 0.7 and metrics.openings['door']['precision'] >= 0.7


def test_a_single_room_is_one_room_with_its_doors_and_windows():
    for seed, kind in ((11, 'rectangle'), (12, 'L'), (13, 'angled45')):
        plan = sample_floorplan(np.random.default_rng(seed), kind=kind)
        cloud = sample_room_cloud(plan, np.random.default_rng(seed + 100), n_points=100_000)
        layout = find_rooms(cloud.points_n3)
        n = len(plan.polygon_n2)
        truth = []
        for o in plan.openings:
            a_2, b_2 = plan.polygon_n2[o.edge_index], plan.polygon_n2[(o.edge_index + 1) % n]
            d_2 = (b_2 - a_2) / np.linalg.norm(b_2 - a_2)
            truth.append(OpeningTruth(o.kind, a_2 + o.start_m * d_2, a_2 + (o.start_m + o.width_m) * d_2))
        metrics = score_layout(layout, [plan.polygon_n2], truth)
        assert metrics.n_rooms == 1 and metrics.mean_best_iou > 0.97, (kind, metrics)
        for kind_ in ('door', 'window'):
            assert metrics.openings[kind_]['recall'] == 1.0 and metrics.openings[kind_]['precision'] == 1.0, metrics


def test_a_notch_between_two_wings_is_outside_not_a_room():
    plan = sample_floorplan(np.random.default_rng(1), kind='U')
    cloud = sample_room_cloud(plan, np.random.default_rng(2), n_points=100_000)
    layout = find_rooms(cloud.points_n3)
    assert len(layout.rooms) == 1 and not [o for o in layout.openings if o.kind == 'opening']


def _faces(rng, faces, per_m2=1500):
    """Points on vertical wall faces: (x0, y0, x1, y1, z0, z1) each."""
    out = []
    for x0, y0, x1, y1, z0, z1 in faces:
        n = int(per_m2 * np.hypot(x1 - x0, y1 - y0) * (z1 - z0))
        t, z = rng.uniform(0, 1, n), rng.uniform(z0, z1, n)
        out.append(np.column_stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0), z]))
    return np.vstack(out) + rng.normal(0, 0.005, (sum(len(o) for o in out), 3))


def _two_rooms(rng, second_y1, second_faces):
    """Room A (0..4 x 0..3) and a room B north of it behind a wall 0.12 m thick (y 3.0 to 3.12),
    2.6 m high, with a door (x 0.5 to 1.1, head 2.0) through it; A's faces all seen, B's given."""
    a = [(0, 0, 4, 0, 0, 2.6), (0, 0, 0, 3, 0, 2.6), (4, 0, 4, 3, 0, 2.6),
         (0, 3, 0.5, 3, 0, 2.6), (1.1, 3, 4, 3, 0, 2.6), (0.5, 3, 1.1, 3, 2.0, 2.6),
         (0, 3.12, 0, second_y1, 0, 2.6), (0, second_y1, 4, second_y1, 0, 2.6), (4, 3.12, 4, second_y1, 0, 2.6)]
    return _faces(rng, a + second_faces)


def test_a_closet_looked_into_from_its_door_is_set_back_behind_the_wall_seen_from_outside():
    """A closet's inner face of the wall its door is in is never seen by a camera standing in the
    door: the face found there is the room's outside. With the cameras given, the closet's edge
    moves back by a wall's thickness; without them it stays on the face seen."""
    rng = np.random.default_rng(5)
    points = _two_rooms(rng, 3.9, [])          # B (the closet) seen from its door: no inner face of y = 3.12
    closet = Polygon([(0, 3.12), (4, 3.12), (4, 3.9), (0, 3.9)])
    cameras_n2 = np.array([[2.0, 1.5], [1.0, 2.2], [3.0, 1.0], [0.8, 3.06]])
    config = RoomsConfig(scan=True)

    def closet_iou(viewpoints_n2):
        layout = find_rooms(points, config, 0.0, viewpoints_n2)
        assert len(layout.rooms) == 2
        found = max((Polygon(r.polygon_n2) for r in layout.rooms), key=lambda q: q.intersection(closet).area)
        return found.intersection(closet).area / found.union(closet).area
    assert closet_iou(cameras_n2) > 0.97
    assert closet_iou(None) < 0.9
    assert closet_iou(np.vstack([cameras_n2, [[2.0, 3.5]]])) < 0.9      # a camera in it: its own face was not there


def test_a_wall_face_not_seen_behind_furniture_is_no_doorway_where_its_other_face_is_seen():
    """Room B's face of the wall it shares with A is hidden below 1.9 m over 0.8 m (a wardrobe
    not in the cloud), and seen only up to 2.2 m above it; A's face is whole there: one door (the
    real one), not two."""
    rng = np.random.default_rng(6)
    b = [(0, 3.12, 0.5, 3.12, 0, 2.6), (1.1, 3.12, 2.0, 3.12, 0, 2.6), (2.0, 3.12, 2.8, 3.12, 1.9, 2.2),
         (2.8, 3.12, 4, 3.12, 0, 2.6), (0.5, 3.12, 1.1, 3.12, 2.0, 2.6)]
    layout = find_rooms(_two_rooms(rng, 6.0, b), RoomsConfig(scan=True), 0.0,
                        np.array([[2.0, 1.5], [0.8, 3.06], [2.0, 4.5]]))
    assert len(layout.rooms) == 2
    doors = [o for o in layout.openings if o.kind in ('door', 'opening')]
    assert len(doors) == 1 and abs(doors[0].midpoint_2[0] - 0.8) < 0.15, doors


def test_the_perimeter_closes_a_room_whose_walls_a_scan_saw_in_part():
    """A 5 x 4 m room whose north wall was seen only over its first metre (x 0 to 1): the walls
    leave it open, so without its perimeter it is no room; inside the perimeter it is."""
    rng = np.random.default_rng(7)
    points = _faces(rng, [(0, 0, 5, 0, 0, 2.6), (0, 0, 0, 4, 0, 2.6), (5, 0, 5, 4, 0, 2.6), (0, 4, 1, 4, 0, 2.6)])
    room = Polygon([(0, 0), (5, 0), (5, 4), (0, 4)])
    cameras_n2 = np.array([[2.5, 2.0], [1.5, 1.0], [3.5, 3.0]])
    assert find_rooms(points, RoomsConfig(scan=True), 0.0, cameras_n2).rooms == ()
    layout = find_rooms(points, RoomsConfig(scan=True), 0.0, cameras_n2, np.array(room.exterior.coords[:-1]))
    assert len(layout.rooms) == 1
    found = Polygon(layout.rooms[0].polygon_n2)
    assert found.intersection(room).area / found.union(room).area > 0.95


def test_a_walled_space_no_camera_entered_and_no_door_leads_into_is_no_room():
    """Room A with a box 1.2 x 1.5 m walled to the ceiling on all sides against its east wall (a
    built-in cupboard seen from outside, or furniture read as walls): with the cameras known it is
    left out; without them (a bare wall cloud) it stays a room."""
    rng = np.random.default_rng(8)
    points = _faces(rng, [(0, 0, 5, 0, 0, 2.6), (0, 0, 0, 4, 0, 2.6), (5, 0, 5, 4, 0, 2.6), (0, 4, 5, 4, 0, 2.6),
                          (3.8, 1.0, 5, 1.0, 0, 2.6), (3.8, 2.5, 5, 2.5, 0, 2.6), (3.8, 1.0, 3.8, 2.5, 0, 2.6)])
    cameras_n2 = np.array([[2.0, 2.0], [1.0, 1.0], [3.0, 3.5]])
    with_cameras = find_rooms(points, RoomsConfig(scan=True), 0.0, cameras_n2)
    assert len(with_cameras.rooms) == 1 and Polygon(with_cameras.rooms[0].polygon_n2).area > 15
    assert len(find_rooms(points, RoomsConfig(scan=True), 0.0).rooms) == 2


def test_bad_clouds_are_refused_with_a_reason():
    with pytest.raises(InputError, match='at least 100'):
        find_rooms(np.zeros((10, 3)))
    flat = np.random.default_rng(0).uniform(0, 5, size=(5000, 3)) * [1, 1, 0.1]
    with pytest.raises(InputError, match='up axis'):
        find_rooms(flat)
    with pytest.raises(InputError, match='shape'):
        find_rooms(np.zeros((100, 2)))
    with pytest.raises(ValueError, match='door_width_m'):
        RoomsConfig(door_width_m=(2.0, 1.0))


def test_the_layout_survives_json_and_lists_each_wall_once(apartment_and_layout):
    _, layout = apartment_and_layout
    doc = json.loads(json.dumps(layout.to_json()))
    again = RoomLayout.from_json(doc)
    assert [r.id for r in again.rooms] == [r.id for r in layout.rooms]
    assert all(np.allclose(a.polygon_n2, b.polygon_n2, atol=1e-3) for a, b in zip(again.rooms, layout.rooms))
    assert [(o.kind, o.rooms) for o in again.openings] == [(o.kind, o.rooms) for o in layout.openings]
    assert again.wall_top_m == pytest.approx(layout.wall_top_m, abs=1e-3)
    segments = layout.wall_segments(0.2)
    n_edges = sum(len(r.walls) for r in layout.rooms)
    n_shared = sum(w.room is not None for r in layout.rooms for w in r.walls)
    assert n_edges - n_shared <= len(segments) < n_edges                   # shared walls once


def test_exports_hold_the_rooms_and_openings(apartment_and_layout):
    import ezdxf
    import ifcopenshell
    import xml.etree.ElementTree as ET
    from perimeter_nodes.core.io.export import export
    apartment, layout = apartment_and_layout
    n_doors = sum(o.kind == 'door' for o in layout.openings)
    n_windows = sum(o.kind == 'window' for o in layout.openings)

    model = ifcopenshell.file.from_string(export(apartment.outline_n2, 'ifc', layout=layout))
    assert model.schema == 'IFC4'
    assert len(model.by_type('IfcSpace')) == len(layout.rooms)
    assert len(model.by_type('IfcDoor')) == n_doors and len(model.by_type('IfcWindow')) == n_windows
    assert len(model.by_type('IfcOpeningElement')) == len(layout.openings)
    assert len(model.by_type('IfcWall')) == len(layout.wall_segments(0.2))
    for filling in model.by_type('IfcDoor') + model.by_type('IfcWindow'):
        void = filling.FillsVoids[0].RelatingOpeningElement
        assert void.VoidsElements[0].RelatingBuildingElement.is_a('IfcWall')
        assert filling.OverallHeight > 0.3 and filling.OverallWidth > 0.3
    assert {s.Name for s in model.by_type('IfcSpace')} == {f'room {r.id}' for r in layout.rooms}

    dxf = ezdxf.read(io.StringIO(export(apartment.outline_n2, 'dxf', layout=layout)))
    count = lambda layer: len(dxf.modelspace().query(f'*[layer=="{layer}"]'))
    assert count('ROOMS') == len(layout.rooms) and count('DOORS') == n_doors and count('WINDOWS') == n_windows
    assert count('PERIMETER') == 1 and count('WALLS') == sum(len(r.walls) for r in layout.rooms)

    features = json.loads(export(apartment.outline_n2, 'geojson', layout=layout))['features']
    kinds = [f['properties']['kind'] for f in features]
    assert kinds.count('room') == len(layout.rooms) and kinds.count('door') == n_doors and kinds[0] == 'perimeter'

    svg = ET.fromstring(export(apartment.outline_n2, 'svg', layout=layout))
    groups = {g.attrib['id']: g for g in svg if g.tag.endswith('g')}
    assert len(groups['ROOMS']) == len(layout.rooms) and len(groups['DOORS']) == n_doors


def test_from_cloud_writes_rooms_that_export_reads(tmp_path):
    from perimeter_nodes.cli import main as cli
    apartment = sample_apartment(np.random.default_rng(41))
    cloud = sample_apartment_cloud(apartment, np.random.default_rng(42), n_points=200_000)
    np.save(tmp_path / 'walls.npy', cloud.points_n3.astype(np.float32))
    assert cli(['from-cloud', str(tmp_path / 'walls.npy'), '--out', str(tmp_path / 'out')]) == 0
    doc = json.loads((tmp_path / 'out' / 'perimeter.json').read_text())
    assert len(doc['rooms']) == len(apartment.rooms) and doc['openings'] and doc['polygon']
    assert score_layout(RoomLayout.from_json(doc), *_truth(apartment)).mean_best_iou > 0.9
    assert cli(['export', str(tmp_path / 'out' / 'perimeter.json'), '--format', 'ifc']) == 0
    assert (tmp_path / 'out' / 'perimeter.ifc').read_text().count('IFCSPACE(') == len(apartment.rooms)


def test_from_cloud_takes_a_whole_scan_with_floor_and_ceiling(tmp_path):
    """A scan exported whole holds the floor and the ceiling too: they are left out by their normals,
    so the rooms come out as from the walls alone (with them kept, the ceiling closes every room);
    a wall cloud's few such points are kept."""
    from perimeter_nodes.cli import main as cli
    from perimeter_nodes.core.io.clouds import without_horizontal_surfaces
    apartment = sample_apartment(np.random.default_rng(41))
    walls_n3 = sample_apartment_cloud(apartment, np.random.default_rng(42), n_points=200_000).points_n3
    scan_n3 = sample_apartment_cloud(apartment, np.random.default_rng(42), n_points=200_000,
                                     levels_fraction=0.75).points_n3
    assert without_horizontal_surfaces(walls_n3)[1] == 0      # a wall cloud is kept whole
    kept_n3, n_left_out = without_horizontal_surfaces(scan_n3)
    assert 0.97 * 150_000 < n_left_out < 150_000 + 0.05 * len(walls_n3)
    assert len(kept_n3) + n_left_out == len(scan_n3)
    np.save(tmp_path / 'scan.npy', scan_n3.astype(np.float32))
    assert cli(['from-cloud', str(tmp_path / 'scan.npy'), '--out', str(tmp_path / 'out')]) == 0
    doc = json.loads((tmp_path / 'out' / 'perimeter.json').read_text())
    assert len(doc['rooms']) == len(apartment.rooms)
    assert score_layout(RoomLayout.from_json(doc), *_truth(apartment)).mean_best_iou > 0.9
    assert cli(['from-cloud', str(tmp_path / 'scan.npy'), '--out', str(tmp_path / 'kept'), '--keep-horizontal']) == 0
    assert len(json.loads((tmp_path / 'kept' / 'perimeter.json').read_text()).get('rooms', [])) < len(apartment.rooms)


def test_room_ids_stay_with_their_rooms_across_updates(apartment_and_layout):
    import dataclasses
    from perimeter_nodes.core.rooms.layout import Room
    from perimeter_nodes.core.rooms.tracking import RoomTracker
    _, layout = apartment_and_layout
    tracker = RoomTracker()
    first = tracker.update(layout)
    assert [r.id for r in first.rooms] == list(range(len(layout.rooms)))
    # The next split finds the same rooms in another order, slightly moved, one room gone and a new one.
    moved = [Room(100 + k, r.polygon_n2 + 0.03, r.walls) for k, r in enumerate(reversed(first.rooms[1:]))]
    extra = Room(7, first.rooms[0].polygon_n2 + 50.0)
    second = tracker.update(dataclasses.replace(layout, rooms=tuple(moved + [extra]), openings=()))
    by_shape = {tuple(np.round(r.polygon_n2[0] - 0.03, 3)): r.id for r in second.rooms}
    for room in first.rooms[1:]:
        assert by_shape[tuple(np.round(room.polygon_n2[0], 3))] == room.id
    assert max(r.id for r in second.rooms) == len(layout.rooms)          # the new room: a fresh id
    assert tracker.removed == (first.rooms[0].id,)


def test_rooms_as_messages_and_markers(apartment_and_layout):
    from perimeter_nodes.core.io import messages
    _, layout = apartment_and_layout
    room = layout.rooms[0]
    raw = messages.serialize(messages.room_to_msg(room.polygon_n2, room.id, 123, 'map'))
    msg = messages.deserialize(raw, messages.POLYGON_INSTANCE_STAMPED)
    assert msg.polygon.id == room.id and msg.header.frame_id == 'map'
    assert np.allclose([[p.x, p.y] for p in msg.polygon.polygon.points], room.polygon_n2, atol=1e-5)
    markers = messages.support_markers(layout.rooms[0].polygon_n2, np.ones(len(room.polygon_n2), bool),
                                       [''] * len(room.polygon_n2), np.ones(len(room.polygon_n2), bool), None, 0,
                                       layout=layout).markers
    namespaces = [m.ns for m in markers]
    assert namespaces.count('rooms') == namespaces.count('room_names') == len(layout.rooms)
    assert namespaces.count('openings') == len(layout.openings)
    messages.deserialize(messages.serialize(messages.support_markers(
        room.polygon_n2, np.ones(len(room.polygon_n2), bool), [''] * len(room.polygon_n2),
        np.ones(len(room.polygon_n2), bool), None, 0, layout=layout)), messages.MARKER_ARRAY)


def test_the_apartment_tour_walks_through_every_room():
    from perimeter_nodes.core.synthetic.apartment_scene import apartment_tour, build_apartment_scene, room_plans
    apartment = sample_apartment(np.random.default_rng(51))
    poses = apartment_tour(apartment, np.random.default_rng(52), None, 15.0)
    xy, forward_n2 = poses[:, :2, 3], poses[:, :2, 2]
    for room in apartment.rooms:
        shape = Polygon(room.polygon_n2)
        inside = shape.buffer(-0.05)
        entered = any(inside.contains(shapely.Point(p)) for p in xy[::3])
        # a closet is looked into from its door: the camera in the doorway, looking into the room
        looked_in = sum(shape.distance(shapely.Point(p)) < 0.15 and inside.contains(shapely.Point(p + 0.4 * f))
                        for p, f in zip(xy, forward_n2 / np.linalg.norm(forward_n2, axis=1, keepdims=True)))
        assert entered or (room.name == 'closet' and looked_in >= 15), room.name
    assert np.all(np.linalg.norm(np.diff(xy, axis=0), axis=1) * 15.0 < 1.5)      # walking speed at 15 Hz
    assert not _outside_rooms_and_doorways(apartment, xy).any()                  # never inside a wall
    pitch_deg = np.degrees(np.arcsin(poses[:, 2, 2]))
    assert pitch_deg.min() < -20 and pitch_deg.max() > 8       # looks down to the floor line and up to the tops
    assert len(apartment_tour(apartment, np.random.default_rng(52), 300, 15.0)) == 300
    plans = room_plans(apartment)
    assert [p.area_m2 for p in plans] == pytest.approx([r.area_m2 for r in apartment.rooms])
    assert sum(len(p.openings) for p in plans) >= len(apartment.openings)   # doors counted in both rooms
    scene = build_apartment_scene(apartment, np.random.default_rng(53))
    assert len(scene.lighting.positions_l3) == len(apartment.rooms)


def test_tours_walk_round_corners_and_look_into_closets():
    """A straight line from a room's middle to its door may cross a wall (an L-shaped room, a closet
    cut out of a bedroom), and a room may be shallower than the walk to its door: no tour of
    these floors (each of which had poses inside walls before) leaves the rooms and doorways."""
    from perimeter_nodes.core.synthetic.sequence import SynthConfig, generate
    for kind, seed in (('apartment', 8005), ('apartment', 9014), ('house', 9001), ('house', 9012)):
        sequence = generate(SynthConfig(seed=seed, kind=kind, n_frames=None))
        assert not _outside_rooms_and_doorways(sequence.apartment, sequence.poses_n44[:, :2, 3]).any(), (kind, seed)


def test_an_rgbd_scan_of_an_apartment_gives_its_rooms():
    from perimeter_nodes.core.pipeline import Pipeline
    from perimeter_nodes.core.synthetic.recording import sequence_frames
    from perimeter_nodes.core.synthetic.sequence import SynthConfig, generate
    sequence = generate(SynthConfig(seed=61, kind='apartment', n_frames=450, width=240, height=180))
    pipeline = Pipeline()
    for frame in sequence_frames(sequence):
        pipeline.add(frame)
    metrics = score_layout(pipeline.fused_rooms(), *_truth(sequence.apartment))
    assert metrics.rooms_found >= metrics.n_true_rooms - 1 and metrics.mean_best_iou > 0.85, metrics
    assert metrics.openings['door']['recall'] >= 0.6 and metrics.openings['window']['recall'] >= 0.6, metrics
    truth = sequence.ground_truth()
    assert len(truth['rooms']) == len(sequence.apartment.rooms) and truth['openings']


def test_synth_writes_an_apartment_bag_with_its_rooms(tmp_path):
    from perimeter_nodes.cli import main as cli
    bag = tmp_path / 'flat.mcap'
    assert cli(['synth', str(bag), '--kind', 'apartment', '--seed', '3', '--frames', '30', '--width', '96',
                '--height', '72']) == 0
    truth = json.loads((tmp_path / 'flat.gt.json').read_text())
    assert 4 <= len(truth['rooms']) <= 8 and {'name', 'polygon', 'id'} <= set(truth['rooms'][0])
    assert {o['kind'] for o in truth['openings']} == {'door', 'window', 'opening'}
    assert cli(['synth', str(bag), '--kind', 'apartment', '--path', 'spin']) == 2      # its own tour only
