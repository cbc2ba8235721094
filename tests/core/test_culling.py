"""Alpha-shape culling: exterior walls stay (also with gaps), interior walls and outliers go."""
import numpy as np
import pytest

from perimeter_nodes.core.errors import ConfigError, InputError
from perimeter_nodes.core.perimeter.culling import (alpha_cull, circumradii_m, subsample_exactly,
                                                     voxel_downsample_2d)


def _segment_points(rng, a, b, n, noise_m=0.01):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a + rng.random((n, 1)) * (b - a) + rng.normal(0.0, noise_m, (n, 2))


def _ring(rng, polygon_n2, n_per_edge):
    return np.vstack([_segment_points(rng, polygon_n2[i], polygon_n2[(i + 1) % len(polygon_n2)], n_per_edge)
                      for i in range(len(polygon_n2))])


RECT_N2 = np.array([[0.0, 0.0], [7.0, 0.0], [7.0, 5.0], [0.0, 5.0]])


def test_circumradius_of_right_triangle_is_half_the_hypotenuse():
    vertices_k2 = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0], [1.0, 1.0], [2.0, 2.0]])
    radius_t = circumradii_m(vertices_k2, np.array([[0, 1, 2], [0, 3, 4]]))
    assert radius_t[0] == pytest.approx(2.5)
    assert np.isinf(radius_t[1])    # collinear


def test_voxel_downsample_maps_each_point_to_its_cell_centroid():
    points_n2 = np.array([[0.01, 0.01], [0.02, 0.02], [1.0, 1.0]])
    centroids_k2, cell_n = voxel_downsample_2d(points_n2, 0.05)
    assert len(centroids_k2) == 2
    np.testing.assert_allclose(centroids_k2[cell_n[0]], [0.015, 0.015])
    assert cell_n[0] == cell_n[1] != cell_n[2]


def test_interior_wall_is_culled_and_exterior_walls_stay():
    rng = np.random.default_rng(1)
    exterior_n2 = _ring(rng, RECT_N2, 4000)
    interior_n2 = _segment_points(rng, [3.5, 1.5], [3.5, 3.5], 1500)     # free-standing partition
    stub_n2 = _segment_points(rng, [0.0, 2.5], [3.0, 2.5], 1500)         # partition from the left wall
    result = alpha_cull(np.vstack([exterior_n2, interior_n2, stub_n2]))
    keep = result.keep_mask_n
    assert keep[:len(exterior_n2)].all()
    assert not keep[len(exterior_n2):len(exterior_n2) + len(interior_n2)].any()
    stub_kept = keep[len(exterior_n2) + len(interior_n2):]
    assert stub_kept.mean() < 0.25           # only the part within d_cull of the wall it meets


def test_exterior_walls_with_a_door_gap_are_kept():
    rng = np.random.default_rng(2)
    exterior_n2 = _ring(rng, RECT_N2, 4000)
    door = (exterior_n2[:, 1] < 0.1) & (exterior_n2[:, 0] > 2.0) & (exterior_n2[:, 0] < 3.2)
    exterior_n2 = exterior_n2[~door]
    interior_n2 = _segment_points(rng, [3.0, 2.0], [5.0, 2.0], 800)
    result = alpha_cull(np.vstack([exterior_n2, interior_n2]))
    assert result.keep_mask_n[:len(exterior_n2)].all()
    assert not result.keep_mask_n[len(exterior_n2):].any()


def test_notch_walls_survive_with_the_fine_scale_only():
    rng = np.random.default_rng(3)
    u_n2 = np.array([[0, 0], [8, 0], [8, 6], [5.5, 6], [5.5, 3], [2.5, 3], [2.5, 6], [0, 6]], float)
    points_n2 = _ring(rng, u_n2, 2500)
    notch_bottom = (np.abs(points_n2[:, 1] - 3.0) < 0.05) & (points_n2[:, 0] > 3.0) & (points_n2[:, 0] < 5.0)
    paper = alpha_cull(points_n2, alpha_per_m=0.5)
    two_scale = alpha_cull(points_n2, alpha_per_m=0.5, alpha_fine_per_m=1.5)
    assert not paper.keep_mask_n[notch_bottom].any()       # the 3 m notch is inside the 2 m alpha shape
    assert two_scale.keep_mask_n[notch_bottom].all()
    # The fine fill of the notch's wedges reaches about 0.5 m (d_cull) from its two corners, so
    # only points right at those corners may go; the lines through them are kept.
    culled_n2 = points_n2[~two_scale.keep_mask_n]
    corners_c2 = np.array([[5.5, 3.0], [2.5, 3.0]])
    assert np.linalg.norm(culled_n2[:, None] - corners_c2[None], axis=2).min(axis=1).max() < 0.15


