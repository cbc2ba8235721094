"""The camera path as free space: weak polygon edges move out to enclose the viewpoints."""
import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from perimeter_nodes.core.errors import ConfigError, InputError
from perimeter_nodes.core.evaluation.metrics import evaluate_polygon
from perimeter_nodes.core.perimeter.estimator import PerimeterConfig, estimate_perimeter
from perimeter_nodes.core.perimeter.polygon import edge_supports
from perimeter_nodes.core.perimeter.viewpoints import enclose_viewpoints, thin_viewpoints, weak_edges


def _wall_points(segments, rng, per_m=400, noise_m=0.01, height_m=2.5):
    """Points (n, 3) on vertical walls over the 2D segments ((a, b), ...), z in [0, height]."""
    chunks = []
    for a, b in segments:
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = int(per_m * np.linalg.norm(b - a))
        xy_n2 = a + rng.random((n, 1)) * (b - a)
        chunks.append(np.column_stack([xy_n2, rng.uniform(0.0, height_m, n)]))
    points_n3 = np.concatenate(chunks)
    return points_n3 + rng.normal(0.0, noise_m, points_n3.shape)


# A 6 x 4 m room whose right wall (x = 6) was never measured: only the first 3 m of the bottom and
# top walls were, so the estimator can only close the room at about x = 3. The camera walked to x = 5.
ROOM_N2 = np.array([[0, 0], [6.0, 0], [6.0, 4.0], [0, 4.0]])
SEEN = [((0, 0), (3.0, 0)), ((0, 4.0), (3.0, 4.0)), ((0, 0), (0, 4.0))]
PATH_N2 = np.column_stack([np.linspace(1.0, 5.0, 30), np.full(30, 2.0) + 0.5 * np.sin(np.linspace(0, 6, 30))])


def test_a_room_closed_only_by_the_camera_path_is_open_and_still_holds_the_path():
    """By default the outline stays near the observations: the walls beyond where their points end
    and the wall placed beyond the path are open where they stray from both."""
    points_n3 = _wall_points(SEEN, np.random.default_rng(0))
    estimate = estimate_perimeter(points_n3, PerimeterConfig(n_trials=3), np.random.default_rng(1),
                                  viewpoints_n2=PATH_N2)
    room = Polygon(estimate.polygon_n2)
    assert not estimate.closed and room.is_valid and all(room.contains(Point(p)) for p in PATH_N2)
    observed_n2 = np.vstack([points_n3[:, :2], PATH_N2])
    for vertex in estimate.polygon_n2:
        assert np.linalg.norm(observed_n2 - vertex, axis=1).min() <= 0.45     # no invented corner


def test_the_wall_the_points_miss_moves_out_beyond_the_camera_path():
    points_n3 = _wall_points(SEEN, np.random.default_rng(0))
    config = PerimeterConfig(n_trials=3, open_beyond_m=0.0)      # closed at any cost: see the next test
    without = estimate_perimeter(points_n3, config, np.random.default_rng(1))
    with_path = estimate_perimeter(points_n3, config, np.random.default_rng(1), viewpoints_n2=PATH_N2)
    assert without.polygon_n2[:, 0].max() < 3.3                   # closed where the points end
    right_x = with_path.polygon_n2[:, 0].max()
    assert right_x == pytest.approx(5.0 + config.viewpoint_clearance_m, abs=0.08)   # viewpoints thinned to 0.1 m cells
    room = Polygon(with_path.polygon_n2)
    assert room.is_valid and room.exterior.is_ccw and len(with_path.polygon_n2) == 4
    assert all(room.contains(Point(p)) for p in PATH_N2)
    assert evaluate_polygon(with_path.polygon_n2, ROOM_N2).iou > evaluate_polygon(without.polygon_n2, ROOM_N2).iou + 0.3
    moved = int(np.argmax(with_path.polygon_n2[:, 0] + np.roll(with_path.polygon_n2[:, 0], -1)))
    assert not with_path.walls[moved].measured                     # still an inferred edge, now longer
    off = estimate_perimeter(points_n3, PerimeterConfig(n_trials=3, viewpoint_clearance_m=0.0, open_beyond_m=0.0),
                             np.random.default_rng(1), viewpoints_n2=PATH_N2)
    np.testing.assert_allclose(off.polygon_n2, without.polygon_n2)


def test_measured_walls_stay_and_inside_viewpoints_change_nothing():
    rng = np.random.default_rng(2)
    points_n3 = _wall_points([(ROOM_N2[i], ROOM_N2[(i + 1) % 4]) for i in range(4)], rng)
    config = PerimeterConfig(n_trials=3)
    reference = estimate_perimeter(points_n3, config, np.random.default_rng(3))
    inside = estimate_perimeter(points_n3, config, np.random.default_rng(3), viewpoints_n2=PATH_N2)
    np.testing.assert_allclose(inside.polygon_n2, reference.polygon_n2)
    # A camera beyond a measured wall (looking in through a doorway, or a bad pose) moves nothing.
    outside = estimate_perimeter(points_n3, config, np.random.default_rng(3),
                                 viewpoints_n2=np.array([[7.0, 2.0], [6.5, 1.0]]))
    np.testing.assert_allclose(outside.polygon_n2, reference.polygon_n2)


