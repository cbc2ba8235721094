"""Walls from the floor contact: a frame's labels as a virtual laser scan, fused on the floor plane."""
import numpy as np
import pytest

from perimeter_nodes.core.errors import ConfigError, InputError
from perimeter_nodes.core.evaluation.metrics import evaluate_polygon
from perimeter_nodes.core.fusion.floor_scan import FloorScanConfig, FloorScanMap, scan_from_labels
from perimeter_nodes.core.perimeter.estimator import estimate_perimeter
from perimeter_nodes.core.synthetic.sequence import SynthConfig, generate
from perimeter_nodes.core.types import LABEL_CEILING, LABEL_FLOOR, LABEL_OTHER, LABEL_WALL


def _level_camera(height_m=1.5, pitch_deg=-20.0, width=160, height=120, focal_px=120.0):
    """K and a camera at (0, 0, height_m) looking along +x, pitched down."""
    K_33 = np.array([[focal_px, 0, (width - 1) / 2], [0, focal_px, (height - 1) / 2], [0, 0, 1.0]])
    p = np.radians(pitch_deg)
    forward, right = np.array([np.cos(p), 0, np.sin(p)]), np.array([0, -1.0, 0])
    world_T_cam = np.eye(4)
    world_T_cam[:3, 0], world_T_cam[:3, 1], world_T_cam[:3, 2] = right, np.cross(forward, right), forward
    world_T_cam[:3, 3] = [0, 0, height_m]
    return K_33, world_T_cam


def _wall_at(x_m, K_33, world_T_cam, width=160, height=120, ceiling_m=2.6):
    """Labels of a camera facing a wall x = x_m (floor below its foot, ceiling above its top)."""
    rows, cols = np.mgrid[0:height, 0:width]
    rays = world_T_cam[:3, :3] @ np.linalg.solve(K_33, np.stack([cols.ravel(), rows.ravel(), np.ones(rows.size)]))
    origin = world_T_cam[:3, 3]
    z_at_wall = origin[2] + rays[2] * (x_m - origin[0]) / rays[0]
    labels = np.where(z_at_wall < 0, LABEL_FLOOR, np.where(z_at_wall > ceiling_m, LABEL_CEILING, LABEL_WALL))
    return labels.reshape(height, width).astype(np.uint8)


def test_a_frame_facing_a_wall_reads_its_foot_and_the_free_floor_before_it():
    K_33, world_T_cam = _level_camera()
    labels = _wall_at(3.0, K_33, world_T_cam)
    scan = scan_from_labels(labels, K_33, world_T_cam)
    assert np.isfinite(scan.floor_wall_row_n).all()
    m = FloorScanMap()
    for _ in range(4):                                     # a wall cell needs min_wall_weight of frames
        m.add(scan)
    assert len(m.wall_points()) == 0                       # the floor height is not known yet
    m.set_floor_z(0.0)
    xy_k2, _ = m.wall_cells()
    assert len(xy_k2) > 10 and np.abs(xy_k2[:, 0] - 3.0).max() < 0.03      # the wall's foot, within 3 cm
    free = m._free_w > 0
    assert free.any()
    # free space lies between the camera and the wall only
    ys, xs = np.nonzero(free)
    free_x = (xs + m._origin_ij[0] + 0.5) * m.config.cell_m
    assert free_x.max() < 3.0 and free_x.min() >= 0.0
    points_n3 = m.wall_points()
    assert set(np.round(points_n3[:, 2], 3)) == set(m.config.wall_heights_m)


