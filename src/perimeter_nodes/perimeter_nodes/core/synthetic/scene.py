"""The 3D world of a floor plan, ready for ray casting (Open3D CPU `RaycastingScene`, `map` frame).

Exterior walls are slabs extruded outward from the polygon with their doors and windows cut out, so
rays leave the room through openings and hit an outdoor ground and backdrop; most doors open onto a
hall instead (floor, walls and ceiling beyond the door, as in a home: the floor seen through a door
is floor, but not the room's). Inside there are the
floor, the ceiling, interior partitions (with a lintel over their doorway), in most rooms a
skirting board along the foot of the exterior walls (white, wood or a darker shade of the wall;
labelled wall: it is where real walls meet the floor) and, with clutter, furniture and
posters/pictures hung on the walls.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import open3d as o3d
import shapely
from shapely.geometry import Polygon

from .furniture import add_furniture, footprint_m2, place_furniture
from .materials import (TEXTURE_SIZE, Material, Palette, TexturePyramid, build_texture_pyramid, floor_material, paint,
                        random_colour, sample_palette, wood)
from .mesh import LABEL_CEILING, LABEL_FLOOR, LABEL_OTHER, LABEL_WALL, MeshBuilder, TriangleSoup
from .rooms import FloorPlan, interior_angles_deg

WALL_THICKNESS_RANGE_M = (0.1, 0.25)
PARTITION_THICKNESS_M = 0.1
PARTITION_DOOR_HEIGHT_M = 2.1
MAX_DOORWAY_M = 2.0
OUTSIDE_RADIUS_M = 25.0          # half side of the outdoor backdrop box around the room
OUTSIDE_HEIGHT_M = 15.0
OUTDOOR_EMISSION_RANGE = (1.0, 2.0)
SKIRTING_FRACTION = 0.75         # rooms with a skirting board
SKIRTING_HEIGHT_RANGE_M = (0.05, 0.15)
SKIRTING_DEPTH_RANGE_M = (0.01, 0.025)
SKIRTING_TILE_M = 1.0
HALL_FRACTION = 0.7              # doors that open onto a hall; the others open onto the outdoors
HALL_DEPTH_RANGE_M = (1.0, 4.0)  # from the wall's outer face to the hall's far wall
HALL_SIDE_RANGE_M = (0.0, 2.0)   # how far the hall runs on beyond each side of its door
HALL_SAME_FLOOR_FRACTION = 0.5   # halls whose floor is the room's (one floor through the home)
HALL_SAME_WALL_FRACTION = 0.6    # and whose walls are the room's paint
_Z_3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True, eq=False)
class Lighting:
    """Lambert lighting of the indoor surfaces, in linear RGB.

    ambient_3: irradiance reaching every surface; positions_l3: point lights in `map` metres;
    colours_l3: their irradiance on a facing surface at distance 0, falling off as
    1 / (1 + (d / falloff_m)**2).
    """

    ambient_3: np.ndarray
    positions_l3: np.ndarray
    colours_l3: np.ndarray
    falloff_m: float


@dataclass(frozen=True, eq=False)
class SynthScene:
    """A ray-castable room.

    raycaster: Open3D scene holding exactly the triangles of `surfaces`, in the same order.
    normals_3t: float32 unit front-face normals of the triangles in `map` (channel-first for rendering).
    texture_map_8t: float32 [u_axis_3, u_offset, v_axis_3, v_offset] of each triangle (channel-first):
        a point p of the triangle has texel coordinates u = u_axis . p + u_offset, v = v_axis . p + v_offset.
    texels_per_m_t: float32 texture scale of each triangle.
    textures: the materials' albedo with mip levels, indexed by surfaces.material_t.
    furniture_footprints_m2: (4, 2) ccw footprint of every piece of furniture in `map` metres;
    furniture_heights_m: the height of each piece.
    """

    plan: FloorPlan
    raycaster: o3d.t.geometry.RaycastingScene
    surfaces: TriangleSoup
    normals_3t: np.ndarray
    texture_map_8t: np.ndarray
    texels_per_m_t: np.ndarray
    textures: TexturePyramid
    lighting: Lighting
    furniture_footprints_m2: tuple[np.ndarray, ...]
    furniture_heights_m: tuple[float, ...]


def build_scene(plan: FloorPlan, rng: np.random.Generator, clutter: bool = True, halls: bool = True) -> SynthScene:
    """Mesh `plan` with random materials and lights; with `clutter`, add furniture and wall posters;
    with `halls`, a hall behind most doors (`_add_halls`; without, every door opens onto the outdoors).

    Deterministic for a given `rng` state.
    """
    # The halls are drawn from their own stream, so that a seed's room, furniture and camera path
    # are what they were before halls existed; it depends on the room too, so that rooms of other
    # kinds drawn with the same seed get their own halls.
    hall_rng = _side_stream(rng, np.asarray(plan.polygon_n2, np.float64).tobytes())
    palette = sample_palette(rng, n_posters=int(rng.integers(2, 7)) if clutter else 0)
    # The skirting's material follows the palette's and the halls' follow it; the skirting is drawn
    # after everything else, so that the rest of a seed's scene is what it was before skirting boards existed.
    hall_materials = (floor_material(hall_rng),
                      paint(hall_rng, random_colour(hall_rng, (0, 360), (0.0, 0.2), (0.7, 0.97))))
    builder = MeshBuilder(np.array([m.texels_per_m for m in palette.materials] + [TEXTURE_SIZE / SKIRTING_TILE_M]
                                   + [m.texels_per_m for m in hall_materials]))
    thickness_m = rng.uniform(*WALL_THICKNESS_RANGE_M)
    _add_exterior_walls(builder, plan, palette, thickness_m)
    _add_partitions(builder, plan, palette)
    add_floor_and_ceiling(builder, plan, palette)
    add_outside(builder, plan, palette, rng.uniform(*OUTDOOR_EMISSION_RANGE))
    if halls:
        _add_halls(builder, plan, palette, thickness_m, hall_rng, len(palette.materials) + 1)
    placed = place_furniture(plan, rng) if clutter else []
    add_furniture(builder, palette, rng, placed)
    if clutter:
        _add_wall_art(builder, plan, palette, rng)
    lighting = sample_lighting(plan, rng)
    skirting = _skirting_material(rng, palette)
    if rng.random() < SKIRTING_FRACTION:
        _add_skirting(builder, plan, len(palette.materials), rng.uniform(*SKIRTING_HEIGHT_RANGE_M),
                      rng.uniform(*SKIRTING_DEPTH_RANGE_M))
    return raycastable(plan, builder.build(), build_texture_pyramid(palette.materials + (skirting, *hall_materials)),
                       lighting,
                       tuple(footprint_m2(design, *pose) for design, *pose in placed),
                       tuple(design.height_m for design, *_ in placed))


def _side_stream(rng: np.random.Generator, salt: bytes) -> np.random.Generator:
    """A generator seeded from `rng`'s state and `salt`, without drawing from `rng`."""
    digest = hashlib.sha256(repr(rng.bit_generator.state).encode() + salt).digest()
    return np.random.default_rng(int.from_bytes(digest[:16], 'little'))


