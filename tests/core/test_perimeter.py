"""Perimeter stage end to end on hand-made and sampled wall clouds, and its building blocks."""
import numpy as np
import pytest
from shapely.geometry import Polygon

from perimeter_nodes.core.errors import ConfigError, InputError
from perimeter_nodes.core.evaluation.metrics import evaluate_polygon
from perimeter_nodes.core.perimeter.clustering import (RansacLineClusterer, available_clusterers, make_clusterer,
                                                        register_clusterer)
from perimeter_nodes.core.perimeter.estimator import (PerimeterConfig, _most_agreeing, estimate_perimeter,
                                                      without_furniture)
from perimeter_nodes.core.perimeter.lines import angle_between_rad, fit_line, intersect
from perimeter_nodes.core.perimeter.polygon import (corners_from_walls, merge_consecutive, polygon_from_walls, shortest_tour,
                                                    straighten, wall_tour)
from perimeter_nodes.core.perimeter.walls import (dominant_orientation_rad, drop_stubs, fit_wall, merge_overlapping,
                                                 snap_walls)
from perimeter_nodes.core.synthetic.clouds import sample_room_cloud
from perimeter_nodes.core.synthetic.rooms import FloorPlan, Opening, sample_floorplan


def _rotate(polygon_n2, angle_rad):
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return polygon_n2 @ np.array([[c, -s], [s, c]]).T


def _wall_cloud(polygon_n2, rng, n_points=30_000, noise_m=0.01, height_m=2.6, interior_k22=()):
    """Points on the vertical walls of a polygon (and on partitions), z in [0, height]."""
    segments = [(polygon_n2[i], polygon_n2[(i + 1) % len(polygon_n2)]) for i in range(len(polygon_n2))]
    segments += [tuple(s) for s in interior_k22]
    lengths = np.array([np.linalg.norm(b - a) for a, b in segments])
    seg_n = rng.choice(len(segments), n_points, p=lengths / lengths.sum())
    a_n2 = np.array([segments[i][0] for i in seg_n])
    b_n2 = np.array([segments[i][1] for i in seg_n])
    xy_n2 = a_n2 + rng.random((n_points, 1)) * (b_n2 - a_n2)
    points_n3 = np.column_stack([xy_n2, rng.uniform(0.0, height_m, n_points)])
    return points_n3 + rng.normal(0.0, noise_m, points_n3.shape)


def _assert_good_polygon(polygon_n2):
    shape = Polygon(polygon_n2)
    assert shape.is_valid and shape.exterior.is_ccw
    for i in range(len(polygon_n2)):     # no collinear vertex
        a, b, c = polygon_n2[i - 1], polygon_n2[i], polygon_n2[(i + 1) % len(polygon_n2)]
        cross = (b - a)[0] * (c - b)[1] - (b - a)[1] * (c - b)[0]
        assert abs(cross) / (np.linalg.norm(b - a) * np.linalg.norm(c - b)) > 0.05


def test_rotated_rectangle_with_partition_is_recovered():
    rng = np.random.default_rng(0)
    gt_n2 = _rotate(np.array([[0, 0], [6.0, 0], [6.0, 4.0], [0, 4.0]]), np.deg2rad(27.0)) + [2.0, -1.0]
    partition_k22 = _rotate(np.array([[[3.0, 0.0], [3.0, 2.5]]]), np.deg2rad(27.0)) + [2.0, -1.0]
    estimate = estimate_perimeter(_wall_cloud(gt_n2, rng, interior_k22=partition_k22), rng=rng)
    _assert_good_polygon(estimate.polygon_n2)
    metrics = evaluate_polygon(estimate.polygon_n2, gt_n2)
    assert len(estimate.polygon_n2) == 4
    assert metrics.iou > 0.98 and metrics.corner_error_m < 0.05 and metrics.angle_error_deg < 0.5
    assert set(estimate.timings_ms) == {'culling', 'clustering', 'polygon'}
    assert len(estimate.walls) == 4 and all(w.measured and w.n_points > 50 for w in estimate.walls)


