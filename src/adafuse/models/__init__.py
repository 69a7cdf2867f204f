"""2D backbones behind one interface (``Backbone.predict(images, boxes) -> HeatmapOutput``), the heatmap codec
and the person crops.

- ``base``: ``Backbone``, ``HeatmapOutput`` (the contract fusion relies on).
- ``simplebaseline``: the paper's SimpleBaseline (ResNet-18..152 + deconvolutions), trained here.
- ``pretrained``: MediaPipe BlazePose through ai-edge-litert, for real footage.
- ``codec``: Gaussian targets and argmax / soft-argmax decoding.
- ``crops``: crops by person box as one affine, shared with the cameras.
- ``store``: the model cache and ``adafuse models fetch``.
"""

from adafuse.models.base import Backbone, HeatmapOutput

__all__ = ["Backbone", "HeatmapOutput"]