def _add_halls(builder: MeshBuilder, plan: FloorPlan, palette: Palette, thickness_m: float,
               rng: np.random.Generator, hall_materials: int) -> None:
    """Behind HALL_FRACTION of the doors a hall: a box beyond the exterior wall, HALL_DEPTH_RANGE_M
    deep, running on HALL_SIDE_RANGE_M beyond each side of the door, with a floor (from the wall's
    inner face, so that it covers the threshold), walls and a ceiling facing into it. Its floor is
    the room's or the material `hall_materials`, its walls the room's paint or the material after it.
    A hall that would reach the room or another hall shrinks, and is left out when it still does."""
    room_outside = Polygon(plan.polygon_n2).buffer(thickness_m + 0.05, join_style='mitre')
    placed = []
    h_m = plan.height_m
    for opening in plan.openings:
        if opening.kind != 'door' or rng.random() >= HALL_FRACTION:
            continue
        depth_m, left_m, right_m = rng.uniform(*HALL_DEPTH_RANGE_M), *rng.uniform(*HALL_SIDE_RANGE_M, size=2)
        floor = palette.floor if rng.random() < HALL_SAME_FLOOR_FRACTION else hall_materials
        wall = palette.wall if rng.random() < HALL_SAME_WALL_FRACTION else hall_materials + 1
        p0_3, along_3, outward_3, _ = _edge_frame(plan, opening.edge_index)
        for _ in range(4):
            s0, s1 = opening.start_m - left_m, opening.start_m + opening.width_m + right_m
            near, far = thickness_m, thickness_m + depth_m
            footprint = Polygon([(p0_3 + s * along_3 + o * outward_3)[:2]
                                 for s, o in ((s0 - 0.1, near + 0.1), (s1 + 0.1, near + 0.1), (s1 + 0.1, far + 0.1),
                                              (s0 - 0.1, far + 0.1))])
            if not footprint.intersects(room_outside) and not any(footprint.intersects(p) for p in placed):
                break
            depth_m, left_m, right_m = 0.6 * depth_m, 0.5 * left_m, 0.5 * right_m
        else:
            continue
        placed.append(footprint)
        # the floor under the door's threshold and the hall's, both in the world's texture frame (so
        # that one floor runs on seamlessly), and the hall's ceiling
        x_3, y_3, up_3 = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), h_m * _Z_3
        for (a0, a1), (b0, b1) in (((opening.start_m, opening.start_m + opening.width_m), (0.0, near)),
                                   ((s0, s1), (near, far))):
            quad_43 = np.array([p0_3 + s * along_3 + o * outward_3
                                for s, o in ((a0, b0), (a0, b1), (a1, b1), (a1, b0))])
            builder.add_triangles(quad_43[[[0, 1, 2], [0, 2, 3]]], LABEL_FLOOR, floor, x_3, y_3)    # faces up
            if b0 > 0:
                builder.add_triangles(quad_43[[[0, 2, 1], [0, 3, 2]]] + up_3, LABEL_CEILING, palette.ceiling, x_3, y_3)
        width_3, depth_3 = (s1 - s0) * along_3, (far - near) * outward_3
        near_3, far_3 = p0_3 + s0 * along_3 + near * outward_3, p0_3 + s0 * along_3 + far * outward_3
        builder.add_quad(far_3 + width_3, -width_3, up_3, LABEL_WALL, wall)     # the far wall, facing the door
        builder.add_quad(far_3, -depth_3, up_3, LABEL_WALL, wall)               # the sides, facing each other
        builder.add_quad(near_3 + width_3, depth_3, up_3, LABEL_WALL, wall)


