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

_SIDE_PREFIXES: tuple[tuple[str, str], ...] = (("left", "right"), ("l", "r"))


def flip_permutation(names: tuple[str, ...] | list[str]) -> tuple[int, ...]:
    """Index of each joint's mirror image: the joint whose name swaps a leading left/right (or l/r) prefix.

    Prefixes match in any case and the mate keeps the case pattern (``lknee``/``rknee``, ``left_knee``/``right_knee``,
    ``LKnee``/``RKnee``, ``LeftKnee``/``RightKnee``). Joints without a counterpart in ``names`` (root, neck, ...) map
    to themselves. For ``OCCLUSION_PERSON`` this is ``OCCLUSION_PERSON_FLIP``.

    Args:
        names: (J,) joint names.

    Returns:
        (J,) indices: heatmaps of a mirrored image, reindexed by it, are in the original joint order.
    """
    index = {n: i for i, n in enumerate(names)}

    def cased(q: str, like: str) -> str:
        if like.isupper():
            return q.upper()
        return q.title() if like[:1].isupper() else q

    out = []
    for i, n in enumerate(names):
        mate = i
        for a, b in _SIDE_PREFIXES:
            for p, q in ((a, b), (b, a)):
                like = n[:len(p)]
                if like.lower() == p and (like.islower() or like.isupper() or like.istitle()):
                    other = cased(q, n[:len(p)]) + n[len(p):]
                    if other in index and other != n:
                        mate = index[other]
                        break
            if mate != i:
                break
        out.append(mate)
    return tuple(out)


def left_right_pairs(names: tuple[str, ...] | list[str]) -> tuple[tuple[int, int], ...]:
    """(left-or-first, mate) index pairs of the joints that have a mirror joint (``flip_permutation``), each once."""
    mate = flip_permutation(names)
    return tuple((i, m) for i, m in enumerate(mate) if i < m)


# Bones by joint name, for any skeleton of ``adafuse.io.keypoints.SKELETONS`` (OpenPose / Pose2Sim / BlazePose
# names) and OCCLUSION_PERSON; ``skeleton_bones`` keeps those whose two joints a skeleton has.
_BONE_NAMES: tuple[tuple[str, str], ...] = tuple(
    (OCCLUSION_PERSON[a], OCCLUSION_PERSON[b]) for a, b in OCCLUSION_PERSON_BONES
) + tuple((s + a, s + b) for s in "LR" for a, b in (
    ("Shoulder", "Elbow"), ("Elbow", "Wrist"), ("Hip", "Knee"), ("Knee", "Ankle"), ("Ankle", "Heel"),
    ("Ankle", "BigToe"), ("BigToe", "SmallToe"), ("Shoulder", "Hip"), ("Eye", "Ear"),
)) + (
    ("Neck", "LShoulder"), ("Neck", "RShoulder"), ("MidHip", "LHip"), ("MidHip", "RHip"), ("Neck", "MidHip"),
    ("Hip", "LHip"), ("Hip", "RHip"), ("Neck", "Hip"), ("Neck", "Nose"), ("Neck", "Head"), ("Nose", "LEye"),
    ("Nose", "REye"), ("nose", "left_eye"), ("nose", "right_eye"), ("left_eye", "left_ear"),
    ("right_eye", "right_ear"), ("LAnkle", "left_heel"), ("RAnkle", "right_heel"), ("left_heel", "left_foot_index"),
    ("right_heel", "right_foot_index"), ("LWrist", "left_index"), ("RWrist", "right_index"),
)


def skeleton_bones(names: tuple[str, ...] | list[str]) -> tuple[tuple[int, int], ...]:
    """Bones (index pairs) of a skeleton given its joint names: the known bones whose two joints it has.

    Args:
        names: (J,) joint names (OCCLUSION_PERSON, or OpenPose / Pose2Sim / BlazePose keypoint names).

    Returns:
        (a, b) index pairs into ``names``; for OCCLUSION_PERSON exactly ``OCCLUSION_PERSON_BONES``.
    """
    index = {n: i for i, n in enumerate(names)}
    return tuple((index[a], index[b]) for a, b in _BONE_NAMES if a in index and b in index)
