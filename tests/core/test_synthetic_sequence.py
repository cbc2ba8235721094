"""Camera paths and whole synthetic sequences: safety, smoothness, wall coverage, determinism."""
import numpy as np
import pytest
from shapely.geometry import LineString, MultiLineString, Point, Polygon

from perimeter_nodes.core.errors import ConfigError, InputError
from perimeter_nodes.core.synthetic.mesh import NO_EDGE
from perimeter_nodes.core.synthetic.render import cast_view
from perimeter_nodes.core.synthetic.rooms import FLOORPLAN_KINDS
from perimeter_nodes.core.synthetic.sequence import FIRST_STAMP_NS, SynthConfig, generate, generate_sequence
from perimeter_nodes.core.synthetic.trajectory import camera_path

RATE_HZ = 15.0
COVERAGE_BINS = 10


@pytest.fixture(scope='module', params=FLOORPLAN_KINDS)
def sequence(request):
    seed = 100 + FLOORPLAN_KINDS.index(request.param)
    return generate(SynthConfig(seed=seed, kind=request.param, n_frames=200, width=64, height=48, rate_hz=RATE_HZ))


def test_camera_stays_inside_clear_of_walls_and_furniture(sequence):
    plan = sequence.plan
    room = Polygon(plan.polygon_n2)
    walls = room.exterior
    if len(plan.interior_walls_k22):
        walls = walls.union(MultiLineString(list(plan.interior_walls_k22)))
    furniture = [Polygon(f) for f in sequence.scene.furniture_footprints_m2]
    for xyz in sequence.poses_n44[:, :3, 3]:
        point = Point(xyz[:2])
        assert room.contains(point)
        assert walls.distance(point) >= 0.5
        assert all(f.distance(point) >= 0.3 for f in furniture)
        assert 1.15 <= xyz[2] <= min(1.75, plan.height_m)


def test_path_is_smooth_and_poses_are_rotations(sequence):
    poses_n44 = sequence.poses_n44
    R_n33 = poses_n44[:, :3, :3]
    assert np.allclose(R_n33 @ R_n33.transpose(0, 2, 1), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(R_n33), 1.0)
    assert np.allclose(poses_n44[:, 3], [0, 0, 0, 1])
    speed_mps = np.linalg.norm(np.diff(poses_n44[:, :3, 3], axis=0), axis=1) * RATE_HZ
    assert speed_mps.max() < 1.6                       # nominal <= 0.8; a short sequence plays faster
    forward_n3 = poses_n44[:, :3, 2]
    turn_deg = np.degrees(np.arccos(np.clip(np.sum(forward_n3[1:] * forward_n3[:-1], axis=1), -1, 1)))
    assert turn_deg.max() * RATE_HZ < 100.0
    pitch_deg = np.degrees(np.arcsin(forward_n3[:, 2]))
    assert np.abs(pitch_deg).max() <= 20.0 + 1e-6
    acceleration_mps2 = np.diff(np.gradient(poses_n44[:, :2, 3], axis=0), axis=0) * RATE_HZ ** 2
    assert np.abs(acceleration_mps2).max() < 3.5       # no jerks in the walk


def test_every_exterior_wall_is_seen_along_most_of_its_length(sequence):
    plan, scene = sequence.plan, sequence.scene
    n_edges = len(plan.polygon_n2)
    seen_eb = np.zeros((n_edges, COVERAGE_BINS), dtype=bool)
    starts_e2 = plan.polygon_n2
    along_e2 = np.roll(plan.polygon_n2, -1, axis=0) - starts_e2
    for world_T_cam in sequence.poses_n44[::2]:
        hits = cast_view(scene, sequence.intrinsics, world_T_cam)
        edge_k = scene.surfaces.exterior_edge_t[hits.triangle_hw[hits.triangle_hw >= 0]]
        on_edge = edge_k != NO_EDGE
        rows, cols = np.nonzero(hits.triangle_hw >= 0)
        rays_k3 = np.column_stack([(cols - sequence.intrinsics.cx) / sequence.intrinsics.fx,
                                   (rows - sequence.intrinsics.cy) / sequence.intrinsics.fy, np.ones(len(rows))])
        points_k3 = world_T_cam[:3, 3] + hits.depth_hw[rows, cols][:, None] * rays_k3 @ world_T_cam[:3, :3].T
        edge_k, points_k2 = edge_k[on_edge], points_k3[on_edge, :2]
        fraction_k = np.sum((points_k2 - starts_e2[edge_k]) * along_e2[edge_k], axis=1) / np.sum(
            along_e2[edge_k] ** 2, axis=1)
        bins_k = np.clip((fraction_k * COVERAGE_BINS).astype(int), 0, COVERAGE_BINS - 1)
        seen_eb[edge_k, bins_k] = True
    coverage_e = seen_eb.mean(axis=1)
    # in a closet the furniture stands close to the path and hides more of a wall
    assert coverage_e.min() >= (0.5 if plan.kind == 'small' else 0.7), f'{plan.kind}: wall coverage per edge {coverage_e}'