def test_far_outlier_blob_is_dropped():
    rng = np.random.default_rng(4)
    exterior_n2 = _ring(rng, RECT_N2, 3000)
    blob_n2 = rng.normal([20.0, 20.0], 0.05, (300, 2))
    result = alpha_cull(np.vstack([exterior_n2, blob_n2]))
    assert result.keep_mask_n[:len(exterior_n2)].all()
    assert not result.keep_mask_n[len(exterior_n2):].any()


def test_a_cloud_of_visible_walls_is_not_culled():
    # The far wall of an arm seen from one spot through its opening, its side walls never seen: a
    # short isolated segment that alpha culling drops as a stray blob; in a cloud of walls each
    # seen unhidden from a viewpoint (the RGB-only floor scan's) it is kept.
    from perimeter_nodes.core.perimeter.estimator import PerimeterConfig, culled_candidates
    rng = np.random.default_rng(5)
    exterior_n2 = _ring(rng, RECT_N2, 750)
    far_wall_n2 = np.column_stack([rng.uniform(1.0, 2.5, 200), np.full(200, RECT_N2[:, 1].max() + 3.0)])
    points_n3 = np.column_stack([np.vstack([exterior_n2, far_wall_n2]), np.full(3200, 1.0)])
    points_n3 = np.vstack([points_n3, np.zeros((100, 3))])           # the floor below the wall band
    _, culled_m = culled_candidates(points_n3, PerimeterConfig())
    _, kept_m = culled_candidates(points_n3, PerimeterConfig(), visible=True)
    assert len(kept_m) == 3200 and set(culled_m) < set(kept_m)
    assert not np.isin(np.arange(3000, 3200), culled_m).any()


def test_a_room_seen_in_two_parts_keeps_both(monkeypatch):
    # A T room whose stem walls were not seen for their first 2 m below the bar: the stem is a
    # solid component of its own, as long as the bar's, and must not be culled as an outlier.
    from perimeter_nodes.core.perimeter import culling
    rng = np.random.default_rng(3)
    bar = [((0, 0), (0, 3)), ((0, 3), (6, 3)), ((6, 3), (6, 0)), ((6, 0), (3.5, 0)), ((1.5, 0), (0, 0))]
    stem = [((1.5, -5), (1.5, -2)), ((3.5, -5), (3.5, -2)), ((1.5, -5), (3.5, -5))]
    bar_n2 = np.vstack([_segment_points(rng, a, b, 1500) for a, b in bar])
    stem_n2 = np.vstack([_segment_points(rng, a, b, 1500) for a, b in stem])
    points_n2 = np.vstack([bar_n2, stem_n2])
    keep_n = alpha_cull(points_n2, alpha_fine_per_m=1.5).keep_mask_n
    assert keep_n.all()
    monkeypatch.setattr(culling, 'MIN_COMPONENT_FRACTION', 1.0)      # the longest component only
    assert not alpha_cull(points_n2, alpha_fine_per_m=1.5).keep_mask_n[len(bar_n2):].any()


def test_collinear_points_raise_input_error():
    points_n2 = np.column_stack([np.linspace(0, 5, 500), np.zeros(500)])
    with pytest.raises(InputError, match='one line'):
        alpha_cull(points_n2)


def test_bad_parameters_raise_config_error():
    points_n2 = _ring(np.random.default_rng(5), RECT_N2, 100)
    for kw in ({'alpha_per_m': 0.0}, {'d_cull_m': -1.0}, {'voxel_m': 0.0}):
        with pytest.raises(ConfigError):
            alpha_cull(points_n2, **kw)


def test_subsample_exactly_returns_n_indices_from_the_candidates():
    rng = np.random.default_rng(6)
    many = subsample_exactly(np.arange(10, 5000), 1280, rng)
    few = subsample_exactly(np.arange(100), 1280, rng)
    assert len(many) == len(np.unique(many)) == 1280 and many.min() >= 10
    assert len(few) == 1280 and set(few) == set(range(100))
    with pytest.raises(InputError):
        subsample_exactly(np.array([], dtype=int), 10, rng)