def test_furniture_taken_for_floor_is_not_the_rooms_floor_where_the_layout_says_so():
    """A sofa (x 2.4-3.0 m, 0.45 m high) against the wall x = 3, before the left half of the
    image: the network takes all of it for floor, so the labels alone put the wall's foot where
    the seat meets the wall, seen from 1.5 m up: 4.3 m out. The layout (the empty room's floor)
    says the seat's far part is not the room's floor: no reading there, the wall where it shows."""
    K_33, world_T_cam = _level_camera()
    labels = _wall_at(3.0, K_33, world_T_cam)
    layout_floor_hw = labels == LABEL_FLOOR
    rows, cols = np.mgrid[0:120, 0:160]
    rays_3n = world_T_cam[:3, :3] @ np.linalg.solve(K_33, np.stack([cols.ravel(), rows.ravel(), np.ones(rows.size)]))
    down_n = rays_3n[2] < 0
    seat_x_n = rays_3n[0] * (0.45 - 1.5) / np.where(down_n, rays_3n[2], -1)     # where a ray meets the seat's plane
    front_z_n = 1.5 + rays_3n[2] * 2.4 / rays_3n[0]                             # and the sofa's front
    sofa_n = (down_n & (seat_x_n >= 2.4) & (seat_x_n <= 3.0) | (front_z_n >= 0) & (front_z_n <= 0.45))
    labels[(sofa_n & (cols.ravel() < 80)).reshape(120, 160)] = LABEL_FLOOR

    def wall_x(layout):
        m = FloorScanMap()
        m.set_floor_z(0.0)
        for _ in range(4):
            m.add(scan_from_labels(labels, K_33, world_T_cam, layout_floor_hw=layout))
        return m.wall_cells()[0][:, 0]
    assert (wall_x(None) > 4.0).sum() > 10                # the seat's back edge, far beyond the wall
    with_layout = wall_x(layout_floor_hw)
    assert len(with_layout) > 10 and np.abs(with_layout - 3.0).max() < 0.03
    with pytest.raises(InputError, match='differ in size'):
        scan_from_labels(labels, K_33, world_T_cam, layout_floor_hw=layout_floor_hw[1:])


def test_the_layout_edge_counts_in_metres_on_the_floor_so_a_coarse_edge_keeps_a_near_walls_foot():
    """The layout's edge is coarse: before a wall 1.2 m away it stops 5 cm (some 3 px) short of
    the foot. The labels' contact is within layout_tolerance_m of it on the floor and stands; a
    layout that ends half a metre short denies it."""
    K_33, world_T_cam = _level_camera(pitch_deg=-40.0)
    labels = _wall_at(1.2, K_33, world_T_cam)

    def wall_x(layout_x_m):
        m = FloorScanMap()
        m.set_floor_z(0.0)
        layout_floor_hw = _wall_at(layout_x_m, K_33, world_T_cam) == LABEL_FLOOR
        for _ in range(4):
            m.add(scan_from_labels(labels, K_33, world_T_cam, layout_floor_hw=layout_floor_hw))
        return m.wall_cells()[0][:, 0]
    short_rows = (_wall_at(1.15, K_33, world_T_cam) == LABEL_WALL).sum(0) - (labels == LABEL_WALL).sum(0)
    assert short_rows.min() >= 2                         # a pixel veto would drop every contact
    near = wall_x(1.15)
    assert len(near) > 10 and np.abs(near - 1.2).max() < 0.03
    assert len(wall_x(0.7)) == 0


def test_a_wall_mislabel_in_the_room_is_seen_through_by_later_frames():
    K_33, world_T_cam = _level_camera()
    m = FloorScanMap(FloorScanConfig(min_wall_weight=0.5))
    m.set_floor_z(0.0)
    bad = _wall_at(3.0, K_33, world_T_cam)
    bad[:, :] = np.where(bad == LABEL_WALL, LABEL_OTHER, bad)
    near = _wall_at(2.0, K_33, world_T_cam)
    bad[:, 60:100] = near[:, 60:100]                   # a stripe of "wall" at 2 m, once
    m.add(scan_from_labels(bad, K_33, world_T_cam))
    assert (np.abs(m.wall_cells()[0][:, 0] - 2.0) < 0.05).any()
    for _ in range(3):                                 # then the floor is seen free up to the wall at 3 m
        m.add(scan_from_labels(_wall_at(3.0, K_33, world_T_cam), K_33, world_T_cam))
    xy_k2, _ = m.wall_cells()
    assert not (np.abs(xy_k2[:, 0] - 2.0) < 0.3).any() and (np.abs(xy_k2[:, 0] - 3.0) < 0.03).any()


