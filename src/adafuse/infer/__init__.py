"""3D poses from your own calibrated cameras (``adafuse infer``).

- ``run_inference(InferenceInputs(calib, out, keypoints=..., videos=..., images=...), InferConfig(...))``
  -> ``InferenceResult`` (``adafuse.infer.pipeline``);
- ``fetch_pose2sim_demo()`` / ``demo_paths()``: Pose2Sim's real 4-camera demo (``adafuse.models.demo_data``);
  ``demo_inputs(out, mode)``: the demo as inputs of a run (``adafuse.infer.sources``);
- ``butterworth`` / ``interpolate_gaps``: temporal post-processing (``adafuse.infer.filter``).

The submodules are imported lazily so that ``import adafuse.infer`` stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "run_inference": "adafuse.infer.pipeline", "InferenceInputs": "adafuse.infer.pipeline",
    "InferenceResult": "adafuse.infer.pipeline", "format_summary": "adafuse.infer.outputs",
    "fetch_pose2sim_demo": "adafuse.models.demo_data", "demo_paths": "adafuse.models.demo_data",
    "demo_inputs": "adafuse.infer.sources",
    "butterworth": "adafuse.infer.filter", "interpolate_gaps": "adafuse.infer.filter",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'adafuse.infer' has no attribute {name!r}")