def _skirting_material(rng: np.random.Generator, palette: Palette) -> Material:
    """White or off-white paint, a wood, or a darker shade of the wall's colour."""
    choice = rng.random()
    if choice < 0.5:
        return paint(rng, random_colour(rng, (0, 360), (0.0, 0.08), (0.85, 0.98)))
    if choice < 0.8:
        return wood(rng, random_colour(rng, (15, 40), (0.3, 0.7), (0.3, 0.7)), planks=False)
    wall_srgb_3 = np.power(palette.materials[palette.wall].albedo_tt3.mean(axis=(0, 1)), 1 / 2.2)
    return paint(rng, np.clip(wall_srgb_3 * rng.uniform(0.5, 0.85), 0, 1))


def _add_skirting(builder: MeshBuilder, plan: FloorPlan, material: int, height_m: float, depth_m: float) -> None:
    """A board height_m high and depth_m proud of the inner face of every exterior wall, broken at doors."""
    for edge in range(len(plan.polygon_n2)):
        p0_3, along_3, outward_3, length_m = _edge_frame(plan, edge)
        doors = sorted((o.start_m, o.start_m + o.width_m) for o in plan.openings
                       if o.edge_index == edge and o.z_bottom_m < height_m)
        s_m = 0.0
        for s0, s1 in doors + [(length_m, length_m)]:
            if s0 - s_m > 1e-3:
                builder.add_box(p0_3 + s_m * along_3 - depth_m * outward_3 + height_m * _Z_3, (s0 - s_m) * along_3,
                                depth_m * outward_3, -height_m * _Z_3, LABEL_WALL, material, inner_edge=edge)
            s_m = max(s_m, s1)


