"""The fused wall map as state: bounded keyframe store, save/load, pose-jump rebuilds."""
import numpy as np
import pytest
from room_views import INTR, room_views
from shapely.geometry import LineString, Point

from perimeter_nodes.core.fusion.map_store import Keyframe, KeyframeStore, KeyframeStoreConfig, WallMap
from perimeter_nodes.core.fusion.relocalisation import PoseJumpConfig, suspected_jump
from perimeter_nodes.core.perimeter.estimator import estimate_perimeter
from perimeter_nodes.core.evaluation.metrics import evaluate_polygon
from perimeter_nodes.core.state import StateError
from perimeter_nodes.core.types import LABEL_WALL, Intrinsics

FRAME_NS = 100_000_000  # 10 Hz stream


def yaw_about_z(yaw_deg, t_3):
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = t_3
    return T


@pytest.fixture(scope='module')
def room():
    """A rectangle room seen from its centre, one view per 12 degrees (true poses)."""
    plan, views = room_views(21, 12.0)
    return plan, [(T, view.depth_hw, view.labels_hw == LABEL_WALL) for T, view in views]


def boundary_distance_m(points_n3, polygon_n2):
    ring = LineString(np.vstack([polygon_n2, polygon_n2[:1]]))
    return np.array([ring.distance(Point(p[:2])) for p in points_n3[::7]])


def fill(wall_map, views, first=0):
    for i, (T, depth, mask) in enumerate(views):
        wall_map.integrate((first + i) * FRAME_NS, depth, INTR, T, mask)


def test_rebuild_save_reset_load_give_back_the_same_wall_points(room, tmp_path):
    _, views = room
    wall_map = WallMap()
    fill(wall_map, views)
    live = wall_map.wall_points()
    assert len(wall_map.store) == len(views) and len(live) > 2000
    wall_map.rebuild()
    np.testing.assert_array_equal(wall_map.wall_points(), live)  # the store holds what the TSDF fused

    path = wall_map.save(tmp_path / 'state' / 'tsdf_fuser.npz')
    assert path.is_file() and not list(path.parent.glob('*.tmp'))
    revision = wall_map.revision
    wall_map.reset()
    assert len(wall_map.wall_points()) == 0 and len(wall_map.store) == 0 and wall_map.revision > revision
    assert wall_map.load(path) == len(views)
    np.testing.assert_array_equal(wall_map.wall_points(), live)
    fresh = WallMap()  # another process (a restarted node) loads the same map
    fresh.load(path)
    np.testing.assert_array_equal(fresh.wall_points(), live)
    np.testing.assert_array_equal(fresh.viewpoints(), [T[:3, 3] for T, _, _ in views])   # where the camera was


