"""Camera geometry, epipolar geometry and triangulation, as pure tensor functions.

Coordinate systems (written down once, used everywhere):

- **world**: metres, right-handed; the rig's frame.
- **camera**: OpenCV convention, x right, y down, z forward; ``x_cam = R @ X + t`` (R, t map world to camera).
- **image pixels**: the original image of a camera; (0, 0) is the centre of the top-left pixel; distortion is
  OpenCV's (k1, k2, p1, p2, k3), applied in normalised camera coordinates before ``K``.
- **crop / heatmap pixels**: an image pixel mapped by a 3x3 affine ``A`` (crop + rotation + resize). A cropped or
  heatmap camera is the same camera with ``K' = A @ K`` and a new image size (``Cameras.transform_image``), so no
  later code rebuilds projection matrices by hand.

Foreign conventions (Rodrigues vectors, Human3.6M's ``x_cam = R (X - T)`` with T the camera centre, Qualisys,
Pose2Sim/anipose TOML, EasyMocap YAML) are converted once, when loading (``adafuse.geometry.conversions`` and
``adafuse.io.calibration``).

Tensors are laid out ``(B, V, ...)`` for batch and views; ``Cameras`` fields carry any leading batch shape.
"""

from adafuse.geometry.camera import Cameras
from adafuse.geometry.epipolar import (
    epipolar_lines,
    epipoles,
    fundamental_matrices,
    pairwise_sampson_distance,
    sampson_distance,
)
from adafuse.geometry.triangulation import Triangulation, triangulate, triangulate_ransac

__all__ = [
    "Cameras",
    "Triangulation",
    "epipolar_lines",
    "epipoles",
    "fundamental_matrices",
    "pairwise_sampson_distance",
    "sampson_distance",
    "triangulate",
    "triangulate_ransac",
]
