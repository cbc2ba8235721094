"""Triangle soup with per-triangle surface attributes, built from quads and boxes (world `map`, metres).

Each triangle carries a semantic label, a material index and a texture frame: a world point p on
the triangle has texel coordinates ((p - origin) . u_axis, (p - origin) . v_axis), where the axes
are unit surface directions scaled by the material's texels per metre. Faces of different boxes
that lie in one plane with the same frame share the texture seamlessly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import LABEL_CEILING, LABEL_FLOOR, LABEL_OTHER, LABEL_WALL  # noqa: F401 (used by scene builders)
NO_EDGE = -1
_WORLD_ORIGIN_3 = np.zeros(3)


@dataclass(frozen=True, eq=False)
class TriangleSoup:
    """t triangles, vertices not shared.

    vertices_t33: float32 (t, 3, 3) corners, counter-clockwise seen from the front (normal) side.
    labels_t: uint8 semantic code (LABEL_*); material_t: int32 index into the scene's materials.
    texture_origin_t3, texture_u_t3, texture_v_t3: float32 texture frame (axes in texels per metre).
    emission_t: float32, 0 for surfaces lit by the scene lights, else the self-lit brightness.
    exterior_edge_t: int32 index of the exterior wall (polygon edge) the triangle lies on, NO_EDGE else.
    """

    vertices_t33: np.ndarray
    labels_t: np.ndarray
    material_t: np.ndarray
    texture_origin_t3: np.ndarray
    texture_u_t3: np.ndarray
    texture_v_t3: np.ndarray
    emission_t: np.ndarray
    exterior_edge_t: np.ndarray


class MeshBuilder:
    """Accumulates quads and boxes, then `build()`s a TriangleSoup."""

    def __init__(self, texels_per_m_by_material: np.ndarray) -> None:
        self._texels_per_m = np.asarray(texels_per_m_by_material, dtype=np.float64)
        self._triangles: list[np.ndarray] = []
        self._attributes: list[tuple] = []

    def add_triangles(self, vertices_t33: np.ndarray, label: int, material: int, u_dir_3: np.ndarray,
                      v_dir_3: np.ndarray, origin_3: np.ndarray = _WORLD_ORIGIN_3, emission: float = 0.0,
                      exterior_edge: int = NO_EDGE) -> None:
        """Triangles sharing one texture frame; u_dir_3 and v_dir_3 are unit in-plane directions."""
        vertices_t33 = np.asarray(vertices_t33, dtype=np.float64).reshape(-1, 3, 3)
        scale = self._texels_per_m[material]
        self._triangles.append(vertices_t33)
        self._attributes.append((len(vertices_t33), label, material, np.asarray(origin_3, dtype=np.float64),
                                 scale * np.asarray(u_dir_3, dtype=np.float64),
                                 scale * np.asarray(v_dir_3, dtype=np.float64), emission, exterior_edge))

    def add_quad(self, origin_3: np.ndarray, e1_3: np.ndarray, e2_3: np.ndarray, label: int, material: int,
                 texture_origin_3: np.ndarray = _WORLD_ORIGIN_3, emission: float = 0.0,
                 exterior_edge: int = NO_EDGE) -> None:
        """Parallelogram origin + [0, 1] e1 + [0, 1] e2, facing e1 x e2; texture u along e1, v along e2."""
        o, a, b = (np.asarray(x, dtype=np.float64) for x in (origin_3, e1_3, e2_3))
        corners = np.array([[o, o + a, o + a + b], [o, o + a + b, o + b]])
        self.add_triangles(corners, label, material, a / np.linalg.norm(a), b / np.linalg.norm(b),
                           texture_origin_3, emission, exterior_edge)

    def add_box(self, corner_3: np.ndarray, a_3: np.ndarray, b_3: np.ndarray, c_3: np.ndarray, label: int,
                material: int, emission: float = 0.0, inner_edge: int = NO_EDGE) -> None:
        """Box corner + [0,1] a + [0,1] b + [0,1] c with outward faces; (a, b, c) must be right-handed.

        The -b face gets exterior_edge = `inner_edge` (a wall slab is built with b pointing outward).
        """
        c0, a, b, c = (np.asarray(x, dtype=np.float64) for x in (corner_3, a_3, b_3, c_3))
        faces = ((c0 + c, a, b, NO_EDGE), (c0, b, a, NO_EDGE), (c0 + a, b, c, NO_EDGE), (c0, c, b, NO_EDGE),
                 (c0 + b, c, a, NO_EDGE), (c0, a, c, inner_edge))
        for origin, e1, e2, edge in faces:
            self.add_quad(origin, e1, e2, label, material, emission=emission, exterior_edge=edge)

    def build(self) -> TriangleSoup:
        counts = np.array([attr[0] for attr in self._attributes])

        def per_triangle(index: int, dtype: type) -> np.ndarray:
            return np.repeat(np.array([attr[index] for attr in self._attributes], dtype=dtype), counts, axis=0)

        return TriangleSoup(np.concatenate(self._triangles).astype(np.float32), per_triangle(1, np.uint8),
                            per_triangle(2, np.int32), per_triangle(3, np.float32), per_triangle(4, np.float32),
                            per_triangle(5, np.float32), per_triangle(6, np.float32), per_triangle(7, np.int32))
