"""The stages chained offline (no ROS): a rendered synthetic room to its perimeter."""
import numpy as np

from perimeter_nodes.core.evaluation.metrics import evaluate_polygon
from perimeter_nodes.core.pipeline import RgbdPipeline
from perimeter_nodes.core.synthetic.recording import sequence_frames
from perimeter_nodes.core.synthetic.sequence import generate_sequence


def test_rgbd_pipeline_recovers_an_l_room():
    seq = generate_sequence(seed=31, kind='L', n_frames=120, width=160, height=120, rate_hz=15.0)
    pipeline = RgbdPipeline()
    for frame in sequence_frames(seq):
        labels = pipeline.add(frame)
        assert labels.shape == frame.depth_hw.shape
    estimate = pipeline.estimate()
    metrics = evaluate_polygon(estimate.polygon_n2, seq.plan.polygon_n2)
    assert metrics.iou > 0.9 and metrics.f1_05 >= 0.8, metrics
    assert len(estimate.walls) == len(estimate.polygon_n2)
    assert np.isfinite(estimate.area_m2) and estimate.area_m2 > 0