def test_the_grid_is_bounded_and_readings_beyond_it_are_counted():
    K_33, world_T_cam = _level_camera()
    m = FloorScanMap(FloorScanConfig(max_cells=2000, max_scans=3))
    m.set_floor_z(0.0)
    for x_m in (3.0, 3.5, 4.0, 5.0, 6.0):
        m.add(scan_from_labels(_wall_at(x_m, K_33, world_T_cam), K_33, world_T_cam))
        assert m.n_cells <= 2000
    assert m.dropped_readings > 0 and len(m.scans) == 3


def test_a_map_correction_and_a_new_floor_height_re_fuse_the_stored_scans():
    K_33, world_T_cam = _level_camera()
    m = FloorScanMap()
    m.set_floor_z(0.0)
    for i in range(4):
        m.add(scan_from_labels(_wall_at(3.0, K_33, world_T_cam), K_33, world_T_cam), stamp_ns=i)
    shift = np.eye(4)
    shift[1, 3] = 0.5
    m.correct(shift, before_stamp_ns=10)
    xy_k2, _ = m.wall_cells()
    assert np.abs(xy_k2[:, 0] - 3.0).max() < 0.03 and xy_k2[:, 1].mean() == pytest.approx(0.5, abs=0.05)
    m.set_floor_z(0.3)                                  # the camera is 1.2 m above this floor: the foot is nearer
    assert np.abs(m.wall_cells()[0][:, 0] - 3.0 * 1.2 / 1.5).max() < 0.03
    with pytest.raises(InputError, match='not finite'):
        m.set_floor_z(float('nan'))
    with pytest.raises(ConfigError):
        FloorScanConfig(min_wall_fraction=0.0)


@pytest.mark.parametrize('seed,kind', [(41, 'rectangle'), (42, 'L'), (43, 'free')])
def test_turning_on_the_spot_gives_the_room_without_any_baseline(seed, kind):
    """A camera that only turns (and nods) at one spot: no parallax, but every frame places the
    walls it sees. True labels, so this measures the geometry."""
    seq = generate(SynthConfig(seed=seed, kind=kind, n_frames=120, path_kind='spin', width=160, height=120,
                               noise=False))
    assert np.ptp(seq.poses_n44[:, :3, 3], axis=0).max() == 0.0          # no translation at all
    m = FloorScanMap()
    m.set_floor_z(0.0)
    for i in range(len(seq)):
        m.add(scan_from_labels(seq.render_frame(i).labels_hw, seq.intrinsics.K_33, seq.poses_n44[i]), i)
    viewpoints_n2 = m.viewpoints()[:, :2]
    estimate = estimate_perimeter(m.visible_wall_points(viewpoints_n2), viewpoints_n2=viewpoints_n2, visible=True)
    metrics = evaluate_polygon(estimate.polygon_n2, seq.plan.polygon_n2)
    assert metrics.iou >= 0.9, metrics        # what furniture hides from the spot is not seen


def test_the_map_saves_to_plain_arrays_and_loads_back_exactly():
    K_33, world_T_cam = _level_camera()
    m = FloorScanMap()
    m.set_floor_z(0.0)
    for i, x_m in enumerate((3.0, 3.0, 3.0, 3.2)):
        m.add(scan_from_labels(_wall_at(x_m, K_33, world_T_cam), K_33, world_T_cam), stamp_ns=i)
    arrays = m.to_arrays()
    assert all(isinstance(v, np.ndarray) and v.dtype != object for v in arrays.values())
    loaded = FloorScanMap()
    loaded.load_arrays(arrays)
    np.testing.assert_array_equal(loaded.wall_points(), m.wall_points())
    assert [s for s, _ in loaded.scans] == [0, 1, 2, 3] and loaded.floor_z_m == 0.0
    loaded.rebuild()                                    # the stored readings give the same grid again
    np.testing.assert_allclose(loaded.wall_points(), m.wall_points())
    broken = dict(arrays, offsets=arrays['offsets'][:-1])
    with pytest.raises(InputError, match='do not fit'):
        loaded.load_arrays(broken)
    with pytest.raises(InputError, match='incomplete'):
        loaded.load_arrays({k: v for k, v in arrays.items() if k != 'cols'})
    np.testing.assert_array_equal(loaded.wall_points(), m.wall_points())      # unchanged by the refusals


