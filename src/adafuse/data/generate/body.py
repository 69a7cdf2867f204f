"""Bodies driven by the DeepMimic kinematics: a fast capsule body (tests, quick runs) and, in ``mesh_body``,
realistic skinned meshes.

A body turns a ``motion.Pose`` of N frames into ``BodyFrames``: the 15 ground-truth joints (N, 15, 3) at the
body's own joint centres, and one mesh per frame.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from .mesh import PERSON_ID, Mesh, capsules
from .motion import SCALE, Pose


@dataclass
class BodyFrames:
    """joints: (N, 15, 3) world metres; mesh(i) the body's mesh at frame i; name: the subject's label."""

    joints: np.ndarray
    mesh: Callable[[int], Mesh]
    name: str

    def points(self, step: int = 1) -> np.ndarray:
        """(N, P, 3) body surface points (every ``step``-th vertex) of all frames, for clearance and boxes."""
        return np.stack([self.mesh(i).vertices[::step] for i in range(len(self.joints))])


class Body(Protocol):
    name: str

    def frames(self, pose: Pose) -> BodyFrames: ...


def skin_color(rng: np.random.Generator) -> np.ndarray:
    """A skin tone from very light to very dark."""
    h = rng.uniform(0.03, 0.09)
    s = rng.uniform(0.25, 0.6)
    v = rng.uniform(0.3, 0.95)
    return np.array(colorsys.hsv_to_rgb(h, s, v))


def cloth_color(rng: np.random.Generator) -> np.ndarray:
    if rng.uniform() < 0.3:  # greys, black, white
        g = rng.uniform(0.08, 0.9)
        return np.array([g, g, g]) * rng.uniform(0.95, 1.05, 3)
    return np.array(colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.2, 0.9), rng.uniform(0.2, 0.9)))


def side_color(color: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(3,) a colour clearly unlike ``color`` (3,) in [0, 1]: hue turned by a third to two thirds of the circle,
    saturated and not dark, so the left side of a body stands out from its right side."""
    h, _, v = colorsys.rgb_to_hsv(*np.clip(color, 0, 1))
    return np.array(colorsys.hsv_to_rgb((h + rng.uniform(1 / 3, 2 / 3)) % 1.0, rng.uniform(0.55, 0.95),
                                        float(np.clip(v + rng.uniform(0.2, 0.4) * (1 if v < 0.5 else -1), 0.3, 0.95))))


def _local(pose: Pose, link: str, offset) -> np.ndarray:
    p, r = pose.link(link)
    return p + np.einsum("nij,j->ni", r, np.asarray(offset, dtype=np.float64) * SCALE)


class CapsuleBody:
    """Capsules on the DeepMimic skeleton with random thickness and skin/shirt/trouser/shoe colours.

    Ground-truth joints are the skeleton's joint centres, each inside its capsules (so the body surface in front
    of a joint is a few centimetres away: within the 0.30 m occlusion threshold).
    """

    def __init__(self, rng: np.random.Generator, index: int = 0, marks: bool = False):
        self.name = f"capsule{index:03d}"
        self.thick = rng.uniform(0.85, 1.25)
        self.limb = rng.uniform(0.85, 1.15)
        skin, shirt, pants, shoes = skin_color(rng), cloth_color(rng), cloth_color(rng), cloth_color(rng) * 0.5
        self.short_sleeves = rng.uniform() < 0.5
        self.colors = dict(skin=skin, shirt=shirt, pants=pants, shoes=shoes)
        # left/right marks (drawn last, so the other choices stay those of an unmarked body): the left shoe,
        # upper arm and thigh in other colours
        self.left = dict(self.colors)
        if marks:
            self.left.update(shoes=side_color(shoes, rng), shirt=side_color(shirt, rng), pants=side_color(pants, rng))

    def frames(self, pose: Pose) -> BodyFrames:
        j = pose.joints15()
        head = _local(pose, "neck", (0.0, 0.7, 0.0))
        c, cl = self.colors, self.left
        arm = c["skin"] if self.short_sleeves else c["shirt"]
        arm_l = c["skin"] if self.short_sleeves else cl["shirt"]
        hand = {s: _local(pose, f"{s}_wrist", (0.0, -0.2, 0.0)) for s in ("right", "left")}
        heel = {s: _local(pose, f"{s}_ankle", (-0.15, -0.1, 0.0)) for s in ("right", "left")}
        toe = {s: _local(pose, f"{s}_ankle", (0.5, -0.1, 0.0)) for s in ("right", "left")}
        t, lm = self.thick, self.limb
        # (p0, p1, radius, colour) per capsule; indices into OCCLUSION_PERSON for joints
        segs = [
            (j[:, 1], j[:, 4], 0.085 * t, c["pants"]),  # pelvis
            (j[:, 0], j[:, 7], 0.10 * t, c["shirt"]),  # lower torso
            (j[:, 7], j[:, 8] - 0.03 * (j[:, 8] - j[:, 7]), 0.115 * t, c["shirt"]),  # chest
            (j[:, 9], j[:, 12], 0.055 * t, c["shirt"]),  # shoulders
            (j[:, 8], head, 0.045 * t, c["skin"]),  # neck
            (head, head, 0.1 * np.ones(1), c["skin"]),  # head
            (j[:, 1], j[:, 2], 0.07 * t * lm, c["pants"]), (j[:, 4], j[:, 5], 0.07 * t * lm, cl["pants"]),
            (j[:, 2], j[:, 3], 0.052 * t * lm, c["pants"]), (j[:, 5], j[:, 6], 0.052 * t * lm, c["pants"]),
            (heel["right"], toe["right"], 0.03 * np.ones(1), c["shoes"]),
            (heel["left"], toe["left"], 0.03 * np.ones(1), cl["shoes"]),
            (j[:, 12], j[:, 13], 0.045 * t * lm, c["shirt"]), (j[:, 9], j[:, 10], 0.045 * t * lm, cl["shirt"]),
            (j[:, 13], j[:, 14], 0.037 * t * lm, arm), (j[:, 10], j[:, 11], 0.037 * t * lm, arm_l),
            (hand["right"], hand["right"], 0.042 * np.ones(1), c["skin"]),
            (hand["left"], hand["left"], 0.042 * np.ones(1), c["skin"]),
        ]
        p0 = np.stack([s[0] for s in segs], 1)  # (N, S, 3)
        p1 = np.stack([s[1] for s in segs], 1)
        radius = np.array([float(np.ravel(s[2])[0]) for s in segs])
        color = np.stack([s[3] for s in segs])

        def mesh(i: int) -> Mesh:
            return capsules(p0[i], p1[i], radius, color, PERSON_ID)

        return BodyFrames(j.astype(np.float64), mesh, self.name)
