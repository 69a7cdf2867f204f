"""Marker names and sets of Pose2Sim's OpenSim models, per input skeleton (data, with its provenance).

Provenance: Pose2Sim 0.8.4 (BSD-3-Clause, David Pagnon), read from the wheel (``pip download --no-deps
pose2sim==0.8.4``): ``Pose2Sim/skeletons.py`` gives each skeleton's tree; Pose2Sim's TRC holds the tree's nodes
that have a keypoint ``id``, in pre-order (``[n.name for _, _, n in RenderTree(model) if n.id is not None]``), so
``TRC_MARKERS`` lists (marker name, keypoint index) in that order. ``OPENSIM_MARKERS`` are the ``<Marker name=...>``
of ``Pose2Sim/OpenSim_Setup/Model_Pose2Sim_<Body25b|Body25|Halpe26|Coco18>.osim``, the markers its scaling and
inverse kinematics use. Pose2Sim 0.8.4 has no COCO-17 skeleton (its ``COCO`` is OpenPose's 18 keypoints, with a
Neck); for ``COCO_17`` adafuse writes the Coco18 model's markers with Neck the mean of the shoulders (marked
derived below), so that model's markers are all present.

A marker is ``(name, sources)``: one keypoint index, or several whose mean it is (NaN when any is missing).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from adafuse.errors import AdafuseError, ShapeError

__all__ = ["TRC_MARKERS", "OPENSIM_MARKERS", "marker_names", "marker_points", "missing_for_opensim"]

Marker = tuple[str, tuple[int, ...]]


def _m(*pairs: tuple[str, int | tuple[int, ...]]) -> tuple[Marker, ...]:
    return tuple((n, s if isinstance(s, tuple) else (s,)) for n, s in pairs)


TRC_MARKERS: dict[str, tuple[Marker, ...]] = {
    "BODY_25B": _m(
        ("RHip", 12), ("RKnee", 14), ("RAnkle", 16), ("RBigToe", 22), ("RSmallToe", 23), ("RHeel", 24),
        ("LHip", 11), ("LKnee", 13), ("LAnkle", 15), ("LBigToe", 19), ("LSmallToe", 20), ("LHeel", 21),
        ("Neck", 17), ("Head", 18), ("Nose", 0), ("RShoulder", 6), ("RElbow", 8), ("RWrist", 10),
        ("LShoulder", 5), ("LElbow", 7), ("LWrist", 9),
    ),
    "BODY_25": _m(
        ("CHip", 8), ("RHip", 9), ("RKnee", 10), ("RAnkle", 11), ("RBigToe", 22), ("RSmallToe", 23), ("RHeel", 24),
        ("LHip", 12), ("LKnee", 13), ("LAnkle", 14), ("LBigToe", 19), ("LSmallToe", 20), ("LHeel", 21),
        ("Neck", 1), ("Nose", 0), ("RShoulder", 2), ("RElbow", 3), ("RWrist", 4), ("LShoulder", 5), ("LElbow", 6),
        ("LWrist", 7),
    ),
    "HALPE_26": _m(
        ("Hip", 19), ("RHip", 12), ("RKnee", 14), ("RAnkle", 16), ("RBigToe", 21), ("RSmallToe", 23), ("RHeel", 25),
        ("LHip", 11), ("LKnee", 13), ("LAnkle", 15), ("LBigToe", 20), ("LSmallToe", 22), ("LHeel", 24),
        ("Neck", 18), ("Head", 17), ("Nose", 0), ("RShoulder", 6), ("RElbow", 8), ("RWrist", 10),
        ("LShoulder", 5), ("LElbow", 7), ("LWrist", 9),
    ),
    # COCO-17 keypoints in Pose2Sim's COCO (OpenPose-18) marker order; Neck derived (mean of the shoulders)
    "COCO_17": _m(
        ("RHip", 12), ("RKnee", 14), ("RAnkle", 16), ("LHip", 11), ("LKnee", 13), ("LAnkle", 15),
        ("Neck", (5, 6)), ("Nose", 0), ("RShoulder", 6), ("RElbow", 8), ("RWrist", 10), ("LShoulder", 5),
        ("LElbow", 7), ("LWrist", 9),
    ),
}

OPENSIM_MARKERS: dict[str, tuple[str, ...]] = {
    "BODY_25B": ("Nose", "Head", "Neck", "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist", "RWrist", "LHip",
                 "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle", "LBigToe", "LSmallToe", "LHeel", "RBigToe",
                 "RSmallToe", "RHeel"),
    "BODY_25": ("Nose", "Neck", "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist", "RWrist", "LHip", "RHip",
                "LKnee", "RKnee", "LAnkle", "RAnkle", "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe",
                "RHeel", "CHip"),
    "HALPE_26": ("Nose", "Head", "Neck", "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist", "RWrist", "Hip",
                 "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle", "LBigToe", "LSmallToe", "LHeel", "RBigToe",
                 "RSmallToe", "RHeel"),
    "COCO_17": ("Nose", "Neck", "LShoulder", "RShoulder", "LElbow", "RElbow", "LWrist", "RWrist", "LHip", "RHip",
                "LKnee", "RKnee", "LAnkle", "RAnkle"),  # Model_Pose2Sim_Coco18.osim
}


def _key(skeleton: str) -> str:
    key = skeleton.upper().replace("-", "_")
    key = "COCO_17" if key == "COCO" else key
    if key not in TRC_MARKERS:
        raise AdafuseError(f"no Pose2Sim/OpenSim marker set for skeleton {skeleton!r}; known: {sorted(TRC_MARKERS)}")
    return key


def marker_names(skeleton: str) -> list[str]:
    """The M marker names Pose2Sim writes for ``skeleton``, in its TRC order."""
    return [n for n, _ in TRC_MARKERS[_key(skeleton)]]


def marker_points(points: np.ndarray, skeleton: str) -> tuple[np.ndarray, list[str]]:
    """3D keypoints of an input skeleton as Pose2Sim's markers.

    Args:
        points: (..., K, 3) the skeleton's K keypoints (metres, NaN = missing), in the skeleton's own order.
        skeleton: BODY_25B, BODY_25, HALPE_26 or COCO_17.

    Returns:
        ((..., M, 3) markers in Pose2Sim's TRC order, their M names); a derived marker is the mean of its sources.
    """
    markers = TRC_MARKERS[_key(skeleton)]
    pts = np.asarray(points, dtype=np.float64)
    need = 1 + max(i for _, s in markers for i in s)
    if pts.ndim < 2 or pts.shape[-1] != 3 or pts.shape[-2] < need:
        raise ShapeError(f"points must have shape (..., K, 3) with K >= {need} for {skeleton}, got {pts.shape}")
    out = np.stack([pts[..., list(s), :].mean(-2) for _, s in markers], -2)
    return out, [n for n, _ in markers]


def missing_for_opensim(names: Sequence[str], skeleton: str) -> list[str]:
    """Markers the skeleton's Pose2Sim OpenSim model uses that ``names`` lacks (empty: the model can be scaled)."""
    have = set(names)
    return [n for n in OPENSIM_MARKERS[_key(skeleton)] if n not in have]