def _segment(a, b, step=0.02):
    t = np.arange(0.0, 1.0, step / np.linalg.norm(np.subtract(b, a)))[:, None]
    return np.asarray(a) + t * (np.asarray(b) - np.asarray(a))


def _room_and_hall(door_lo, door_hi):
    """The walls of a room 4 x 5 m with a door [door_lo, door_hi] in its wall y = 0, and of a hall
    beyond it (its far wall 2.2 m out, its sides 1 m beyond the door's)."""
    room = np.vstack([_segment((0, 0), (door_lo, 0)), _segment((door_hi, 0), (4, 0)), _segment((4, 0), (4, 5)),
                      _segment((4, 5), (0, 5)), _segment((0, 5), (0, 0))])
    hall = np.vstack([_segment((door_lo - 1.0, -2.2), (door_hi + 1.0, -2.2)),
                      _segment((door_lo - 1.0, -0.2), (door_lo - 1.0, -2.2)),
                      _segment((door_hi + 1.0, -0.2), (door_hi + 1.0, -2.2))])
    return room, hall


ROOM_VIEWPOINTS = np.array([[2.0, 2.5], [1.2, 3.5], [3.0, 1.5]])


def test_what_is_seen_only_through_a_doorway_is_no_wall_of_the_room():
    """A room with a 0.9 m door, a hall beyond it, seen from inside: the hall's walls are hidden
    behind the door's line, the room's walls, corners included, all stay; with the doorways left
    open (doorway_max_m 0), or through an opening wider than doorway_max_m, the hall stays."""
    from perimeter_nodes.core.fusion.floor_scan import FloorScanConfig, visible_from
    viewpoints = ROOM_VIEWPOINTS
    room, hall = _room_and_hall(1.5, 2.4)
    points = np.vstack([room, hall])
    keep = visible_from(points, points, viewpoints)
    assert keep[:len(room)].all() and keep[len(room):].mean() < 0.05
    assert visible_from(points, points, viewpoints, FloorScanConfig(doorway_max_m=0.0))[len(room):].mean() > 0.3
    # a hall whose walls were read only in part: through the door's left part nothing is seen, and
    # the first wall seen again (the hall's) is not the door's other end
    part = _segment((1.8, -2.2), (3.4, -2.2))
    points = np.vstack([room, part])
    keep = visible_from(points, points, viewpoints)
    assert keep[:len(room)].all() and keep[len(room):].mean() < 0.05
    room, hall = _room_and_hall(1.0, 2.6)         # 1.6 m: an opening onto the next space, not a door
    points = np.vstack([room, hall])
    keep = visible_from(points, points, viewpoints)
    assert keep[:len(room)].all() and keep[len(room):].mean() > 0.3


def test_a_hall_wall_running_on_from_the_jamb_is_hidden_by_the_doorway():
    """A hall whose side wall runs on from the door's jamb, seen obliquely through the door: the
    profile jumps out at one jamb and comes back to the wall's line gradually at the other, and
    the doorway is closed all the same; the room's walls all stay."""
    from perimeter_nodes.core.fusion.floor_scan import visible_from
    room = np.vstack([_segment((0, 0), (1.5, 0)), _segment((2.4, 0), (4, 0)), _segment((4, 0), (4, 5)),
                      _segment((4, 5), (0, 5)), _segment((0, 5), (0, 0))])
    flush = _segment((2.4, -0.02), (2.4, -3.0))
    hall = np.vstack([flush, _segment((0.5, -3.0), (2.4, -3.0)), _segment((0.5, -0.2), (0.5, -3.0))])
    points = np.vstack([room, hall])
    viewpoints = np.array([[0.6, 2.0], [0.8, 3.0]])
    keep = visible_from(points, points, viewpoints)
    assert keep[:len(room)].all()
    beyond = len(room) + np.flatnonzero(flush[:, 1] < -0.4)
    assert keep[beyond].mean() < 0.1 and keep[len(room):].mean() < 0.1


