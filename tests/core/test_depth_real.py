"""Classical multi-view depth on a few frames of the real captures in ../shared/data (or
$PERIMETER_SHARED_DATA); skipped with a message where the data is absent. The accuracy figures of
record come from benchmarks/depth_bench.py; this is a short regression guard with loose bounds."""
from __future__ import annotations

import itertools
import os
from pathlib import Path

import pytest
import torch

from perimeter_nodes.core.depth.evaluation import DepthErrorSums, depth_error_sums, reference_at
from perimeter_nodes.core.depth.stereo import StereoConfig, StereoDepth, StereoStatus
from perimeter_nodes.core.io.captures import iter_capture

torch.set_num_threads(1)
SHARED_DATA = Path(os.environ.get('PERIMETER_SHARED_DATA',
                                  Path(__file__).resolve().parents[2].parent / 'shared' / 'data'))


@pytest.mark.parametrize('name, fmt, start', [('hololens_office', 'hololens', 100),
                                              ('7scenes_redkitchen', '7scenes', 150)])
def test_classical_depth_on_real_capture(name: str, fmt: str, start: int):
    folder = SHARED_DATA / name
    if not folder.is_dir():
        pytest.skip(f'real capture {folder} is absent: put the shared data at ../shared/data or set '
                    'PERIMETER_SHARED_DATA')
    frames = list(itertools.islice(iter_capture(fmt, folder), start, start + 24))
    stereo = StereoDepth(StereoConfig(consistency=None))
    total = DepthErrorSums()
    for index, ref in enumerate(frames):
        result = stereo.process(ref, keyframe=index % 10 == 9)
        if result.status is StereoStatus.DEPTH:
            total = total + depth_error_sums(result.depth_hw, reference_at(ref.depth_hw, *result.depth_hw.shape))
    metrics = total.metrics()
    assert metrics.n_reference > 0, f'no reference frame of {name} found neighbours'
    assert metrics.abs_rel < 0.25 and metrics.kept_fraction > 0.3, metrics