def test_one_45_degree_wall_is_kept_in_auto_and_lost_in_manhattan():
    rng = np.random.default_rng(1)
    gt_n2 = _rotate(np.array([[0, 0], [6.0, 0], [6.0, 3.0], [4.5, 4.5], [0, 4.5]]), np.deg2rad(-12.0))
    points_n3 = _wall_cloud(gt_n2, rng)
    auto = estimate_perimeter(points_n3, PerimeterConfig(orientation='auto'), np.random.default_rng(2))
    manhattan = estimate_perimeter(points_n3, PerimeterConfig(orientation='manhattan'), np.random.default_rng(2))
    assert len(auto.polygon_n2) == 5
    assert evaluate_polygon(auto.polygon_n2, gt_n2).iou > 0.98
    assert evaluate_polygon(manhattan.polygon_n2, gt_n2).iou < evaluate_polygon(auto.polygon_n2, gt_n2).iou


def test_wall_interrupted_by_a_gap_is_one_edge_and_parallel_neighbours_get_an_inferred_segment():
    rng = np.random.default_rng(3)
    gt_n2 = np.array([[0, 0], [7.0, 0], [7.0, 5.0], [0, 5.0]])
    points_n3 = _wall_cloud(gt_n2, rng)
    gap = (points_n3[:, 1] < 0.2) & (points_n3[:, 0] > 3.0) & (points_n3[:, 0] < 4.0)
    estimate = estimate_perimeter(points_n3[~gap], rng=rng)
    assert len(estimate.polygon_n2) == 4
    bottom = int(np.argmin([estimate.polygon_n2[i, 1] + estimate.polygon_n2[(i + 1) % 4, 1] for i in range(4)]))
    assert estimate.walls[bottom].observed_length_m == pytest.approx(6.0, abs=0.3)

    # A room whose right wall was never seen: the two parallel walls are joined by an inferred edge,
    # which is open (no wall seen there) where it strays from the points, and the room is not closed.
    unseen = points_n3[:, 0] > 6.8
    closing = estimate_perimeter(points_n3[~unseen], PerimeterConfig(open_beyond_m=0.0), rng=rng)
    assert len(closing.polygon_n2) == 4 and closing.closed
    assert sum(not w.measured for w in closing.walls) == 1
    estimate = estimate_perimeter(points_n3[~unseen], rng=rng)
    assert not estimate.closed and sum(w.open for w in estimate.walls) == 1
    i = next(i for i, w in enumerate(estimate.walls) if w.open)
    open_edge = estimate.polygon_n2[[i, (i + 1) % len(estimate.polygon_n2)]]
    assert np.all(open_edge[:, 0] > 6.5) and np.ptp(open_edge[:, 1]) > 3.5    # the unseen right side
    for evaluation in (closing, estimate):
        assert evaluate_polygon(evaluation.polygon_n2, gt_n2).iou > 0.9


def test_sampled_u_room_with_clutter_and_deletions():
    rng = np.random.default_rng(4)
    plan = sample_floorplan(rng, kind='U')
    cloud = sample_room_cloud(plan, rng, n_points=40_000, noise_m=0.015, n_cylinder_deletions=3, clutter=True)
    estimate = estimate_perimeter(cloud.points_n3, rng=rng)
    _assert_good_polygon(estimate.polygon_n2)
    metrics = evaluate_polygon(estimate.polygon_n2, plan.polygon_n2)
    assert metrics.iou > 0.95 and metrics.f1_05 == 1.0


@pytest.mark.parametrize('points_n3, message', [
    (np.zeros((2, 3)), 'wall points'),
    (np.column_stack([np.linspace(0, 5, 3000), np.zeros(3000), np.linspace(0.2, 2.0, 3000)]), 'one line'),
])
def test_not_enough_evidence_raises_input_error(points_n3, message):
    with pytest.raises(InputError, match=message):
        estimate_perimeter(points_n3)


def test_two_perpendicular_walls_only_raise_input_error():
    rng = np.random.default_rng(5)
    corner_n3 = _wall_cloud(np.array([[0, 0], [5.0, 0], [0, 4.0]]), rng)
    keep = (corner_n3[:, 0] < 0.2) | (corner_n3[:, 1] < 0.2)      # the hypotenuse removed
    with pytest.raises(InputError, match='at least three walls'):
        estimate_perimeter(corner_n3[keep])


