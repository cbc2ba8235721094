"""Published perimeter over time: held walls, per-wall / per-corner support and stamps, state JSON."""
import json

import numpy as np
import pytest

from perimeter_nodes.core.io import messages as m
from perimeter_nodes.core.perimeter.estimator import estimate_perimeter
from perimeter_nodes.core.perimeter.tracking import HoldConfig, TrackedPerimeter, track
from perimeter_nodes.core.state import StateError
from perimeter_nodes.core.types import PerimeterEstimate, WallSupport

RECT = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])


def estimate(polygon_n2, lengths, measured=None):
    measured = [True] * len(polygon_n2) if measured is None else measured
    return PerimeterEstimate(np.asarray(polygon_n2, float),
                             tuple(WallSupport(100, float(l), m) for l, m in zip(lengths, measured)))


def wall_points(polygon_n2, step_m=0.05):
    ring = np.vstack([polygon_n2, polygon_n2[:1]])
    return np.vstack([np.linspace(a, b, max(2, int(np.linalg.norm(b - a) / step_m))) for a, b in zip(ring, ring[1:])])


def test_walls_that_barely_moved_and_grew_little_keep_their_place():
    first = track(None, estimate(RECT, [3.5, 2.5, 3.5, 2.5]), wall_points(RECT), 1_000)
    assert first.held == 0 and all(w.last_update_ns == 1_000 for w in first.walls)
    assert all(c.measured and c.n_points >= 5 for c in first.corners)
    # a re-fit jittering every wall by 1-3 cm, with 5 % more observed length: the polygon stays put
    jitter = RECT + np.array([[0.01, -0.02], [0.03, -0.01], [0.02, 0.01], [-0.01, 0.02]])
    second = track(first, estimate(jitter, [3.6, 2.6, 3.6, 2.6]), wall_points(jitter), 2_000)
    assert second.held == 4
    np.testing.assert_allclose(second.polygon_n2, RECT, atol=1e-9)
    assert all(w.last_update_ns == 1_000 for w in second.walls)
    assert [w.observed_length_m for w in second.walls] == [3.6, 2.6, 3.6, 2.6]  # support is the latest
    # the right wall (edge 1) really moved by 10 cm: it is re-fitted, the others stay
    moved = RECT + np.array([[0, 0], [0.1, 0], [0.1, 0], [0, 0]])
    third = track(second, estimate(moved, [3.6, 2.6, 3.6, 2.6]), wall_points(moved), 3_000)
    assert third.held == 3
    np.testing.assert_allclose(third.polygon_n2, moved, atol=1e-9)
    assert [w.last_update_ns for w in third.walls] == [1_000, 3_000, 1_000, 1_000]
    assert [c.last_update_ns for c in third.corners] == [1_000, 3_000, 3_000, 1_000]
    # the bottom wall (edge 0) gained 30 % observed length: re-fitted although it barely moved
    shifted = moved + np.array([[0, 0.02], [0, 0.02], [0, 0], [0, 0]])
    fourth = track(third, estimate(shifted, [3.6 * 1.3, 2.6, 3.6, 2.6]), wall_points(shifted), 4_000)
    assert fourth.walls[0].last_update_ns == 4_000 and fourth.walls[0].fit_length_m == pytest.approx(4.68)
    assert fourth.polygon_n2[0, 1] == pytest.approx(0.02)


def test_a_new_part_of_the_room_leaves_the_seen_walls_in_place():
    """The rectangle grows into an L as the camera sees the rest of the room; the walls seen
    before are held at their lines, the new walls come in at the new stamp."""
    first = track(None, estimate(RECT, [3.8, 2.8, 3.8, 2.8]), wall_points(RECT), 1_000)
    ell = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [2.0, 3.0], [2.0, 5.0], [0.0, 5.0]])
    ell_fit = ell + np.array([[0.02, 0.01], [0.01, 0.01], [0.01, 0.0], [0, 0], [0, 0], [0.02, 0]])
    second = track(first, estimate(ell_fit, [3.8, 2.8, 1.9, 1.9, 1.9, 4.9]), wall_points(ell_fit), 2_000)
    # bottom, right and the seen part of the top wall: same lines, little growth; the left wall grew
    # from 2.8 to 4.9 m observed and is re-fitted
    assert second.held == 3
    np.testing.assert_allclose(second.polygon_n2[1:4], ell[1:4], atol=1e-9)
    np.testing.assert_allclose(second.polygon_n2[0], ell_fit[5][0:1].tolist() + [0.0], atol=1e-9)
    assert [w.last_update_ns for w in second.walls] == [1_000, 1_000, 1_000, 2_000, 2_000, 2_000]


