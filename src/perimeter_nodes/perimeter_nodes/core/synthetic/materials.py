"""Procedural surface materials: square albedo textures in linear RGB, sampled from 3D hit points.

Every texture is TEXTURE_SIZE x TEXTURE_SIZE texels and periodic (FFT-filtered noise and
whole-period patterns), so it repeats across a surface without seams; a poster is a single tile
exactly covering its quad, with a dark border. A surface maps a world point p to texel coordinates
through its own frame (see mesh.py), so a texture is fixed to the 3D surface and consistent across
views, which is what multi-view stereo needs. `TexturePyramid` holds all textures of a scene with
their mip levels, for alias-free lookups at a distance.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

TEXTURE_SIZE = 256
MATERIAL_KINDS = ('paint', 'wallpaper', 'wood', 'carpet', 'tile', 'fabric', 'poster', 'books', 'outdoor', 'ground')


@dataclass(frozen=True, eq=False)
class Material:
    """One texture. albedo_tt3: float32 (T, T, 3) linear RGB in [0, 1]; tile_m: metres covered by
    a side of the texture (a poster is a tile_m square)."""

    kind: str
    albedo_tt3: np.ndarray
    tile_m: float

    @property
    def texels_per_m(self) -> float:
        return TEXTURE_SIZE / self.tile_m


def srgb_to_linear(srgb: np.ndarray) -> np.ndarray:
    """sRGB values in [0, 1] to linear light (gamma 2.2 approximation)."""
    return np.power(np.clip(srgb, 0.0, 1.0), 2.2).astype(np.float32)


def periodic_noise(rng: np.random.Generator, beta: float, low_cycles: float = 1.0,
                   high_cycles: float = TEXTURE_SIZE / 2) -> np.ndarray:
    """(T, T) float32 tileable noise, zero mean and unit std, with a 1/f**beta amplitude spectrum
    kept between `low_cycles` and `high_cycles` cycles per texture side."""
    white_tt = rng.standard_normal((TEXTURE_SIZE, TEXTURE_SIZE), dtype=np.float32)
    radius_tf = np.hypot(np.fft.fftfreq(TEXTURE_SIZE)[:, None], np.fft.rfftfreq(TEXTURE_SIZE)[None, :]) * TEXTURE_SIZE
    gain_tf = np.where((radius_tf >= low_cycles) & (radius_tf <= high_cycles),
                       1.0 / np.maximum(radius_tf, 1.0) ** beta, 0.0)
    noise_tt = np.fft.irfft2(np.fft.rfft2(white_tt) * gain_tf, s=white_tt.shape)
    return ((noise_tt - noise_tt.mean()) / (noise_tt.std() + 1e-12)).astype(np.float32)


def random_colour(rng: np.random.Generator, hue: tuple[float, float], sat: tuple[float, float],
                  val: tuple[float, float]) -> np.ndarray:
    """(3,) sRGB colour in [0, 1] drawn uniformly in the given HSV box (hue in degrees, may wrap)."""
    h = rng.uniform(*hue) % 360.0
    hsv_113 = np.array([[[h / 2.0, rng.uniform(*sat) * 255.0, rng.uniform(*val) * 255.0]]], dtype=np.float32)
    rgb = cv2.cvtColor(hsv_113.astype(np.uint8), cv2.COLOR_HSV2RGB)
    return rgb.reshape(3).astype(np.float32) / 255.0


def _modulate(colour_3: np.ndarray, variation_tt: np.ndarray) -> np.ndarray:
    """Linear albedo texture of sRGB `colour_3` brightened by the relative (T, T) `variation_tt`."""
    return srgb_to_linear(colour_3[None, None, :] * (1.0 + variation_tt[:, :, None]))


def paint(rng: np.random.Generator, colour_3: np.ndarray) -> Material:
    """Near-plain wall paint: 0.3-3 % brightness variation (roller marks, dirt), nearly textureless."""
    amplitude = rng.uniform(0.003, 0.03)
    variation_tt = amplitude * (0.7 * periodic_noise(rng, 1.5) + 0.3 * periodic_noise(rng, 0.3, low_cycles=32))
    return Material('paint', _modulate(colour_3, variation_tt), rng.uniform(1.5, 3.0))


def wallpaper(rng: np.random.Generator, colour_3: np.ndarray) -> Material:
    """Stripes or a dot grid in a slightly darker/lighter shade of `colour_3`."""
    u = np.arange(TEXTURE_SIZE, dtype=np.float32) * (2.0 * np.pi / TEXTURE_SIZE)
    cycles = int(rng.integers(4, 16))
    if rng.random() < 0.5:
        pattern_tt = np.broadcast_to(np.sin(cycles * u)[None, :] > 0.3, (TEXTURE_SIZE, TEXTURE_SIZE))
    else:
        pattern_tt = np.sin(cycles * u)[None, :] * np.sin(cycles * u)[:, None] > 0.6
    contrast = rng.uniform(0.08, 0.25) * rng.choice([-1.0, 1.0])
    variation_tt = contrast * pattern_tt + 0.02 * periodic_noise(rng, 1.0)
    return Material('wallpaper', _modulate(colour_3, variation_tt), rng.uniform(0.8, 1.6))


def wood(rng: np.random.Generator, colour_3: np.ndarray, planks: bool) -> Material:
    """Wood grain along the texture u axis; with `planks`, floor boards of varied tone and dark seams."""
    v = np.arange(TEXTURE_SIZE, dtype=np.float32)[:, None] * (2.0 * np.pi / TEXTURE_SIZE)
    warp_tt = 0.6 * periodic_noise(rng, 2.0, high_cycles=8)
    grain_tt = 0.10 * np.sin(int(rng.integers(30, 60)) * v + 3.0 * warp_tt) + 0.05 * periodic_noise(rng, 0.8)
    variation_tt = grain_tt
    if planks:
        n_planks = int(rng.choice([4, 8]))
        row = np.arange(TEXTURE_SIZE) * n_planks // TEXTURE_SIZE
        variation_tt = variation_tt + rng.uniform(-0.15, 0.15, size=n_planks)[row][:, None]
        variation_tt[np.arange(TEXTURE_SIZE) % (TEXTURE_SIZE // n_planks) < 2, :] = -0.5
    return Material('wood', _modulate(colour_3, variation_tt), rng.uniform(1.2, 2.0) if planks else 1.0)


def carpet(rng: np.random.Generator, colour_3: np.ndarray) -> Material:
    """Fine fibre noise over a soft mottle."""
    variation_tt = 0.12 * periodic_noise(rng, 0.2, low_cycles=40) + 0.06 * periodic_noise(rng, 1.5, high_cycles=16)
    return Material('carpet', _modulate(colour_3, variation_tt), rng.uniform(0.8, 1.5))


def tile(rng: np.random.Generator, colour_3: np.ndarray) -> Material:
    """n x n square tiles of slightly varying tone separated by grout lines."""
    n_tiles = int(rng.choice([2, 4]))
    cell = np.arange(TEXTURE_SIZE) * n_tiles // TEXTURE_SIZE
    tone_nn = rng.uniform(-0.06, 0.06, size=(n_tiles, n_tiles))
    variation_tt = tone_nn[cell[:, None], cell[None, :]] + 0.03 * periodic_noise(rng, 1.0)
    grout = np.arange(TEXTURE_SIZE) % (TEXTURE_SIZE // n_tiles) < 3
    grout_variation = rng.uniform(-0.5, 0.3)
    variation_tt[grout, :] = grout_variation
    variation_tt[:, grout] = grout_variation
    return Material('tile', _modulate(colour_3, variation_tt), n_tiles * rng.uniform(0.3, 0.6))


def fabric(rng: np.random.Generator, colour_3: np.ndarray) -> Material:
    """Woven upholstery: a fine cross weave and some creases."""
    u = np.arange(TEXTURE_SIZE, dtype=np.float32) * (2.0 * np.pi / TEXTURE_SIZE)
    weave_tt = 0.06 * np.sin(64 * u)[None, :] * np.sin(64 * u)[:, None]
    variation_tt = weave_tt + 0.08 * periodic_noise(rng, 1.2, high_cycles=24)
    return Material('fabric', _modulate(colour_3, variation_tt), rng.uniform(0.4, 0.8))


def poster(rng: np.random.Generator, size_m: float) -> Material:
    """A picture, one tile per poster: a background, blobs of colour, shapes and lines of 'text'."""
    background_3 = random_colour(rng, (0, 360), (0.0, 0.6), (0.5, 1.0))
    image_tt3 = np.empty((TEXTURE_SIZE, TEXTURE_SIZE, 3), dtype=np.float32)
    image_tt3[:] = background_3
    if rng.random() < 0.5:   # a 'photo': smooth coloured noise
        for channel in range(3):
            image_tt3[:, :, channel] = np.clip(background_3[channel] + 0.25 * periodic_noise(rng, 2.0), 0, 1)
    for _ in range(int(rng.integers(3, 12))):
        colour = tuple(float(c) for c in random_colour(rng, (0, 360), (0.3, 1.0), (0.2, 1.0)))
        centre = tuple(int(c) for c in rng.integers(0, TEXTURE_SIZE, size=2))
        extent = int(rng.integers(10, TEXTURE_SIZE // 3))
        if rng.random() < 0.5:
            cv2.circle(image_tt3, centre, extent, colour, -1, cv2.LINE_AA)
        else:
            corner = (centre[0] + extent, centre[1] + int(rng.integers(10, TEXTURE_SIZE // 3)))
            cv2.rectangle(image_tt3, centre, corner, colour, -1)
    text_colour = tuple(float(c) for c in random_colour(rng, (0, 360), (0.0, 0.5), (0.0, 0.3)))
    for row in range(int(rng.integers(0, 6))):
        y = TEXTURE_SIZE - 20 - 14 * row
        x = 16
        while x < TEXTURE_SIZE - 30:
            word = int(rng.integers(8, 30))
            cv2.rectangle(image_tt3, (x, y), (x + word, y + 6), text_colour, -1)
            x += word + 6
    cv2.rectangle(image_tt3, (0, 0), (TEXTURE_SIZE - 1, TEXTURE_SIZE - 1), (0.05, 0.05, 0.05), 4)
    return Material('poster', srgb_to_linear(image_tt3), size_m)


def books(rng: np.random.Generator) -> Material:
    """Shelf front: rows of book spines of random colour and width."""
    image_tt3 = np.full((TEXTURE_SIZE, TEXTURE_SIZE, 3), 0.25, dtype=np.float32)
    n_shelves = 4
    shelf_px = TEXTURE_SIZE // n_shelves
    for shelf in range(n_shelves):
        x = 0
        while x < TEXTURE_SIZE:
            spine = int(rng.integers(4, 14))
            top = shelf * shelf_px + int(rng.integers(6, 20))
            spine_colour = random_colour(rng, (0, 360), (0.2, 0.9), (0.2, 0.9))
            image_tt3[top:(shelf + 1) * shelf_px - 4, x:x + spine] = spine_colour
            x += spine + 1
        image_tt3[(shelf + 1) * shelf_px - 4:(shelf + 1) * shelf_px] = 0.45
    return Material('books', srgb_to_linear(image_tt3), 1.0)


def outdoor(rng: np.random.Generator) -> Material:
    """Far backdrop seen through windows and doors: foliage and facades, bright."""
    colour_3 = random_colour(rng, (60, 200), (0.2, 0.6), (0.5, 0.9))
    variation_tt = 0.35 * periodic_noise(rng, 1.3)
    return Material('outdoor', _modulate(colour_3, variation_tt), rng.uniform(8.0, 15.0))


def ground(rng: np.random.Generator) -> Material:
    """Grass or pavement outside the room."""
    colour_3 = random_colour(rng, (30, 120), (0.1, 0.6), (0.3, 0.7))
    variation_tt = 0.25 * periodic_noise(rng, 0.8)
    return Material('ground', _modulate(colour_3, variation_tt), rng.uniform(2.0, 4.0))


@dataclass(frozen=True, eq=False)
class TexturePyramid:
    """Mip levels 0..L-1 of m textures, flattened: level l of material i is a (T >> l)-texel square
    stored row-major from column offsets_ml[i, l] of texels_3n (float32 linear RGB, channel-first)."""

    texels_3n: np.ndarray
    offsets_ml: np.ndarray
    size: int

    @property
    def n_levels(self) -> int:
        return self.offsets_ml.shape[1]


def build_texture_pyramid(materials: tuple[Material, ...], n_levels: int = 5) -> TexturePyramid:
    """Box-filtered mip levels of every material (each level halves the side; periodicity is kept)."""
    levels = []
    for material in materials:
        level_tt3 = material.albedo_tt3
        for _ in range(n_levels):
            levels.append(level_tt3.reshape(-1, 3))
            side = level_tt3.shape[0] // 2
            level_tt3 = cv2.resize(level_tt3, (side, side), interpolation=cv2.INTER_AREA)   # 2 x 2 box mean
    sizes = np.array([len(level) for level in levels])
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).reshape(len(materials), n_levels)
    return TexturePyramid(np.ascontiguousarray(np.concatenate(levels).T, dtype=np.float32), offsets.astype(np.int32),
                          TEXTURE_SIZE)


@dataclass(frozen=True, eq=False)
class Palette:
    """The materials of one scene, by role. Every field is an index into `materials`."""

    materials: tuple[Material, ...]
    wall: int
    ceiling: int
    floor: int
    furniture: tuple[int, ...]
    upholstery: tuple[int, ...]
    posters: tuple[int, ...]
    books: int
    outdoor: int
    ground: int


def floor_material(rng: np.random.Generator) -> Material:
    """A wood (planks), carpet or tile floor of a random colour."""
    floor_kind = rng.choice(['wood', 'carpet', 'tile'])
    if floor_kind == 'wood':
        return wood(rng, random_colour(rng, (15, 40), (0.35, 0.7), (0.35, 0.8)), planks=True)
    if floor_kind == 'carpet':
        return carpet(rng, random_colour(rng, (0, 360), (0.05, 0.5), (0.25, 0.7)))
    return tile(rng, random_colour(rng, (0, 360), (0.0, 0.3), (0.4, 0.95)))


def sample_palette(rng: np.random.Generator, n_posters: int) -> Palette:
    """Random materials for one scene: wall paint (sometimes wallpaper), a white-ish ceiling, a wood,
    carpet or tile floor, furniture woods and paints, upholstery, `n_posters` posters."""
    wall_colour = random_colour(rng, (0, 360), (0.0, 0.25), (0.65, 0.95))
    materials = [wallpaper(rng, wall_colour) if rng.random() < 0.2 else paint(rng, wall_colour),
                 paint(rng, random_colour(rng, (0, 360), (0.0, 0.06), (0.85, 0.97)))]
    materials.append(floor_material(rng))
    furniture = []
    for _ in range(3):
        if rng.random() < 0.6:
            materials.append(wood(rng, random_colour(rng, (15, 40), (0.3, 0.8), (0.2, 0.8)), planks=False))
        else:
            materials.append(paint(rng, random_colour(rng, (0, 360), (0.0, 0.6), (0.2, 0.95))))
        furniture.append(len(materials) - 1)
    upholstery = []
    for _ in range(2):
        materials.append(fabric(rng, random_colour(rng, (0, 360), (0.1, 0.7), (0.2, 0.8))))
        upholstery.append(len(materials) - 1)
    posters = []
    for _ in range(n_posters):
        materials.append(poster(rng, rng.uniform(0.4, 1.2)))
        posters.append(len(materials) - 1)
    materials += [books(rng), outdoor(rng), ground(rng)]
    n = len(materials)
    return Palette(tuple(materials), wall=0, ceiling=1, floor=2, furniture=tuple(furniture),
                   upholstery=tuple(upholstery), posters=tuple(posters), books=n - 3, outdoor=n - 2, ground=n - 1)
