"""Plane-sweep cost volume: per-pixel absolute intensity difference between a reference view and its
neighbours warped onto fronto-parallel planes of the reference camera (DeepPerimeter supplementary,
MVDepthNet style).

Conventions: images are grey float32 in [0, 1]; poses are `world_T_cam` (4x4, camera optical frame ->
world, metres); `K_33` is the pinhole matrix of all images (pixels); depth is along the reference
optical axis in metres. Pixel (u, v) is the centre of column u, row v.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from ..errors import InputError


@dataclass(frozen=True)
class CostVolume:
    """Matching cost of the reference pixels on each depth plane.

    cost_dhw: torch float32 (D, H, W), mean absolute grey difference over the neighbours that see the
        pixel at that plane, in [0, 1]; `empty_cost` where no neighbour sees it.
    valid_count_dhw: torch float32 (D, H, W), number of neighbours whose warped sample lies inside
        their image (and in front of their camera).
    depths_d: numpy float32 (D,), metres, the depth of each plane (plane d of cost_dhw).
    """

    cost_dhw: torch.Tensor
    valid_count_dhw: torch.Tensor
    depths_d: np.ndarray


def inverse_depth_planes(z_min_m: float, z_max_m: float, n_planes: int = 64) -> np.ndarray:
    """Depth hypotheses uniformly spaced in inverse depth.

    Args:
        z_min_m: nearest plane, metres (> 0).
        z_max_m: farthest plane, metres (> z_min_m).
        n_planes: number of planes D (>= 2).

    Returns:
        depths_d: float32 (D,) metres, increasing from z_min_m to z_max_m.
    """
    if not (0.0 < z_min_m < z_max_m) or not np.isfinite(z_max_m):
        raise InputError(f'depth range [{z_min_m}, {z_max_m}] m is invalid: need 0 < z_min_m < z_max_m < inf')
    if int(n_planes) < 2:
        raise InputError(f'n_planes must be >= 2, got {n_planes}')
    inverse_d = np.linspace(1.0 / z_min_m, 1.0 / z_max_m, int(n_planes), dtype=np.float64)
    return (1.0 / inverse_d).astype(np.float32)


def _check_inputs(ref_gray_hw: np.ndarray, ref_world_T_cam: np.ndarray, nbr_gray_nhw: np.ndarray,
                  nbr_world_T_cam_n44: np.ndarray, K_33: np.ndarray, depths_d: np.ndarray) -> None:
    if ref_gray_hw.ndim != 2:
        raise InputError(f'ref_gray_hw must be (H, W) grey, got shape {ref_gray_hw.shape}: convert RGB to grey first')
    height, width = ref_gray_hw.shape
    if height < 2 or width < 2:
        raise InputError(f'reference image {width}x{height} is too small: need at least 2x2 pixels')
    if nbr_gray_nhw.ndim != 3 or nbr_gray_nhw.shape[1:] != (height, width) or nbr_gray_nhw.shape[0] < 1:
        raise InputError(f'nbr_gray_nhw must be (N >= 1, {height}, {width}), got {nbr_gray_nhw.shape}: resample '
                         'the neighbours to the reference resolution and pass at least one')
    if nbr_gray_nhw.shape[0] > 255:
        raise InputError(f'{nbr_gray_nhw.shape[0]} neighbours given: pass at most 255 (a few nearby frames suffice)')
    if nbr_world_T_cam_n44.shape != (nbr_gray_nhw.shape[0], 4, 4) or ref_world_T_cam.shape != (4, 4):
        raise InputError(f'poses must be (4, 4) for the reference and ({nbr_gray_nhw.shape[0]}, 4, 4) for the '
                         f'neighbours, got {ref_world_T_cam.shape} and {nbr_world_T_cam_n44.shape}')
    if K_33.shape != (3, 3):
        raise InputError(f'K_33 must be 3x3, got {K_33.shape}')
    if depths_d.ndim != 1 or depths_d.size < 1 or not np.all(depths_d > 0):
        raise InputError(f'depths_d must be a 1-D array of positive depths in metres, got shape {depths_d.shape}')
    for name, value in (('reference pose', ref_world_T_cam), ('neighbour poses', nbr_world_T_cam_n44),
                        ('K_33', K_33)):
        if not np.all(np.isfinite(value)):
            raise InputError(f'{name} contain non-finite values: drop frames without a valid pose')


def _float_tensor(array: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(array, dtype=np.float32))


@dataclass(frozen=True)
class PlaneSweepWarp:
    """Closed form of the plane-sweep warp of every reference pixel into every neighbour.

    A reference pixel p on the plane z of the reference camera lands, in `grid_sample` coordinates of
    neighbour n (align_corners=True: -1 and +1 are the centres of the border pixels), at
    ``g = g_inf + e / (a_z * z + b_z)``; the denominator is the point's depth in the neighbour camera
    (metres), so it is <= 0 behind that camera.

    g_inf_n21p: torch float32 (N, 2, 1, P), where the pixel's ray at infinity lands (P = H * W, row-major).
    e_n21p: torch float32 (N, 2, 1, P), parallax direction and scale.
    a_z_np: torch float32 (N, P); b_z_n: torch float32 (N,) metres.
    """

    g_inf_n21p: torch.Tensor
    e_n21p: torch.Tensor
    a_z_np: torch.Tensor
    b_z_n: torch.Tensor

    @classmethod
    def from_poses(cls, ref_world_T_cam: np.ndarray, nbr_world_T_cam_n44: np.ndarray, K_33: np.ndarray,
                   height: int, width: int) -> 'PlaneSweepWarp':
        """Warp from poses (4x4 camera -> world, (N, 4, 4) for the neighbours), K_33 and image size H, W.

        With nbr_T_ref = [R | t] and K_n the pinhole matrix followed by pixel -> grid normalisation,
        ``K_n (z R K^-1 p + t) = z a(p) + b``; rays whose point at infinity is behind a neighbour
        (a_z <= 0, only for rotations beyond the field of view) are marked unseen.
        """
        to_grid_33 = np.array([[2.0 / (width - 1), 0.0, -1.0], [0.0, 2.0 / (height - 1), -1.0], [0.0, 0.0, 1.0]])
        nbr_T_ref_n44 = np.linalg.inv(nbr_world_T_cam_n44) @ ref_world_T_cam[None]
        K_grid_33 = to_grid_33 @ K_33
        a_matrix_n33 = K_grid_33 @ nbr_T_ref_n44[:, :3, :3] @ np.linalg.inv(K_33)
        b_n3 = (K_grid_33 @ nbr_T_ref_n44[:, :3, 3:])[..., 0]
        v_hw, u_hw = np.mgrid[0:height, 0:width].astype(np.float64)
        pixels_3p = np.stack([u_hw.ravel(), v_hw.ravel(), np.ones(height * width)])
        a_n3p = a_matrix_n33 @ pixels_3p
        a_z_np = a_n3p[:, 2]
        ahead_np = a_z_np > 1e-9
        safe_a_z_np = np.where(ahead_np, a_z_np, 1.0)
        g_inf_n2p = np.where(ahead_np[:, None], a_n3p[:, :2] / safe_a_z_np[:, None], 2.0)
        e_n2p = np.where(ahead_np[:, None], b_n3[:, :2, None] - g_inf_n2p * b_n3[:, 2:, None], 0.0)
        return cls(_float_tensor(g_inf_n2p[:, :, None]), _float_tensor(e_n2p[:, :, None]), _float_tensor(a_z_np),
                   _float_tensor(b_n3[:, 2]))

    def grid(self, depths_c: torch.Tensor) -> torch.Tensor:
        """Sampling grid for C planes.

        Args:
            depths_c: torch float32 (C,) plane depths, metres.

        Returns:
            grid_ncp2: torch float32 (N, C, P, 2), a strided view of planar x, y storage (`grid_sample`
            accepts it as is); points behind a neighbour go far outside the image.
        """
        denominator_ncp = torch.addcmul(self.b_z_n[:, None, None], self.a_z_np[:, None, :], depths_c[None, :, None])
        weight_n1cp = denominator_ncp.clamp_(min=1e-9).reciprocal_()[:, None]
        return torch.addcmul(self.g_inf_n21p, self.e_n21p, weight_n1cp).permute(0, 2, 3, 1)


def build_cost_volume(ref_gray_hw: np.ndarray, ref_world_T_cam: np.ndarray, nbr_gray_nhw: np.ndarray,
                      nbr_world_T_cam_n44: np.ndarray, K_33: np.ndarray, depths_d: np.ndarray,
                      empty_cost: float = 1.0, planes_per_chunk: int = 4) -> CostVolume:
    """Plane-sweep absolute-difference cost volume, averaged over the neighbours that see each cell.

    Every neighbour is bilinearly sampled on all planes of a chunk by one `grid_sample` call; planes are
    processed in chunks so the intermediate tensors stay in cache. Samples that touch the outermost
    pixel ring of a neighbour image, or fall behind its camera, count as unseen.

    Args:
        ref_gray_hw: float32 (H, W) reference grey image in [0, 1].
        ref_world_T_cam: (4, 4) reference camera optical frame -> world, metres.
        nbr_gray_nhw: float32 (N, H, W) neighbour grey images in [0, 1], same camera and size.
        nbr_world_T_cam_n44: (N, 4, 4) neighbour camera optical frames -> world, metres.
        K_33: (3, 3) pinhole matrix of the (H, W) images, pixels.
        depths_d: (D,) plane depths along the reference optical axis, metres (e.g. `inverse_depth_planes`).
        empty_cost: cost given to (plane, pixel) cells that no neighbour sees.
        planes_per_chunk: planes warped per `grid_sample` call (speed only; results do not depend on it).

    Returns:
        CostVolume with torch float32 cost_dhw (D, H, W) and valid_count_dhw (D, H, W).

    Raises:
        InputError: on inconsistent shapes or non-finite poses.
    """
    ref_gray_hw = np.asarray(ref_gray_hw, dtype=np.float32)
    nbr_gray_nhw = np.asarray(nbr_gray_nhw, dtype=np.float32)
    ref_world_T_cam = np.asarray(ref_world_T_cam, dtype=np.float64)
    nbr_world_T_cam_n44 = np.asarray(nbr_world_T_cam_n44, dtype=np.float64)
    K_33 = np.asarray(K_33, dtype=np.float64)
    depths_d = np.asarray(depths_d, dtype=np.float32)
    _check_inputs(ref_gray_hw, ref_world_T_cam, nbr_gray_nhw, nbr_world_T_cam_n44, K_33, depths_d)
    if int(planes_per_chunk) < 1:
        raise InputError(f'planes_per_chunk must be >= 1, got {planes_per_chunk}')
    n_nbrs, height, width = nbr_gray_nhw.shape
    n_planes = depths_d.shape[0]

    with torch.inference_mode():
        warp = PlaneSweepWarp.from_poses(ref_world_T_cam, nbr_world_T_cam_n44, K_33, height, width)
        # NaN on the outer ring + border padding: any sample not strictly inside the image becomes NaN.
        source_n1hw = torch.from_numpy(nbr_gray_nhw).clone()[:, None]
        source_n1hw[..., 0, :] = source_n1hw[..., -1, :] = float('nan')
        source_n1hw[..., :, 0] = source_n1hw[..., :, -1] = float('nan')
        ref_hw = torch.from_numpy(ref_gray_hw)
        depths_t_d = torch.from_numpy(depths_d)
        cost_dhw = torch.empty(n_planes, height, width)
        valid_count_dhw = torch.empty(n_planes, height, width)
        for start in range(0, n_planes, int(planes_per_chunk)):
            depths_c = depths_t_d[start:start + int(planes_per_chunk)]
            n_chunk = depths_c.shape[0]
            grid_ncp2 = warp.grid(depths_c)
            sampled_n1ph = F.grid_sample(source_n1hw, grid_ncp2.view(n_nbrs, n_chunk * height, width, 2),
                                         mode='bilinear', padding_mode='border', align_corners=True)
            difference_nchw = sampled_n1ph.view(n_nbrs, n_chunk, height, width).sub_(ref_hw).abs_()
            # Seen = not NaN, counted in uint8 (at most 255 neighbours, checked in _check_inputs): on the CPU the
            # cheapest reduction of a mask, well ahead of isnan + a float sum.
            count_chw = torch.eq(difference_nchw, difference_nchw).to(torch.uint8).sum(dim=0, dtype=torch.uint8).float()
            cost_chw = difference_nchw.nan_to_num_(0.0).sum(dim=0).div_(count_chw.clamp(min=1.0))
            cost_dhw[start:start + n_chunk] = cost_chw.masked_fill_(count_chw == 0, float(empty_cost))
            valid_count_dhw[start:start + n_chunk] = count_chw
    return CostVolume(cost_dhw=cost_dhw, valid_count_dhw=valid_count_dhw, depths_d=depths_d)