def raycastable(plan: FloorPlan, surfaces: TriangleSoup, textures: TexturePyramid, lighting: Lighting,
                furniture_footprints_m2: tuple[np.ndarray, ...], furniture_heights_m: tuple[float, ...]) -> SynthScene:
    """The SynthScene of built surfaces: their Open3D ray-casting scene, normals and texture maps."""
    vertices_t33 = surfaces.vertices_t33
    normals_t3 = np.cross(vertices_t33[:, 1] - vertices_t33[:, 0], vertices_t33[:, 2] - vertices_t33[:, 0])
    normals_t3 /= np.linalg.norm(normals_t3, axis=1, keepdims=True)
    u_t3, v_t3, origin_t3 = surfaces.texture_u_t3, surfaces.texture_v_t3, surfaces.texture_origin_t3
    texture_map_t8 = np.concatenate([u_t3, -np.sum(u_t3 * origin_t3, axis=1, keepdims=True),
                                     v_t3, -np.sum(v_t3 * origin_t3, axis=1, keepdims=True)], axis=1)
    raycaster = o3d.t.geometry.RaycastingScene()
    raycaster.add_triangles(o3d.core.Tensor(vertices_t33.reshape(-1, 3)),
                            o3d.core.Tensor(np.arange(3 * len(vertices_t33), dtype=np.uint32).reshape(-1, 3)))
    return SynthScene(plan, raycaster, surfaces, np.ascontiguousarray(normals_t3.T, dtype=np.float32),
                      np.ascontiguousarray(texture_map_t8.T, dtype=np.float32),
                      np.linalg.norm(u_t3, axis=1).astype(np.float32), textures, lighting,
                      furniture_footprints_m2, furniture_heights_m)


