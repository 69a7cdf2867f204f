"""Rooms (floor, walls, ceiling) and furniture occluders (sofas, desks, tables, chairs, cabinets, boxes).

Occluders are placed so body parts are hidden in some views: ``n_between`` of them stand between the person and a
randomly chosen camera, the rest anywhere in the room; none intersects the person's sequence or a camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adafuse.config.data import SceneConfig

from .mesh import FIRST_OCCLUDER_ID, ROOM_ID, Mesh, box, rot_z


def _color(rng: np.random.Generator, sat=(0.1, 0.7), val=(0.25, 0.9)) -> np.ndarray:
    import colorsys

    return np.array(colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(*sat), rng.uniform(*val)))


def _material(rng: np.random.Generator):
    c = _color(rng)
    kind = int(rng.integers(0, 4))
    c2 = np.clip(c * rng.uniform(0.55, 0.9) + rng.uniform(-0.05, 0.05, 3), 0, 1) if kind else c
    return c, c2, (float(kind), float(rng.uniform(2.0, 12.0)))


@dataclass(frozen=True)
class Furniture:
    """An occluder: its boxes (local centre (3,), size (3,)) about a floor position and yaw."""

    kind: str
    position: np.ndarray  # (2,) floor x, y
    yaw: float
    boxes: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...]

    def footprint(self) -> np.ndarray:
        """(4, 2) corners of the oriented bounding rectangle on the floor."""
        lo = np.min([np.asarray(c) - np.asarray(s) / 2 for c, s in self.boxes], 0)
        hi = np.max([np.asarray(c) + np.asarray(s) / 2 for c, s in self.boxes], 0)
        corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        R = rot_z(self.yaw)[:2, :2]
        return corners @ R.T + self.position

    def height(self) -> float:
        return float(max(c[2] + s[2] / 2 for c, s in self.boxes))

    def mesh(self, rng: np.random.Generator, obj_id: int) -> Mesh:
        c, c2, pat = _material(rng)
        R = rot_z(self.yaw)
        parts = []
        for center, size in self.boxes:
            pos = R @ np.asarray(center) + np.array([*self.position, 0.0])
            parts.append(box(pos, size, self.yaw, c, c2, pat, obj_id))
        return Mesh.concat(parts)


def make_furniture(kind: str, rng: np.random.Generator) -> list:
    """Boxes (local centre, size) of a piece of furniture of random dimensions; local x = width, y = depth."""
    u = rng.uniform
    if kind == "sofa":
        w, d, h = u(1.2, 2.2), u(0.7, 0.95), u(0.75, 1.0)
        seat = u(0.38, 0.48)
        arm = u(0.12, 0.25)
        return [((0, 0, seat / 2), (w, d, seat)), ((0, d / 2 - 0.1, h / 2), (w, 0.2, h)),
                ((-w / 2 + arm / 2, 0, seat + 0.12), (arm, d, 0.24)), ((w / 2 - arm / 2, 0, seat + 0.12), (arm, d, 0.24))]
    if kind in ("desk", "table"):
        w, d, h = u(0.9, 1.8), u(0.55, 0.9), u(0.7, 0.8) if kind == "desk" else u(0.45, 0.8)
        t = 0.04
        legs = [((sx * (w / 2 - 0.04), sy * (d / 2 - 0.04), (h - t) / 2), (0.05, 0.05, h - t))
                for sx in (-1, 1) for sy in (-1, 1)]
        parts = [((0, 0, h - t / 2), (w, d, t))] + legs
        if kind == "desk" and rng.uniform() < 0.6:  # a modesty panel / drawer block hides the legs
            parts.append(((w / 4, 0, (h - t) / 2), (w / 2 - 0.05, d - 0.1, h - t)))
        return parts
    if kind == "chair":
        w, seat, back = u(0.42, 0.55), u(0.42, 0.5), u(0.85, 1.05)
        legs = [((sx * (w / 2 - 0.03), sy * (w / 2 - 0.03), seat / 2), (0.04, 0.04, seat)) for sx in (-1, 1) for sy in (-1, 1)]
        return [((0, 0, seat), (w, w, 0.05)), ((0, w / 2 - 0.03, (seat + back) / 2), (w, 0.05, back - seat))] + legs
    if kind == "cabinet":
        w, d, h = u(0.5, 1.2), u(0.35, 0.6), u(0.8, 1.9)
        return [((0, 0, h / 2), (w, d, h))]
    if kind == "box":
        s = u(0.35, 0.8)
        return [((0, 0, s * 0.45), (s * u(0.8, 1.3), s * u(0.8, 1.3), s * 0.9))]
    raise ValueError(f"unknown furniture kind {kind!r}")


def _segment_distance(points: np.ndarray, poly: np.ndarray) -> float:
    """Smallest distance from (N, 2) points to a convex polygon (4, 2) (0 when inside)."""
    d = np.full(len(points), np.inf)
    signs = []
    for i in range(4):
        a, b = poly[i], poly[(i + 1) % 4]
        ab = b - a
        t = np.clip(((points - a) @ ab) / max(ab @ ab, 1e-12), 0, 1)
        d = np.minimum(d, np.linalg.norm(points - (a + t[:, None] * ab), axis=1))
        signs.append(ab[0] * (points[:, 1] - a[1]) - ab[1] * (points[:, 0] - a[0]))
    signs = np.stack(signs, 1)
    # The polygon may be wound either way; a point inside has all crosses of one sign.
    inside2 = (signs >= 0).all(1) | (signs <= 0).all(1)
    d[inside2] = 0.0
    return float(d.min()) if len(d) else np.inf


@dataclass(frozen=True)
class Scene:
    """A static room with occluders. ``mesh`` is what is rendered; ``furniture`` the occluders' layout."""

    mesh: Mesh
    furniture: tuple[Furniture, ...]
    light_dir: np.ndarray
    ambient: float


