"""Realistic skinned bodies: MakeHuman meshes from the ``anny`` package, retargeted from the DeepMimic motion.

Assets: ``export_bodies`` runs anny once (its first construction takes ~2 minutes and a large cache in
``~/.cache/anny``) and stores what we need in a small npz: for each of N adult bodies of random gender, age,
muscle, weight, height and proportions, the rest vertices and bone heads; shared faces and skinning weights
(13,718 vertices, 27,420 triangles, 104 bones). Generation then needs only numpy: our own linear blend skinning.
The npz is looked up in ``$ADAFUSE_CACHE`` (default ``~/.cache/adafuse``) then in this package's ``assets/``.

Retargeting (rotations only, so each body keeps its own bone lengths): anny's rest body is turned to face the
DeepMimic zero pose (x forward, y left, z up). Each anny bone group follows one DeepMimic link: its world
rotation is ``G = R_link(t) M^-1 Q``, where ``M`` is the link's zero-pose orientation and ``Q`` the smallest
rotation taking the anny segment's rest direction (e.g. thigh: hip -> knee) to the DeepMimic zero-pose one, so
the anny segment points where the DeepMimic one points and twists with it. The root moves like DeepMimic's,
scaled by the ratio of leg lengths; the body is lowered so its lowest point touches the floor as the clip's
feet do (5th percentile over the clip of the lowest vertex).

Ground-truth joints are the anny skeleton's joint centres (bone heads) posed the same way.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from adafuse.errors import MissingDependencyError

from .body import BodyFrames, cloth_color, side_color, skin_color
from .mesh import PERSON_ID, Mesh
from .motion import LINK_INDEX, LINKS, SCALE, Y_UP_TO_Z_UP, Pose

ASSET_NAME = "anny_bodies_v1.npz"

# anny rest frame (front -y, left +x, up z) -> DeepMimic zero-pose frame (front +x, left +y, up z)
ANNY_TO_DM = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

# Our 15 joints as anny bone heads ("mid:a,b" = midpoint of two bone heads).
JOINTS_FROM_BONES: tuple[str, ...] = (
    "mid:upperleg01.R,upperleg01.L", "upperleg01.R", "lowerleg01.R", "foot.R", "upperleg01.L", "lowerleg01.L",
    "foot.L", "spine03", "neck01", "upperarm01.L", "lowerarm01.L", "wrist.L", "upperarm01.R", "lowerarm01.R",
    "wrist.R",
)


def _groups() -> list[tuple[str, tuple[str, str] | None, str | None, tuple[str, ...]]]:
    """(DeepMimic link, anny segment (from bone head, to bone head) or None, DeepMimic child link or None,
    anny bone-name prefixes that follow it). Bones are matched by the first group whose prefix matches."""
    g = []
    for s, S in (("L", "left"), ("R", "right")):
        g += [
            (f"{S}_hip", (f"upperleg01.{s}", f"lowerleg01.{s}"), f"{S}_knee", (f"upperleg01.{s}", f"upperleg02.{s}")),
            (f"{S}_knee", (f"lowerleg01.{s}", f"foot.{s}"), f"{S}_ankle", (f"lowerleg01.{s}", f"lowerleg02.{s}")),
            (f"{S}_ankle", None, None, (f"foot.{s}", "toe")),
            (f"{S}_shoulder", (f"upperarm01.{s}", f"lowerarm01.{s}"), f"{S}_elbow",
             (f"upperarm01.{s}", f"upperarm02.{s}")),
            (f"{S}_elbow", (f"lowerarm01.{s}", f"wrist.{s}"), f"{S}_wrist",
             (f"lowerarm01.{s}", f"lowerarm02.{s}", f"wrist.{s}", "finger", "metacarpal")),
        ]
    g += [
        ("root", None, None, ("root", "pelvis", "spine05", "spine04")),
        # the chest pivots at spine03, which is our belly joint (as DeepMimic's chest joint), so bones stay rigid
        ("chest", None, None, ("spine03", "spine02", "spine01", "clavicle", "shoulder01")),
        ("neck", None, None, ("neck", "head", "eye")),
    ]
    return g


def cache_dir() -> Path:
    return Path(os.environ.get("ADAFUSE_CACHE", Path.home() / ".cache" / "adafuse"))


def asset_path() -> Path | None:
    for p in (cache_dir() / ASSET_NAME, Path(__file__).parent / "assets" / ASSET_NAME):
        if p.exists():
            return p
    return None


def export_bodies(path: str | Path | None = None, n: int = 16, seed: int = 0) -> Path:
    """Run anny once and write the body assets npz (see the module docstring). Needs ``pip install anny``."""
    try:
        import anny
        import torch
    except ModuleNotFoundError as exc:
        raise MissingDependencyError("realistic bodies need anny once: pip install 'adafuse[render]' anny") from exc
    path = Path(path) if path else cache_dir() / ASSET_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    model = anny.Anny().to(dtype=torch.float32)
    rng = np.random.default_rng(seed)
    labels = list(model.phenotype_labels)
    ranges = {"gender": (0.0, 1.0), "age": (0.6, 0.95), "muscle": (0.15, 0.85), "weight": (0.15, 0.85),
              "height": (0.15, 0.9), "proportions": (0.2, 0.8)}
    phen = np.stack([[rng.uniform(*ranges.get(k, (0.5, 0.5))) for k in labels] for _ in range(n)])
    phen[:, labels.index("gender")] = np.where(np.arange(n) % 2 == 0, rng.uniform(0.0, 0.2, n), rng.uniform(0.8, 1.0, n))
    with torch.no_grad():
        out = model(phenotype_kwargs={k: torch.as_tensor(phen[:, i], dtype=torch.float32) for i, k in enumerate(labels)})
    verts = out["rest_vertices"].numpy()
    heads = out["rest_bone_heads"].numpy()
    data = dict(
        vertices=verts.astype(np.float32),
        bone_heads=heads.astype(np.float32),
        faces=np.asarray(model.faces, dtype=np.int32),
        weights=model.vertex_bone_weights.numpy().astype(np.float32),
        indices=model.vertex_bone_indices.numpy().astype(np.int16),
        parents=np.asarray(model.bone_parents, dtype=np.int16),
        bone_labels=np.asarray(list(model.bone_labels)),
        phenotype_labels=np.asarray(labels),
        phenotypes=phen.astype(np.float32),
    )
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npz")
    np.savez_compressed(tmp, **data)
    os.replace(tmp, path)
    return path


@dataclass(frozen=True)
class BodyAssets:
    vertices: np.ndarray  # (K, N, 3) rest vertices in the DeepMimic zero-pose frame
    bone_heads: np.ndarray  # (K, B, 3)
    faces: np.ndarray  # (F, 3)
    weights: np.ndarray  # (N, I)
    indices: np.ndarray  # (N, I)
    parents: np.ndarray  # (B,)
    bone_labels: tuple[str, ...]
    group_of_bone: np.ndarray  # (B,) index into _groups()
    region: np.ndarray  # (N,) 0 skin, 1 shirt, 2 pants, 3 shoes, 4 hair, 5 forearm, 6 shin
    side: np.ndarray  # (N,) +1 the person's left, -1 right, 0 centre (from the dominant bone's .L / .R)
    front_mark: np.ndarray  # (N,) bool: a patch on the chest's front (shirt)
    eyes: np.ndarray  # (N,) bool: the eyes and the skin around them


@lru_cache(maxsize=2)
def load_assets(path: str | None = None) -> BodyAssets:
    p = Path(path) if path else asset_path()
    if p is None:
        p = export_bodies()
    z = np.load(p)
    verts = z["vertices"].astype(np.float64) @ ANNY_TO_DM.T
    heads = z["bone_heads"].astype(np.float64) @ ANNY_TO_DM.T
    labels = tuple(str(s) for s in z["bone_labels"])
    groups = _groups()
    gob = np.full(len(labels), -1)
    for b, name in enumerate(labels):
        for gi, (_, _, _, prefixes) in enumerate(groups):
            if any(name.startswith(pr) for pr in prefixes):
                gob[b] = gi
                break
    if (gob < 0).any():
        raise ValueError(f"anny bones without a DeepMimic link: {[labels[i] for i in np.nonzero(gob < 0)[0]]}")
    weights = z["weights"].astype(np.float64)
    indices = z["indices"].astype(np.int64)
    dominant = indices[np.arange(len(indices)), weights.argmax(1)]
    region = np.zeros(len(indices), np.int8)
    for b, name in enumerate(labels):
        sel = dominant == b
        if name.startswith(("spine", "clavicle", "shoulder01", "upperarm")):
            region[sel] = 1
        elif name.startswith(("root", "pelvis", "upperleg")):
            region[sel] = 2
        elif name.startswith(("foot", "toe")):
            region[sel] = 3
        elif name.startswith("lowerarm"):
            region[sel] = 5
        elif name.startswith("lowerleg"):
            region[sel] = 6
    # hair: the top and back of the head (in body 0's rest pose, z up, x forward)
    head_b = labels.index("head")
    eye_b = labels.index("eye.L")
    v0 = verts[0]
    hs = dominant == head_b
    eye = heads[0, eye_b]
    hair = hs & ((v0[:, 2] > eye[2] + 0.03) | ((v0[:, 0] < eye[0] - 0.07) & (v0[:, 2] > eye[2] - 0.05)))
    region[hair] = 4
    side = np.array([1 if n.endswith(".L") else -1 if n.endswith(".R") else 0 for n in labels], np.int8)[dominant]
    # front marker: a patch on the upper chest (x forward, y left, z up), on the shirt, centred left-right
    spine = np.isin(dominant, [labels.index(n) for n in labels if n.startswith("spine")]) & (region == 1)
    chest_z = heads[0, labels.index("spine02")][2], heads[0, labels.index("neck01")][2] - 0.06
    centre_x = np.median(v0[spine, 0]) if spine.any() else 0.0
    front_mark = spine & (v0[:, 0] > centre_x) & (np.abs(v0[:, 1]) < 0.07) & (v0[:, 2] > chest_z[0]) & (v0[:, 2] < chest_z[1])
    eye_centres = heads[0, [eye_b, labels.index("eye.R")]]
    eyes = (np.linalg.norm(v0[:, None] - eye_centres[None], axis=2) < 0.018).any(1) & (region != 4)
    return BodyAssets(verts, heads, z["faces"].astype(np.int32), weights, indices, z["parents"].astype(np.int64),
                      labels, gob, region, side, front_mark, eyes)


def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) smallest rotation taking unit vector a to unit vector b."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1 + 1e-9:  # opposite: rotate pi about any axis orthogonal to a
        axis = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(N, 3) area-weighted vertex normals."""
    tri = verts[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = np.zeros_like(verts)
    for k in range(3):
        np.add.at(n, faces[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


class MeshBody:
    """A random anny body (one of the exported shapes) with random skin, hair and clothing colours.

    With ``marks`` the left side wears other colours than the right one (shoe, sleeve, trouser leg; drawn by
    ``side_color``), and the front a chest patch and dark eyes; they are drawn after every other random choice,
    so a body with marks has the same shape, colours and motion as the one without.
    ``frames(pose)`` retargets the DeepMimic pose onto it (see the module docstring).
    """

    def __init__(self, rng: np.random.Generator, index: int = 0, assets: BodyAssets | None = None,
                 marks: bool = False):
        self.assets = assets or load_assets()
        A = self.assets
        self.shape = int(rng.integers(len(A.vertices)))
        self.name = f"anny{self.shape:02d}"
        skin = skin_color(rng)
        hair = np.array([0.05, 0.04, 0.03]) + rng.uniform(0, 1) ** 2 * np.array([0.45, 0.33, 0.18])
        shirt, pants, shoes = cloth_color(rng), cloth_color(rng), cloth_color(rng) * 0.6
        long_sleeves, long_pants = rng.uniform() < 0.5, rng.uniform() < 0.75
        palette = np.stack([skin, shirt, pants, shoes, hair, shirt if long_sleeves else skin,
                            pants if long_pants else skin])
        self.color = palette[A.region].astype(np.float32)
        shirt_pattern = (float(rng.choice([0, 0, 1, 2, 3])), float(rng.uniform(6, 20)))
        pat = np.zeros((len(A.region), 2), np.float32)
        self.color2 = self.color.copy()
        cloth = np.isin(A.region, [1, 5]) & (palette[A.region] == shirt).all(1)
        pat[cloth] = shirt_pattern
        self.color2[cloth] = np.clip(shirt * rng.uniform(0.5, 0.85), 0, 1)
        self.pattern = pat
        if marks:
            self._mark(rng, palette, long_sleeves, long_pants)
        self._prepare()

    def _mark(self, rng: np.random.Generator, palette: np.ndarray, long_sleeves: bool, long_pants: bool) -> None:
        """Left/right colours and the front marker (see the class docstring)."""
        A = self.assets
        left = A.side > 0
        shoe, sleeve, leg, patch = (side_color(palette[r], rng) for r in (3, 1, 2, 1))
        upper_arm = np.isin(A.indices[np.arange(len(A.indices)), A.weights.argmax(1)],
                            [b for b, n in enumerate(A.bone_labels) if n.startswith("upperarm")])
        for sel, color in (
            (A.region == 3, shoe),
            ((A.region == 1) & upper_arm, sleeve),
            ((A.region == 5) & long_sleeves, sleeve),
            (A.region == 2, leg),  # the pelvis is centre (side 0): only the left thigh
            ((A.region == 6) & long_pants, leg),
        ):
            sel = sel & left
            self.color[sel] = self.color2[sel] = color
            self.pattern[sel] = 0.0
        self.color[A.front_mark] = self.color2[A.front_mark] = patch
        self.pattern[A.front_mark] = 0.0
        self.color[A.eyes] = self.color2[A.eyes] = np.array([0.05, 0.04, 0.04])

    def _prepare(self) -> None:
        A = self.assets
        heads = A.bone_heads[self.shape]
        L = A.bone_labels.index
        groups = _groups()
        self.group_Q = []
        for link, seg, child, _ in groups:
            if seg is None:
                self.group_Q.append(np.eye(3))
                continue
            a = heads[L(seg[1])] - heads[L(seg[0])]
            off = np.asarray(LINKS[LINK_INDEX[child]][2])
            self.group_Q.append(_min_rotation(a, Y_UP_TO_Z_UP @ off))
        self.group_Q = np.stack(self.group_Q)
        self.group_link = np.array([LINK_INDEX[g[0]] for g in groups])
        leg = (np.linalg.norm(heads[L("upperleg01.L")] - heads[L("lowerleg01.L")])
               + np.linalg.norm(heads[L("lowerleg01.L")] - heads[L("foot.L")]))
        dm_leg = (1.686184 + 1.639480) * SCALE
        self.leg_ratio = leg / dm_leg
        # the anny root is not at the hip centre: keep the offset so the hips sit where DeepMimic's do
        self.hip_center = (heads[L("upperleg01.L")] + heads[L("upperleg01.R")]) / 2
        jb = []
        for spec in JOINTS_FROM_BONES:
            if spec.startswith("mid:"):
                a, b = spec[4:].split(",")
                jb.append((L(a), L(b)))
            else:
                jb.append((L(spec), L(spec)))
        self.joint_bones = np.array(jb)
        self.low_vertices = np.arange(0, len(A.region), 7)

    def _transforms(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """Per-bone world rotations G (T, B, 3, 3) and posed bone heads (T, B, 3)."""
        A = self.assets
        heads = A.bone_heads[self.shape]
        Minv = Y_UP_TO_Z_UP.T
        Rg = pose.rotations[:, self.group_link] @ Minv @ self.group_Q  # (T, G, 3, 3)
        G = Rg[:, A.group_of_bone]  # (T, B, 3, 3)
        T = len(pose.positions)
        posed = np.zeros((T, len(heads), 3))
        root = pose.positions[:, LINK_INDEX["root"]].copy()
        root = root * self.leg_ratio
        # place the hip centre at the (scaled) DeepMimic root
        posed[:, 0] = root + np.einsum("tij,j->ti", G[:, 0], heads[0] - self.hip_center)
        for b in range(1, len(heads)):  # parents come first in anny's bone order
            p = A.parents[b]
            posed[:, b] = posed[:, p] + np.einsum("tij,j->ti", G[:, p], heads[b] - heads[p])
        return G, posed

    def _skin(self, G: np.ndarray, posed: np.ndarray, sel: np.ndarray | None = None) -> np.ndarray:
        """(T, n, 3) skinned vertices (all, or the ``sel`` subset)."""
        A = self.assets
        rest = A.vertices[self.shape] if sel is None else A.vertices[self.shape][sel]
        idx = A.indices if sel is None else A.indices[sel]
        w = A.weights if sel is None else A.weights[sel]
        heads = A.bone_heads[self.shape]
        # per influence: G_b (v - h_b) + h'_b
        rel = rest[:, None, :] - heads[idx]  # (n, I, 3)
        out = np.einsum("tniab,nib->tnia", G[:, idx], rel) + posed[:, idx]
        return np.einsum("tnia,ni->tna", out, w)

    def frames(self, pose: Pose) -> BodyFrames:
        G, posed = self._transforms(pose)
        # floor: the lowest vertex over the clip frames given (5th percentile of per-frame minima) touches z = 0
        low = self._skin(G, posed, self.low_vertices)[..., 2].min(1)
        dz = -float(np.percentile(low, 5)) if len(low) > 3 else -float(low.min())
        posed = posed + np.array([0.0, 0.0, dz])
        jb = self.joint_bones
        joints = (posed[:, jb[:, 0]] + posed[:, jb[:, 1]]) / 2
        A = self.assets
        cache: dict[int, Mesh] = {}

        def mesh(i: int) -> Mesh:
            if i not in cache:
                v = self._skin(G[i:i + 1], posed[i:i + 1])[0]
                n = vertex_normals(v, A.faces)
                cache.clear()
                cache[i] = Mesh(v.astype(np.float32), n.astype(np.float32), self.color, self.color2, self.pattern,
                                np.full(len(v), PERSON_ID, np.float32), A.faces)
            return cache[i]

        return BodyFrames(joints, mesh, self.name)


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(description="export the anny body assets once (needs anny)")
    p.add_argument("--out", default=None)
    p.add_argument("--n", type=int, default=16)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    print(export_bodies(a.out, a.n, a.seed))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