def test_missing_or_corrupt_state_raises_a_clear_error_and_keeps_the_map(room, tmp_path):
    _, views = room
    wall_map = WallMap()
    fill(wall_map, views[:3])
    before = wall_map.wall_points()
    with pytest.raises(StateError, match='no saved state .* call ~/save first'):
        wall_map.load(tmp_path / 'nothing.npz')
    good = wall_map.save(tmp_path / 'good.npz').read_bytes()
    for name, data in (('garbage', b'not a zip at all'), ('truncated', good[:len(good) // 2]),
                       ('flipped', good[:200] + bytes(b ^ 0xFF for b in good[200:400]) + good[400:])):
        (tmp_path / f'{name}.npz').write_bytes(data)
        with pytest.raises(StateError, match='corrupt'):
            wall_map.load(tmp_path / f'{name}.npz')
    np.testing.assert_array_equal(wall_map.wall_points(), before)
    assert len(wall_map.store) == 3


def _keyframe(stamp_ns, world_T_cam):
    return Keyframe(stamp_ns, world_T_cam, Intrinsics(10.0, 10.0, 3.5, 2.5, 8, 6),
                    Keyframe.encode_depth_mm(np.full((6, 8), 2000, np.uint16)))


def test_store_replaces_near_duplicate_poses_and_drops_the_oldest_beyond_its_cap():
    store = KeyframeStore(KeyframeStoreConfig(max_keyframes=5, replace_translation_m=0.05,
                                              replace_rotation_deg=5.0))
    # an hour over one spot: 1000 frames jittering by 2 cm / 2 degrees stay one keyframe
    rng = np.random.default_rng(0)
    for i in range(1000):
        store.add(_keyframe(i, yaw_about_z(rng.uniform(-1, 1), rng.uniform(-0.01, 0.01, 3))))
    assert len(store) == 1 and store.replaced == 999 and store.keyframes[0].stamp_ns == 999
    # distinct poses (10 cm apart, or 10 degrees) are kept, up to the cap, oldest dropped first
    for i in range(1, 8):
        assert store.add(_keyframe(1000 + i, yaw_about_z(0, [0.1 * i, 0, 0]))) == 'added'
    assert len(store) == 5 and store.evicted == 3
    assert [k.stamp_ns for k in store.keyframes] == [1003, 1004, 1005, 1006, 1007]
    assert store.add(_keyframe(2000, yaw_about_z(10, [0.5, 0, 0]))) == 'added'  # same place, turned
    assert store.add(_keyframe(2001, yaw_about_z(2, [0.51, 0, 0]))) == 'replaced'  # replaces 1005, not 2000
    assert [k.stamp_ns for k in store.keyframes] == [1004, 1006, 1007, 2000, 2001]
    assert store.nbytes == sum(len(k.depth_png) for k in store.keyframes) and len(store) == 5


def test_a_slowly_moving_camera_does_not_drag_one_keyframe_along():
    """1 cm per frame over 2 m: each frame replaces a neighbour, but slots stay anchored where
    they started, so the path keeps one keyframe per 5 cm."""
    store = KeyframeStore(KeyframeStoreConfig(max_keyframes=1000, replace_translation_m=0.05))
    for i in range(201):
        store.add(_keyframe(i, yaw_about_z(0, [0.01 * i, 0, 0])))
    xs = np.sort([k.world_T_cam[0, 3] for k in store.keyframes])
    assert 30 <= len(store) <= 45 and store.replaced == 201 - len(store)
    assert xs[0] <= 0.05 and xs[-1] >= 1.95 and np.diff(xs).max() <= 0.11
    store.correct(yaw_about_z(90, [1, 0, 0]))  # anchors move with the keyframes
    assert store.add(_keyframe(999, yaw_about_z(90, [1, 0.5, 0]))) == 'replaced'


def test_a_correction_is_suspected_only_on_a_large_motion_within_the_window():
    config = PoseJumpConfig(translation_m=0.5, rotation_deg=20.0, window_s=0.5, speed_factor=3.0)
    pose_jump = suspected_jump
    a = yaw_about_z(0, [1, 2, 1.5])
    assert pose_jump(0, a, FRAME_NS, yaw_about_z(15, [1.3, 2, 1.5]), config) is None  # a fast but real motion
    assert pose_jump(0, a, 2_000_000_000, yaw_about_z(0, [3, 2, 1.5]), config) is None  # a gap in the stream
    assert pose_jump(FRAME_NS, a, 0, yaw_about_z(0, [3, 2, 1.5]), config) is None  # out of order
    correction = yaw_about_z(30, [1, 0, 0])
    new_T_old = pose_jump(0, a, FRAME_NS, correction @ a, config)
    np.testing.assert_allclose(new_T_old, correction, atol=1e-12)
    assert pose_jump(0, a, FRAME_NS, yaw_about_z(25, [1, 2, 1.5]), config) is not None  # rotation alone
    assert pose_jump(0, a, FRAME_NS, correction @ a, PoseJumpConfig(enabled=False)) is None
    # 30 deg over 0.4 s of dropped frames by a camera panning at 60 deg/s is motion, not a jump
    assert pose_jump(0, a, 400_000_000, yaw_about_z(30, [1, 2, 1.5]), config) is not None
    assert pose_jump(0, a, 400_000_000, yaw_about_z(30, [1, 2, 1.5]), config, recent_speed=(0.1, 60.0)) is None
    assert pose_jump(0, a, FRAME_NS, correction @ a, config, recent_speed=(0.1, 60.0)) is not None


def test_a_fast_pan_with_dropped_frames_is_not_a_pose_jump():
    wall_map = WallMap()
    intrinsics = Intrinsics(100.0, 100.0, 39.5, 29.5, 80, 60)
    depth_hw = np.full((60, 80), 2.0, np.float32)
    stamp_ns, yaw_deg = 0, 0.0
    for step in range(40):                  # 60 deg/s at 15 Hz, every 7th frame pair 6 frames apart
        gap = 6 if step % 7 == 6 else 1
        stamp_ns += gap * FRAME_NS
        yaw_deg += 4.0 * gap
        wall_map.integrate(stamp_ns, depth_hw, intrinsics, yaw_about_z(yaw_deg, [1, 2, 1.5]))
    assert wall_map.pose_jumps == 0
    wall_map.integrate(stamp_ns + FRAME_NS, depth_hw, intrinsics, yaw_about_z(yaw_deg + 4.0, [2.5, 2, 1.5]))
    assert wall_map.pose_jumps == 1          # 1.5 m in one frame period still is


def test_a_pose_jump_rebuilds_the_map_in_the_corrected_frame_instead_of_doubling_walls(room):
    """Half the room is fused, then the map frame is corrected by 1 m + 30 deg (the camera holds
    still over that frame), and the other half is fused in the new frame."""
    plan, views = room
    correction = yaw_about_z(30, [1.0, 0.4, 0])
    half = len(views) // 2
    before = views[:half + 1]
    after = [(correction @ T, d, m) for T, d, m in views[half:]]  # views[half] again: no camera motion
    corrected_n2 = (np.c_[plan.polygon_n2, np.zeros(len(plan.polygon_n2))] @ correction[:3, :3].T)[:, :2] + \
        correction[:2, 3]

    results = {}
    for name, jumps in (('rebuild', PoseJumpConfig()), ('no rebuild', PoseJumpConfig(enabled=False))):
        wall_map = WallMap(jump_config=jumps)
        fill(wall_map, before)
        fill(wall_map, after, first=len(before))
        points = wall_map.wall_points()
        results[name] = (wall_map.pose_jumps, boundary_distance_m(points, corrected_n2), points)
        if name == 'rebuild':   # the camera centres moved with the keyframes into the corrected frame (ICP-refined)
            centre_3 = views[0][0][:3, 3]
            np.testing.assert_allclose(wall_map.viewpoints(), np.tile(correction[:3, :3] @ centre_3 + correction[:3, 3],
                                                                      (len(wall_map.store), 1)), atol=0.01)
    jumps, dist, points = results['rebuild']
    assert jumps == 1
    assert np.percentile(dist, 95) < 0.06, np.percentile(dist, 95)  # one consistent frame: walls on the walls
    iou = evaluate_polygon(estimate_perimeter(points).polygon_n2, corrected_n2).iou
    assert iou > 0.95, iou
    jumps, dist, _ = results['no rebuild']
    assert jumps == 0
    assert (dist > 0.2).mean() > 0.3  # without the rebuild, the walls of the first half are doubled


def test_walls_of_dropped_keyframes_survive_rebuilds_and_saves_and_the_tsdf_follows_the_store(room, tmp_path):
    """max_keyframes 10 over 21 views: the walls of the 11 dropped keyframes are kept as points, so
    a rebuild (here also the one the map makes itself once 10 were dropped), a save and a load
    give back every wall; the TSDF holds only the stored keyframes' frames after it."""
    plan, views = room
    full = WallMap()
    fill(full, views)
    reference = full.wall_points()
    capped = WallMap(store_config=KeyframeStoreConfig(max_keyframes=10, replace_translation_m=0.0,
                                                      replace_rotation_deg=0.0))
    fill(capped, views)
    assert len(capped.store) == 10 and capped.store.evicted == len(views) - 10 and capped.rebuilds >= 1
    assert capped.fuser.frames_integrated < len(views)          # bounded by the store, not the stream
    for points in (capped.wall_points(), _after_rebuild(capped), _after_load(capped, tmp_path)):
        assert np.percentile(boundary_distance_m(points, plan.polygon_n2), 95) < 0.06
        covered = np.percentile(_nearest_m(reference, points), 95)
        assert covered < 0.08, covered           # every wall of the uncapped map is still there


def test_the_places_dropped_keyframes_were_seen_from_are_kept(room, tmp_path):
    """The viewpoints of a map (the room split tells a room entered from one looked into by them)
    hold the camera centres of the keyframes the store dropped, one per 0.1 m cell, through a save
    and a load."""
    _, views = room
    walked = []
    for i, (T, depth, mask) in enumerate(views):
        T = T.copy()
        T[0, 3] += 0.25 * i                   # a camera walking along x (the walls move with it: no matter)
        walked.append((T, depth, mask))
    capped = WallMap(store_config=KeyframeStoreConfig(max_keyframes=5, replace_translation_m=0.0,
                                                      replace_rotation_deg=0.0))
    fill(capped, walked)
    assert len(capped.store) == 5
    fresh = WallMap(store_config=capped.store.config)
    fresh.load(capped.save(tmp_path / 'walked.npz'))
    centres_n3 = np.array([T[:3, 3] for T, _, _ in walked])
    for wall_map in (capped, fresh):
        viewpoints_n3 = wall_map.viewpoints()
        assert len(viewpoints_n3) == len(walked)
        assert np.max(np.linalg.norm(viewpoints_n3[:, None] - centres_n3[None], axis=2).min(axis=0)) < 1e-4
    capped.reset()
    assert len(capped.viewpoints()) == 0


def _after_rebuild(wall_map):
    wall_map.rebuild()
    return wall_map.wall_points()


def _after_load(wall_map, tmp_path):
    path = wall_map.save(tmp_path / 'capped.npz')
    fresh = WallMap(store_config=wall_map.store.config)
    fresh.load(path)
    assert len(fresh.retired.points_n3) == len(wall_map.retired.points_n3)
    return fresh.wall_points()


def _nearest_m(points_n3, other_n3):
    from scipy.spatial import cKDTree
    return cKDTree(other_n3).query(points_n3[::5])[0]


def test_retired_walls_stay_within_their_bound_by_coarsening():
    from perimeter_nodes.core.fusion.map_store import RetiredWalls
    rng = np.random.default_rng(0)
    retired = RetiredWalls(voxel_m=0.04, max_points=2000)
    for _ in range(5):
        retired.add(rng.uniform(0, 10, size=(20000, 3)))
    assert len(retired.points_n3) <= 2000 and retired.voxel_m > 0.04


def test_a_background_rebuild_does_not_block_and_keeps_the_frames_fused_meanwhile(room):
    _, views = room
    sync_map = WallMap()
    fill(sync_map, views)
    background = WallMap(background=True)
    fill(background, views[:15])
    background.rebuild()
    assert background.rebuilding                       # returned at once
    fill(background, views[15:], first=15)             # fused meanwhile
    background.wait_for_rebuild()
    assert not background.rebuilding and background.rebuilds == 1
    np.testing.assert_allclose(np.sort(background.wall_points(), axis=0), np.sort(sync_map.wall_points(), axis=0),
                               atol=0.02)


def test_a_load_of_more_keyframes_than_the_cap_keeps_their_walls(room, tmp_path):
    plan, views = room
    wall_map = WallMap()
    fill(wall_map, views)
    path = wall_map.save(tmp_path / 'all.npz')
    small = WallMap(store_config=KeyframeStoreConfig(max_keyframes=5))
    assert small.load(path) == len(views)
    assert len(small.store) == 5 and len(small.retired.points_n3) > 1000
    covered = np.percentile(_nearest_m(wall_map.wall_points(), small.wall_points()), 95)
    assert covered < 0.08, covered
