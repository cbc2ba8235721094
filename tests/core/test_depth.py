"""Synthetic tests of the multi-view-stereo depth core: a textured fronto-parallel plane seen by
neighbours whose images are the reference warped by the plane's exact homography."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from perimeter_nodes.core.depth import make_depth_estimator
from perimeter_nodes.core.depth.classical import ClassicalConfig, estimate_depth_classical, image_noise_sigma
from perimeter_nodes.core.depth.cost_volume import build_cost_volume, inverse_depth_planes
from perimeter_nodes.core.depth.consistency import ConsistencyConfig, ConsistencyFilter
from perimeter_nodes.core.depth.evaluation import depth_error_sums, evaluate_depths, reference_at
from perimeter_nodes.core.depth.keyframes import NeighbourStore, NeighbourConfig, relative_motion, scene_depth_m
from perimeter_nodes.core.errors import ConfigError, InputError
from perimeter_nodes.core.types import Intrinsics, PosedFrame

torch.set_num_threads(1)
WIDTH, HEIGHT = 320, 240
INTRINSICS = Intrinsics(250.0, 250.0, 159.5, 119.5, WIDTH, HEIGHT)
TEXTURELESS_COLUMNS = 60  # the left strip of the reference texture is flat grey


def _texture_hw(seed: int = 1) -> np.ndarray:
    noise_hw = cv2.GaussianBlur(np.random.default_rng(seed).random((HEIGHT, WIDTH)).astype(np.float32), (0, 0), 1.5)
    texture_hw = (noise_hw - noise_hw.min()) / (noise_hw.max() - noise_hw.min())
    texture_hw[:, :TEXTURELESS_COLUMNS] = 0.5
    return texture_hw


def _pose(translation_3: tuple[float, float, float], yaw_deg: float = 0.0) -> np.ndarray:
    world_T_cam = np.eye(4)
    world_T_cam[:3, :3] = cv2.Rodrigues(np.array([0.0, np.radians(yaw_deg), 0.0]))[0]
    world_T_cam[:3, 3] = translation_3
    return world_T_cam


def _plane_view(texture_hw: np.ndarray, plane_depth_m: float, world_T_cam: np.ndarray) -> np.ndarray:
    """What a camera at world_T_cam sees of the plane z = plane_depth_m of the reference (at the origin)
    painted with texture_hw: the reference image warped by the plane-induced homography."""
    cam_T_ref = np.linalg.inv(world_T_cam)
    K_33 = INTRINSICS.K_33
    normal_13 = np.array([[0.0, 0.0, 1.0]])
    cam_H_ref_33 = K_33 @ (cam_T_ref[:3, :3] + cam_T_ref[:3, 3:] @ normal_13 / plane_depth_m) @ np.linalg.inv(K_33)
    return cv2.warpPerspective(texture_hw, cam_H_ref_33, (WIDTH, HEIGHT), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REFLECT)


def _frame(gray_hw: np.ndarray, world_T_cam: np.ndarray, stamp_ns: int) -> PosedFrame:
    rgb_hw3 = np.repeat(np.round(gray_hw * 255).astype(np.uint8)[..., None], 3, axis=2)
    return PosedFrame(stamp_ns=stamp_ns, rgb_hw3=rgb_hw3, intrinsics=INTRINSICS, world_T_cam=world_T_cam)


NEIGHBOUR_POSES = (_pose((0.10, 0.0, 0.0), 2.0), _pose((-0.08, 0.03, 0.02), -3.0))


def _scene(plane_depth_m: float) -> tuple[PosedFrame, list[PosedFrame]]:
    texture_hw = _texture_hw()
    ref = _frame(texture_hw, np.eye(4), 0)
    neighbours = [_frame(_plane_view(texture_hw, plane_depth_m, pose), pose, i + 1)
                  for i, pose in enumerate(NEIGHBOUR_POSES)]
    return ref, neighbours


def test_inverse_depth_planes_are_uniform_in_inverse_depth():
    depths_d = inverse_depth_planes(0.5, 5.0, 64)
    assert depths_d.shape == (64,) and depths_d.dtype == np.float32
    assert depths_d[0] == pytest.approx(0.5) and depths_d[-1] == pytest.approx(5.0)
    assert np.allclose(np.diff(1.0 / depths_d.astype(np.float64)), (0.2 - 2.0) / 63, rtol=1e-4)
    with pytest.raises(InputError, match='z_min_m < z_max_m'):
        inverse_depth_planes(2.0, 1.0)


def test_cost_volume_minimum_lands_on_the_plane_depth():
    depths_d = inverse_depth_planes(0.4, 8.0, 64)
    plane_index = 40
    texture_hw = _texture_hw()
    nbr_world_T_cam_n44 = np.stack(NEIGHBOUR_POSES)
    nbr_gray_nhw = np.stack([_plane_view(texture_hw, float(depths_d[plane_index]), p) for p in NEIGHBOUR_POSES])
    volume = build_cost_volume(texture_hw, np.eye(4), nbr_gray_nhw, nbr_world_T_cam_n44, INTRINSICS.K_33, depths_d)
    assert volume.cost_dhw.shape == volume.valid_count_dhw.shape == (64, HEIGHT, WIDTH)
    textured_centre_dhw = volume.cost_dhw[:, 40:200, 100:280]
    assert int(textured_centre_dhw.mean(dim=(1, 2)).argmin()) == plane_index
    window_cost_dhw = torch.nn.functional.avg_pool2d(textured_centre_dhw[None], 7, stride=1)[0]
    assert (window_cost_dhw.argmin(dim=0) - plane_index).abs().le(1).float().mean() > 0.9
    assert float(volume.valid_count_dhw[:, 100:140, 140:180].min()) == 2.0


def test_cost_volume_marks_unseen_cells_and_does_not_depend_on_chunking():
    depths_d = inverse_depth_planes(0.4, 8.0, 16)
    texture_hw = _texture_hw()
    pose = _pose((0.3, 0.0, 0.0))
    nbr_gray_1hw = _plane_view(texture_hw, 2.0, pose)[None]
    volume = build_cost_volume(texture_hw, np.eye(4), nbr_gray_1hw, pose[None], INTRINSICS.K_33, depths_d,
                               empty_cost=7.0, planes_per_chunk=5)
    # On the nearest plane (disparity 250 px * 0.3 m / 0.4 m = 187 px) the left part of the reference is
    # seen by no neighbour shifted 0.3 m to the right; the outer rows fall on (or round onto) the
    # neighbour's border ring.
    unseen_hw = volume.valid_count_dhw[0] == 0
    assert bool(unseen_hw[:, :180].all()) and not bool(unseen_hw[2:-2, 195:].any())
    assert bool(unseen_hw[0].all())
    assert bool((volume.cost_dhw[0][unseen_hw] == 7.0).all())
    one_by_one = build_cost_volume(texture_hw, np.eye(4), nbr_gray_1hw, pose[None], INTRINSICS.K_33, depths_d,
                                   empty_cost=7.0, planes_per_chunk=1)
    assert torch.allclose(volume.cost_dhw, one_by_one.cost_dhw)


def test_cost_volume_marks_points_behind_the_neighbour_unseen():
    depths_d = inverse_depth_planes(0.4, 8.0, 32)
    texture_hw = _texture_hw()
    forward_pose = _pose((0.0, 0.0, 1.0))  # 1 m ahead of the reference: nearer planes are behind it
    volume = build_cost_volume(texture_hw, np.eye(4), texture_hw[None], forward_pose[None], INTRINSICS.K_33,
                               depths_d)
    behind_d = torch.from_numpy(depths_d < 0.99)
    assert bool((volume.valid_count_dhw[behind_d] == 0).all())
    assert bool((volume.valid_count_dhw[~behind_d][:, HEIGHT // 2, WIDTH // 2] == 1).all())


def test_cost_volume_rejects_inconsistent_inputs():
    depths_d = inverse_depth_planes(0.4, 8.0, 8)
    texture_hw = _texture_hw()
    with pytest.raises(InputError, match='reference resolution'):
        build_cost_volume(texture_hw, np.eye(4), texture_hw[None, :100], np.eye(4)[None], INTRINSICS.K_33, depths_d)
    bad_pose = np.full((1, 4, 4), np.nan)
    with pytest.raises(InputError, match='non-finite'):
        build_cost_volume(texture_hw, np.eye(4), texture_hw[None], bad_pose, INTRINSICS.K_33, depths_d)


def test_classical_recovers_plane_depth_and_leaves_textureless_empty():
    plane_depth_m = 2.3
    ref, neighbours = _scene(plane_depth_m)
    estimate = estimate_depth_classical(ref, neighbours, config=ClassicalConfig())
    depth_hw, confidence_hw = estimate.depth_hw, estimate.confidence_hw
    assert depth_hw.shape == (HEIGHT, WIDTH) and depth_hw.dtype == np.float32
    assert estimate.intrinsics.width == WIDTH
    textured_hw = depth_hw[10:-10, TEXTURELESS_COLUMNS + 15:-10]
    kept_k = textured_hw[textured_hw > 0]
    assert kept_k.size > 0.8 * textured_hw.size
    relative_error_k = np.abs(kept_k / plane_depth_m - 1.0)
    assert np.median(relative_error_k) < 0.01 and np.percentile(relative_error_k, 95) < 0.03
    assert (depth_hw[:, :TEXTURELESS_COLUMNS - 5] > 0).mean() < 0.01
    assert np.all((confidence_hw >= 0) & (confidence_hw <= 1)) and np.all(confidence_hw[depth_hw == 0] == 0)


def test_classical_leaves_pixels_whose_near_planes_leave_the_neighbours_empty():
    # One neighbour 0.3 m to the right: for the reference's left 75 columns the planes nearer than 1 m
    # (min_judged_depth_m; 75 px of disparity there) warp out of its image, only the farther ones stay in. A winner
    # among those alone is not trusted (at an image border it is often a far, false wall): those pixels stay
    # empty, even where the true plane (33 px) was seen; the rest still gets the plane's depth.
    plane_depth_m = 2.3
    texture_hw = _texture_hw()
    texture_hw[:, :TEXTURELESS_COLUMNS] = _texture_hw(seed=2)[:, :TEXTURELESS_COLUMNS]
    pose = _pose((0.3, 0.0, 0.0))
    ref = _frame(texture_hw, np.eye(4), 0)
    neighbour = _frame(_plane_view(texture_hw, plane_depth_m, pose), pose, 1)
    config = ClassicalConfig()
    depth_hw = estimate_depth_classical(ref, [neighbour], config=config).depth_hw
    unjudged_px = int(250.0 * 0.3 / config.min_judged_depth_m)
    assert (depth_hw[:, :unjudged_px - 2] > 0).mean() == 0.0
    seen_hw = depth_hw[10:-10, unjudged_px + 15:-10]
    assert (seen_hw > 0).mean() > 0.8
    assert np.median(np.abs(seen_hw[seen_hw > 0] / plane_depth_m - 1.0)) < 0.02


@pytest.mark.parametrize('sigma', [0.002, 0.005, 0.012])
def test_image_noise_sigma_measures_the_noise_not_the_scene(sigma):
    rows_hw, cols_hw = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float32)
    scene_hw = 0.2 + 0.5 * cols_hw / WIDTH + 0.1 * np.sin(rows_hw / 9.0)     # shading and slow texture
    scene_hw[:, WIDTH // 2:] += 0.2                                           # and a strong edge
    noisy_hw = scene_hw + np.random.default_rng(3).normal(0.0, sigma, scene_hw.shape).astype(np.float32)
    assert image_noise_sigma(noisy_hw) == pytest.approx(sigma, rel=0.15)
    assert image_noise_sigma(scene_hw) < 0.1 * sigma
    with pytest.raises(InputError, match='3x3'):
        image_noise_sigma(np.zeros((2, 5), np.float32))


def test_low_noise_thresholds_replace_the_defaults_only_below_low_noise_sigma():
    config = ClassicalConfig()
    low = config.for_image_noise(0.5 * config.low_noise_sigma)
    assert (low.min_confidence, low.aggregation_radius_px, low.aggregation_eps, low.texture_std_full) == (
        config.low_noise_min_confidence, config.low_noise_aggregation_radius_px, config.low_noise_aggregation_eps,
        config.low_noise_texture_std_full)
    assert config.for_image_noise(config.low_noise_sigma) is config
    assert ClassicalConfig(low_noise_sigma=0.0).for_image_noise(0.0) == ClassicalConfig(low_noise_sigma=0.0)
    with pytest.raises(ConfigError, match='low_noise_sigma'):
        ClassicalConfig(low_noise_sigma=-1.0)
    with pytest.raises(ConfigError, match='low_noise_min_confidence'):
        ClassicalConfig(low_noise_min_confidence=1.5)
    # the estimate says which thresholds it used, and they are the low-noise values
    ref, neighbours = _scene(2.3)
    always = estimate_depth_classical(ref, neighbours, config=ClassicalConfig(low_noise_sigma=1.0))
    explicit = estimate_depth_classical(ref, neighbours, config=ClassicalConfig(
        low_noise_sigma=0.0, min_confidence=config.low_noise_min_confidence,
        aggregation_radius_px=config.low_noise_aggregation_radius_px,
        aggregation_eps=config.low_noise_aggregation_eps, texture_std_full=config.low_noise_texture_std_full))
    never = estimate_depth_classical(ref, neighbours, config=ClassicalConfig(low_noise_sigma=0.0))
    assert always.low_noise and not explicit.low_noise and not never.low_noise
    assert always.image_noise_sigma == pytest.approx(explicit.image_noise_sigma)
    np.testing.assert_array_equal(always.depth_hw, explicit.depth_hw)
    assert not np.array_equal(always.depth_hw, never.depth_hw)


def test_classical_leaves_out_of_range_depth_empty():
    ref, neighbours = _scene(20.0)
    estimate = estimate_depth_classical(ref, neighbours, config=ClassicalConfig(z_max_m=6.0))
    assert (estimate.depth_hw > 0).mean() < 0.05


def test_classical_needs_neighbours_and_matching_sizes():
    ref, neighbours = _scene(2.0)
    with pytest.raises(InputError, match='at least one neighbour'):
        estimate_depth_classical(ref, [])
    small = PosedFrame(1, neighbours[0].rgb_hw3[:100], INTRINSICS, neighbours[0].world_T_cam)
    with pytest.raises(InputError, match='one camera'):
        estimate_depth_classical(ref, [small])
    with pytest.raises(ConfigError):
        ClassicalConfig(z_min_m=3.0, z_max_m=1.0)


def test_factory_builds_classical_and_rejects_unknown_methods():
    ref, neighbours = _scene(2.0)
    estimator = make_depth_estimator('classical', ClassicalConfig(working_width=160))
    assert estimator(ref, neighbours).depth_hw.shape == (120, 160)
    with pytest.raises(ConfigError, match='unknown depth method'):
        make_depth_estimator('magic')


def test_keyframe_store_keeps_frames_by_motion_and_is_bounded():
    config = NeighbourConfig(store_min_translation_m=0.01, store_min_rotation_deg=2.0, buffer_size=3)
    store = NeighbourStore(config)
    gray_hw = _texture_hw()
    kept = [store.add(_frame(gray_hw, _pose((0.006 * i, 0.0, 0.0)), i)) for i in range(8)]
    assert kept == [True, False, True, False, True, False, True, False] and len(store) == 3  # 2, 4, 6 remain
    assert store.add(_frame(gray_hw, _pose((0.036, 0.0, 0.0), yaw_deg=3.0), 8))  # turned, not moved
    with pytest.raises(InputError, match='world_T_cam'):
        store.add(_frame(gray_hw, np.full((4, 4), np.nan), 99))


def test_a_turning_camera_falls_back_to_neighbours_of_larger_rotation():
    gray_hw = _texture_hw()
    ref = _frame(gray_hw, _pose((0.2, 0.0, 0.0), yaw_deg=30.0), 100)
    for fallback_deg, expected in ((40.0, [0]), (0.0, []), (25.0, [])):
        store = NeighbourStore(NeighbourConfig(max_rotation_deg=25.0, fallback_rotation_deg=fallback_deg,
                                              store_min_translation_m=0.0))
        store.add(_frame(gray_hw, _pose((0.0, 0.0, 0.0)), 0))  # 30 deg away: only the fallback takes it
        assert [f.stamp_ns for f in store.neighbours(ref, scene_depth_m=2.0)] == expected
    store = NeighbourStore(NeighbourConfig(store_min_translation_m=0.0))
    store.add(_frame(gray_hw, _pose((0.0, 0.0, 0.0)), 0))
    store.add(_frame(gray_hw, _pose((0.1, 0.0, 0.0), yaw_deg=20.0), 1))  # within 25 deg: preferred
    assert [f.stamp_ns for f in store.neighbours(ref, scene_depth_m=2.0)] == [1]  # over the larger baseline
    with pytest.raises(ConfigError, match='fallback_rotation_deg'):
        NeighbourConfig(max_rotation_deg=25.0, fallback_rotation_deg=10.0)


def test_neighbours_need_parallax_relative_to_the_scene_depth():
    config = NeighbourConfig(max_rotation_deg=15.0, min_baseline_m=0.02, min_parallax=0.05, max_neighbours=2,
                             store_min_translation_m=0.0, fallback_scene_depth_m=10.0)
    store = NeighbourStore(config)
    gray_hw = _texture_hw()
    for i, x_m in enumerate((0.0, 0.08, 0.12, 0.15)):
        store.add(_frame(gray_hw, _pose((x_m, 0.0, 0.0)), i))
    store.add(_frame(gray_hw, _pose((0.05, 0.0, 0.0), yaw_deg=20.0), 4))  # too much rotation
    store.add(_frame(gray_hw, _pose((0.2, 0.4, 0.0)), 5))  # 0.4 m away: too far
    store.add(_frame(gray_hw, _pose((0.2, 0.0, 0.0)), 100))  # the reference itself
    ref = _frame(gray_hw, _pose((0.2, 0.0, 0.0)), 100)
    # 1 m away, 5 cm of baseline is 0.05 rad of parallax: the two largest baselines win.
    assert [f.stamp_ns for f in store.neighbours(ref, scene_depth_m=1.0)] == [0, 1]
    # 4 m away, only the frame 20 cm away has 0.05 rad.
    assert [f.stamp_ns for f in store.neighbours(ref, scene_depth_m=4.0)] == [0]
    assert store.neighbours(ref, scene_depth_m=5.0) == []
    with pytest.raises(InputError, match='scene_depth_m'):
        store.neighbours(ref, scene_depth_m=0.0)
    translation_m, rotation_deg = relative_motion(np.eye(4), _pose((0.3, 0.4, 0.0), yaw_deg=10.0))
    assert translation_m == pytest.approx(0.5) and rotation_deg == pytest.approx(10.0)
    with pytest.raises(ConfigError):
        NeighbourConfig(min_baseline_m=0.5)
    with pytest.raises(ConfigError, match='min_parallax'):
        NeighbourConfig(min_parallax=-0.1)


def test_an_inflated_scene_depth_falls_back_to_the_default_depth_for_its_parallax_test():
    # One far-off estimate must not leave every later keyframe without neighbours.
    gray_hw = _texture_hw()
    store = NeighbourStore(NeighbourConfig(min_parallax=0.012, store_min_translation_m=0.0))
    store.add(_frame(gray_hw, _pose((0.0, 0.0, 0.0)), 0))
    ref = _frame(gray_hw, _pose((0.05, 0.0, 0.0)), 1)       # 5 cm: enough at 2.5 m, not at 7 m (8.4 cm)
    assert [f.stamp_ns for f in store.neighbours(ref, scene_depth_m=7.0)] == [0]
    strict = NeighbourStore(NeighbourConfig(min_parallax=0.012, store_min_translation_m=0.0,
                                           fallback_scene_depth_m=7.0))
    strict.add(_frame(gray_hw, _pose((0.0, 0.0, 0.0)), 0))
    assert strict.neighbours(ref, scene_depth_m=7.0) == []
    with pytest.raises(ConfigError, match='fallback_scene_depth_m'):
        NeighbourConfig(fallback_scene_depth_m=0.0)


def test_scene_depth_is_the_median_of_the_kept_depths():
    depth_hw = np.array([[0.0, 1.0], [2.0, 4.0]], dtype=np.float32)
    assert scene_depth_m(depth_hw) == pytest.approx(2.0)
    assert scene_depth_m(np.zeros((2, 2), np.float32), fallback_m=3.0) == pytest.approx(3.0)


def test_evaluation_pools_pixels_in_range():
    reference_hw = np.array([[1.0, 2.0], [0.0, 9.0]], dtype=np.float32)  # 0 invalid, 9 out of range
    depth_hw = np.array([[1.1, 0.0], [3.0, 9.0]], dtype=np.float32)
    sums = depth_error_sums(depth_hw, reference_hw)
    assert (sums.n_reference, sums.n_kept) == (2, 1)
    metrics = evaluate_depths([(depth_hw, reference_hw), (reference_hw, reference_hw)])
    assert metrics.kept_fraction == pytest.approx(3 / 4)
    assert metrics.abs_rel == pytest.approx(0.1 / 3)
    assert metrics.rmse_m == pytest.approx(np.sqrt(0.01 / 3))
    assert reference_at(np.ones((4, 6), np.float32), 2, 3).shape == (2, 3)
    with pytest.raises(InputError, match='reference_at'):
        depth_error_sums(depth_hw, np.ones((3, 3), np.float32))


def test_consistency_filter_keeps_depths_that_another_view_confirms():
    consistency = ConsistencyFilter(ConsistencyConfig(history=2, max_relative_difference=0.05))
    plane_hw = np.full((HEIGHT, WIDTH), 2.0, dtype=np.float32)  # fronto-parallel wall 2 m ahead
    assert not consistency.filter(plane_hw, INTRINSICS.K_33, _pose((0.0, 0.0, 0.0))).any()  # nothing to check yet
    moved_world_T_cam = _pose((0.1, 0.0, 0.0))  # same wall, 10 cm to the right: still 2 m ahead
    wrong_hw = plane_hw.copy()
    wrong_hw[100:110, 150:160] = 3.0  # an outlier patch
    wrong_hw[:, :20] = 0.0  # empty pixels stay empty
    kept_hw = consistency.filter(wrong_hw, INTRINSICS.K_33, moved_world_T_cam)
    assert not kept_hw[100:110, 150:160].any() and not kept_hw[:, :20].any()
    # The right border of the moved view sees wall the first view did not: no confirmation there.
    confirmed_hw = kept_hw[:, 20:WIDTH - 20]
    assert (confirmed_hw == 2.0).mean() > 0.95
    with pytest.raises(ConfigError, match='min_agreeing'):
        ConsistencyConfig(history=2, min_agreeing=3)
