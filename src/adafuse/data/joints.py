"""Joint sets and skeletons.

``OCCLUSION_PERSON`` is the 15-joint set of the Occlusion-Person dataset (Human3.6M's 17 without nose and head),
in the official order. Every tensor with a joints dim in this project uses this order unless it says otherwise.
"""

from __future__ import annotations

OCCLUSION_PERSON: tuple[str, ...] = (
    "root", "rhip", "rknee", "rankle", "lhip", "lknee", "lankle", "belly",
    "neck", "lshoulder", "lelbow", "lwrist", "rshoulder", "relbow", "rwrist",
)

# Bones as (parent, child) index pairs of OCCLUSION_PERSON, for drawing and bone-length checks.
OCCLUSION_PERSON_BONES: tuple[tuple[int, int], ...] = (
    (0, 1), (1, 2), (2, 3), (0, 4), (4, 5), (5, 6), (0, 7), (7, 8),
    (8, 9), (9, 10), (10, 11), (8, 12), (12, 13), (13, 14),
)

# Left/right swap permutation (for flips and symmetric metrics).
OCCLUSION_PERSON_FLIP: tuple[int, ...] = (0, 4, 5, 6, 1, 2, 3, 7, 8, 12, 13, 14, 9, 10, 11)
