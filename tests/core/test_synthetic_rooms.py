"""Floor plans of the synthetic world: shapes, validity, determinism."""
import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Polygon

from perimeter_nodes.core.errors import InputError
from perimeter_nodes.core.synthetic.rooms import (FLOORPLAN_KINDS, FloorPlan, Opening, interior_angles_deg,
                                                  polygon_signed_area_m2, sample_floorplan)

SEEDS = range(40)


@pytest.mark.parametrize('kind', FLOORPLAN_KINDS)
def test_every_kind_is_a_simple_ccw_polygon_of_sane_size(kind):
    for seed in SEEDS:
        plan = sample_floorplan(np.random.default_rng(seed), kind)
        polygon = Polygon(plan.polygon_n2)
        assert plan.kind == kind
        assert polygon.is_valid and polygon.exterior.is_ccw
        assert polygon_signed_area_m2(plan.polygon_n2) > 0
        assert 8.0 <= plan.area_m2 <= 85.0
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


def test_manhattan_kinds_stay_manhattan():
    for kind in ('rectangle', 'L', 'T', 'U', 'two_rooms'):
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
    assert {plan.kind for plan in plans} == set(FLOORPLAN_KINDS)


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
