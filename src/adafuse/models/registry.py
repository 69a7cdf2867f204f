"""The one backbone registry: ``load_backbone(name_or_file)`` -> a ``Backbone`` giving heatmaps of our joints.

=======================  ================================================================================
name or file             backbone
=======================  ================================================================================
``blazepose`` (default)  MediaPipe BlazePose full (``blazepose-lite`` / ``-full`` / ``-heavy``), cached by
                         ``adafuse models fetch``; the offline default for real footage
``simplebaseline``       the shipped SimpleBaseline checkpoint (trained here on synthetic renders)
``FILE.pt``              a checkpoint of ``adafuse models import`` (released PoseResNet) or of
                         ``adafuse train backbone``
``FILE.onnx`` etc.       an ONNX model (``adafuse.models.onnx``: ``.onnx``, a folder / ``.zip`` holding
                         ``end2end.onnx``, or a file name in rtmlib's cache)
=======================  ================================================================================

A backbone whose channels are another skeleton (COCO-17, HALPE-26, H36M-17, the official union joints) is wrapped
in ``JointMapped``: a joint the skeleton has by name is its channel; ``neck`` may also be a ``thorax`` channel;
``root`` = mid-point of the hips, ``neck`` = mid-point of the shoulders, ``belly`` = mid-point of root and neck
(the same rules as ``adafuse.io.keypoints`` for 2D keypoints and ``adafuse.models.pretrained`` for BlazePose).
A derived joint's heatmap is a Gaussian (``derived_sigma`` cells) at the mean of its parents' decoded positions,
with the smaller of their peaks, so fusion sees the same kind of heatmap for every joint.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import torch
from torch import Tensor

from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import AdafuseError, ShapeError
from adafuse.models.base import Backbone, HeatmapOutput
from adafuse.models.codec import decode, encode

NAMES = ("blazepose", "blazepose-lite", "blazepose-full", "blazepose-heavy", "simplebaseline")
DEFAULT = "blazepose"
ONNX_SUFFIXES = (".onnx", ".zip")
# joint -> alternative channel names that are the same joint (names compared lower-cased, so Pose2Sim's
# "LShoulder" is our "lshoulder"); HALPE's "Hip" and BODY_25's "MidHip" are the mid-hip root
ALIASES: dict[str, tuple[str, ...]] = {"neck": ("thorax",), "root": ("hip", "midhip"), "belly": ("spine",)}
# joint -> the two joints whose mid-point it is, when the skeleton lacks it (in dependency order)
DERIVED: dict[str, tuple[str, str]] = {"root": ("lhip", "rhip"), "neck": ("lshoulder", "rshoulder"),
                                       "belly": ("root", "neck")}


def _key(name: str) -> str:
    return name.lower()


def joint_plan(names: Sequence[str], joint_names: Sequence[str]) -> dict[str, Any]:
    """How to make each of ``joint_names`` from channels named ``names`` (names compared lower-cased):
    ``{joint: index}`` or ``{joint: (a, b)}`` (mid-point of two joints), keyed by lower-cased names, parents of
    mid-points included. Raises ``ShapeError`` naming a joint that cannot be made."""
    index = {_key(n): i for i, n in enumerate(names)}
    plan: dict[str, Any] = {}

    def make(joint: str) -> bool:
        if joint in plan:
            return True
        for alias in (joint, *ALIASES.get(joint, ())):
            if alias in index:
                plan[joint] = index[alias]
                return True
        if joint in DERIVED and all(make(p) for p in DERIVED[joint]):
            plan[joint] = DERIVED[joint]
            return True
        return False

    missing = [j for j in joint_names if not make(_key(j))]
    if missing:
        raise ShapeError(f"joints {missing} cannot be made from the backbone's keypoints {tuple(names)}")
    return plan


def map_heatmaps(heatmaps: Tensor, names: Sequence[str], joint_names: Sequence[str] = OCCLUSION_PERSON,
                 derived_sigma: float = 1.5) -> Tensor:
    """Heatmaps of one skeleton -> heatmaps of ``joint_names`` (module docstring for the rules).

    Args:
        heatmaps: (*, K, h, w) heatmaps of channels ``names``.
        names: (K,) channel names (ours, ``lhip``, or Pose2Sim's, ``LHip``).
        joint_names: (J,) wanted joints.
        derived_sigma: Gaussian sigma (cells) of derived joints.

    Returns:
        (*, J, h, w).
    """
    if heatmaps.dim() < 3 or heatmaps.shape[-3] != len(names):
        raise ShapeError(f"heatmaps must have shape (*, {len(names)}, h, w), got {tuple(heatmaps.shape)}")
    plan = joint_plan(names, joint_names)
    h, w = heatmaps.shape[-2:]
    out: dict[str, Tensor] = {j: heatmaps[..., i, :, :] for j, i in plan.items() if isinstance(i, int)}
    derived = [j for j in plan if not isinstance(plan[j], int)]  # dependency order (parents made first)
    if derived:
        exact = [j for j in plan if isinstance(plan[j], int)]
        coords, peaks = decode(torch.stack([out[j] for j in exact], -3), "taylor")  # (*, E, 2), (*, E)
        pos = {j: coords[..., k, :] for k, j in enumerate(exact)}
        peak = {j: peaks[..., k] for k, j in enumerate(exact)}
        for j in derived:
            a, b = plan[j]
            pos[j] = (pos[a] + pos[b]) / 2
            peak[j] = torch.minimum(peak[a], peak[b])
        g, _ = encode(torch.stack([pos[j] for j in derived], -2), (w, h), derived_sigma)  # (*, D, h, w)
        for k, j in enumerate(derived):
            out[j] = g[..., k, :, :].to(heatmaps.dtype) * peak[j][..., None, None].to(heatmaps.dtype)
    return torch.stack([out[_key(j)] for j in joint_names], -3)


class JointMapped(Backbone):
    """A backbone whose channels are another skeleton, seen as heatmaps of ``joint_names`` (``map_heatmaps``)."""

    def __init__(self, inner: Backbone, joint_names: Sequence[str] = OCCLUSION_PERSON, derived_sigma: float = 1.5):
        joint_plan(inner.joint_names, joint_names)  # fail now, not at the first frame
        self.inner = inner
        self.joint_names = tuple(joint_names)
        self.derived_sigma = derived_sigma

    def predict(self, images: Tensor, boxes: Tensor) -> HeatmapOutput:
        out = self.inner.predict(images, boxes)
        hm = map_heatmaps(out.heatmaps, self.inner.joint_names, self.joint_names, self.derived_sigma)
        return HeatmapOutput(hm, out.affine)


def _is_onnx(path: Path) -> bool:
    if path.suffix in ONNX_SUFFIXES or (path.is_dir() and any(path.rglob("*.onnx"))):
        return True
    if not path.exists() and len(path.parts) == 1:  # a bare name: maybe a file in rtmlib's cache
        from adafuse.models.onnx import rtmlib_cache

        stem = path.name[:-5] if path.name.endswith(".onnx") else path.name
        return (rtmlib_cache() / f"{stem}.onnx").exists()
    return False


def load_backbone(name_or_file: str | Path = DEFAULT, joint_names: Sequence[str] | None = OCCLUSION_PERSON,
                  num_threads: int = 1, **options: Any) -> Backbone:
    """The backbone named (``NAMES``) or stored in a file, giving heatmaps of ``joint_names``.

    Args:
        name_or_file: ``blazepose`` (default), ``blazepose-lite|full|heavy``, ``simplebaseline``, a ``.pt``
            checkpoint (``adafuse models import`` or ``adafuse train backbone``), or an ONNX model.
        joint_names: the joints the caller works with (default ``OCCLUSION_PERSON``); ``None``: the model's own
            skeleton, unmapped (BlazePose: its 33 landmarks, ``BLAZEPOSE``).
        num_threads: interpreter / onnxruntime threads (BlazePose, ONNX).
        options: passed to the backbone's constructor (e.g. ``skeleton=``, ``channels=`` for ONNX,
            ``flip_test=`` for SimpleBaseline).

    Returns:
        a ``Backbone`` whose ``joint_names == tuple(joint_names)`` (or the model's own when ``None``).
    """
    name = str(name_or_file)
    joint_names = None if joint_names is None else tuple(joint_names)
    if options.get("flip_test") and not (name == "simplebaseline" or Path(name).suffix in (".pt", ".pth", ".tar")):
        raise AdafuseError(f"the test-time flip is a SimpleBaseline option; backbone {name!r} has none")
    if name.startswith("blazepose"):
        if name not in NAMES:
            raise AdafuseError(f"unknown backbone {name!r}; known names: {', '.join(NAMES)}, or a .pt / .onnx file")
        from adafuse.models.pretrained import BlazePose

        variant = "full" if name == "blazepose" else name.split("-", 1)[1]
        from adafuse.io.keypoints import skeleton_names

        own = skeleton_names("BLAZEPOSE")  # its 33 landmarks, named as Pose2Sim names them
        return BlazePose(variant, num_threads=max(num_threads, 1), joint_names=joint_names or own, **options)
    if name == "simplebaseline":
        from adafuse.models.simplebaseline import SimpleBaseline

        return _mapped(SimpleBaseline.shipped(**options), joint_names)
    path = Path(name).expanduser()
    if _is_onnx(path):
        from adafuse.models.onnx import ONNXBackbone

        return _mapped(ONNXBackbone(path, num_threads=num_threads, **options), joint_names)
    if path.suffix in (".pt", ".pth", ".tar") or path.is_file():
        return _mapped(_checkpoint_backbone(path, **options), joint_names)
    raise AdafuseError(f"unknown backbone {name!r}: not one of {', '.join(NAMES)} and no such file")


def _checkpoint_backbone(path: Path, **options: Any) -> Backbone:
    from adafuse.models.convert import CHECKPOINT_KIND, ImportedSimpleBaseline
    from adafuse.models.simplebaseline import SimpleBaseline
    from adafuse.io.checkpoint import load

    if not path.is_file():
        raise AdafuseError(f"backbone checkpoint not found: {path}")
    try:
        ckpt = load(path)
    except Exception as exc:  # torch raises several types for a foreign file
        raise AdafuseError(f"{path}: not an adafuse backbone checkpoint ({type(exc).__name__})") from exc
    if not isinstance(ckpt, dict) or "config" not in ckpt or "model" not in ckpt:
        raise AdafuseError(f"{path}: not an adafuse backbone checkpoint; a released one must be converted first: "
                           f"adafuse models import {path} --kind adafuse-official|simplebaseline --out OUT.pt")
    if ckpt.get("kind") == CHECKPOINT_KIND:
        return ImportedSimpleBaseline.from_file(path, **options)
    return SimpleBaseline.from_checkpoint(path, **options)


def _mapped(backbone: Backbone, joint_names: tuple[str, ...] | None) -> Backbone:
    if joint_names is None or tuple(backbone.joint_names) == joint_names:
        return backbone
    return JointMapped(backbone, joint_names)