def test_a_sensor_cloud_loses_the_walls_seen_only_through_a_doorway_and_keeps_hidden_ones():
    """The TSDF's walls (`seen_only_through_doorways`): a hall's walls seen through the door go, and
    so does a wall behind the hall's, which no viewpoint sees even through the door; the room's
    walls stay, and so does a wall that no viewpoint sees, behind no door (behind a partition, say);
    seen from in the hall too, the hall's walls are walls."""
    from perimeter_nodes.core.fusion.floor_scan import FloorScanConfig, seen_only_through_doorways
    room, hall = _room_and_hall(1.5, 2.4)
    behind_the_hall = _segment((1.0, -3.0), (2.9, -3.0))
    hidden = _segment((3.6, -1.0), (3.95, -1.0))
    points = np.vstack([room, hall, behind_the_hall, hidden])
    k = np.cumsum([len(room), len(hall), len(behind_the_hall)])
    flagged = seen_only_through_doorways(points, ROOM_VIEWPOINTS)
    assert not flagged[:k[0]].any() and flagged[k[0]:k[1]].mean() > 0.4 and flagged[k[1]:k[2]].mean() > 0.9
    assert not flagged[k[2]:].any()
    assert not seen_only_through_doorways(points, ROOM_VIEWPOINTS, FloorScanConfig(doorway_max_m=0.0)).any()
    from_the_hall = seen_only_through_doorways(points, np.vstack([ROOM_VIEWPOINTS, [[2.0, -1.2]]]))
    assert from_the_hall[k[0]:k[1]].mean() < 0.1
    assert not seen_only_through_doorways(points, np.zeros((0, 2))).any()


def test_walls_hidden_behind_nearer_walls_from_every_viewpoint_are_not_walls():
    # From the origin: a wall at x = 2 with an opening at y 0.4-1.9 (wider than a door), a cluster
    # of misplaced readings 0.8 m behind it, a wall at x = 4 seen through the opening, and a lone
    # speck at x = 1 in front of the wall (it hides nothing).
    from perimeter_nodes.core.fusion.floor_scan import visible_from
    ys = np.arange(-1.0, 2.5, 0.02)
    near = np.column_stack([np.full(len(ys), 2.0), ys])[(ys < 0.4) | (ys > 1.9)]
    behind = np.column_stack([np.full(16, 2.8), np.linspace(-0.3, 0.3, 16)])
    through_gap = np.column_stack([np.full(6, 4.0), np.linspace(1.3, 1.5, 6)])
    behind_speck = np.array([[3.0, -0.9]])
    speck = np.array([[1.0, -0.3]])
    points = np.vstack([near, behind, through_gap, speck, behind_speck])
    keep = visible_from(points, points, np.zeros((1, 2)))
    k = np.cumsum([len(near), len(behind), len(through_gap), 1])
    assert keep[:k[0]].all() and not keep[k[0]:k[1]].any() and keep[k[1]:k[2]].all() and keep[k[2]]
    assert not keep[-1]                     # behind the wall at x = 2 (the speck is no occluder)
    # seen from another viewpoint, behind the gap, the cluster is a wall again; without any
    # viewpoint nothing is judged
    assert visible_from(behind, points, np.array([[0.0, 0.0], [2.5, 0.65]])).all()
    assert visible_from(behind, points, np.zeros((0, 2))).all()