def test_walls_of_a_partly_seen_room_whose_lines_cross_are_bridged_into_a_simple_polygon():
    # Three walls of a 4 x 3 m room seen in part, and a short slanted piece past the top right
    # corner: intersecting consecutive lines crosses the ring over itself.
    def wall(a, b):
        return fit_wall(np.asarray(a) + np.linspace(0, 1, 40)[:, None] * (np.asarray(b) - np.asarray(a)), 0.1)
    walls = [wall((0.5, 0), (3.5, 0)), wall((4, 0.5), (4, 2.5)), wall((3.5, 3), (0.5, 3)),
             wall((4.13, 3.31), (3.28, 3.65))]
    walls = [walls[i] for i in wall_tour(walls)]
    crossing_n2, _ = corners_from_walls(walls, np.deg2rad(10.0))
    assert not Polygon(crossing_n2).is_valid
    polygon_n2, supports = polygon_from_walls(walls, np.vstack([w.points_k2 for w in walls]),
                                              parallel_rad=np.deg2rad(10.0), support_band_m=0.15)
    ring = Polygon(polygon_n2)
    assert ring.is_valid and ring.exterior.is_ccw
    assert evaluate_polygon(polygon_n2, np.array([[0, 0], [4, 0], [4, 3], [0, 3.0]])).iou > 0.75
    assert sum(not s.measured for s in supports) == 2         # the two bridges are inferred edges


def test_straighten_drops_corners_within_the_support_band_and_keeps_real_ones():
    # A 6 x 4 m room: its bottom wall fitted as two parts bent 0.1 m out (one part measured, one
    # inferred), a 45-degree cut at its top right corner, and a jog of 0.3 m in its left wall.
    vertices_n2 = np.array([[0, 0], [2, -0.1], [6, 0], [6, 3.5], [5.5, 4], [0, 4], [0, 2.5], [-0.3, 2.5],
                            [-0.3, 1.5], [0, 1.5]], float)
    measured_n = np.array([True, False, True, True, True, True, True, True, True, True])
    straight_n2, straight_measured_n = straighten(vertices_n2, measured_n, tol_m=0.15, max_turn_rad=np.deg2rad(20))
    assert [2, -0.1] not in straight_n2.tolist() and len(straight_n2) == len(vertices_n2) - 1
    assert straight_measured_n[0]                         # the bottom wall, measured in part: measured
    for kept in ([5.5, 4], [-0.3, 2.5], [0, 1.5]):        # the cut corner and the jog stay
        assert kept in straight_n2.tolist()
    # bent farther out than the band, or turning more than the limit: a corner
    assert len(straighten(vertices_n2 * [1, 3], measured_n, 0.15, np.deg2rad(20))[0]) == len(vertices_n2)
    assert len(straighten(vertices_n2, measured_n, 0.15, np.deg2rad(2))[0]) == len(vertices_n2)


def test_config_validates_its_values():
    for kw in ({'z_min_m': 2.0, 'z_max_m': 1.0}, {'alpha_per_m': 0.0}, {'orientation': 'diagonal'},
               {'theta_merge_deg': 95.0}, {'tour_through': 'random'}, {'alpha_fine_per_m': 0.1},
               {'straight_deg': 95.0}):
        with pytest.raises(ConfigError):
            PerimeterConfig(**kw)


def test_of_trials_that_agree_equally_the_one_with_fewest_corners_wins():
    square_n2 = np.array([[0, 0], [5, 0], [5, 4], [0, 4]], float)
    notched_n2 = np.array([[0, 0], [2, 0], [2, 0.05], [2.1, 0.05], [2.1, 0], [5, 0], [5, 4], [0, 4]], float)
    shifted_n2 = square_n2 + [0.6, 0.0]
    # the notched outline agrees a little better (three of four trials have it), but within the tie
    assert _most_agreeing([notched_n2, notched_n2, notched_n2, square_n2]) == 3
    # one trial far off is no tie: the trials that agree win
    assert _most_agreeing([shifted_n2, square_n2, square_n2 + [0.01, 0]]) in (1, 2)


