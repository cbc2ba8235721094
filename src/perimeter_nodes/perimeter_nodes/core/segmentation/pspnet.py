"""Pyramid scene parsing network (PSPNet, Zhao et al. 2017) for floor/wall/ceiling/other, in plain torch.

A dilated ResNet turns an image into features at 1/`output_stride` of its size, a pyramid pooling
module averages them over 1x1, 2x2, 3x3 and 6x6 bins and concatenates the upsampled summaries with
the features, and a 3x3 conv + 1x1 classifier head gives class logits, bilinearly upsampled to the
input size. DeepPerimeter (supplementary, "Semantic segmentation for walls") uses it with a
ResNet-50; `resnet18` is a reduced-width variant for live CPU use.

At output stride 16 a logit covers 16x16 pixels, too coarse for the wall/floor contact that the
RGB-only floor scan reads (one pixel of it is centimetres of range). With `decoder_channels` > 0 a
light decoder in the manner of DeepLabv3+ (Chen et al. 2018) joins the head's features, upsampled,
with the backbone's first stage at 1/4 of the input and classifies there.

This module builds the architecture only; `weights.load_segmentation_model` reads the weights.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from ..errors import ConfigError
from ..types import LABEL_CEILING

NUM_CLASSES = LABEL_CEILING + 1
BACKBONES = ('resnet18', 'resnet50')
_BLOCKS_PER_STAGE = {'resnet18': (2, 2, 2, 2), 'resnet50': (3, 4, 6, 3)}


@dataclass(frozen=True)
class PSPNetConfig:
    """backbone: 'resnet18' (basic blocks) or 'resnet50' (bottlenecks); base_width: channels of the
    first stage (64 is the standard ResNet, 32 halves every stage); output_stride: 8 (stages 3 and 4
    dilated by 2 and 4, the paper's setting) or 16 (stage 4 dilated by 2); pyramid_bins: pooled grid
    sizes of the pyramid module; head_channels: width of the 3x3 conv after the pyramid;
    dropout: before the classifier; num_classes: 4 (other, floor, wall, ceiling); decoder_channels:
    width of the stride-4 decoder (0: none, the paper's PSPNet classifies at the output stride);
    layout_head: a second head on the pyramid's features, as wide as the classes' (a 3x3 conv,
    dropout, a 1x1 conv), whose one output follows the classes': the logit of the empty room's
    floor (the floor with the furniture looked through, up to the walls' foot: `empty_floor_mask`).
    A head of its own, so that it can be trained with everything else frozen and the classes kept
    exactly (`TrainConfig.layout_only`)."""

    backbone: str = 'resnet18'
    base_width: int = 32
    output_stride: int = 8
    pyramid_bins: tuple[int, ...] = (1, 2, 3, 6)
    head_channels: int = 128
    dropout: float = 0.1
    num_classes: int = NUM_CLASSES
    decoder_channels: int = 0
    layout_head: bool = False

    def __post_init__(self) -> None:
        if self.backbone not in BACKBONES:
            raise ConfigError(f'backbone {self.backbone!r} is unknown: use one of {BACKBONES}')
        if self.output_stride not in (8, 16):
            raise ConfigError(f'output_stride must be 8 or 16, got {self.output_stride}')
        if self.base_width < 8 or self.head_channels < 8 or self.num_classes < 2 or not self.pyramid_bins \
                or self.decoder_channels < 0:
            raise ConfigError('need base_width >= 8, head_channels >= 8, num_classes >= 2, some pyramid_bins and '
                              'decoder_channels >= 0')

    def as_dict(self) -> dict:
        return {'backbone': self.backbone, 'base_width': self.base_width, 'output_stride': self.output_stride,
                'pyramid_bins': list(self.pyramid_bins), 'head_channels': self.head_channels,
                'dropout': self.dropout, 'num_classes': self.num_classes, 'decoder_channels': self.decoder_channels,
                'layout_head': self.layout_head}

    @classmethod
    def from_dict(cls, values: dict) -> 'PSPNetConfig':
        known = {k: v for k, v in values.items() if k in cls.__dataclass_fields__}
        if 'pyramid_bins' in known:
            known['pyramid_bins'] = tuple(int(b) for b in known['pyramid_bins'])
        return cls(**known)


# The paper's ResNet-50 PSPNet, the light CPU one (shipped), and the light one with the stride-4
# decoder (trained and measured, not shipped: docs/pipeline.md, "Models").
PRESETS = {
    'pspnet_r50': PSPNetConfig(backbone='resnet50', base_width=64, output_stride=8, head_channels=512),
    'pspnet_r18': PSPNetConfig(backbone='resnet18', base_width=32, output_stride=16, head_channels=128,
                               layout_head=True),
    'pspnet_r18_decoder': PSPNetConfig(backbone='resnet18', base_width=32, output_stride=16, head_channels=128,
                                       decoder_channels=48),
}


def _conv_bn_relu(c_in: int, c_out: int, kernel: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    padding = dilation * (kernel // 2)
    return nn.Sequential(nn.Conv2d(c_in, c_out, kernel, stride, padding, dilation, bias=False),
                         nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


class BasicBlock(nn.Module):
    """Two 3x3 convs with a residual connection (ResNet-18/34). (B, c_in, H, W) -> (B, c, H/s, W/s)."""

    expansion = 1

    def __init__(self, c_in: int, c: int, stride: int, dilation: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c, 3, stride, dilation, dilation, bias=False)
        self.bn1 = nn.BatchNorm2d(c)
        self.conv2 = nn.Conv2d(c, c, 3, 1, dilation, dilation, bias=False)
        self.bn2 = nn.BatchNorm2d(c)
        self.shortcut = _shortcut(c_in, c, stride)

    def forward(self, x_bchw: torch.Tensor) -> torch.Tensor:
        y_bchw = F.relu(self.bn1(self.conv1(x_bchw)), inplace=True)
        return F.relu(self.bn2(self.conv2(y_bchw)) + self.shortcut(x_bchw), inplace=True)


class Bottleneck(nn.Module):
    """1x1 reduce, 3x3, 1x1 expand by 4, residual (ResNet-50). (B, c_in, H, W) -> (B, 4c, H/s, W/s)."""

    expansion = 4

    def __init__(self, c_in: int, c: int, stride: int, dilation: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(c)
        self.conv2 = nn.Conv2d(c, c, 3, stride, dilation, dilation, bias=False)
        self.bn2 = nn.BatchNorm2d(c)
        self.conv3 = nn.Conv2d(c, 4 * c, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(4 * c)
        self.shortcut = _shortcut(c_in, 4 * c, stride)

    def forward(self, x_bchw: torch.Tensor) -> torch.Tensor:
        y_bchw = F.relu(self.bn1(self.conv1(x_bchw)), inplace=True)
        y_bchw = F.relu(self.bn2(self.conv2(y_bchw)), inplace=True)
        return F.relu(self.bn3(self.conv3(y_bchw)) + self.shortcut(x_bchw), inplace=True)


def _shortcut(c_in: int, c_out: int, stride: int) -> nn.Module:
    if stride == 1 and c_in == c_out:
        return nn.Identity()
    return nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out))


class DilatedResNet(nn.Module):
    """ResNet whose last stages trade stride for dilation.

    Input (B, 3, H, W) normalised RGB; output (B, out_channels, ceil(H/os), ceil(W/os)).
    The stem is the three 3x3 convs of the PSPNet ResNets ("deep stem") followed by a max pool.
    """

    def __init__(self, config: PSPNetConfig):
        super().__init__()
        block = BasicBlock if config.backbone == 'resnet18' else Bottleneck
        w = config.base_width
        self.stem = nn.Sequential(_conv_bn_relu(3, w // 2, 3, stride=2), _conv_bn_relu(w // 2, w // 2, 3),
                                  _conv_bn_relu(w // 2, w, 3), nn.MaxPool2d(3, 2, 1))
        strides, dilations = ((1, 2, 1, 1), (1, 1, 2, 4)) if config.output_stride == 8 else ((1, 2, 2, 1), (1, 1, 1, 2))
        stages, c_in = [], w
        for i, n_blocks in enumerate(_BLOCKS_PER_STAGE[config.backbone]):
            c = w * 2 ** i
            blocks = [block(c_in, c, strides[i], dilations[i])]
            c_in = c * block.expansion
            blocks += [block(c_in, c, 1, dilations[i]) for _ in range(n_blocks - 1)]
            stages.append(nn.Sequential(*blocks))
        self.stages = nn.Sequential(*stages)
        self.low_channels = w * block.expansion
        self.out_channels = c_in

    def forward(self, rgb_b3hw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(features of the first stage at 1/4 of the input, features at the output stride)."""
        low_bchw = self.stages[0](self.stem(rgb_b3hw))
        return low_bchw, self.stages[1:](low_bchw)


class PyramidPooling(nn.Module):
    """Pyramid pooling module: (B, C, h, w) -> (B, 2C, h, w), the features and one C/len(bins)
    channel summary per bin size, each average-pooled to bin x bin and upsampled back."""

    def __init__(self, channels: int, bins: tuple[int, ...]):
        super().__init__()
        reduced = channels // len(bins)
        self.branches = nn.ModuleList(
            nn.Sequential(nn.AdaptiveAvgPool2d(b), nn.Conv2d(channels, reduced, 1, bias=False), nn.BatchNorm2d(reduced),
                          nn.ReLU(inplace=True)) for b in bins)
        self.out_channels = channels + reduced * len(bins)

    def forward(self, features_bchw: torch.Tensor) -> torch.Tensor:
        size_hw = features_bchw.shape[-2:]
        pooled = [F.interpolate(branch(features_bchw), size=size_hw, mode='bilinear', align_corners=False)
                  for branch in self.branches]
        return torch.cat([features_bchw, *pooled], dim=1)


class PSPNet(nn.Module):
    """(B, 3, H, W) normalised RGB -> (B, num_classes [+ 1], H, W) logits: the classes' (before
    softmax), then the layout's where there is a layout head (before a sigmoid).

    Normalise with `normalize_rgb` (uint8 RGB -> zero-mean unit-range floats).
    """

    def __init__(self, config: PSPNetConfig = PRESETS['pspnet_r18']):
        super().__init__()
        self.config = config
        self.backbone = DilatedResNet(config)
        self.pyramid = PyramidPooling(self.backbone.out_channels, config.pyramid_bins)
        head = [_conv_bn_relu(self.pyramid.out_channels, config.head_channels, 3)]
        self.decoder = None
        if config.decoder_channels:
            self.decoder = Decoder(self.backbone.low_channels, config.head_channels, config.decoder_channels,
                                   config.dropout, config.num_classes)
        else:
            head += [nn.Dropout2d(config.dropout), nn.Conv2d(config.head_channels, config.num_classes, 1)]
        self.head = nn.Sequential(*head)
        self.layout = nn.Sequential(_conv_bn_relu(self.pyramid.out_channels, config.head_channels, 3),
                                    nn.Dropout2d(config.dropout), nn.Conv2d(config.head_channels, 1, 1)) \
            if config.layout_head else None

    def forward(self, rgb_b3hw: torch.Tensor) -> torch.Tensor:
        low_bchw, features_bchw = self.backbone(rgb_b3hw)
        pooled_bchw = self.pyramid(features_bchw)
        logits_bkhw = self.head(pooled_bchw)
        if self.decoder is not None:
            logits_bkhw = self.decoder(low_bchw, logits_bkhw)
        size = rgb_b3hw.shape[-2:]
        logits_bkhw = F.interpolate(logits_bkhw, size=size, mode='bilinear', align_corners=False)
        if self.layout is None:
            return logits_bkhw
        layout_b1hw = F.interpolate(self.layout(pooled_bchw), size=size, mode='bilinear', align_corners=False)
        return torch.cat([logits_bkhw, layout_b1hw], dim=1)


class Decoder(nn.Module):
    """The head's features (B, head_channels, h, w), upsampled to the first stage's (B, low_channels,
    4h', 4w') and joined with them: a 1x1 reduction of each, a 3x3 conv, the classifier -> (B,
    num_classes, 4h', 4w') logits."""

    def __init__(self, low_channels: int, head_channels: int, channels: int, dropout: float, num_classes: int):
        super().__init__()
        self.low = _conv_bn_relu(low_channels, channels // 2, 1)
        self.join = nn.Sequential(_conv_bn_relu(head_channels + channels // 2, channels, 1),
                                  _conv_bn_relu(channels, channels, 3), nn.Dropout2d(dropout),
                                  nn.Conv2d(channels, num_classes, 1))

    def forward(self, low_bchw: torch.Tensor, head_bchw: torch.Tensor) -> torch.Tensor:
        head_bchw = F.interpolate(head_bchw, size=low_bchw.shape[-2:], mode='bilinear', align_corners=False)
        return self.join(torch.cat([self.low(low_bchw), head_bchw], dim=1))


def inference_copy(model: PSPNet) -> PSPNet:
    """A copy of `model` for inference only (its outputs equal the model's in eval mode to float
    rounding): every batch norm folded into the convolution before it and the weights in channels-last
    order. On a CPU both cut the time of a frame (the narrow stem's convolutions most; the speed
    table of benchmarks/seg_bench.py times both forms). The copy cannot be trained (its batch norms are gone); the model
    is left as it was."""
    folded = copy.deepcopy(model).eval()
    for module in folded.modules():
        if isinstance(module, nn.Sequential):
            for i in range(len(module) - 1):
                if isinstance(module[i], nn.Conv2d) and isinstance(module[i + 1], nn.BatchNorm2d):
                    module[i], module[i + 1] = fuse_conv_bn_eval(module[i], module[i + 1]), nn.Identity()
        for j in (1, 2, 3):    # BasicBlock's and Bottleneck's convN / bnN pairs
            conv, norm = getattr(module, f'conv{j}', None), getattr(module, f'bn{j}', None)
            if isinstance(conv, nn.Conv2d) and isinstance(norm, nn.BatchNorm2d):
                setattr(module, f'conv{j}', fuse_conv_bn_eval(conv, norm))
                setattr(module, f'bn{j}', nn.Identity())
    return folded.to(memory_format=torch.channels_last)


# Per-channel statistics of the RGB normalisation (the common ImageNet values, in [0, 1] units).
RGB_MEAN_3 = (0.485, 0.456, 0.406)
RGB_STD_3 = (0.229, 0.224, 0.225)


def normalize_rgb(rgb_bhw3_uint8: torch.Tensor) -> torch.Tensor:
    """(B, H, W, 3) uint8 RGB -> (B, 3, H, W) float32 normalised network input."""
    mean_13 = torch.tensor(RGB_MEAN_3, dtype=torch.float32, device=rgb_bhw3_uint8.device)
    std_13 = torch.tensor(RGB_STD_3, dtype=torch.float32, device=rgb_bhw3_uint8.device)
    rgb_bhw3 = (rgb_bhw3_uint8.float() / 255.0 - mean_13) / std_13
    return rgb_bhw3.permute(0, 3, 1, 2).contiguous()
