"""MediaPipe BlazePose (GHUM 3D landmark model) as a heatmap backbone for real footage, run with ``ai-edge-litert``.

The landmark model takes a person-centred 256 x 256 RGB crop in [0, 1] (``input_1`` [1, 256, 256, 3]) and gives,
among other outputs, ``Identity_3`` [1, 64, 64, 39]: heatmap logits of its 39 landmarks (33 BlazePose landmarks
and 6 auxiliary points). We crop by the person box (the same affine machinery as SimpleBaseline, no detector), take
``sigmoid(logits)`` and map the landmarks onto our joint set ``OCCLUSION_PERSON``:

=========  =================================  =========
ours       BlazePose                           kind
=========  =================================  =========
rhip       24 right_hip                        exact
rknee      26 right_knee                       exact
rankle     28 right_ankle                      exact
lhip       23 left_hip                         exact
lknee      25 left_knee                        exact
lankle     27 left_ankle                       exact
lshoulder  11 left_shoulder                    exact
lelbow     13 left_elbow                       exact
lwrist     15 left_wrist                       exact
rshoulder  12 right_shoulder                   exact
relbow     14 right_elbow                      exact
rwrist     16 right_wrist                      exact
root       mid-point of 23, 24 (hips)          derived
neck       mid-point of 11, 12 (shoulders)     derived (Human3.6M's "thorax")
belly      mid-point of root and neck          derived (Human3.6M's "spine")
=========  =================================  =========

"exact" means the channel is the model's own heatmap for a landmark of the same name; BlazePose's landmarks
follow its own annotation (e.g. its hips sit a little lower and wider than Human3.6M's hip joint centres), so the
names match but the anatomical definitions differ slightly. A derived joint's heatmap is a Gaussian (sigma
``derived_sigma`` cells) at the mean of the decoded (``decode(..., "taylor")``) positions of its parents, with the smaller of their peak values,
so fusion sees the same kind of heatmap for every joint. Left/right are the person's own, as in our data.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import Tensor

from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import MissingDependencyError, ShapeError
from adafuse.io.keypoints import SKELETONS
from adafuse.models.base import Backbone, HeatmapOutput
from adafuse.models.codec import decode, encode
from adafuse.models.crops import crop_boxes
from adafuse.models.store import model_file

INPUT_SIZE = (256, 256)
HEATMAP_SIZE = (64, 64)
NUM_LANDMARKS = 39
HEATMAP_OUTPUT = "Identity_3"

# BlazePose landmark index of each of our joints that it has directly; the others are derived below.
EXACT: dict[str, int] = {
    "rhip": 24, "rknee": 26, "rankle": 28, "lhip": 23, "lknee": 25, "lankle": 27,
    "lshoulder": 11, "lelbow": 13, "lwrist": 15, "rshoulder": 12, "relbow": 14, "rwrist": 16,
}
# ... and every one of its 33 landmarks under Pose2Sim's BLAZEPOSE names (the skeleton of ``adafuse infer`` on videos)
LANDMARKS: dict[str, int] = {name: i for i, name in enumerate(SKELETONS["BLAZEPOSE"])}
# derived joint -> the two joints (ours) whose mid-point it is, in dependency order.
DERIVED: dict[str, tuple[str, str]] = {"root": ("lhip", "rhip"), "neck": ("lshoulder", "rshoulder"), "belly": ("root", "neck")}
VARIANTS = {"lite": "blazepose-lite", "full": "blazepose-full", "heavy": "blazepose-heavy"}


def input_to_blazepose_heatmap(dtype=None) -> Tensor:
    """(3, 3) affine from 256 px input pixels (centres at integers) to BlazePose's 64 x 64 heatmap cells.

    BlazePose's heatmap cell ``i`` sits at input position ``4 i`` in MediaPipe's continuous coordinates (where pixel
    ``k`` spans ``[k, k+1]``), i.e. at pixel-centre coordinate ``4 i - 0.5``: ``x_hm = (x + 0.5) / 4``. Measured
    here: the median of (regressed landmark - 4 * heatmap peak) over 977 confident landmarks is (0.06, -0.45) px,
    where the SimpleBaseline convention (``input_to_heatmap``: cell centre at ``4 i + 1.5``) would give 2 px.
    """
    A = torch.eye(3, dtype=dtype or torch.get_default_dtype())
    A[0, 0] = A[1, 1] = HEATMAP_SIZE[0] / INPUT_SIZE[0]
    A[0, 2] = A[1, 2] = 0.5 * HEATMAP_SIZE[0] / INPUT_SIZE[0]
    return A


def _interpreter(path: Path, num_threads: int):
    try:
        from ai_edge_litert.interpreter import Interpreter
    except ImportError as exc:
        raise MissingDependencyError(
            "the pretrained backbone needs ai-edge-litert; run: pip install 'adafuse[pretrained]'"
        ) from exc
    return Interpreter(model_path=str(path), num_threads=num_threads)


def blazepose_to_joints(heatmaps: Tensor, joint_names: Sequence[str] = OCCLUSION_PERSON, derived_sigma: float = 1.5) -> Tensor:
    """Map BlazePose's 39 landmark heatmaps onto a joint set (see the module docstring for exact/derived).

    Args:
        heatmaps: (*, 39, h, w) BlazePose heatmaps (after the sigmoid).
        joint_names: our joint names, each in ``EXACT`` or ``DERIVED``.
        derived_sigma: Gaussian sigma (cells) of the derived joints' heatmaps.

    Returns:
        (*, J, h, w) heatmaps in the order of ``joint_names``.
    """
    if heatmaps.dim() < 3 or heatmaps.shape[-3] != NUM_LANDMARKS:
        raise ShapeError(f"heatmaps must have shape (*, {NUM_LANDMARKS}, h, w), got {tuple(heatmaps.shape)}")
    h, w = heatmaps.shape[-2:]
    out: dict[str, Tensor] = {n: heatmaps[..., i, :, :] for n, i in {**LANDMARKS, **EXACT}.items()}
    # decode the four exact parents at once, then the derived positions and one encode for all derived joints
    parents = ("lhip", "rhip", "lshoulder", "rshoulder")
    coords, peaks = decode(heatmaps[..., [EXACT[n] for n in parents], :, :], "taylor")  # (*, 4, 2), (*, 4)
    pos = {n: coords[..., k, :] for k, n in enumerate(parents)}
    peak = {n: peaks[..., k] for k, n in enumerate(parents)}
    for name, (a, b) in DERIVED.items():
        pos[name] = (pos[a] + pos[b]) / 2
        peak[name] = torch.minimum(peak[a], peak[b])
    names = tuple(DERIVED)
    g, _ = encode(torch.stack([pos[n] for n in names], -2), (w, h), derived_sigma)  # (*, 3, h, w)
    amp = torch.stack([peak[n] for n in names], -1)
    for k, name in enumerate(names):
        out[name] = g[..., k, :, :] * amp[..., k, None, None]
    missing = [n for n in joint_names if n not in out]
    if missing:
        raise ShapeError(f"joint_names has joints BlazePose cannot give: {missing}")
    return torch.stack([out[n] for n in joint_names], -3)


class BlazePose(Backbone):
    """The pretrained real-image backbone (MediaPipe BlazePose landmark model, 256 px crops, 64 x 64 heatmaps).

    Args:
        variant: ``"lite"``, ``"full"`` (default; in the mediapipe wheel) or ``"heavy"``.
        model_path: a .tflite file instead of the cached one.
        num_threads: interpreter threads.
        padding: box padding of the square crops.
        joint_names: output joint set (default ``OCCLUSION_PERSON``).
        derived_sigma: sigma of the derived joints' heatmaps (cells).
    """

    def __init__(self, variant: str = "full", model_path: str | Path | None = None, num_threads: int = 2,
                 padding: float = 1.25, joint_names: Sequence[str] = OCCLUSION_PERSON, derived_sigma: float = 1.5) -> None:
        if model_path is None:
            if variant not in VARIANTS:
                raise ShapeError(f"variant must be one of {sorted(VARIANTS)}, got {variant!r}")
            model_path = model_file(VARIANTS[variant], f"pose_landmark_{variant}.tflite")
        self.model_path = Path(model_path)
        self.interpreter = _interpreter(self.model_path, num_threads)
        self.interpreter.allocate_tensors()
        self._input = self.interpreter.get_input_details()[0]["index"]
        outs = {d["name"]: d["index"] for d in self.interpreter.get_output_details()}
        if HEATMAP_OUTPUT not in outs:
            raise ShapeError(f"{self.model_path}: no {HEATMAP_OUTPUT} output; is this a BlazePose landmark model?")
        self._heatmaps = outs[HEATMAP_OUTPUT]
        self.padding = padding
        self.joint_names = tuple(joint_names)
        self.derived_sigma = derived_sigma
        self.input_size = INPUT_SIZE
        self.heatmap_size = HEATMAP_SIZE

    def raw_heatmaps(self, crops: Tensor) -> Tensor:
        """(N, 3, 256, 256) float crops in [0, 1] -> (N, 39, 64, 64) BlazePose heatmaps (sigmoid of the logits)."""
        if crops.dim() != 4 or tuple(crops.shape[1:]) != (3, *INPUT_SIZE[::-1]):
            raise ShapeError(f"crops must have shape (N, 3, 256, 256), got {tuple(crops.shape)}")
        x = np.ascontiguousarray(crops.permute(0, 2, 3, 1).numpy(), dtype=np.float32)
        out = []
        for i in range(x.shape[0]):  # the .tflite graph has a fixed batch of 1
            self.interpreter.set_tensor(self._input, x[i : i + 1])
            self.interpreter.invoke()
            out.append(self.interpreter.get_tensor(self._heatmaps)[0].copy())
        logits = torch.from_numpy(np.stack(out)).permute(0, 3, 1, 2)
        return torch.sigmoid(logits)

    @torch.no_grad()
    def predict(self, images: Tensor, boxes: Tensor) -> HeatmapOutput:
        B, V = images.shape[:2]
        crops, A = crop_boxes(images, boxes, INPUT_SIZE, self.padding)
        raw = self.raw_heatmaps(crops.flatten(0, 1))
        hm = blazepose_to_joints(raw, self.joint_names, self.derived_sigma)
        affine = input_to_blazepose_heatmap(A.dtype) @ A
        return HeatmapOutput(hm.unflatten(0, (B, V)).float(), affine)