def test_the_polygon_most_trials_agree_on_wins_over_one_unlucky_clustering():
    class FirstCallScrambled:
        """RANSAC clustering, except that its first call labels the points at random (an unlucky trial)."""

        def __init__(self):
            self.calls = 0

        def cluster(self, points_n2, rng):
            self.calls += 1
            if self.calls == 1:
                return rng.integers(0, 6, len(points_n2))
            return RansacLineClusterer().cluster(points_n2, rng)

    register_clusterer('first_call_scrambled', FirstCallScrambled)
    gt_n2 = np.array([[0, 0], [6.0, 0], [6.0, 2.5], [2.5, 2.5], [2.5, 5.0], [0, 5.0]])
    cloud_n3 = _wall_cloud(gt_n2, np.random.default_rng(3))
    one = PerimeterConfig(clusterer='first_call_scrambled', n_trials=1)
    try:
        assert evaluate_polygon(estimate_perimeter(cloud_n3, one).polygon_n2, gt_n2).iou < 0.9
    except InputError:
        pass
    three = PerimeterConfig(clusterer='first_call_scrambled', n_trials=3)
    assert evaluate_polygon(estimate_perimeter(cloud_n3, three).polygon_n2, gt_n2).iou > 0.98
    with pytest.raises(ConfigError):
        PerimeterConfig(n_trials=0)


def test_clusterer_registry_allows_a_learned_clusterer_by_name():
    class Everything:
        def cluster(self, points_n2, rng):
            return np.zeros(len(points_n2), dtype=int)

    register_clusterer('test-everything', Everything)
    assert 'ransac' in available_clusterers() and 'test-everything' in available_clusterers()
    assert isinstance(make_clusterer('ransac', inlier_m=0.05), RansacLineClusterer)
    with pytest.raises(ConfigError, match='unknown clusterer'):
        make_clusterer('clusternet-not-imported')
    with pytest.raises(ConfigError, match='bad parameters'):
        make_clusterer('ransac', no_such_parameter=1)
    with pytest.raises(InputError, match='at least three walls'):
        estimate_perimeter(_wall_cloud(np.array([[0, 0], [5.0, 0], [5, 4.0], [0, 4]]), np.random.default_rng(6)),
                           PerimeterConfig(clusterer='test-everything'))


def test_ransac_separates_collinear_walls_across_a_wide_gap():
    rng = np.random.default_rng(7)
    left_n2 = np.column_stack([rng.uniform(0, 2, 300), rng.normal(0, 0.01, 300)])
    right_n2 = np.column_stack([rng.uniform(4, 6, 300), rng.normal(0, 0.01, 300)])
    labels_n = RansacLineClusterer().cluster(np.vstack([left_n2, right_n2]), rng)
    assert len(set(labels_n[:300])) == 1 and len(set(labels_n[300:])) == 1 and labels_n[0] != labels_n[-1]


def test_ransac_keeps_short_runs_of_a_line_seen_either_side_of_a_gap_a_door_wide():
    """Two 0.3 m runs of one line (shorter than min_length_m, 0.4 m, each): one wall where they
    are 0.8 m apart (the wall either side of a door, a wall seen only near its corners), none
    where they are 3 m apart, nor of a 0.3 m run alone."""
    rng = np.random.default_rng(9)

    def runs(*starts_m):
        return np.vstack([np.column_stack([rng.uniform(a, a + 0.3, 60), rng.normal(0, 0.005, 60)]) for a in starts_m])

    for points_n2, walls in ((runs(0.0, 1.1), 1), (runs(0.0, 3.3), 0), (runs(0.0), 0)):
        labels_n = RansacLineClusterer().cluster(points_n2, rng)
        assert len(set(labels_n[labels_n >= 0])) == walls and ((labels_n >= 0).all() if walls else (labels_n < 0).all())
    with pytest.raises(ConfigError, match='bridge_m'):
        RansacLineClusterer(bridge_m=-1.0)


def test_line_fit_intersection_tour_and_orientation():
    rng = np.random.default_rng(8)
    t = rng.uniform(-1, 1, 200)
    line = fit_line(np.column_stack([t, 2 * t + 1]))
    assert abs(line.distances_m(np.array([[0.0, 1.0]]))[0]) < 1e-9
    other = fit_line(np.column_stack([t, -t]))
    np.testing.assert_allclose(intersect(line, other), [-1 / 3, 1 / 3], atol=1e-9)
    square_k2 = np.array([[0, 0], [1, 1], [1, 0], [0, 1]], float)
    tour = shortest_tour(np.linalg.norm(square_k2[:, None] - square_k2[None], axis=2))
    assert sorted(tour) == [0, 1, 2, 3]
    tour_edges = {frozenset((tour[i], tour[i - 1])) for i in range(4)}
    assert tour_edges == {frozenset(p) for p in ((0, 2), (2, 1), (1, 3), (3, 0))}      # the square's sides

    # Two long orthogonal walls at 20 degrees and a short 45-degree one: the room is at 20 degrees.
    angle = np.deg2rad(20.0)
    walls = []
    for direction_rad, length_m in ((angle, 3.0), (angle + np.pi / 2, 3.0), (angle + np.pi / 4, 1.0)):
        s = np.linspace(0, length_m, 50)
        walls.append(fit_wall(np.column_stack([s * np.cos(direction_rad), s * np.sin(direction_rad)]), 0.1))
    assert dominant_orientation_rad(walls) == pytest.approx(angle, abs=1e-6)


