"""The pipeline offline (no ROS): rendered synthetic rooms to their perimeter, RGB-D and RGB-only."""
import dataclasses

import numpy as np
import pytest

from perimeter_nodes.core.depth.stereo import StereoStatus
from perimeter_nodes.core.errors import ConfigError
from perimeter_nodes.core.evaluation.metrics import evaluate_polygon
from perimeter_nodes.core.pipeline import FrameOutcome, Pipeline, PipelineConfig
from perimeter_nodes.core.segmentation.labeller import LabellerConfig
from perimeter_nodes.core.synthetic.recording import sequence_frames
from perimeter_nodes.core.synthetic.sequence import SynthConfig, generate, generate_sequence
from perimeter_nodes.core.types import LABEL_WALL


def test_rgbd_pipeline_recovers_an_l_room():
    seq = generate_sequence(seed=31, kind='L', n_frames=120, width=160, height=120, rate_hz=15.0)
    pipeline = Pipeline()
    for frame in sequence_frames(seq):
        result = pipeline.add(frame)
        assert result.labels_hw.shape == frame.depth_hw.shape and result.stereo is None
    assert pipeline.camera_depth and not pipeline.fusion.scans
    estimate = pipeline.estimate()
    metrics = evaluate_polygon(estimate.polygon_n2, seq.plan.polygon_n2)
    assert metrics.iou > 0.9 and metrics.f1_05 >= 0.8, metrics
    assert len(estimate.walls) == len(estimate.polygon_n2)
    assert np.isfinite(estimate.area_m2) and estimate.area_m2 > 0


def test_rgbd_pipeline_fuses_at_the_fusion_width():
    seq = generate_sequence(seed=33, kind='rectangle', n_frames=2, width=320, height=240, rate_hz=15.0)
    frame = next(iter(sequence_frames(seq)))
    result = Pipeline(PipelineConfig(fusion_width_px=160)).add(frame)
    assert result.depth_hw.shape == result.labels_hw.shape == (120, 160)


def test_rgb_only_pipeline_recovers_a_room_seen_by_a_camera_turning_on_the_spot():
    """No translation, so no stereo baseline: the floor scans alone give the walls."""
    seq = generate(SynthConfig(seed=34, kind='rectangle', n_frames=90, path_kind='spin', width=160, height=120))
    pipeline = Pipeline(PipelineConfig(fusion=dataclasses.replace(PipelineConfig().fusion, floor_z_m=0.0)))
    outcomes = []
    for frame in sequence_frames(seq):
        result = pipeline.add(dataclasses.replace(frame, depth_hw=None, labels_hw=None))
        outcomes.append(result.outcome)
        assert result.stereo in tuple(StereoStatus) and result.labels_hw.shape == frame.rgb_hw3.shape[:2]
    assert not pipeline.camera_depth and pipeline.fusion.scans
    assert outcomes.count(FrameOutcome.FUSED) == len(outcomes)
    metrics = evaluate_polygon(pipeline.estimate().polygon_n2, seq.plan.polygon_n2)
    assert metrics.iou > 0.8, metrics


@pytest.mark.parametrize('floor_z_m', [0.0, float('nan')])
def test_rgb_only_stereo_runs_only_while_its_depth_is_of_use(floor_z_m):
    """A walk (a stereo baseline): with the floor given, stereo stops once the floor scan has
    walls; with the floor measured from stereo it never stops."""
    seq = generate(SynthConfig(seed=35, kind='rectangle', n_frames=60, path_kind='walk', width=160, height=120))
    pipeline = Pipeline(PipelineConfig(fusion=dataclasses.replace(PipelineConfig().fusion, floor_z_m=floor_z_m)))
    statuses = []
    for frame in sequence_frames(seq):
        had_walls = pipeline.fusion.scan_map.has_walls()
        statuses.append(pipeline.add(dataclasses.replace(frame, depth_hw=None, labels_hw=None)).stereo)
        assert (statuses[-1] is StereoStatus.NOT_NEEDED) == (had_walls and np.isfinite(floor_z_m))
    if np.isfinite(floor_z_m):
        assert statuses[-1] is StereoStatus.NOT_NEEDED
    else:
        assert StereoStatus.DEPTH in statuses and StereoStatus.NOT_NEEDED not in statuses


def test_pipeline_segmenters():
    seq = generate_sequence(seed=32, kind='rectangle', n_frames=3, width=80, height=60, rate_hz=15.0)
    frame = next(iter(sequence_frames(seq)))
    everything = Pipeline(PipelineConfig(labeller=LabellerConfig(segmenter='all_wall'))).add(frame).labels_hw
    assert np.all(everything == LABEL_WALL)          # the ablation fuses every depth pixel
    geometric = Pipeline(PipelineConfig(labeller=LabellerConfig(segmenter='geometric'))).add(frame).labels_hw
    assert 0 < np.mean(geometric == LABEL_WALL) < 1
    with pytest.raises(ConfigError, match='unknown segmenter'):
        LabellerConfig(segmenter='magic')
    with pytest.raises(ConfigError, match='no depth but the stream is RGB-D'):
        pipeline = Pipeline()
        pipeline.add(frame)
        pipeline.add(dataclasses.replace(frame, depth_hw=None))


def test_stages_are_made_when_first_used():
    pipeline = Pipeline(PipelineConfig(labeller=LabellerConfig(model_name='no_such_model')))
    assert 'labeller' not in vars(pipeline) and 'stereo' not in vars(pipeline)
    from perimeter_nodes.core.errors import ModelError
    with pytest.raises(ModelError):
        pipeline.labeller