def _edge_frame(plan: FloorPlan, edge: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Start vertex (3,), unit direction (3,), unit outward normal (3,) and length of exterior edge `edge`."""
    p0_2 = plan.polygon_n2[edge]
    p1_2 = plan.polygon_n2[(edge + 1) % len(plan.polygon_n2)]
    length_m = float(np.linalg.norm(p1_2 - p0_2))
    along_2 = (p1_2 - p0_2) / length_m
    return (np.array([*p0_2, 0.0]), np.array([*along_2, 0.0]), np.array([along_2[1], -along_2[0], 0.0]), length_m)


def _add_exterior_walls(builder: MeshBuilder, plan: FloorPlan, palette: Palette, thickness_m: float) -> None:
    """One slab per edge, split around its openings; slabs overlap at the outer side of every corner."""
    angles_rad = np.radians(interior_angles_deg(plan.polygon_n2))
    # At a convex corner the slab runs on past the vertex to the outer mitre point, closing the corner.
    overhang_n = np.where(angles_rad < np.pi, thickness_m / np.tan(angles_rad / 2.0), 0.0)
    n = len(plan.polygon_n2)
    height_m = plan.height_m
    for edge in range(n):
        p0_3, along_3, outward_3, length_m = _edge_frame(plan, edge)
        holes = sorted((o.start_m, o.start_m + o.width_m, o.z_bottom_m, o.z_top_m)
                       for o in plan.openings if o.edge_index == edge)
        pieces = []                                   # (s0, s1, z0, z1) along the edge and up
        s_m = -overhang_n[edge]
        for s0, s1, z0, z1 in holes:
            pieces += [(s_m, s0, 0.0, height_m), (s0, s1, 0.0, z0), (s0, s1, z1, height_m)]
            s_m = s1
        pieces.append((s_m, length_m + overhang_n[(edge + 1) % n], 0.0, height_m))
        for s0, s1, z0, z1 in pieces:
            if s1 - s0 < 1e-6 or z1 - z0 < 1e-6:
                continue
            # right-handed (along, outward, down) from the top corner; its -outward face faces the room
            corner_3 = p0_3 + s0 * along_3 + z1 * _Z_3
            builder.add_box(corner_3, (s1 - s0) * along_3, thickness_m * outward_3, -(z1 - z0) * _Z_3,
                            LABEL_WALL, palette.wall, inner_edge=edge)


def _add_partitions(builder: MeshBuilder, plan: FloorPlan, palette: Palette) -> None:
    """Interior walls as full-height slabs on their centre lines. Where a segment continues the
    previous one in line after a gap of at most MAX_DOORWAY_M (a doorway), a lintel spans the gap
    from PARTITION_DOOR_HEIGHT_M up to the ceiling."""
    segments_k22 = plan.interior_walls_k22
    slabs = [(q0_2, q1_2, 0.0) for q0_2, q1_2 in segments_k22]
    for (p0_2, p1_2), (q0_2, _) in zip(segments_k22[:-1], segments_k22[1:]):
        along_2, gap_2 = p1_2 - p0_2, q0_2 - p1_2
        in_line = abs(along_2[0] * gap_2[1] - along_2[1] * gap_2[0]) < 1e-6 * np.linalg.norm(along_2)
        if in_line and 0 < np.dot(along_2, gap_2) and np.linalg.norm(gap_2) <= MAX_DOORWAY_M:
            slabs.append((p1_2, q0_2, PARTITION_DOOR_HEIGHT_M))
    for q0_2, q1_2, z0_m in slabs:
        along_2 = (q1_2 - q0_2) / np.linalg.norm(q1_2 - q0_2)
        left_3 = np.array([-along_2[1], along_2[0], 0.0])
        corner_3 = np.array([*q0_2, z0_m]) - 0.5 * PARTITION_THICKNESS_M * left_3
        builder.add_box(corner_3, np.array([*(q1_2 - q0_2), 0.0]), PARTITION_THICKNESS_M * left_3,
                        (plan.height_m - z0_m) * _Z_3, LABEL_WALL, palette.wall)


def add_floor_and_ceiling(builder: MeshBuilder, plan: FloorPlan, palette: Palette) -> None:
    """The room polygon triangulated (constrained Delaunay) at z = 0 facing up and at z = height facing down."""
    triangles = shapely.get_parts(shapely.constrained_delaunay_triangles(Polygon(plan.polygon_n2)))
    corners_k32 = np.stack([np.asarray(t.exterior.coords)[:3] for t in triangles])
    d1_k2, d2_k2 = corners_k32[:, 1] - corners_k32[:, 0], corners_k32[:, 2] - corners_k32[:, 0]
    clockwise = d1_k2[:, 0] * d2_k2[:, 1] - d1_k2[:, 1] * d2_k2[:, 0] < 0
    corners_k32[clockwise] = corners_k32[clockwise][:, ::-1]
    floor_k33 = np.concatenate([corners_k32, np.zeros((len(corners_k32), 3, 1))], axis=2)
    ceiling_k33 = np.concatenate([corners_k32[:, ::-1], np.full((len(corners_k32), 3, 1), plan.height_m)], axis=2)
    x_3, y_3 = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    builder.add_triangles(floor_k33, LABEL_FLOOR, palette.floor, x_3, y_3)
    builder.add_triangles(ceiling_k33, LABEL_CEILING, palette.ceiling, x_3, y_3)


def add_outside(builder: MeshBuilder, plan: FloorPlan, palette: Palette, emission: float) -> None:
    """Self-lit ground 2 cm below the floor and an inward-facing backdrop box around the room."""
    cx, cy = plan.polygon_n2.mean(axis=0)
    r, h = OUTSIDE_RADIUS_M, OUTSIDE_HEIGHT_M
    corner_3 = np.array([cx - r, cy - r, -0.02])
    x_3, y_3 = np.array([2 * r, 0.0, 0.0]), np.array([0.0, 2 * r, 0.0])
    builder.add_quad(corner_3, x_3, y_3, LABEL_OTHER, palette.ground, emission=emission)
    up_3 = np.array([0.0, 0.0, h])
    corners = (corner_3, corner_3 + x_3, corner_3 + x_3 + y_3, corner_3 + y_3)
    for i in range(4):   # the walls face the centre: (next - this) x up points inward for ccw corners
        builder.add_quad(corners[i], up_3, corners[(i + 1) % 4] - corners[i], LABEL_OTHER, palette.outdoor,
                         emission=emission)
    builder.add_quad(corner_3 + up_3, y_3, x_3, LABEL_OTHER, palette.outdoor, emission=emission)


def _add_wall_art(builder: MeshBuilder, plan: FloorPlan, palette: Palette, rng: np.random.Generator) -> None:
    """Each poster of the palette on a random exterior wall, clear of openings and other art.

    Half are flat posters 3 mm proud of the wall, half framed pictures (a 2.5 cm frame box).
    Labelled wall, since they lie on the wall plane.
    """
    taken: dict[int, list[tuple[float, float]]] = {}
    for o in plan.openings:
        taken.setdefault(o.edge_index, []).append((o.start_m, o.start_m + o.width_m))
    for material in palette.posters:
        size_m = palette.materials[material].tile_m
        edge = int(rng.integers(len(plan.polygon_n2)))
        p0_3, along_3, outward_3, length_m = _edge_frame(plan, edge)
        if length_m < size_m + 0.4:
            continue
        start_m = rng.uniform(0.2, length_m - size_m - 0.2)
        if any(start_m - 0.1 < hi and lo < start_m + size_m + 0.1 for lo, hi in taken.get(edge, [])):
            continue
        taken.setdefault(edge, []).append((start_m, start_m + size_m))
        top_m = min(rng.uniform(1.6, 2.2), plan.height_m - 0.15)
        framed = rng.random() < 0.5
        proud_m = 0.025 if framed else 0.003
        if framed:
            frame_corner_3 = p0_3 + start_m * along_3 + top_m * _Z_3 - proud_m * outward_3
            builder.add_box(frame_corner_3, size_m * along_3, proud_m * outward_3, -size_m * _Z_3, LABEL_WALL,
                            palette.furniture[0], inner_edge=edge)
        # The picture faces the room, texture u to the viewer's right (-along) and v down from its top-left.
        inset_m = 0.05 if framed else 0.0
        top_left_3 = p0_3 + (start_m + size_m - inset_m) * along_3 + (top_m - inset_m) * _Z_3 \
            - (proud_m + 0.001) * outward_3
        width_m = size_m - 2 * inset_m
        right_3, down_3 = -width_m * along_3, -width_m * _Z_3
        corners_233 = np.array([[top_left_3, top_left_3 + down_3, top_left_3 + right_3 + down_3],
                                [top_left_3, top_left_3 + right_3 + down_3, top_left_3 + right_3]])
        builder.add_triangles(corners_233, LABEL_WALL, material, -along_3, -_Z_3, origin_3=top_left_3,
                              exterior_edge=edge)


def sample_lighting(plan: FloorPlan, rng: np.random.Generator) -> Lighting:
    """1-3 ceiling lights of warm to cool white inside the room, plus an ambient term."""
    room = Polygon(plan.polygon_n2)
    room = room.buffer(-0.8) if not room.buffer(-0.8).is_empty else room
    lo_x, lo_y, hi_x, hi_y = room.bounds
    n_lights = int(rng.integers(1, 4))
    positions = []
    for _ in range(100 * n_lights):                      # rejection sampling inside the room
        xy = rng.uniform([lo_x, lo_y], [hi_x, hi_y])
        if room.contains(shapely.Point(xy)):
            positions.append([xy[0], xy[1], plan.height_m - rng.uniform(0.2, 0.5)])
        if len(positions) == n_lights:
            break
    if not positions:
        positions.append([*room.representative_point().coords[0], plan.height_m - 0.3])
    warm_3, cool_3 = np.array([1.0, 0.85, 0.68]), np.array([0.92, 0.96, 1.0])
    mix_l1 = rng.uniform(0, 1, size=(len(positions), 1))
    colours_l3 = (mix_l1 * warm_3 + (1 - mix_l1) * cool_3) * rng.uniform(0.5, 1.1, size=(len(positions), 1))
    ambient_3 = rng.uniform(0.2, 0.45) * (0.5 * warm_3 + 0.5 * cool_3)
    return Lighting(ambient_3.astype(np.float32), np.array(positions, dtype=np.float32),
                    colours_l3.astype(np.float32), float(rng.uniform(2.0, 3.5)))

