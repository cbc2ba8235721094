"""Polygon metrics: IoU, corner error, spurious corners, Hungarian P/R/F1, wall angle error."""
import numpy as np
import pytest

from perimeter_nodes.core.errors import InputError
from perimeter_nodes.core.evaluation.metrics import PolygonMetrics, evaluate_polygon, mean_metrics

SQUARE_N2 = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])


def test_identical_polygons_are_perfect():
    m = evaluate_polygon(SQUARE_N2, SQUARE_N2)
    assert m.iou == pytest.approx(1.0) and m.corner_error_m == 0.0 and m.spurious_corners == 0.0
    assert m.f1_03 == m.f1_05 == m.precision_05 == m.recall_05 == 1.0
    assert m.angle_error_deg == pytest.approx(0.0)


def test_shifted_polygon_iou_and_corner_radii():
    m = evaluate_polygon(SQUARE_N2 + [0.4, 0.0], SQUARE_N2)
    assert m.iou == pytest.approx(3.6 * 4 / (4.4 * 4))
    assert m.corner_error_m == pytest.approx(0.4)
    assert m.f1_03 == 0.0 and m.f1_05 == 1.0


def test_extra_corners_count_as_spurious_and_lower_precision():
    pred_n2 = np.array([[0, 0], [2, 0.05], [4, 0], [4, 4], [2, 4.05], [0, 4]], float)
    m = evaluate_polygon(pred_n2, SQUARE_N2)
    assert m.spurious_corners == pytest.approx(0.5)
    assert m.precision_05 == pytest.approx(4 / 6) and m.recall_05 == 1.0
    assert m.f1_05 == pytest.approx(2 * (4 / 6) / (4 / 6 + 1))
    assert evaluate_polygon(SQUARE_N2, pred_n2).spurious_corners == 0.0      # floored at 0


def test_matching_is_one_to_one():
    # Two predicted corners near the same GT corner: only one may match it.
    pred_n2 = np.array([[0, 0], [0.1, 0], [4, 4], [0, 4]], float)
    m = evaluate_polygon(pred_n2, SQUARE_N2)
    assert m.recall_05 == pytest.approx(3 / 4) and m.precision_05 == pytest.approx(3 / 4)


def test_rotated_prediction_has_the_rotation_as_angle_error_and_order_does_not_matter():
    angle = np.deg2rad(3.0)
    centre = SQUARE_N2.mean(axis=0)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    pred_n2 = (SQUARE_N2 - centre) @ rot.T + centre
    assert evaluate_polygon(pred_n2, SQUARE_N2).angle_error_deg == pytest.approx(3.0, abs=1e-6)
    assert evaluate_polygon(pred_n2[::-1], SQUARE_N2).angle_error_deg == pytest.approx(3.0, abs=1e-6)


def test_far_prediction_has_no_matched_wall():
    m = evaluate_polygon(SQUARE_N2 + 10.0, SQUARE_N2)
    assert m.iou == 0.0 and m.f1_05 == 0.0 and np.isnan(m.angle_error_deg)


def test_invalid_polygons_raise_input_error():
    with pytest.raises(InputError):
        evaluate_polygon(SQUARE_N2[:2], SQUARE_N2)
    with pytest.raises(InputError, match='self-intersecting'):
        evaluate_polygon(np.array([[0, 0], [4, 4], [4, 0], [0, 4]], float), SQUARE_N2)


def test_mean_metrics_skips_nan_angles():
    a = evaluate_polygon(SQUARE_N2, SQUARE_N2)
    b = evaluate_polygon(SQUARE_N2 + 10.0, SQUARE_N2)
    means = mean_metrics([a, b])
    assert means['iou'] == pytest.approx(0.5) and means['angle_error_deg'] == pytest.approx(0.0)
    assert set(means) == set(PolygonMetrics.__dataclass_fields__)
    assert all(np.isnan(v) for v in mean_metrics([]).values())
