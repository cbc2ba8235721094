"""Floor plans of the synthetic world: shapes, validity, determinism."""
import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Polygon

from perimeter_nodes.core.errors import InputError
from perimeter_nodes.core.synthetic.rooms import (FLOORPLAN_KINDS, RANDOM_FLOORPLAN_KINDS, SMALL_SIDE_RANGE_M,
                                                  FloorPlan, Opening, interior_angles_deg, polygon_signed_area_m2, sample_floorplan)

SEEDS = range(40)


@pytest.mark.parametrize('kind', FLOORPLAN_KINDS)
def test_every_kind_is_a_simple_ccw_polygon_of_sane_size(kind):
    for seed in SEEDS:
        plan = sample_floorplan(np.random.default_rng(seed), kind)
        polygon = Polygon(plan.polygon_n2)
        assert plan.kind == kind
        assert polygon.is_valid and polygon.exterior.is_ccw
        assert polygon_signed_area_m2(plan.polygon_n2) > 0
        low_m2, high_m2 = np.square(SMALL_SIDE_RANGE_M) if kind == 'small' else (8.0, 85.0)
        assert low_m2 <= plan.area_m2 <= high_m2
        extent_m = plan.polygon_n2.max(axis=0) - plan.polygon_n2.min(axis=0)
        assert extent_m.max() <= 13.0                       # <= 9 m x 9 m room, rotated
        assert plan.edge_lengths_n.min() >= 0.8
        angles_deg = interior_angles_deg(plan.polygon_n2)
        assert angles_deg.min() >= 60.0 - 1e-6
        assert np.abs(angles_deg - 180.0).min() > 5.0      # no collinear vertices
        assert not np.allclose(plan.polygon_n2[0], plan.polygon_n2[-1])
        assert 2.3 <= plan.height_m <= 3.2
        assert plan.polygon_n2.dtype == np.float64 and not plan.polygon_n2.flags.writeable


def test_kind_shapes():
    rng = np.random.default_rng(0)
    for _ in range(20):
        assert len(sample_floorplan(rng, 'rectangle').polygon_n2) == 4
        assert len(sample_floorplan(rng, 'L').polygon_n2) == 6
        assert len(sample_floorplan(rng, 'T').polygon_n2) == 8
        assert len(sample_floorplan(rng, 'U').polygon_n2) == 8
        assert 5 <= len(sample_floorplan(rng, 'free').polygon_n2) <= 8
        angled = sample_floorplan(rng, 'angled45')
        angles_deg = interior_angles_deg(angled.polygon_n2)
        diagonal = np.isclose(angles_deg, 135.0)
        assert 1 <= diagonal.sum() // 2 <= 2 and diagonal.sum() % 2 == 0
        lengths_n = angled.edge_lengths_n
        # the edge between the two 135 degree vertices of a cut is the diagonal wall
        cut_edges = diagonal & np.roll(diagonal, -1)
        assert (lengths_n[cut_edges] >= 1.0 - 1e-9).all()


def test_chain_rooms_are_suites_of_three_or_four_bays():
    corners = set()
    for seed in range(60):
        plan = sample_floorplan(np.random.default_rng(seed), 'chain', rotate=False)
        corners.add(len(plan.polygon_n2))
        assert plan.interior_walls_k22.shape == (0, 2, 2)
        # bays side by side along x: the vertical walls stand at 4 or 5 distinct x positions
        edges_n2 = np.roll(plan.polygon_n2, -1, axis=0) - plan.polygon_n2
        vertical_x = plan.polygon_n2[np.isclose(edges_n2[:, 0], 0.0), 0]
        assert len(np.unique(vertical_x.round(6))) in (4, 5)
        extent_m = plan.polygon_n2.max(axis=0) - plan.polygon_n2.min(axis=0)
        assert np.linalg.norm(extent_m) <= 12.5 + 1e-9
    assert {10, 12, 14} <= corners and corners <= set(range(10, 17))


def test_manhattan_kinds_stay_manhattan():
    for kind in ('rectangle', 'L', 'T', 'U', 'two_rooms', 'chain'):
        for seed in SEEDS:
            angles_deg = interior_angles_deg(sample_floorplan(np.random.default_rng(seed), kind).polygon_n2)
            assert np.all(np.isclose(angles_deg, 90.0) | np.isclose(angles_deg, 270.0))


def test_two_rooms_has_a_partition_with_a_door_gap_inside_the_outline():
    for seed in SEEDS:
        plan = sample_floorplan(np.random.default_rng(seed), 'two_rooms')
        assert plan.interior_walls_k22.shape == (2, 2, 2)
        polygon = Polygon(plan.polygon_n2).buffer(1e-6)
        for segment_22 in plan.interior_walls_k22:
            assert polygon.contains(LineString(segment_22))
        gap_m = np.linalg.norm(plan.interior_walls_k22[1, 0] - plan.interior_walls_k22[0, 1])
        assert 1.35 - 1e-9 <= gap_m <= 1.6 + 1e-9
        # the partition splits the room: the outline minus the closed partition line is two pieces
        partition = LineString([plan.interior_walls_k22[0, 0], plan.interior_walls_k22[1, 1]])
        pieces = shapely.get_parts(Polygon(plan.polygon_n2).difference(partition.buffer(0.01)))
        assert len(pieces) == 2


