"""Weight-free multi-view depth from the plane-sweep cost volume.

Pipeline: grey images at the working resolution -> cost volume (`build_cost_volume`) -> edge-aware
cost aggregation (guided filter, the reference image as guide) -> winner-take-all with parabola
sub-plane refinement in inverse depth -> confidence (cost distinctiveness x texture; out-of-range
pixels and pixels unseen at a plane from min_judged_depth_m out rejected) -> confidence- and
colour-weighted median filtering of the depth, which also drops pixels that disagree with their
neighbourhood. Pixels below the confidence threshold stay 0.

The thresholds follow the camera's image noise (`image_noise_sigma` of each reference image): a
low-noise image (a real camera, grey noise about 0.002) counts weaker texture and less distinct
costs as evidence than a noisy one (the synthetic renderer, about 0.011), where such texture is
the noise itself.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from ..config import setting
from ..errors import ConfigError, InputError
from ..types import Intrinsics, PosedFrame
from .cost_volume import CostVolume, build_cost_volume, inverse_depth_planes


@dataclass(frozen=True)
class ClassicalConfig:
    """Parameters of the classical multi-view depth path.

    working_width: images are resampled to this width (height keeps the aspect ratio), pixels.
    z_min_m, z_max_m, n_planes: depth hypotheses, uniform in inverse depth, metres.
    match_brightness: scale each neighbour's grey image to the reference's mean (auto exposure).
    aggregation_radius_px: half size of the guided-filter window used to aggregate the costs.
    aggregation_eps: guided-filter regulariser (grey variance units); larger = closer to a box filter.
    distinctiveness_exclusion_planes: planes around the best one ignored when finding the runner-up cost.
    texture_radius_px: half size of the window of the reference's local grey standard deviation.
    texture_std_full: local grey std (grey in [0, 1]) at which texture no longer lowers the confidence.
    min_confidence: pixels whose confidence is below this are left empty.
    median_radius_px: half size of the weighted-median window.
    median_sigma_gray: grey-difference scale of the weighted median's colour weights.
    max_median_deviation: relative depth deviation from the weighted median above which a pixel is
        dropped as an outlier.
    min_judged_depth_m: a pixel is judged only where a neighbour sees it at every plane from this depth
        out (nearer planes may leave the neighbours' images): near an image border, a winner among the
        far planes alone is a guess, often a false wall far behind the true one.
    low_noise_sigma: image noise (grey std in [0, 1], `image_noise_sigma`) below which the
        low_noise_* values replace min_confidence, aggregation_radius_px, aggregation_eps and
        texture_std_full for that image; 0 never replaces them.
    """

    working_width: int = setting(320,
                                 'classical: MVS image width (px; the network runs at its trained width)',
                                 (32, 2048), name='mvs_working_width')
    z_min_m: float = setting(0.4, 'classical: nearest depth hypothesis (m)', (0.05, 10.0))
    z_max_m: float = setting(8.0, 'classical: farthest depth hypothesis (m)', (0.5, 100.0))
    n_planes: int = setting(64, 'classical: depth hypotheses of the cost volume', (8, 256))
    match_brightness: bool = True
    aggregation_radius_px: int = setting(12, 'classical: half size of the cost-aggregation window (px)', (0, 64))
    aggregation_eps: float = setting(0.1, 'classical: guided-filter regulariser (grey variance; larger = box '
                                          'filter)', (0.0001, 10.0))
    distinctiveness_exclusion_planes: int = 2
    texture_radius_px: int = 3
    texture_std_full: float = setting(0.02,
                                      'classical: local grey std (0-1) at which texture stops lowering the '
                                      'confidence',
                                      (0.001, 1.0))
    min_confidence: float = setting(0.07, 'classical: pixels below this confidence are left empty', (0.0, 0.99))
    median_radius_px: int = 3
    median_sigma_gray: float = 0.1
    max_median_deviation: float = 0.05
    min_judged_depth_m: float = 1.0
    low_noise_sigma: float = setting(0.008,
                                     'classical: image noise (grey std 0-1) below which the low_noise_* values '
                                     'apply to that image (0: never)',
                                     (0.0, 1.0))
    low_noise_min_confidence: float = setting(0.055, 'classical, low-noise image: min_confidence', (0.0, 0.99))
    low_noise_aggregation_radius_px: int = setting(20, 'classical, low-noise image: aggregation_radius_px', (0, 64))
    low_noise_aggregation_eps: float = setting(0.3, 'classical, low-noise image: aggregation_eps', (0.0001, 10.0))
    low_noise_texture_std_full: float = setting(0.015, 'classical, low-noise image: texture_std_full', (0.001, 1.0))

    def __post_init__(self) -> None:
        if int(self.working_width) < 16:
            raise ConfigError(f'working_width must be >= 16 pixels, got {self.working_width}')
        if not 0.0 < self.z_min_m < self.z_max_m:
            raise ConfigError(f'need 0 < z_min_m < z_max_m, got [{self.z_min_m}, {self.z_max_m}]')
        if int(self.n_planes) < 2 * int(self.distinctiveness_exclusion_planes) + 3:
            raise ConfigError(f'n_planes={self.n_planes} is too few for distinctiveness_exclusion_planes='
                              f'{self.distinctiveness_exclusion_planes}')
        for name in ('aggregation_radius_px', 'texture_radius_px', 'median_radius_px',
                     'distinctiveness_exclusion_planes', 'low_noise_aggregation_radius_px'):
            if int(getattr(self, name)) < 0:
                raise ConfigError(f'{name} must be >= 0, got {getattr(self, name)}')
        for name in ('aggregation_eps', 'texture_std_full', 'median_sigma_gray', 'max_median_deviation',
                     'low_noise_aggregation_eps', 'low_noise_texture_std_full'):
            if not getattr(self, name) > 0:
                raise ConfigError(f'{name} must be > 0, got {getattr(self, name)}')
        for name in ('min_confidence', 'low_noise_min_confidence'):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ConfigError(f'{name} must be in [0, 1), got {getattr(self, name)}')
        if not self.low_noise_sigma >= 0.0:
            raise ConfigError(f'low_noise_sigma must be >= 0 (0: never), got {self.low_noise_sigma}')

    def is_low_noise(self, noise_sigma: float) -> bool:
        """Whether an image of noise noise_sigma (grey std in [0, 1]) gets the low_noise_* values."""
        return noise_sigma < self.low_noise_sigma

    def for_image_noise(self, noise_sigma: float) -> 'ClassicalConfig':
        """This config, with its low_noise_* values in place where noise_sigma (grey std in [0, 1])
        is below low_noise_sigma."""
        if not self.is_low_noise(noise_sigma):
            return self
        return replace(self, min_confidence=self.low_noise_min_confidence,
                       aggregation_radius_px=self.low_noise_aggregation_radius_px,
                       aggregation_eps=self.low_noise_aggregation_eps,
                       texture_std_full=self.low_noise_texture_std_full)


# The Laplacian-difference mask of Immerkaer's noise estimate ("Fast noise variance estimation",
# 1996): it cancels any locally planar intensity, and i.i.d. noise of std sigma gives it std 6 sigma.
_NOISE_MASK_33 = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
_MAD_TO_STD = 0.6745    # median absolute value of a zero-mean unit Gaussian


def image_noise_sigma(gray_hw: np.ndarray) -> float:
    """Std of the i.i.d. noise of a float32 (H, W) grey image in [0, 1], from the median absolute
    response of Immerkaer's mask (the median keeps edges and texture out of it)."""
    response_hw = cv2.filter2D(np.asarray(gray_hw, np.float32), -1, _NOISE_MASK_33)[1:-1, 1:-1]
    if response_hw.size == 0:
        raise InputError(f'image_noise_sigma needs an image of at least 3x3 pixels, got {np.shape(gray_hw)}')
    return float(np.median(np.abs(response_hw))) / (6.0 * _MAD_TO_STD)


@dataclass(frozen=True)
class DepthEstimate:
    """Depth of a reference frame at the working resolution.

    depth_hw: float32 (H, W) metres along the optical axis, 0 where no depth is given.
    confidence_hw: float32 (H, W) in [0, 1], 0 where depth_hw is 0.
    intrinsics: pinhole intrinsics of the (H, W) grid.
    image_noise_sigma: the reference image's noise (grey std in [0, 1]) where the method measured it.
    low_noise: whether the classical low-noise thresholds were used.
    """

    depth_hw: np.ndarray
    confidence_hw: np.ndarray
    intrinsics: Intrinsics
    image_noise_sigma: float | None = None
    low_noise: bool = False


def working_intrinsics(intrinsics: Intrinsics, working_width: int) -> Intrinsics:
    """Intrinsics of `intrinsics`' camera resampled to `working_width` (height keeps the aspect ratio)."""
    height = max(2, int(round(intrinsics.height * working_width / intrinsics.width)))
    return intrinsics.scaled(int(working_width), height)


def gray_at(frame: PosedFrame, working: Intrinsics) -> np.ndarray:
    """float32 (H, W) grey in [0, 1] of `frame.rgb_hw3`, area-resampled to `working.width` x `working.height`."""
    rgb_hw3 = np.asarray(frame.rgb_hw3)
    if rgb_hw3.ndim != 3 or rgb_hw3.shape[2] != 3 or rgb_hw3.dtype != np.uint8:
        raise InputError(f'frame at stamp {frame.stamp_ns}: rgb_hw3 must be uint8 (H, W, 3), got '
                         f'{rgb_hw3.dtype} {rgb_hw3.shape}')
    gray_hw = cv2.cvtColor(rgb_hw3, cv2.COLOR_RGB2GRAY)
    if gray_hw.shape != (working.height, working.width):
        gray_hw = cv2.resize(gray_hw, (working.width, working.height), interpolation=cv2.INTER_AREA)
    return gray_hw.astype(np.float32) / 255.0


def checked_intrinsics(ref: PosedFrame, neighbours: Sequence[PosedFrame], intrinsics: Intrinsics | None,
                       caller: str) -> Intrinsics:
    """The intrinsics of the frames (`ref.intrinsics` when None), after checking that there is a
    neighbour and that every image has their size. Raises InputError otherwise."""
    if len(neighbours) == 0:
        raise InputError(f'{caller} needs at least one neighbour frame: wait until the frame buffer holds a frame '
                         'with enough baseline to the reference')
    intrinsics = ref.intrinsics if intrinsics is None else intrinsics
    for frame in (ref, *neighbours):
        if np.asarray(frame.rgb_hw3).shape[:2] != (intrinsics.height, intrinsics.width):
            raise InputError(f'frame at stamp {frame.stamp_ns} is {np.asarray(frame.rgb_hw3).shape[1::-1]} but the '
                             f'intrinsics are for {intrinsics.width}x{intrinsics.height}: pass frames of one camera')
    return intrinsics


def neighbour_grays(ref_gray_hw: np.ndarray, neighbours: Sequence[PosedFrame], working: Intrinsics,
                    match_brightness: bool) -> np.ndarray:
    """float32 (N, H, W) grey images of the neighbours at the working size, gain-matched to the reference's
    mean when match_brightness (auto exposure)."""
    nbr_gray_nhw = np.stack([gray_at(frame, working) for frame in neighbours])
    if match_brightness:
        gain_n = ref_gray_hw.mean() / np.maximum(nbr_gray_nhw.mean(axis=(1, 2)), 1e-3)
        nbr_gray_nhw = np.clip(nbr_gray_nhw * gain_n[:, None, None], 0.0, 1.0)
    return nbr_gray_nhw


def _box_hwc(image_hwc: np.ndarray, radius_px: int) -> np.ndarray:
    """Mean over a (2r+1)^2 window (border reflected) of float32 (H, W) or (H, W, C) channels."""
    size = (2 * radius_px + 1,) * 2
    if image_hwc.ndim == 2:
        return cv2.blur(image_hwc, size, borderType=cv2.BORDER_REFLECT)
    # OpenCV filters at most 512 channels per call.
    return np.concatenate([cv2.blur(np.ascontiguousarray(image_hwc[..., start:start + 512]), size,
                                    borderType=cv2.BORDER_REFLECT).reshape(*image_hwc.shape[:2], -1)
                           for start in range(0, image_hwc.shape[2], 512)], axis=2)


def guided_filter_hwc(guide_hw: np.ndarray, image_hwc: np.ndarray, radius_px: int, eps: float) -> np.ndarray:
    """Grey-guided filter (He et al.) of every channel of `image_hwc`.

    Args:
        guide_hw: float32 (H, W) guide, grey in [0, 1].
        image_hwc: float32 (H, W, C) channels to filter.
        radius_px: half window size, pixels.
        eps: regulariser, in squared guide units.

    Returns:
        float32 (H, W, C) filtered channels.
    """
    guide_hw1 = guide_hw[..., None]
    mean_guide_hw = _box_hwc(guide_hw, radius_px)
    var_guide_hw = _box_hwc(guide_hw * guide_hw, radius_px) - mean_guide_hw * mean_guide_hw
    mean_image_hwc = _box_hwc(image_hwc, radius_px)
    cov_hwc = _box_hwc(image_hwc * guide_hw1, radius_px) - mean_image_hwc * mean_guide_hw[..., None]
    slope_hwc = cov_hwc / (var_guide_hw[..., None] + eps)
    offset_hwc = mean_image_hwc - slope_hwc * mean_guide_hw[..., None]
    return _box_hwc(slope_hwc, radius_px) * guide_hw1 + _box_hwc(offset_hwc, radius_px)


def winner_take_all(cost_hwd: np.ndarray, exclusion_planes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best plane with parabola refinement and the cost ratio to the runner-up.

    Args:
        cost_hwd: float32 (H, W, D) aggregated cost, lower is better.
        exclusion_planes: planes on each side of the best one excluded from the runner-up search.

    Returns:
        index_hw: float32 (H, W) refined plane index in [0, D - 1].
        best_plane_hw: int64 (H, W) integer winner.
        ratio_hw: float32 (H, W) best cost / runner-up cost in [0, 1] (1 = ambiguous).
    """
    height, width, n_planes = cost_hwd.shape
    best_plane_hw = np.argmin(cost_hwd, axis=2)
    rows_hw, cols_hw = np.mgrid[0:height, 0:width]
    best_cost_hw = cost_hwd[rows_hw, cols_hw, best_plane_hw]
    before_hw = cost_hwd[rows_hw, cols_hw, np.clip(best_plane_hw - 1, 0, n_planes - 1)]
    after_hw = cost_hwd[rows_hw, cols_hw, np.clip(best_plane_hw + 1, 0, n_planes - 1)]
    curvature_hw = before_hw - 2.0 * best_cost_hw + after_hw
    offset_hw = np.where(curvature_hw > 1e-12, 0.5 * (before_hw - after_hw) / np.maximum(curvature_hw, 1e-12), 0.0)
    index_hw = np.clip(best_plane_hw + np.clip(offset_hw, -0.5, 0.5), 0, n_planes - 1).astype(np.float32)

    plane_d = np.arange(n_planes)
    near_best_hwd = np.abs(plane_d[None, None, :] - best_plane_hw[..., None]) <= exclusion_planes
    runner_up_hw = np.where(near_best_hwd, np.inf, cost_hwd).min(axis=2)
    ratio_hw = np.clip(best_cost_hw / np.maximum(runner_up_hw, 1e-9), 0.0, 1.0).astype(np.float32)
    return index_hw, best_plane_hw, ratio_hw


def weighted_median_depth(depth_hw: np.ndarray, weight_hw: np.ndarray, guide_hw: np.ndarray,
                          radius_px: int, sigma_gray: float) -> np.ndarray:
    """Joint weighted median of a sparse depth map, guided by the reference grey image.

    Each neighbour q of pixel p in a (2r+1)^2 window votes with weight_hw[q] * exp(-(I_q - I_p)^2 /
    (2 sigma^2)); pixels with depth 0 or weight 0 do not vote.

    Args:
        depth_hw: float32 (H, W) metres, 0 = empty.
        weight_hw: float32 (H, W) >= 0 vote weights (e.g. confidence).
        guide_hw: float32 (H, W) grey in [0, 1].
        radius_px: half window size, pixels.
        sigma_gray: grey-difference scale of the colour weight.

    Returns:
        float32 (H, W) weighted median in metres, 0 where no pixel in the window voted.
    """
    size = 2 * radius_px + 1
    height, width = depth_hw.shape
    with torch.inference_mode():
        def patches(image_hw: np.ndarray) -> torch.Tensor:
            image_11hw = torch.from_numpy(np.ascontiguousarray(image_hw, dtype=np.float32))[None, None]
            padded_11hw = F.pad(image_11hw, (radius_px,) * 4, mode='replicate')
            return F.unfold(padded_11hw, size)[0]  # (size^2, H * W)

        depth_kp, weight_kp, guide_kp = patches(depth_hw), patches(weight_hw), patches(guide_hw)
        centre_p = torch.from_numpy(np.ascontiguousarray(guide_hw, dtype=np.float32)).reshape(1, -1)
        votes_kp = weight_kp * torch.exp(-(guide_kp - centre_p) ** 2 / (2.0 * sigma_gray ** 2))
        votes_kp = votes_kp * (depth_kp > 0)
        sorted_depth_kp, order_kp = torch.sort(depth_kp, dim=0)
        cumulative_kp = torch.cumsum(torch.gather(votes_kp, 0, order_kp), dim=0)
        total_1p = cumulative_kp[-1:]
        median_index_1p = torch.searchsorted(cumulative_kp.T.contiguous(), 0.5 * total_1p.T.contiguous()).T
        median_index_1p = median_index_1p.clamp_(max=size * size - 1)
        median_p = torch.gather(sorted_depth_kp, 0, median_index_1p)[0]
        median_p = torch.where(total_1p[0] > 0, median_p, torch.zeros(()))
    return median_p.reshape(height, width).numpy()


def estimate_depth_classical(ref: PosedFrame, neighbours: Sequence[PosedFrame],
                             intrinsics: Intrinsics | None = None,
                             config: ClassicalConfig = ClassicalConfig()) -> DepthEstimate:
    """Depth of `ref` from its stereo neighbours, with a confidence; needs no learned weights.

    Args:
        ref: reference frame (rgb_hw3 uint8, world_T_cam 4x4 camera -> world, metres).
        neighbours: >= 1 frames of the same camera (e.g. `FrameBuffer.neighbours(ref)`).
        intrinsics: intrinsics of the frames' images; `ref.intrinsics` when None.
        config: parameters (`ClassicalConfig`; its low-noise values apply where the reference image's
            `image_noise_sigma` is below `low_noise_sigma`).

    Returns:
        DepthEstimate at the working resolution: depth_hw float32 metres (0 = empty: textureless,
        ambiguous, occluded, unseen or outside [z_min_m, z_max_m]) and confidence_hw float32 in [0, 1].

    Raises:
        InputError: no neighbours, or frames whose images or intrinsics disagree.
    """
    intrinsics = checked_intrinsics(ref, neighbours, intrinsics, 'estimate_depth_classical')
    working = working_intrinsics(intrinsics, config.working_width)
    ref_gray_hw = gray_at(ref, working)
    noise_sigma = image_noise_sigma(ref_gray_hw)
    config = config.for_image_noise(noise_sigma)
    nbr_gray_nhw = neighbour_grays(ref_gray_hw, neighbours, working, config.match_brightness)
    depths_d = inverse_depth_planes(config.z_min_m, config.z_max_m, config.n_planes)
    volume = build_cost_volume(ref_gray_hw, np.asarray(ref.world_T_cam, dtype=np.float64), nbr_gray_nhw,
                               np.stack([np.asarray(frame.world_T_cam, dtype=np.float64) for frame in neighbours]),
                               working.K_33, depths_d)
    depth_hw, confidence_hw = depth_from_cost_volume(volume, ref_gray_hw, config)
    return DepthEstimate(depth_hw=depth_hw, confidence_hw=confidence_hw, intrinsics=working,
                         image_noise_sigma=noise_sigma, low_noise=config.is_low_noise(noise_sigma))


def depth_from_cost_volume(volume: CostVolume, ref_gray_hw: np.ndarray,
                           config: ClassicalConfig = ClassicalConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Classical depth and confidence from a plane-sweep cost volume.

    Args:
        volume: CostVolume of the reference (D, H, W) with planes uniform in inverse depth.
        ref_gray_hw: float32 (H, W) reference grey image in [0, 1] (the aggregation and median guide).
        config: parameters (its depth-range fields are not used here: the planes come with `volume`).

    Returns:
        depth_hw: float32 (H, W) metres, 0 = empty; confidence_hw: float32 (H, W) in [0, 1], 0 where empty.
    """
    depths_d = volume.depths_d
    cost_hwd = np.ascontiguousarray(volume.cost_dhw.numpy().transpose(1, 2, 0))
    seen_hwd = volume.valid_count_dhw.numpy().transpose(1, 2, 0) > 0
    aggregated_hwd = guided_filter_hwc(ref_gray_hw, cost_hwd, int(config.aggregation_radius_px),
                                       config.aggregation_eps)

    index_hw, best_plane_hw, ratio_hw = winner_take_all(aggregated_hwd, int(config.distinctiveness_exclusion_planes))
    inverse_depth_hw = 1.0 / depths_d[0] + index_hw * (1.0 / depths_d[-1] - 1.0 / depths_d[0]) / (len(depths_d) - 1)
    depth_hw = (1.0 / inverse_depth_hw).astype(np.float32)

    mean_hw = _box_hwc(ref_gray_hw, int(config.texture_radius_px))
    local_std_hw = np.sqrt(np.maximum(_box_hwc(ref_gray_hw * ref_gray_hw, int(config.texture_radius_px))
                                      - mean_hw * mean_hw, 0.0))
    texture_hw = np.clip(local_std_hw / config.texture_std_full, 0.0, 1.0)
    seen_hw = seen_hwd[:, :, depths_d >= config.min_judged_depth_m].all(axis=2)
    inside_range_hw = (best_plane_hw > 0) & (best_plane_hw < len(depths_d) - 1)
    confidence_hw = ((1.0 - ratio_hw) * texture_hw * seen_hw * inside_range_hw).astype(np.float32)
    keep_hw = confidence_hw >= config.min_confidence
    depth_hw = np.where(keep_hw, depth_hw, 0.0).astype(np.float32)

    median_hw = weighted_median_depth(depth_hw, confidence_hw * keep_hw, ref_gray_hw,
                                      int(config.median_radius_px), config.median_sigma_gray)
    consistent_hw = keep_hw & (np.abs(median_hw - depth_hw) <= config.max_median_deviation * median_hw)
    return (np.where(consistent_hw, median_hw, 0.0).astype(np.float32),
            np.where(consistent_hw, confidence_hw, 0.0).astype(np.float32))