def test_sequence_is_deterministic_and_lazy():
    config = dict(seed=3, kind='L', n_frames=20, width=48, height=32, rate_hz=RATE_HZ)
    a, b = generate_sequence(**config), generate_sequence(**config)
    assert np.array_equal(a.poses_n44, b.poses_n44)
    assert np.array_equal(a.plan.polygon_n2, b.plan.polygon_n2)
    frames_a = list(a.frames())
    assert [s for s, _ in frames_a] == list(a.stamps_ns)
    assert frames_a[0][0] == FIRST_STAMP_NS
    assert np.abs(np.diff(a.stamps_ns) - 1e9 / RATE_HZ).max() <= 1.0
    view_b = b.render_frame(7)                         # any order gives the same bytes
    assert np.array_equal(frames_a[7][1].rgb_hw3, view_b.rgb_hw3)
    assert np.array_equal(frames_a[7][1].depth_hw, view_b.depth_hw)
    other = generate_sequence(**{**config, 'seed': 4})
    assert not np.array_equal(other.poses_n44, a.poses_n44)


def test_sequence_outputs_and_ground_truth():
    seq = generate_sequence(seed=1, kind=None, n_frames=3, width=40, height=30, rate_hz=30.0, clutter=False)
    assert seq.poses_n44.shape == (3, 4, 4) and len(seq) == 3
    assert 60.0 <= np.degrees(2 * np.arctan(20 / seq.intrinsics.fx)) <= 70.0
    gt = seq.ground_truth()
    assert gt['frame_id'] == 'map' and gt['height'] == seq.plan.height_m
    assert Polygon(gt['polygon']).exterior.is_ccw
    _, view = next(seq.frames())
    assert view.rgb_hw3.shape == (30, 40, 3) and view.depth_hw.shape == (30, 40)
    assert seq.scene.furniture_footprints_m2 == ()


def test_robot_path_is_steady():
    seq = generate(SynthConfig(seed=9, kind='rectangle', n_frames=150, width=32, height=24, path_kind='robot'))
    heights_m = seq.poses_n44[:, 2, 3]
    assert np.ptp(heights_m) < 1e-9 and 1.2 <= heights_m[0] <= 1.35
    assert np.allclose(seq.poses_n44[:, 2, 0], 0.0, atol=1e-9)       # no roll: camera x stays level


@pytest.mark.parametrize('seed', [21, 22])
def test_fast_path_walks_at_two_metres_a_second_with_snap_turns_and_drops_frames(seed):
    seq = generate(SynthConfig(seed=seed, kind='L', n_frames=240, width=32, height=24, path_kind='fast',
                               dropped_frames=0.1))
    gap_s = np.diff(seq.stamps_ns) * 1e-9
    assert 0.08 <= 1 - len(seq) / 240 <= 0.15 and gap_s.max() <= 5 / 15 + 1e-6 and (gap_s > 1.5 / 15).sum() >= 5
    speed_mps = np.linalg.norm(np.diff(seq.poses_n44[:, :3, 3], axis=0), axis=1) / gap_s
    forward_n3 = seq.poses_n44[:, :3, 2]
    yaw_rate_deg_s = np.degrees(np.abs(np.diff(np.unwrap(np.arctan2(forward_n3[:, 1], forward_n3[:, 0]))))) / gap_s
    assert 1.5 <= np.percentile(speed_mps, 95) <= 2.1
    assert yaw_rate_deg_s.max() >= 400 and (yaw_rate_deg_s > 200).sum() >= 5
    plan = Polygon(seq.plan.polygon_n2)
    assert all(plan.contains(Point(*xy)) for xy in seq.poses_n44[:, :2, 3])
    np.testing.assert_array_equal(seq.published_poses_n44, seq.poses_n44)


def test_relocalisation_publishes_the_first_half_in_another_map_frame():
    seq = generate(SynthConfig(seed=23, kind='rectangle', n_frames=40, width=32, height=24,
                               relocalisation=(0.8, 0.3, 20.0)))
    old_T_true = seq.published_poses_n44[0] @ np.linalg.inv(seq.poses_n44[0])
    np.testing.assert_allclose(old_T_true[:3, 3], [0.8, 0.3, 0.0], atol=1e-9)
    assert np.degrees(np.arctan2(old_T_true[1, 0], old_T_true[0, 0])) == pytest.approx(20.0)
    np.testing.assert_allclose(seq.published_poses_n44[:20], old_T_true @ seq.poses_n44[:20], atol=1e-9)
    np.testing.assert_array_equal(seq.published_poses_n44[20:], seq.poses_n44[20:])


def test_bad_requests_name_the_fix():
    with pytest.raises(ConfigError, match='rectangle'):
        SynthConfig(kind='hexagon')
    with pytest.raises(ConfigError, match='walk'):
        SynthConfig(path_kind='fly')
    with pytest.raises(ConfigError, match='n_frames'):
        SynthConfig(n_frames=0)
    with pytest.raises(ConfigError, match='dropped_frames'):
        SynthConfig(dropped_frames=0.9)
    seq = generate_sequence(seed=0, kind='rectangle', n_frames=2, width=16, height=16, rate_hz=15.0)
    with pytest.raises(InputError, match='walk'):
        camera_path(seq.plan, np.random.default_rng(0), 10, kind='crawl')
    with pytest.raises(InputError, match='n_frames'):
        camera_path(seq.plan, np.random.default_rng(0), 0)


def test_camera_path_alone_is_deterministic():
    seq = generate_sequence(seed=2, kind='U', n_frames=2, width=16, height=16, rate_hz=15.0)
    a = camera_path(seq.plan, np.random.default_rng(5), 120, 30.0, 'walk', seq.scene.furniture_footprints_m2)
    b = camera_path(seq.plan, np.random.default_rng(5), 120, 30.0, 'walk', seq.scene.furniture_footprints_m2)
    assert a.shape == (120, 4, 4) and np.array_equal(a, b)
    assert LineString(a[:, :2, 3]).length > 0.5        # it walks, not only turns