def test_openings_fit_their_walls():
    for kind in FLOORPLAN_KINDS:
        for seed in SEEDS:
            plan = sample_floorplan(np.random.default_rng(seed), kind)
            lengths_n = plan.edge_lengths_n
            for opening in plan.openings:
                assert opening.start_m >= 0.3 - 1e-9
                assert opening.start_m + opening.width_m <= lengths_n[opening.edge_index] - 0.3 + 1e-9
                assert 0.0 <= opening.z_bottom_m < opening.z_top_m <= plan.height_m
                if opening.kind == 'door':
                    assert opening.z_bottom_m == 0.0
            for edge in range(len(plan.polygon_n2)):
                spans = sorted((o.start_m, o.start_m + o.width_m) for o in plan.openings if o.edge_index == edge)
                assert all(a[1] < b[0] for a, b in zip(spans, spans[1:]))


def test_openings_appear_across_seeds():
    plans = [sample_floorplan(np.random.default_rng(seed)) for seed in range(60)]
    kinds = {o.kind for plan in plans for o in plan.openings}
    assert kinds == {'door', 'window'}
    assert {plan.kind for plan in plans} == set(RANDOM_FLOORPLAN_KINDS)


# Rooms of kind=None drawn before the 'chain' kind existed (kind, corners, first two vertices,
# height, rotation): a random draw must stay the same room for every seed (other models'
# training data are rendered from these seeds).
_RANDOM_DRAWS_BEFORE_CHAIN = {
    0: ('free', 8, [[-2.536282, 5.133473], [-3.025955, 3.253941]], 2.421587, 2.123159),
    1: ('U', 8, [[-1.501206, -7.264204], [4.379003, -0.674827]], 3.044932, 0.842209),
    5: ('angled45', 8, [[-2.437138, -4.241173], [-1.435396, -4.668679]], 2.887132, 0.382035),
    42: ('rectangle', 4, [[0.677716, 3.956721], [-2.535149, -0.124848]], 2.927631, 4.045524),
    1000: ('L', 6, [[2.145852, -2.505564], [0.814002, 4.386132]], 2.471933, 1.761697),
}


def test_random_draws_never_give_chain_and_are_unchanged_by_it():
    assert 'chain' in FLOORPLAN_KINDS and 'chain' not in RANDOM_FLOORPLAN_KINDS
    assert FLOORPLAN_KINDS[:len(RANDOM_FLOORPLAN_KINDS)] == RANDOM_FLOORPLAN_KINDS
    for seed, (kind, n_corners, first_two, height_m, rotation_rad) in _RANDOM_DRAWS_BEFORE_CHAIN.items():
        plan = sample_floorplan(np.random.default_rng(seed))
        assert (plan.kind, len(plan.polygon_n2)) == (kind, n_corners)
        assert np.allclose(plan.polygon_n2[:2], first_two, atol=2e-6)
        assert plan.height_m == pytest.approx(height_m, abs=2e-6)
        assert plan.rotation_rad == pytest.approx(rotation_rad, abs=2e-6)


def test_deterministic_by_seed():
    for kind in (*FLOORPLAN_KINDS, None):
        a = sample_floorplan(np.random.default_rng(7), kind)
        b = sample_floorplan(np.random.default_rng(7), kind)
        assert np.array_equal(a.polygon_n2, b.polygon_n2)
        assert np.array_equal(a.interior_walls_k22, b.interior_walls_k22)
        assert (a.height_m, a.kind, a.openings, a.rotation_rad) == (b.height_m, b.kind, b.openings, b.rotation_rad)
    c = sample_floorplan(np.random.default_rng(8), 'L')
    assert not np.array_equal(c.polygon_n2, sample_floorplan(np.random.default_rng(7), 'L').polygon_n2)


def test_rotate_false_keeps_the_room_axis_aligned():
    plan = sample_floorplan(np.random.default_rng(3), 'L', rotate=False)
    assert plan.rotation_rad == 0.0
    edges_n2 = np.roll(plan.polygon_n2, -1, axis=0) - plan.polygon_n2
    assert np.all(np.isclose(edges_n2, 0.0).any(axis=1))


def test_unknown_kind_names_the_valid_kinds():
    with pytest.raises(InputError, match='rectangle'):
        sample_floorplan(np.random.default_rng(0), 'hexagon')


def test_floorplan_rejects_clockwise_polygon_and_bad_opening():
    square_n2 = np.array([[0, 0], [4, 0], [4, 4], [0, 4]], dtype=float)
    with pytest.raises(InputError, match='counter-clockwise'):
        FloorPlan(square_n2[::-1], 2.5, 'rectangle')
    with pytest.raises(InputError, match='edges'):
        FloorPlan(square_n2, 2.5, 'rectangle', (Opening(4, 1.0, 1.0, 0.0, 2.0, 'door'),))
    with pytest.raises(InputError, match='door'):
        Opening(0, 1.0, 1.0, 0.0, 2.0, 'hatch')
