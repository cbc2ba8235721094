"""A room seen in part is open: no invented walls or corners far from what was observed; closed
rooms are unchanged."""
import numpy as np
import pytest

from perimeter_nodes.core.evaluation.metrics import evaluate_polygon
from perimeter_nodes.core.io.report import perimeter_json
from perimeter_nodes.core.navigation.grid import FREE, OCCUPIED, polygon_to_grid
from perimeter_nodes.core.perimeter.estimator import PerimeterConfig, estimate_perimeter

ROOM_N2 = np.array([[0, 0], [5.0, 0], [5.0, 4.0], [0, 4.0]])


def _walls(segments, rng, per_m=600, noise_m=0.01):
    chunks = []
    for a, b in segments:
        a, b = np.asarray(a, float), np.asarray(b, float)
        t = rng.random(int(per_m * np.linalg.norm(b - a)))
        chunks.append(np.column_stack([a + t[:, None] * (b - a) + rng.normal(0, noise_m, (len(t), 2)),
                                       rng.uniform(0.1, 2.4, len(t))]))
    return np.concatenate(chunks)


def _farthest_vertex_m(polygon_n2, observed_n2):
    return max(np.linalg.norm(observed_n2 - v, axis=1).min() for v in polygon_n2)


@pytest.mark.parametrize('seen', [
    [((0, 0), (0, 4)), ((0, 4), (5, 4)), ((5, 4), (5, 0))],                       # three walls, bottom never seen
    [((0, 0), (0, 4)), ((0, 4), (5, 4)), ((5, 4), (5, 2.5)), ((0, 0), (1.5, 0))],  # two corners of it missing
])
def test_a_room_with_walls_never_seen_is_open_with_no_invented_corner(seen):
    points_n3 = _walls(seen, np.random.default_rng(1))
    estimate = estimate_perimeter(points_n3, rng=np.random.default_rng(2))
    assert not estimate.closed and any(w.open for w in estimate.walls)
    assert _farthest_vertex_m(estimate.polygon_n2, points_n3[:, :2]) <= 0.45
    for i, wall in enumerate(estimate.walls):       # every open edge runs where no wall was seen
        if wall.open:
            a, b = estimate.polygon_n2[i], estimate.polygon_n2[(i + 1) % len(estimate.polygon_n2)]
            middle = 0.5 * (a + b)
            assert np.linalg.norm(points_n3[:, :2] - middle, axis=1).min() > 0.4
    doc = perimeter_json(estimate, stamp_ns=0, frames_in=0, keyframes_used=0, timings_ms={})
    assert doc['closed'] is False and [w['open'] for w in doc['walls']] == [w.open for w in estimate.walls]
    grid = polygon_to_grid(estimate.polygon_n2, 0.05, open_edges_n=np.array([w.open for w in estimate.walls]))
    for i, wall in enumerate(estimate.walls):        # open sides are no walls on the grid
        a, b = estimate.polygon_n2[i], estimate.polygon_n2[(i + 1) % len(estimate.polygon_n2)]
        cell = grid.cells_hw[tuple(grid.world_to_cell((0.5 * (a + b))[None])[0])]
        assert (cell != OCCUPIED) if wall.open else (cell == OCCUPIED)


def test_a_closed_room_with_doors_and_a_hidden_corner_is_unchanged():
    seen = [((0, 0), (2.0, 0)), ((2.9, 0), (5, 0)),          # a 0.9 m door
            ((5, 0), (5, 3.4)), ((4.4, 4), (0, 4)),           # the top right corner hidden over 0.6 m
            ((0, 4), (0, 0))]
    points_n3 = _walls(seen, np.random.default_rng(3))
    closing = estimate_perimeter(points_n3, PerimeterConfig(open_beyond_m=0.0), np.random.default_rng(4))
    estimate = estimate_perimeter(points_n3, rng=np.random.default_rng(4))
    assert estimate.closed and not any(w.open for w in estimate.walls)
    np.testing.assert_array_equal(estimate.polygon_n2, closing.polygon_n2)
    assert evaluate_polygon(estimate.polygon_n2, ROOM_N2).iou > 0.98
    grid = polygon_to_grid(estimate.polygon_n2, 0.05)
    assert grid.cells_hw[tuple(grid.world_to_cell(np.array([[2.5, 2.0]]))[0])] == FREE
