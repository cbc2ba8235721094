"""MVDepthNet-style depth network: the reference image and its plane-sweep cost volume in, inverse
depth at four scales and a per-pixel uncertainty out (DeepPerimeter supplementary, after Wang and
Shen, MVDepthNet, 3DV 2018).

An encoder-decoder with skip connections; each decoder level predicts inverse depth, which the next
level refines. Besides the image and the raw cost volume the network sees a soft-argmin prior: the
cost volume box-filtered over 5 x 5 pixels, a softmax over planes at a learned temperature, its
expected inverse depth and its peak probability (GC-Net's soft argmin); the finest level predicts a
residual on that prior, which lets a network small enough to train on a CPU use the cost volume
from the first iterations instead of having to discover plane indexing on its own. The
full-resolution level also predicts `log_b`, the log of the expected absolute error of log depth
(a Laplace scale, trained by negative log-likelihood), which becomes the confidence: pixels the
network itself expects to be wrong are left empty.

Shapes: B batch, D cost planes, H x W the working resolution (any size: inputs are padded to a
multiple of 16 and the outputs cropped back).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..config import setting
from ..errors import ConfigError
from ..types import Intrinsics, PosedFrame
from .classical import DepthEstimate, checked_intrinsics, gray_at, neighbour_grays, working_intrinsics
from .cost_volume import CostVolume, build_cost_volume, inverse_depth_planes

_LEVELS = 4          # encoder downsamplings: inputs are padded to a multiple of 2**_LEVELS
_RGB_MEAN, _RGB_STD = 0.45, 0.25


@dataclass(frozen=True)
class MVDepthNetConfig:
    """Architecture. n_planes, z_min_m, z_max_m: the cost volume's planes (uniform in inverse depth,
    metres), also the range of the predicted depth; base_channels: width of the first level (the
    levels have 1, 1, 2, 4, 4 times it); working_width: the image width (px) the network was trained
    at and runs at (the cost volume's disparities scale with it)."""

    n_planes: int = 64
    z_min_m: float = 0.4
    z_max_m: float = 8.0
    base_channels: int = 32
    working_width: int = 160

    def __post_init__(self) -> None:
        if int(self.n_planes) < 2 or int(self.base_channels) < 4 or not 0.0 < self.z_min_m < self.z_max_m \
                or int(self.working_width) < 16:
            raise ConfigError(f'MVDepthNet config {self}: need n_planes >= 2, base_channels >= 4, '
                              'working_width >= 16 and 0 < z_min_m < z_max_m')

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> 'MVDepthNetConfig':
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ConfigError(f'unknown MVDepthNet architecture keys {sorted(unknown)}: the manifest was written by '
                              'another version; retrain with `perimeter train-depth`')
        return cls(**values)


def _block(in_channels: int, out_channels: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(in_channels, out_channels, 3, stride, 1, bias=False),
                         nn.BatchNorm2d(out_channels), nn.ReLU(inplace=True))


def _up(x_bchw: torch.Tensor) -> torch.Tensor:
    return F.interpolate(x_bchw, scale_factor=2.0, mode='bilinear', align_corners=False)


class MVDepthNet(nn.Module):
    """forward(rgb_b3hw, cost_bdhw, seen_b1hw) -> (inverse depths, log_b).

    rgb_b3hw: reference image normalised by `normalize_rgb`; cost_bdhw: mean absolute grey
    difference per plane in [0, 1] (`CostVolume.cost_dhw`); seen_b1hw: fraction of (plane,
    neighbour) samples that fell inside a neighbour image, in [0, 1].
    Returns a list of 4 inverse-depth maps (B, 1, H / 2**s, W / 2**s) in 1/m, finest first, each
    within [1/z_max_m, 1/z_min_m], and log_b_b1hw, the predicted log absolute error of log depth.
    """

    def __init__(self, config: MVDepthNetConfig = MVDepthNetConfig()):
        super().__init__()
        self.config = config
        c = int(config.base_channels)
        widths = (c, c, 2 * c, 4 * c, 4 * c)
        self.stem = _block(int(config.n_planes) + 6, widths[0])
        self.down = nn.ModuleList(nn.Sequential(_block(widths[i], widths[i + 1], 2), _block(widths[i + 1], widths[i + 1]))
                                  for i in range(_LEVELS))
        # decoder level i (from coarse to fine) takes the upsampled coarser features, the skip of its
        # scale and (except the coarsest) the upsampled coarser prediction
        self.decode = nn.ModuleList()
        self.predict = nn.ModuleList()
        for level in range(_LEVELS - 1, -1, -1):       # output scales 1/8, 1/4, 1/2, 1
            extra = 0 if level == _LEVELS - 1 else 1     # the coarser prediction
            self.decode.append(nn.Sequential(_block(widths[level + 1] + widths[level] + extra, widths[level]),
                                             _block(widths[level], widths[level])))
            self.predict.append(nn.Conv2d(widths[level], 2 if level == 0 else 1, 3, 1, 1))
        self.inv_min = 1.0 / float(config.z_max_m)
        self.inv_range = 1.0 / float(config.z_min_m) - 1.0 / float(config.z_max_m)
        # the planes' inverse depths mapped to [0, 1] (plane 0 = z_min_m = 1): uniform in inverse depth
        self.register_buffer('plane_position_d', torch.linspace(1.0, 0.0, int(config.n_planes)), persistent=False)
        self.log_temperature = nn.Parameter(torch.tensor(float(np.log(0.02))))

    def soft_argmin(self, cost_bdhw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(prior, peak), each (B, 1, H, W) float32: the expected plane position in [0, 1] (1 = z_min_m,
        linear in inverse depth) and the largest plane probability, of the 5 x 5 box-filtered costs."""
        with torch.autocast(cost_bdhw.device.type, enabled=False):
            aggregated = F.avg_pool2d(cost_bdhw.float(), 5, stride=1, padding=2, count_include_pad=False)
            probability = torch.softmax(-aggregated / self.log_temperature.float().exp(), dim=1)
            prior = (probability * self.plane_position_d[None, :, None, None]).sum(dim=1, keepdim=True)
            return prior, probability.amax(dim=1, keepdim=True)

    def forward(self, rgb_b3hw: torch.Tensor, cost_bdhw: torch.Tensor,
                seen_b1hw: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        height, width = rgb_b3hw.shape[-2:]
        multiple = 2 ** _LEVELS
        pad_h, pad_w = (-height) % multiple, (-width) % multiple
        prior_b1hw, peak_b1hw = self.soft_argmin(cost_bdhw)
        x = torch.cat([rgb_b3hw, cost_bdhw, seen_b1hw, prior_b1hw, peak_b1hw], dim=1)
        if pad_h or pad_w:
            x = F.pad(x, (0, pad_w, 0, pad_h), mode='replicate')
        skips = [self.stem(x)]
        for down in self.down:
            skips.append(down(skips[-1]))
        features = skips[-1]
        previous = None
        inverse_depths: list[torch.Tensor] = []
        log_b = None
        for i, (decode, predict) in enumerate(zip(self.decode, self.predict)):
            level = _LEVELS - 1 - i
            parts = [_up(features), skips[level]]
            if previous is not None:
                parts.append(_up(previous))
            features = decode(torch.cat(parts, dim=1))
            out = predict(features)
            previous = out[:, :1]
            if level == 0:                      # a residual on the soft-argmin prior (as a logit)
                prior = F.pad(prior_b1hw, (0, pad_w, 0, pad_h), mode='replicate').clamp(0.005, 0.995)
                previous = previous + torch.log(prior / (1.0 - prior))
            scale = 2 ** level
            crop_h, crop_w = -(-height // scale), -(-width // scale)
            inverse_depths.append(self.inv_min + self.inv_range * torch.sigmoid(previous[..., :crop_h, :crop_w]))
            if level == 0:
                log_b = out[:, 1:2, :height, :width]
        return inverse_depths[::-1], log_b


def normalize_rgb(rgb_bhw3: torch.Tensor) -> torch.Tensor:
    """uint8 (B, H, W, 3) RGB -> float32 (B, 3, H, W) network input."""
    return (rgb_bhw3.permute(0, 3, 1, 2).float() / 255.0 - _RGB_MEAN) / _RGB_STD


def network_inputs(volume: CostVolume, n_neighbours: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(1, D, H, W) cost and (1, 1, H, W) seen fraction of a CostVolume built from n_neighbours frames."""
    seen_1hw = volume.valid_count_dhw.mean(dim=0, keepdim=True) / float(max(1, n_neighbours))
    return volume.cost_dhw[None], seen_1hw[None]


@dataclass(frozen=True)
class NetworkDepthConfig:
    """Inference (at the model's working resolution, `MVDepthNetConfig.working_width`).
    max_log_error: pixels whose predicted absolute error of log depth (about the relative depth
    error) exceeds it are left empty (0.2: chosen on the synthetic validation rooms, where the
    shipped model keeps 15 % of the pixels at Rel 0.15); match_brightness: scale each neighbour's grey image to the
    reference's mean (auto exposure), as in training."""

    max_log_error: float = setting(0.2,
                                   'network: pixels whose predicted log-depth error exceeds this are left empty',
                                   (0.001, 1.0))
    match_brightness: bool = True

    def __post_init__(self) -> None:
        if not self.max_log_error > 0:
            raise ConfigError(f'network depth config {self}: need max_log_error > 0')


def estimate_depth_network(ref: PosedFrame, neighbours: Sequence[PosedFrame], model: MVDepthNet,
                           intrinsics: Intrinsics | None = None,
                           config: NetworkDepthConfig = NetworkDepthConfig()) -> DepthEstimate:
    """Depth of `ref` from its stereo neighbours by the trained network, with a confidence.

    Args:
        ref, neighbours: frames of one camera (rgb_hw3 uint8, world_T_cam 4x4 optical -> world, metres).
        model: a trained MVDepthNet in eval mode (`weights.load_depth_model`).
        intrinsics: of the frames' images; `ref.intrinsics` when None.
        config: `NetworkDepthConfig`.

    Returns:
        DepthEstimate at the working resolution: depth_hw float32 metres, 0 where the predicted error
        exceeds config.max_log_error; confidence_hw = exp(-predicted error / max_log_error) there, else 0.

    Raises:
        InputError: no neighbours or frames that disagree with the intrinsics.
    """
    intrinsics = checked_intrinsics(ref, neighbours, intrinsics, 'estimate_depth_network')
    arch = model.config
    working = working_intrinsics(intrinsics, int(arch.working_width))
    ref_gray_hw = gray_at(ref, working)
    nbr_gray_nhw = neighbour_grays(ref_gray_hw, neighbours, working, config.match_brightness)
    volume = build_cost_volume(ref_gray_hw, np.asarray(ref.world_T_cam, dtype=np.float64), nbr_gray_nhw,
                               np.stack([np.asarray(f.world_T_cam, dtype=np.float64) for f in neighbours]),
                               working.K_33, inverse_depth_planes(arch.z_min_m, arch.z_max_m, arch.n_planes))
    rgb_hw3 = np.asarray(ref.rgb_hw3)
    if rgb_hw3.shape[:2] != (working.height, working.width):
        rgb_hw3 = cv2.resize(rgb_hw3, (working.width, working.height), interpolation=cv2.INTER_AREA)
    cost_1dhw, seen_11hw = network_inputs(volume, len(neighbours))
    device = next(model.parameters()).device
    with torch.inference_mode():
        inverse_depths, log_b_11hw = model(normalize_rgb(torch.from_numpy(np.ascontiguousarray(rgb_hw3))[None]).to(device),
                                           cost_1dhw.to(device), seen_11hw.to(device))
    depth_hw = (1.0 / inverse_depths[0][0, 0].float().cpu().numpy()).astype(np.float32)
    error_hw = np.exp(log_b_11hw[0, 0].float().cpu().numpy())
    keep_hw = error_hw <= config.max_log_error
    confidence_hw = np.where(keep_hw, np.exp(-error_hw / config.max_log_error), 0.0).astype(np.float32)
    return DepthEstimate(depth_hw=np.where(keep_hw, depth_hw, 0.0).astype(np.float32), confidence_hw=confidence_hw,
                         intrinsics=working)