def test_sampler_labels_exterior_points_and_honours_openings():
    plan = FloorPlan(np.array([[0, 0], [5.0, 0], [5.0, 4.0], [0, 4.0]]), 2.5, 'rectangle',
                     openings=(Opening(0, 1.0, 1.0, 0.0, 2.0, 'door'),),
                     interior_walls_k22=np.array([[[2.5, 0.0], [2.5, 2.0]]]))
    cloud = sample_room_cloud(plan, np.random.default_rng(9), n_points=20_000, noise_m=0.0, clutter=False)
    assert cloud.points_n3.shape == (20_000, 3) and cloud.normals_n3.shape == (20_000, 3)
    on_edge0 = cloud.wall_ids_n == 0
    assert np.allclose(cloud.points_n3[on_edge0, 1], 0.0) and np.allclose(cloud.normals_n3[on_edge0], [0, 1, 0])
    in_door = on_edge0 & (cloud.points_n3[:, 0] > 1.0) & (cloud.points_n3[:, 0] < 2.0) & (cloud.points_n3[:, 2] < 2.0)
    assert not in_door.any()
    partition = cloud.wall_ids_n == -1
    assert partition.any() and np.allclose(np.abs(cloud.points_n3[partition, 0] - 2.5), 0.05)


def _wall_between(a, b, rng, n=200, noise_m=0.005):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return fit_wall(a + rng.random((n, 1)) * (b - a) + rng.normal(0, noise_m, (n, 2)), 0.1)


def test_faces_in_front_of_a_wall_are_dropped_but_distant_parallel_walls_kept():
    rng = np.random.default_rng(10)
    wall = _wall_between([0, 0], [6, 0], rng, n=600)
    cabinet = _wall_between([2, 0.6], [3.5, 0.6], rng)
    opposite = _wall_between([0, 2.0], [6, 2.0], rng, n=500)
    kept = merge_overlapping([cabinet, wall, opposite], theta_merge_rad=np.deg2rad(30), e_merge_m=0.3,
                             shadow_m=0.8, trim_m=0.1)
    assert kept == [wall, opposite]
    twice = merge_overlapping([wall, _wall_between([1, 0.05], [5, 0.05], rng)], theta_merge_rad=np.deg2rad(30),
                              e_merge_m=0.3, shadow_m=0.8, trim_m=0.1)
    assert len(twice) == 1 and len(twice[0].points_k2) == 800


def _low_cabinet_room(rng):
    """A 6 x 4 m room with a cabinet 3.6 m long and 0.8 m high standing 0.3 m off the wall y = 4: the
    wall behind it is seen only above it and in parts (as a headset's sweep sees it)."""
    room_n2 = np.array([[0, 0], [6.0, 0], [6.0, 4.0], [0, 4.0]])
    walls_n3 = _wall_cloud(room_n2, rng, n_points=8000)
    behind_n = (walls_n3[:, 1] > 3.9) & (walls_n3[:, 0] > 1.0) & (walls_n3[:, 0] < 4.6)
    walls_n3 = walls_n3[~(behind_n & ((walls_n3[:, 2] < 1.6) | (np.abs(walls_n3[:, 0] - 2.8) < 1.3)))]
    faces = [((1.0, 3.1), (4.6, 3.1)), ((1.0, 3.1), (1.0, 3.7)), ((4.6, 3.1), (4.6, 3.7))]
    cabinet_n3 = np.vstack([np.column_stack([np.asarray(a) + rng.random((1000, 1)) * np.subtract(b, a),
                                             rng.uniform(0.0, 0.8, 1000)]) for a, b in faces])
    viewpoints_n2 = np.column_stack([rng.uniform(1, 5, 50), rng.uniform(1, 2.5, 50)])
    return room_n2, np.vstack([walls_n3, cabinet_n3 + rng.normal(0, 0.01, cabinet_n3.shape)]), viewpoints_n2