def make_scene(cfg: SceneConfig, rng: np.random.Generator, body_xy: np.ndarray, cam_centers: np.ndarray,
               center: np.ndarray) -> Scene:
    """Draw a room and occluders around the person.

    Args:
        cfg: scene settings.
        rng: random generator.
        body_xy: (N, 2) floor positions of every body point over the sequence (kept clear).
        cam_centers: (V, 3) camera centres (kept clear; in-between occluders aim at them).
        center: (3,) the person's mean position on the floor.
    """
    half = rng.uniform(*cfg.room_half_size, 2)
    # the room must contain the cameras
    half = np.maximum(half, np.abs(cam_centers[:, :2] - center[:2]).max(0) + 0.6)
    H = cfg.wall_height
    floor_c, floor_c2, floor_pat = _material(rng)
    floor_pat = (float(rng.choice([1, 2, 3])), float(rng.uniform(1.0, 4.0)))
    wall_c, wall_c2, wall_pat = _material(rng)
    cx, cy = center[0], center[1]
    t = 0.1
    parts = [
        box((cx, cy, -t / 2), (2 * half[0], 2 * half[1], t), 0.0, floor_c, floor_c2, floor_pat, ROOM_ID),
        box((cx, cy, H + t / 2), (2 * half[0], 2 * half[1], t), 0.0, (0.9, 0.9, 0.88), None, (0.0, 1.0), ROOM_ID),
        box((cx + half[0] + t / 2, cy, H / 2), (t, 2 * half[1], H), 0.0, wall_c, wall_c2, wall_pat, ROOM_ID),
        box((cx - half[0] - t / 2, cy, H / 2), (t, 2 * half[1], H), 0.0, wall_c, wall_c2, wall_pat, ROOM_ID),
        box((cx, cy + half[1] + t / 2, H / 2), (2 * half[0], t, H), 0.0, wall_c, wall_c2, wall_pat, ROOM_ID),
        box((cx, cy - half[1] - t / 2, H / 2), (2 * half[0], t, H), 0.0, wall_c, wall_c2, wall_pat, ROOM_ID),
    ]
    placed: list[Furniture] = []
    n_between = int(rng.integers(cfg.n_between[0], cfg.n_between[1] + 1))
    n_else = int(rng.integers(cfg.n_elsewhere[0], cfg.n_elsewhere[1] + 1))
    cams_xy = cam_centers[:, :2]
    targets = rng.permutation(len(cam_centers))
    for k in range(n_between + n_else):
        between = k < n_between
        for _attempt in range(30):
            kind = str(rng.choice(cfg.between_kinds if between else cfg.kinds))
            boxes = make_furniture(kind, rng)
            if between:
                cam = cams_xy[targets[k % len(targets)]]
                direction = cam - center[:2]
                cam_dist = max(np.linalg.norm(direction), 1e-9)
                direction /= cam_dist
                perp = np.array([-direction[1], direction[0]])
                side = rng.normal(0, 0.15)
                lo = np.min([np.asarray(c) - np.asarray(sz) / 2 for c, sz in boxes], 0)
                hi = np.max([np.asarray(c) + np.asarray(sz) / 2 for c, sz in boxes], 0)
                half_w, half_d = max(abs(lo[0]), abs(hi[0])), max(abs(lo[1]), abs(hi[1]))
                # just beyond the person's whole sequence (its sweep towards that camera, in the occluder's
                # corridor), so it hides the person from that camera without touching it
                rel = body_xy - center[:2]
                corridor = np.abs(rel @ perp - side) < half_w + 0.3
                reach = float((rel @ direction)[corridor].max()) if corridor.any() else 0.0
                dist = max(reach, 0.0) + half_d + cfg.clearance + rng.uniform(*cfg.between_gap)
                if dist + half_d > cam_dist - 0.4:
                    continue
                pos = center[:2] + direction * dist + perp * side
                # face the person (its width across the line of sight), with some jitter
                yaw = float(np.arctan2(direction[1], direction[0]) + np.pi / 2 + rng.normal(0, 0.3))
            else:
                pos = center[:2] + rng.uniform(-1, 1, 2) * (half - 0.5)
                yaw = float(rng.uniform(0, 2 * np.pi))
            f = Furniture(kind, pos, yaw, tuple((tuple(map(float, c)), tuple(map(float, s))) for c, s in boxes))
            if between and f.height() > cfg.between_max_height:
                continue
            poly = f.footprint()
            if (np.abs(poly - center[:2]).max(0) >= half).any():
                continue
            if _segment_distance(body_xy, poly) < cfg.clearance or _segment_distance(cams_xy, poly) < 0.25:
                continue
            if any(_overlap(poly, g.footprint()) for g in placed):
                continue
            placed.append(f)
            break
    for i, f in enumerate(placed):
        parts.append(f.mesh(rng, FIRST_OCCLUDER_ID + i))
    light = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.8, 2.0)])
    return Scene(Mesh.concat(parts), tuple(placed), light / np.linalg.norm(light), float(rng.uniform(0.3, 0.5)))


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two convex quads (4, 2)."""
    for poly in (a, b):
        for i in range(4):
            e = poly[(i + 1) % 4] - poly[i]
            n = np.array([-e[1], e[0]])
            pa, pb = a @ n, b @ n
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True
