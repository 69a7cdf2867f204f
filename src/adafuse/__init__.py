"""adafuse: occlusion-robust multi-view 3D human pose estimation (AdaFuse, IJCV 2020).

Subpackages, in pipeline order:

- ``adafuse.geometry``: cameras, epipolar geometry, triangulation (pure tensor functions).
- ``adafuse.io``: calibration files, 2D keypoint files, 3D exports.
- ``adafuse.data``: the synthetic Occlusion-Person-style generator and the dataset loader.
- ``adafuse.models``: 2D backbones (SimpleBaseline, pretrained BlazePose) and the heatmap codec.
- ``adafuse.fusion``: epipolar line-max, NoFuse/HeuristicFuse/ScoreFuse/AdaFuse, soft-argmax, weight network.
- ``adafuse.train``: training loops for the backbone and the fusion weight network.
- ``adafuse.eval``: metrics and the paper's experiments.
- ``adafuse.infer``: the real-rig pipeline (videos, images or 2D keypoints in; 3D out).
- ``adafuse.bench``: benchmarks behind ``adafuse bench NAME --json``.
- ``adafuse.config``: every config default, as frozen dataclasses.
"""

import os as _os

# OpenMP's busy-waiting makes torch's multi-threaded CPU kernels collapse on a loaded machine (measured: one DLT call
# 0.25 s idle, 5-41 s at load 10 on 2 cores). Passive waiting must be set before torch is imported; users can override.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
