"""Triangle meshes with per-vertex attributes for the renderer, and the primitives the scenes are built of.

A ``Mesh`` holds ``vertices (N, 3)`` world metres, ``normals (N, 3)``, ``color (N, 3)`` and ``color2 (N, 3)`` in
[0, 1], ``pattern (N, 2)`` (kind: 0 plain, 1 checker, 2 stripes, 3 noise-like; frequency in cycles per metre),
``ids (N,)`` object ids (0 room, 1 person, >= 2 occluders) and ``faces (M, 3)`` int32.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

ROOM_ID, PERSON_ID, FIRST_OCCLUDER_ID = 0, 1, 2


@dataclass
class Mesh:
    vertices: np.ndarray
    normals: np.ndarray
    color: np.ndarray
    color2: np.ndarray
    pattern: np.ndarray
    ids: np.ndarray
    faces: np.ndarray

    @staticmethod
    def empty() -> "Mesh":
        z3 = np.zeros((0, 3), np.float32)
        return Mesh(z3, z3, z3, z3, np.zeros((0, 2), np.float32), np.zeros(0, np.float32), np.zeros((0, 3), np.int32))

    @staticmethod
    def concat(meshes: list["Mesh"]) -> "Mesh":
        meshes = [m for m in meshes if len(m.vertices)]
        if not meshes:
            return Mesh.empty()
        offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
        return Mesh(
            *(np.concatenate([getattr(m, f) for m in meshes]).astype(np.float32)
              for f in ("vertices", "normals", "color", "color2", "pattern", "ids")),
            np.concatenate([m.faces + o for m, o in zip(meshes, offsets)]).astype(np.int32),
        )

    def interleaved(self) -> np.ndarray:
        """(N, 15) float32 rows: position, normal, color, color2, pattern, id."""
        return np.concatenate([
            self.vertices, self.normals, self.color, self.color2, self.pattern, self.ids[:, None],
        ], 1).astype(np.float32)


def _attrs(n: int, color, color2=None, pattern=(0.0, 1.0), obj_id: int = 0):
    c = np.broadcast_to(np.asarray(color, np.float32), (n, 3))
    c2 = c if color2 is None else np.broadcast_to(np.asarray(color2, np.float32), (n, 3))
    return c, c2, np.broadcast_to(np.asarray(pattern, np.float32), (n, 2)), np.full(n, obj_id, np.float32)


_BOX_FACES = np.array([  # normal, then the 4 corners (signs) counter-clockwise seen from outside
    [(1, 0, 0), (1, -1, -1), (1, 1, -1), (1, 1, 1), (1, -1, 1)],
    [(-1, 0, 0), (-1, 1, -1), (-1, -1, -1), (-1, -1, 1), (-1, 1, 1)],
    [(0, 1, 0), (1, 1, -1), (-1, 1, -1), (-1, 1, 1), (1, 1, 1)],
    [(0, -1, 0), (-1, -1, -1), (1, -1, -1), (1, -1, 1), (-1, -1, 1)],
    [(0, 0, 1), (-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)],
    [(0, 0, -1), (-1, 1, -1), (1, 1, -1), (1, -1, -1), (-1, -1, -1)],
], dtype=np.float32)


def rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def box(center, size, yaw: float = 0.0, color=(0.5, 0.5, 0.5), color2=None, pattern=(0.0, 1.0),
        obj_id: int = 0, inward: bool = False) -> Mesh:
    """An oriented box: ``center`` (3,), full ``size`` (3,), rotated by ``yaw`` about z; 24 vertices, 12 faces.
    ``inward`` flips the normals (the inside of a room)."""
    R = rot_z(yaw)
    half = np.asarray(size, np.float64) / 2
    normals = np.repeat(_BOX_FACES[:, 0], 4, 0)
    corners = _BOX_FACES[:, 1:].reshape(-1, 3) * half
    verts = corners @ R.T + np.asarray(center)
    nrm = normals @ R.T * (-1 if inward else 1)
    faces = (np.arange(6)[:, None, None] * 4 + np.array([[0, 1, 2], [0, 2, 3]])[None]).reshape(-1, 3)
    return Mesh(verts.astype(np.float32), nrm.astype(np.float32), *_attrs(24, color, color2, pattern, obj_id),
                faces.astype(np.int32))


@lru_cache(maxsize=4)
def _capsule_template(n_around: int = 12, n_rings: int = 4):
    """Unit-sphere points split in two hemispheres (upper flagged), and faces joining them into a capsule."""
    rings = []  # latitude angles from -90 (bottom pole) to +90 (top pole), equator duplicated
    lats = np.concatenate([np.linspace(-np.pi / 2, 0, n_rings + 1), np.linspace(0, np.pi / 2, n_rings + 1)])
    upper = np.concatenate([np.zeros(n_rings + 1, bool), np.ones(n_rings + 1, bool)])
    az = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    pts, flag = [], []
    for lat, up in zip(lats, upper):
        ring = np.stack([np.cos(lat) * np.cos(az), np.cos(lat) * np.sin(az), np.full_like(az, np.sin(lat))], 1)
        pts.append(ring)
        flag.append(np.full(n_around, up))
        rings.append(None)
    pts = np.concatenate(pts)
    flag = np.concatenate(flag)
    faces = []
    for r in range(len(lats) - 1):
        a = r * n_around + np.arange(n_around)
        b = r * n_around + (np.arange(n_around) + 1) % n_around
        c, d = a + n_around, b + n_around
        faces.append(np.stack([a, b, d], 1))
        faces.append(np.stack([a, d, c], 1))
    return pts.astype(np.float64), flag, np.concatenate(faces).astype(np.int32)


def capsules(p0: np.ndarray, p1: np.ndarray, radius: np.ndarray, color: np.ndarray, obj_id: int = PERSON_ID,
             color2: np.ndarray | None = None, pattern: np.ndarray | None = None) -> Mesh:
    """S capsules from ``p0`` (S, 3) to ``p1`` (S, 3) with ``radius`` (S,) and ``color`` (S, 3), one mesh."""
    pts, upper, tfaces = _capsule_template()
    p0, p1 = np.asarray(p0, np.float64), np.asarray(p1, np.float64)
    S = len(p0)
    axis = p1 - p0
    length = np.linalg.norm(axis, axis=1)
    z = axis / np.maximum(length, 1e-9)[:, None]
    z[length < 1e-9] = (0.0, 0.0, 1.0)
    helper = np.where(np.abs(z[:, 2:3]) < 0.9, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    frame = np.stack([x, y, z], 2)  # (S, 3, 3) columns
    nrm = np.einsum("sij,nj->sni", frame, pts)  # (S, N, 3)
    verts = p0[:, None] + nrm * np.asarray(radius)[:, None, None] + upper[None, :, None] * axis[:, None]
    n = len(pts)
    faces = (tfaces[None] + (np.arange(S) * n)[:, None, None]).reshape(-1, 3)
    col = np.repeat(np.asarray(color, np.float32), n, 0)
    col2 = col if color2 is None else np.repeat(np.asarray(color2, np.float32), n, 0)
    pat = np.zeros((S * n, 2), np.float32) if pattern is None else np.repeat(np.asarray(pattern, np.float32), n, 0)
    return Mesh(verts.reshape(-1, 3).astype(np.float32), nrm.reshape(-1, 3).astype(np.float32), col, col2, pat,
                np.full(S * n, obj_id, np.float32), faces.astype(np.int32))