def test_low_furniture_is_not_a_wall_where_the_cameras_stood_above_it():
    rng = np.random.default_rng(12)
    room_n2, points_n3, viewpoints_n2 = _low_cabinet_room(rng)
    head = estimate_perimeter(points_n3, rng=np.random.default_rng(0), viewpoints_n2=viewpoints_n2, camera_z_m=1.5)
    assert len(head.polygon_n2) == 4 and evaluate_polygon(head.polygon_n2, room_n2).iou > 0.99
    # the cabinet's sides make a notch when the test is off, and when the cameras stood no higher than it
    # (a robot's camera sees only the foot of a near wall, so low clusters may be walls)
    for config, camera_z_m in ((PerimeterConfig(furniture_top_m=0.0), 1.5), (PerimeterConfig(), 1.1)):
        notched = estimate_perimeter(points_n3, config, np.random.default_rng(0), viewpoints_n2, camera_z_m=camera_z_m)
        assert len(notched.polygon_n2) > 4 and evaluate_polygon(notched.polygon_n2, room_n2).iou < 0.95


def test_without_furniture_leaves_low_clusters_out_only_beside_taller_ones():
    labels_k = np.array([0, 0, 1, 1, -1])
    heights_k = np.array([2.2, 0.3, 0.7, 0.5, 0.2])
    assert without_furniture(labels_k, heights_k, 1.0).tolist() == [0, 0, -1, -1, -1]
    assert without_furniture(labels_k, heights_k, 0.0).tolist() == labels_k.tolist()            # off
    assert without_furniture(labels_k, np.minimum(heights_k, 1.1), 1.0).tolist() == labels_k.tolist()  # a low band


def test_stub_on_the_middle_of_a_wall_is_dropped_and_corner_walls_kept():
    rng = np.random.default_rng(11)
    bottom = _wall_between([0, 0], [6, 0], rng)
    left = _wall_between([0, 0], [0, 4], rng)
    stub = _wall_between([3, 0], [3, 0.5], rng, n=40)
    kept = drop_stubs([bottom, left, stub], theta_merge_rad=np.deg2rad(30), touch_m=0.2, margin_m=0.3)
    assert kept == [bottom, left]


def test_merge_consecutive_joins_a_split_wall_but_not_the_collinear_arms_of_a_u():
    rng = np.random.default_rng(12)
    u = [(0, 0), (8, 0), (8, 6), (5.5, 6), (5.5, 3), (2.5, 3), (2.5, 6), (0, 6)]
    walls = [_wall_between(u[i], u[(i + 1) % 8], rng) for i in range(8)]
    split = [_wall_between((0, 0), (3, 0), rng), _wall_between((4, 0), (8, 0), rng)] + walls[1:]
    merged = merge_consecutive(split, theta_merge_rad=np.deg2rad(30), e_merge_m=0.3, trim_m=0.1)
    assert len(merged) == 8
    assert merge_consecutive(walls, theta_merge_rad=np.deg2rad(30), e_merge_m=0.3, trim_m=0.1) == walls


@pytest.mark.parametrize('angle_deg, mode, expected_deg', [
    (0.6, 'auto', 0.0), (45.8, 'auto', 45.0), (3.0, 'auto', 3.0), (20.0, 'auto', 20.0), (20.0, 'common_angles', 0.0),
    (30.0, 'common_angles', 45.0), (40.0, 'manhattan', 0.0), (20.0, 'free', 20.0),
])
def test_snapping_modes(angle_deg, mode, expected_deg):
    rng = np.random.default_rng(13)
    base = _wall_between([0, 0], [6, 0], rng, n=800)
    a = np.deg2rad(angle_deg)
    probe = _wall_between([0, 1], [3 * np.cos(a), 1 + 3 * np.sin(a)], rng, n=400)
    snapped = snap_walls([base, probe], mode=mode, auto_snap_rad=(np.deg2rad(1.0), np.deg2rad(5.0)), trim_m=0.1)
    base_rad = snapped[0].line.angle_rad          # the room orientation, within a degree of the base wall
    assert np.degrees(angle_between_rad(base_rad, 0.0)) < 1.0
    relative_deg = np.degrees(angle_between_rad(snapped[1].line.angle_rad, base_rad + np.deg2rad(expected_deg)))
    assert relative_deg < 1.0
