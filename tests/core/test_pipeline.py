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


def test_pipeline_segmenters():
    import pytest

    from perimeter_nodes.core.errors import ConfigError
    from perimeter_nodes.core.types import LABEL_WALL
    seq = generate_sequence(seed=32, kind='rectangle', n_frames=3, width=80, height=60, rate_hz=15.0)
    frame = next(iter(sequence_frames(seq)))
    everything = RgbdPipeline(segmenter='none').add(frame)
    assert np.all(everything == LABEL_WALL)          # the ablation fuses every depth pixel
    geometric = RgbdPipeline().add(frame)
    assert 0 < np.mean(geometric == LABEL_WALL) < 1
    with pytest.raises(ConfigError, match='unknown segmenter'):
        RgbdPipeline(segmenter='magic')