def test_enclose_viewpoints_moves_only_weak_edges_and_recounts_their_support():
    square_n2 = np.array([[0, 0], [4.0, 0], [4.0, 4.0], [0, 4.0]])
    points_n2 = np.concatenate([np.column_stack([np.linspace(0, 4, 200), np.zeros(200)]),     # bottom
                                np.column_stack([np.full(200, 4.0), np.linspace(0, 4, 200)])])  # right
    supports = edge_supports(square_n2, np.array([True, True, True, False]), points_n2, 0.15)
    assert list(weak_edges(square_n2, supports, 0.5)) == [False, False, True, True]
    views_n2 = np.array([[2.0, 4.5], [-1.0, 2.0], [3.9, 2.0]])    # beyond top, beyond left, near right
    polygon_n2, new_supports = enclose_viewpoints(square_n2, supports, views_n2, points_n2, clearance_m=0.3,
                                                  min_cover=0.5, support_band_m=0.15)
    assert polygon_n2[:, 1].max() == pytest.approx(4.8)          # top moved out to 4.5 + 0.3
    assert polygon_n2[:, 0].min() == pytest.approx(-1.3)         # left moved out to -1.0 - 0.3
    assert polygon_n2[:, 0].max() == pytest.approx(4.0)          # the measured right wall stays
    assert new_supports[0].observed_length_m == pytest.approx(4.0, abs=0.11)   # bottom: its points, not more
    assert [s.measured for s in new_supports] == [True, True, False, False]    # a moved edge is inferred
    same, same_supports = enclose_viewpoints(square_n2, supports, np.array([[2.0, 2.0]]), points_n2,
                                             clearance_m=0.3, min_cover=0.5, support_band_m=0.15)
    np.testing.assert_allclose(same, square_n2)
    assert same_supports == supports


def test_viewpoint_inputs_and_settings_are_checked():
    np.testing.assert_allclose(thin_viewpoints(np.array([[0.01, 0.02], [0.03, 0.04], [np.nan, 1.0], [1.0, 1.0]])),
                               [[0.05, 0.05], [1.05, 1.05]])
    with pytest.raises(InputError, match='shape'):
        thin_viewpoints(np.zeros((4, 3)))
    with pytest.raises(ConfigError, match='viewpoint_clearance_m'):
        PerimeterConfig(viewpoint_clearance_m=-0.1)
    with pytest.raises(ConfigError, match='weak_edge_cover'):
        PerimeterConfig(weak_edge_cover=1.5)
    with pytest.raises(ConfigError, match='min_views_beyond_wall'):
        PerimeterConfig(min_views_beyond_wall=-1)


def test_a_measured_wall_moves_when_a_metre_of_the_camera_path_lies_beyond_it():
    """A U room's notch side taken for its outer wall (the outer wall got no points): the camera
    walked 1.5 m beyond it, so it is an inner face and the room extends past the path."""
    square_n2 = np.array([[0, 0], [4.0, 0], [4.0, 4.0], [0, 4.0]])
    points_n2 = np.concatenate([np.column_stack([np.linspace(0, 4, 200), np.zeros(200)]),
                                np.column_stack([np.full(200, 4.0), np.linspace(0, 4, 200)])])
    supports = edge_supports(square_n2, np.ones(4, bool), points_n2, 0.15)     # right wall (edge 1) measured
    path_n2 = np.column_stack([np.full(20, 4.6), np.linspace(0.5, 3.5, 20)])   # 20 cells beyond it
    kwargs = dict(clearance_m=0.3, min_cover=0.5, support_band_m=0.15)
    moved, moved_supports = enclose_viewpoints(square_n2, supports, path_n2, points_n2, min_views_beyond_wall=10,
                                               **kwargs)
    assert moved[:, 0].max() == pytest.approx(4.9)
    assert [s.measured for s in moved_supports] == [True, False, True, True]
    for few in (path_n2[:5], path_n2):     # 5 cells beyond a measured wall, or the rule off: it stays
        stays, _ = enclose_viewpoints(square_n2, supports, few, points_n2,
                                      min_views_beyond_wall=10 if len(few) == 5 else 0, **kwargs)
        np.testing.assert_allclose(stays, square_n2)


def test_a_measured_wall_steps_out_where_the_camera_walked_on_past_its_end():
    """The right wall's points end halfway (y = 2) and the camera walked on beyond the line of the
    wall past that end (into an alcove): only the part past the points' end moves out, with a step."""
    square_n2 = np.array([[0, 0], [4.0, 0], [4.0, 4.0], [0, 4.0]])
    points_n2 = np.concatenate([np.column_stack([np.linspace(0, 4, 200), np.zeros(200)]),
                                np.column_stack([np.full(100, 4.0), np.linspace(0, 2, 100)])])
    supports = edge_supports(square_n2, np.ones(4, bool), points_n2, 0.15)
    path_n2 = np.column_stack([np.full(12, 4.6), np.linspace(2.6, 3.7, 12)])    # 12 cells beyond, past y = 2
    stepped, stepped_supports = enclose_viewpoints(square_n2, supports, path_n2, points_n2, clearance_m=0.3,
                                                   min_cover=0.5, support_band_m=0.15, min_views_beyond_wall=10)
    np.testing.assert_allclose(stepped, [[0, 0], [4.0, 0], [4.0, 2.0], [4.9, 2.0], [4.9, 4.0], [0, 4.0]], atol=0.02)
    assert [s.measured for s in stepped_supports] == [True, True, False, False, True, True]
    # the path beyond the middle of the wall (a walk out through a gap in it): the whole wall moves
    middle_n2 = np.column_stack([np.full(12, 4.6), np.linspace(0.4, 1.5, 12)])
    points_n2 = np.concatenate([points_n2, np.column_stack([np.full(100, 4.0), np.linspace(2, 4, 100)])])
    supports = edge_supports(square_n2, np.ones(4, bool), points_n2, 0.15)
    moved, _ = enclose_viewpoints(square_n2, supports, middle_n2, points_n2, clearance_m=0.3, min_cover=0.5,
                                  support_band_m=0.15, min_views_beyond_wall=10)
    np.testing.assert_allclose(moved, [[0, 0], [4.9, 0], [4.9, 4.0], [0, 4.0]], atol=0.02)
