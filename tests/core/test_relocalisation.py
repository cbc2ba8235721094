"""Map-frame corrections told from fast motion: a fast head turn must never move the map, a real
relocalisation must still be absorbed."""
import numpy as np
import pytest

from perimeter_nodes.core.evaluation.metrics import evaluate_polygon
from perimeter_nodes.core.fusion import relocalisation
from perimeter_nodes.core.fusion.map_store import WallMap
from perimeter_nodes.core.fusion.relocalisation import PoseJumpConfig, View, view_agreement
from perimeter_nodes.core.perimeter.estimator import estimate_perimeter
from perimeter_nodes.core.synthetic.sequence import SynthConfig, generate
from perimeter_nodes.core.types import LABEL_WALL, Intrinsics


def fuse(config: SynthConfig, jumps: PoseJumpConfig = PoseJumpConfig()) -> tuple[WallMap, float]:
    """Fuse a synthetic sequence's true depth and wall labels with its published poses; (map, IoU)."""
    seq = generate(config)
    wall_map = WallMap(jump_config=jumps)
    for index, (stamp_ns, view) in enumerate(seq.frames()):
        wall_map.integrate(stamp_ns, view.depth_hw, seq.intrinsics, seq.published_poses_n44[index],
                           view.labels_hw == LABEL_WALL)
    estimate = estimate_perimeter(wall_map.wall_points(), viewpoints_n2=wall_map.viewpoints()[:, :2])
    return wall_map, evaluate_polygon(estimate.polygon_n2, seq.plan.polygon_n2).iou


def fast(kind: str, seed: int, **kwargs) -> SynthConfig:
    """A fast camera path in a room whose doors open onto the outdoors: the IoU then measures the
    map's frame alone (what a hall seen through a door costs is the benchmarks' business)."""
    return SynthConfig(seed=seed, kind=kind, n_frames=240, width=160, height=120, path_kind='fast',
                       dropped_frames=0.1, halls=False, **kwargs)


@pytest.mark.parametrize('kind, seed', [('L', 11), ('U', 12)])
def test_fast_head_turns_with_dropped_frames_never_move_the_map(kind, seed):
    wall_map, iou = fuse(fast(kind, seed))
    assert wall_map.pose_jumps == 0, wall_map.jumps.counts
    assert iou >= 0.95, iou


def test_every_fast_step_suspected_is_refused_by_the_depth():
    """With no speed allowance every snap turn is suspected; the view test refuses them all, and so
    does the map test on its own."""
    wall_map, iou = fuse(fast('U', 13), PoseJumpConfig(speed_factor=0.0))
    counts = wall_map.jumps.counts
    assert counts['suspected'] >= 20 and counts['accepted'] == 0, counts
    assert iou >= 0.95, iou


def test_the_map_test_alone_refuses_fast_turns(monkeypatch):
    monkeypatch.setattr(relocalisation.JumpDecision, '_view_went_on', lambda self, prev, view: np.eye(4))
    wall_map, iou = fuse(fast('T', 14), PoseJumpConfig(speed_factor=0.0))
    counts = wall_map.jumps.counts
    assert counts['suspected'] >= 20 and counts['accepted'] == 0, counts
    assert iou >= 0.95, iou


@pytest.mark.parametrize('kind, seed, offset', [('L', 15, (0.8, 0.3, 20.0)), ('U', 16, (-1.5, 1.0, -60.0))])
def test_a_relocalisation_half_way_is_verified_and_absorbed(kind, seed, offset):
    config = SynthConfig(seed=seed, kind=kind, n_frames=240, width=160, height=120, path_kind='walk',
                         dropped_frames=0.05, relocalisation=offset)
    wall_map, iou = fuse(config)
    assert wall_map.pose_jumps == 1, wall_map.jumps.counts
    assert iou >= 0.95, iou
    _, iou_without = fuse(config, PoseJumpConfig(enabled=False))
    assert iou_without < iou - 0.02, (iou_without, iou)     # the doubled walls the correction removes


def test_view_agreement_sees_a_turned_camera():
    intrinsics = Intrinsics(100.0, 100.0, 79.5, 59.5, 160, 120)
    rows = np.arange(120, dtype=np.float32)[:, None]
    depth_hw = np.broadcast_to(1.5 + 4.0 * np.abs(np.arange(160, dtype=np.float32) - 60) / 160 + 0 * rows,
                               (120, 160)).copy()
    view = View.of(0, depth_hw, intrinsics, np.eye(4))
    assert view_agreement(view, view, np.eye(4), 0.1) == (1.0, view.depth_bh_bw.size)
    turned = View.of(1, np.roll(depth_hw, 48, axis=1), intrinsics, np.eye(4))
    agreement, n = view_agreement(turned, view, np.eye(4), 0.1)
    assert n == view.depth_bh_bw.size and agreement < 0.5