def test_holding_can_be_switched_off_and_never_breaks_the_polygon():
    first = track(None, estimate(RECT, [3.5, 2.5, 3.5, 2.5]), wall_points(RECT), 1)
    jitter = RECT + 0.01
    off = track(first, estimate(jitter, [3.5, 2.5, 3.5, 2.5]), wall_points(jitter), 2, HoldConfig(enabled=False))
    assert off.held == 0 and np.allclose(off.polygon_n2, jitter)
    # a previous wall that would cut the new polygon if held: the new estimate is published as it is
    narrow = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 0.04], [0.0, 0.04]])
    shifted = narrow + np.array([[0, 0.03], [0, 0.03], [0, -0.005], [0, -0.005]])  # both held: area 0
    prev = track(None, estimate(narrow, [4, 0.04, 4, 0.04]), wall_points(narrow), 1)
    out = track(prev, estimate(shifted, [4, 0.04, 4, 0.04]), wall_points(shifted), 2, HoldConfig(offset_m=0.05))
    assert out.held == 0 and np.allclose(out.polygon_n2, shifted)


def test_inferred_walls_and_unobserved_corners_are_marked_so():
    polygon = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])
    seen = wall_points(polygon[:3])[:-1]  # left wall and the corners at (0, 3) and (0, 0) barely seen
    seen = seen[(seen[:, 0] > 0.5)]
    out = track(None, estimate(polygon, [3.5, 2.5, 3.5, 0.0], [True, True, True, False]), seen, 5)
    assert [w.measured for w in out.walls] == [True, True, True, False]
    assert [c.measured for c in out.corners] == [False, True, True, False]
    assert 'inferred' in out.walls[3].describe() and 'measured' in out.walls[0].describe()


def test_state_json_round_trip_and_bad_documents(tmp_path):
    cloud = np.c_[wall_points(RECT, 0.01), np.zeros(len(wall_points(RECT, 0.01)))]
    cloud = np.vstack([cloud + [0, 0, z] for z in (0.5, 1.0, 1.5)])
    est = estimate_perimeter(cloud)
    tracked = track(None, est, cloud[:, :2], 7)
    doc = json.loads(json.dumps(tracked.to_json()))
    back = TrackedPerimeter.from_json(doc)
    np.testing.assert_array_equal(back.polygon_n2, tracked.polygon_n2)
    assert back.walls == tracked.walls and back.corners == tracked.corners and back.stamp_ns == 7
    assert back.estimate().walls == est.walls
    with pytest.raises(StateError, match='not a saved perimeter'):
        TrackedPerimeter.from_json({'polygon': [[0, 0]]}, 'x.json')
    with pytest.raises(StateError, match='inconsistent'):
        TrackedPerimeter.from_json({**doc, 'walls': doc['walls'][:2]}, 'x.json')


def test_markers_draw_inferred_walls_dashed_with_a_support_text_per_wall():
    tracked = track(None, estimate(RECT, [3.5, 2.5, 3.5, 0.0], [True, True, True, False]), wall_points(RECT[:3]), 9)
    msg = m.deserialize(m.serialize(m.support_markers(
        tracked.polygon_n2, np.array([w.measured for w in tracked.walls]), [w.describe() for w in tracked.walls],
        np.array([c.measured for c in tracked.corners]), np.zeros((10, 3)), 9,
        viewpoints_n2=np.array([[1.0, 1.0], [2.0, 1.5]]))), m.MARKER_ARRAY)
    by_ns = {}
    for mk in msg.markers:
        by_ns.setdefault(mk.ns, []).append(mk)
    assert msg.markers[0].action == m.MARKER_DELETEALL
    solid = np.array([[p.x, p.y] for p in by_ns['walls_measured'][0].points])
    assert len(solid) == 6  # three measured walls, one segment each
    dashes = np.array([[p.x, p.y] for p in by_ns['walls_inferred'][0].points]).reshape(-1, 2, 2)
    assert len(dashes) == 9 and np.allclose(dashes[:, :, 0], 0.0)  # the 3 m left wall in 0.2 m dashes
    drawn_m = np.linalg.norm(dashes[:, 1] - dashes[:, 0], axis=1).sum()
    assert 1.6 < drawn_m < 2.0  # with gaps: less than the 3 m of the wall
    assert len(by_ns['corners_measured'][0].points) + len(by_ns['corners_inferred'][0].points) == 4
    texts = by_ns['wall_support']
    assert [t.text for t in texts] == [w.describe() for w in tracked.walls] and texts[3].text.startswith('inferred')
    assert (texts[0].pose.position.x, texts[0].pose.position.y) == (2.0, 0.0)
    assert [(p.x, p.y) for p in by_ns['viewpoints'][0].points] == [(1.0, 1.0), (2.0, 1.5)]
    cleared = m.support_markers(np.zeros((0, 2)), [], [], [], None, 10)
    assert [mk.action for mk in cleared.markers] == [m.MARKER_DELETEALL]
