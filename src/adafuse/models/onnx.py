"""2D pose models exported to ONNX (RTMPose / RTMW through rtmlib, SimpleBaseline / HRNet / ViTPose exports) as a
``Backbone``, run with ``onnxruntime`` (the optional extra ``adafuse[onnx]``).

Two output kinds, told apart by the graph's outputs:

- heatmap models: one output (N, K, h, w). Cell convention ``heatmap``: ``"msra"`` (mmpose's MSRAHeatmap and the
  official SimpleBaseline: cell ``i`` at input pixel ``i * W / w``; the default), ``"udp"`` (mmpose's UDPHeatmap,
  e.g. ViTPose: ``x_hm = x_in (w - 1) / (W - 1)``; the default when the file name says ``vitpose`` or ``udp``, as
  rtmlib decodes ViTPose) or ``"adafuse"`` (our ``input_to_heatmap``, for our own exports).
- SimCC models (RTMPose, RTMW): two outputs (N, K, W * r) and (N, K, H * r), split ratio ``r`` = 2.0, bin ``b`` at
  input pixel ``b / r``. Each 1D distribution is clamped at 0 and averaged over bins of ``simcc_stride`` input
  pixels (``f = simcc_stride * r`` bins; 4 px by default, the resolution of a SimpleBaseline heatmap, so that fusion
  stays fast), and the heatmap is their outer product ``H[y, x] = p_y[y] * p_x[x]``. Pooled cell ``c`` is the mean of
  bins ``f c .. f c + f - 1``, centred on bin ``f c + (f - 1) / 2``: ``x_hm = (r x_in - (f - 1) / 2) / f``.

The input size is read from the model's input (N, 3, H, W) (or, when those dims are symbolic, from an ``HxW`` in
the file name, as rtmlib's files are named); the crop is the person box grown to the input's aspect ratio and
padded by 1.25, as rtmlib and mmpose do. Pixels are scaled to 0..255, put in ``channels`` order and normalised
by ``mean`` / ``std`` (default ImageNet's, in RGB: mmpose trains RTMPose with ``bgr_to_rgb=True``; rtmlib itself
feeds OpenCV's BGR frames unconverted, ``channels="bgr"`` reproduces that). A model exported by
``export_onnx`` carries its own settings in its metadata (``adafuse.*`` keys, including its ``joint_names``);
``export_backbone`` writes one of a SimpleBaseline (the shipped one, or an imported / trained checkpoint).

The skeleton comes from ``skeleton`` or the keypoint count: 17 -> COCO-17 (H36M-17 when the file name says
``h36m``), 26 -> HALPE-26, 133 -> COCO-WholeBody, of which the body part (the 17 COCO keypoints and 6 foot
keypoints) is kept. ``joint_names`` are named as ``adafuse.io.keypoints`` names that skeleton's keypoints (H36M-17:
our joint names); ``adafuse.models.registry`` maps them onto the joints the pipeline uses.

Model files are never downloaded: pass an ``.onnx`` file, a folder or ``.zip`` holding an mmdeploy
``end2end.onnx``, or a file name (with or without ``.onnx``) in rtmlib's cache (``$TORCH_HOME/hub/checkpoints`` or
``~/.cache/rtmlib/hub/checkpoints``), e.g. ``rtmpose-m_simcc-body7_pt-body7-halpe26_700e-256x192-4d3e73dd_20230605``.
"""

from __future__ import annotations

import json
import os
import re
import warnings
import zipfile
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from adafuse.errors import AdafuseError, MissingDependencyError, ShapeError
from adafuse.io.keypoints import SKELETONS as KEYPOINT_SKELETONS
from adafuse.models.base import Backbone, HeatmapOutput
from adafuse.models.crops import crop_boxes, input_to_heatmap

# COCO-WholeBody's feet (keypoints 17..22), named as Pose2Sim names them
FOOT_JOINTS = ("LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel")
SKELETONS: dict[str, tuple[str, ...]] = {
    # COCO-17 and HALPE-26 (AlphaPose, rtmlib's body7-halpe26 models) as adafuse.io.keypoints names them
    "COCO_17": KEYPOINT_SKELETONS["COCO_17"],
    "HALPE_26": KEYPOINT_SKELETONS["HALPE_26"],
    # Human3.6M's 17 (mmpose h36m order) in our naming: its thorax is our neck, its spine our belly
    "H36M_17": ("root", "rhip", "rknee", "rankle", "lhip", "lknee", "lankle", "belly", "neck", "nose", "head",
                "lshoulder", "lelbow", "lwrist", "rshoulder", "relbow", "rwrist"),
    # COCO-WholeBody's 133: only the body part (17 body + 6 feet) is kept
    "WHOLEBODY_133": KEYPOINT_SKELETONS["COCO_17"] + FOOT_JOINTS,
}
SKELETON_SIZES = {"COCO_17": 17, "HALPE_26": 26, "H36M_17": 17, "WHOLEBODY_133": 133}
IMAGENET_MEAN_255 = (123.675, 116.28, 103.53)
IMAGENET_STD_255 = (58.395, 57.12, 57.375)
HEATMAP_CONVENTIONS = ("msra", "udp", "adafuse")
SIMCC_SPLIT = 2.0
INSTALL_HINT = 'pip install "adafuse[onnx]"'


def rtmlib_cache() -> Path:
    """rtmlib's model folder (``$TORCH_HOME/hub/checkpoints``, default ``$XDG_CACHE_HOME/rtmlib`` = ~/.cache/rtmlib)."""
    home = os.environ.get("TORCH_HOME") or os.path.join(os.environ.get("XDG_CACHE_HOME", "~/.cache"), "rtmlib")
    return Path(os.path.expanduser(home)) / "hub" / "checkpoints"


def resolve_model(model: str | Path) -> tuple[bytes | str, str]:
    """The model to open (a path, or the bytes of ``end2end.onnx`` inside a zip) and its name (for hints).

    Accepts an ``.onnx`` file, a folder or ``.zip`` holding ``end2end.onnx`` (mmdeploy's SDK layout), or a name
    in rtmlib's cache. Raises ``AdafuseError`` naming the places looked in.
    """
    p = Path(model).expanduser()
    tried = [p]
    if not p.exists() and len(p.parts) == 1:
        stem = p.name[:-5] if p.name.endswith(".onnx") else p.name
        for cand in (rtmlib_cache() / f"{stem}.onnx", rtmlib_cache() / stem):
            tried.append(cand)
            if cand.exists():
                p = cand
                break
    if p.is_dir():
        found = sorted(p.rglob("end2end.onnx")) or sorted(p.rglob("*.onnx"))
        if not found:
            raise AdafuseError(f"{p}: no .onnx file in this folder")
        return str(found[0]), p.name
    if p.is_file() and p.suffix == ".zip":
        with zipfile.ZipFile(p) as zf:
            names = [n for n in zf.namelist() if n.endswith("end2end.onnx")] or \
                    [n for n in zf.namelist() if n.endswith(".onnx")]
            if not names:
                raise AdafuseError(f"{p}: no .onnx file in this zip")
            return zf.read(names[0]), p.stem
    if p.is_file():
        return str(p), p.name
    raise AdafuseError(f"ONNX model {model!r} not found (looked at {', '.join(str(t) for t in tried)}); models are "
                       "never downloaded by adafuse: pass the .onnx file you have")


def open_session(model: bytes | str, num_threads: int):
    """An onnxruntime CPU session (no spinning threads); one-line errors for a missing runtime or a bad file."""
    try:
        import onnxruntime as ort
    except ImportError as exc:
        raise MissingDependencyError(f"ONNX models need onnxruntime; run: {INSTALL_HINT}") from exc
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = max(int(num_threads), 1)
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    # no busy-waiting threads: on a shared CPU they cost more than they save (as OMP_WAIT_POLICY=PASSIVE for torch)
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    try:
        return ort.InferenceSession(model, sess_options=opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own Fail / InvalidGraph / ... types
        raise AdafuseError(f"onnxruntime cannot load the model: {str(exc).splitlines()[0][:200]}") from exc


def skeleton_for(num_keypoints: int, skeleton: str | None = None, name: str = "") -> str:
    """The skeleton of a model with ``num_keypoints`` outputs (``skeleton`` wins; 17 is COCO unless the file name
    says h36m)."""
    if skeleton is not None:
        key = skeleton.upper().replace("-", "_")
        key = {"COCO": "COCO_17", "HALPE": "HALPE_26", "H36M": "H36M_17", "WHOLEBODY": "WHOLEBODY_133",
               "COCO_WHOLEBODY": "WHOLEBODY_133"}.get(key, key)
        if key not in SKELETONS:
            raise AdafuseError(f"skeleton {skeleton!r} is not known; use one of {sorted(SKELETONS)}")
        if SKELETON_SIZES[key] != num_keypoints:
            raise AdafuseError(f"skeleton {key} has {SKELETON_SIZES[key]} keypoints, the model gives {num_keypoints}")
        return key
    if num_keypoints == 17:
        return "H36M_17" if "h36m" in name.lower() else "COCO_17"
    by_size = {26: "HALPE_26", 133: "WHOLEBODY_133"}
    if num_keypoints not in by_size:
        raise AdafuseError(f"a model with {num_keypoints} keypoints: pass skeleton= one of {sorted(SKELETONS)} "
                           "(none has this count)")
    return by_size[num_keypoints]


def simcc_to_heatmaps(simcc_x: Tensor, simcc_y: Tensor, split: float = SIMCC_SPLIT, stride: float = 4.0
                      ) -> tuple[Tensor, Tensor]:
    """SimCC x and y distributions -> 2D heatmaps (their outer product after pooling) and the input -> heatmap affine.

    Args:
        simcc_x: (N, K, Lx) x distributions, bin ``b`` at input pixel ``b / split``.
        simcc_y: (N, K, Ly) y distributions.
        split: SimCC split ratio (bins per input pixel).
        stride: input pixels per heatmap cell; ``stride * split`` must be a whole number of bins.

    Returns:
        heatmaps (N, K, ceil(Ly / f), ceil(Lx / f)) with ``f = stride * split``, and (3, 3) affine input pixels ->
        heatmap cells ``x_hm = (split x_in - (f - 1) / 2) / f``.
    """
    if simcc_x.dim() != 3 or simcc_y.dim() != 3 or simcc_x.shape[:2] != simcc_y.shape[:2]:
        raise ShapeError(f"simcc_x, simcc_y must be (N, K, Lx), (N, K, Ly), got {tuple(simcc_x.shape)}, "
                         f"{tuple(simcc_y.shape)}")
    f = stride * split
    if abs(f - round(f)) > 1e-6 or round(f) < 1:
        raise ShapeError(f"stride * split must be a whole number of bins, got {stride} * {split}")
    f = int(round(f))

    def pool(p: Tensor) -> Tensor:  # mean over f bins (zeros past the end), negatives clamped: a density
        p = p.clamp_min(0)
        pad = (-p.shape[-1]) % f
        return F.avg_pool1d(F.pad(p, (0, pad)), f, f) if f > 1 else p

    px, py = pool(simcc_x.float()), pool(simcc_y.float())
    hm = py.unsqueeze(-1) * px.unsqueeze(-2)
    A = torch.eye(3)
    A[0, 0] = A[1, 1] = split / f
    A[0, 2] = A[1, 2] = -(f - 1) / 2 / f
    return hm, A


def heatmap_affine(convention: str, in_size: Sequence[int], hm_size: Sequence[int]) -> Tensor:
    """(3, 3) input pixels -> heatmap cells for a heatmap model's cell convention (module docstring)."""
    (W, H), (w, h) = in_size, hm_size
    A = torch.eye(3)
    if convention == "msra":
        A[0, 0], A[1, 1] = w / W, h / H
    elif convention == "udp":
        A[0, 0], A[1, 1] = (w - 1) / max(W - 1, 1), (h - 1) / max(H - 1, 1)
    elif convention == "adafuse":
        A = input_to_heatmap((W, H), (w, h))
    else:
        raise AdafuseError(f"heatmap convention must be one of {HEATMAP_CONVENTIONS}, got {convention!r}")
    return A


class ONNXBackbone(Backbone):
    """A top-down 2D pose model in ONNX (heatmap or SimCC outputs) behind the ``Backbone`` contract.

    Args:
        model: ``.onnx`` file, folder / ``.zip`` with ``end2end.onnx``, or a name in rtmlib's cache.
        skeleton: COCO_17, HALPE_26, H36M_17 or WHOLEBODY_133; default from the keypoint count (and file name).
        mean, std: per-channel normalisation on 0..255 pixels in ``channels`` order (default ImageNet's).
        channels: ``"rgb"`` (default) or ``"bgr"``.
        heatmap: heatmap models' cell convention, ``"msra"`` (default), ``"udp"`` or ``"adafuse"``.
        simcc_stride: input pixels per heatmap cell for SimCC models (4).
        padding: box padding of the crops (default 1.25, as rtmlib and mmpose).
        num_threads: onnxruntime intra-op threads.
        batch_size: crops per run when the model's batch dim is free (a fixed batch runs one crop at a time).
    """

    def __init__(self, model: str | Path, skeleton: str | None = None, mean: Sequence[float] | None = None,
                 std: Sequence[float] | None = None, channels: str | None = None, heatmap: str | None = None,
                 simcc_stride: float = 4.0, padding: float | None = None, num_threads: int = 1,
                 batch_size: int = 8) -> None:
        src, self.name = resolve_model(model)
        self.session = open_session(src, num_threads)
        meta = self.session.get_modelmeta().custom_metadata_map or {}

        def setting(value, key, default):
            if value is not None:
                return value
            return json.loads(meta[f"adafuse.{key}"]) if f"adafuse.{key}" in meta else default

        inputs = self.session.get_inputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4:
            raise ShapeError(f"{self.name}: expected one input (N, 3, H, W), got "
                             f"{[(i.name, i.shape) for i in inputs]}")
        self._input = inputs[0].name
        n, c, H, W = inputs[0].shape
        if c not in (3, None) and not isinstance(c, str):
            raise ShapeError(f"{self.name}: the input has {c} channels, expected 3")
        if not (isinstance(H, int) and isinstance(W, int)):
            m = re.search(r"(?<!\d)(\d{2,4})x(\d{2,4})(?!\d)", self.name)
            if not m:
                raise ShapeError(f"{self.name}: the input size is symbolic ({H} x {W}) and the file name has no HxW")
            H, W = int(m.group(1)), int(m.group(2))
        self.input_size = (int(W), int(H))
        self.fixed_batch = n if isinstance(n, int) else None
        self.batch_size = int(self.fixed_batch or batch_size)
        outs = self.session.get_outputs()
        self._outputs = [o.name for o in outs]
        if len(outs) == 1 and len(outs[0].shape) == 4:
            self.kind = "heatmap"
            K = outs[0].shape[1]
        elif len(outs) >= 2 and all(len(o.shape) == 3 for o in outs[:2]):
            self.kind = "simcc"
            named = {o.name: o for o in outs}
            if "simcc_x" in named and "simcc_y" in named:
                self._outputs = ["simcc_x", "simcc_y"]
            else:
                self._outputs = [outs[0].name, outs[1].name]
            K = named[self._outputs[0]].shape[1]
        else:
            raise ShapeError(f"{self.name}: outputs {[(o.name, o.shape) for o in outs]} are neither one heatmap "
                             "(N, K, h, w) nor SimCC x/y (N, K, L)")
        if not isinstance(K, int):  # a symbolic keypoint count: one run on a blank crop tells it
            probe = np.zeros((self.fixed_batch or 1, 3, self.input_size[1], self.input_size[0]), np.float32)
            K = self.session.run(self._outputs[:1], {self._input: probe})[0].shape[1]
        self.num_keypoints = int(K)
        names = None if skeleton is not None else setting(None, "joint_names", None)
        if names is not None:  # our own exports name their channels
            if len(names) != self.num_keypoints:
                raise ShapeError(f"{self.name}: {len(names)} joint names in its metadata for {self.num_keypoints} "
                                 "keypoints")
            self.skeleton, self.joint_names = str(setting(None, "skeleton", "custom")), tuple(names)
        else:
            self.skeleton = skeleton_for(self.num_keypoints, setting(skeleton, "skeleton", None), self.name)
            self.joint_names = SKELETONS[self.skeleton]
        self.mean = np.asarray(setting(mean, "mean", IMAGENET_MEAN_255), np.float32).reshape(1, 3, 1, 1)
        self.std = np.asarray(setting(std, "std", IMAGENET_STD_255), np.float32).reshape(1, 3, 1, 1)
        self.channels = setting(channels, "channels", "rgb")
        if self.channels not in ("rgb", "bgr"):
            raise AdafuseError(f"channels must be 'rgb' or 'bgr', got {self.channels!r}")
        udp = any(w in self.name.lower() for w in ("vitpose", "udp"))
        self.heatmap = setting(heatmap, "heatmap", "udp" if udp else "msra")
        if self.heatmap not in HEATMAP_CONVENTIONS:
            raise AdafuseError(f"heatmap convention must be one of {HEATMAP_CONVENTIONS}, got {self.heatmap!r}")
        self.simcc_stride = float(simcc_stride)
        self.padding = float(setting(padding, "padding", 1.25))

    def _run(self, x: np.ndarray) -> list[np.ndarray]:
        step = self.batch_size
        parts = [self.session.run(self._outputs, {self._input: x[i: i + step]}) for i in range(0, len(x), step)]
        return [np.concatenate([p[k] for p in parts]) for k in range(len(self._outputs))]

    def raw(self, crops: Tensor) -> tuple[Tensor, Tensor]:
        """(N, 3, H, W) RGB crops in [0, 1] -> (N, K', h, w) heatmaps of the kept keypoints and the (3, 3) affine
        input pixels -> heatmap cells."""
        x = crops.numpy().astype(np.float32) * 255.0
        if self.channels == "bgr":
            x = x[:, ::-1]
        x = np.ascontiguousarray((x - self.mean) / self.std, dtype=np.float32)
        outs = [torch.from_numpy(o) for o in self._run(x)]
        if self.kind == "simcc":
            W, H = self.input_size
            split = outs[0].shape[-1] / W
            if abs(outs[1].shape[-1] / H - split) > 1e-6:
                raise ShapeError(f"{self.name}: SimCC lengths {outs[0].shape[-1]}, {outs[1].shape[-1]} do not share "
                                 f"one split ratio for an input of {W} x {H}")
            hm, A = simcc_to_heatmaps(outs[0], outs[1], split, self.simcc_stride)
        else:
            hm = outs[0].float()
            A = heatmap_affine(self.heatmap, self.input_size, (hm.shape[-1], hm.shape[-2]))
        return hm[:, : len(self.joint_names)], A

    @torch.no_grad()
    def predict(self, images: Tensor, boxes: Tensor) -> HeatmapOutput:
        B, V = images.shape[:2]
        crops, A = crop_boxes(images, boxes, self.input_size, self.padding)
        hm, A_hm = self.raw(crops.flatten(0, 1))
        return HeatmapOutput(hm.unflatten(0, (B, V)), A_hm.to(A.dtype) @ A)


def export_onnx(module: torch.nn.Module, path: str | Path, input_size: Sequence[int], output_names: Sequence[str],
                metadata: dict | None = None, dynamic_batch: bool = True, dynamic_size: bool = False) -> Path:
    """Export a torch pose network to ONNX (legacy TorchScript exporter: no onnxscript needed), with adafuse
    settings (``skeleton``, ``joint_names``, ``mean``, ``std``, ``channels``, ``heatmap``, ``padding``) in its
    metadata.

    Args:
        module: (N, 3, H, W) -> heatmaps (N, K, h, w) or SimCC (x, y).
        path: the ``.onnx`` file to write.
        input_size: (width, height).
        output_names: ``["heatmaps"]`` or ``["simcc_x", "simcc_y"]``.
        metadata: values stored JSON-encoded under ``adafuse.<key>``.
        dynamic_batch: a free batch dim (else fixed 1, as some exports have).
        dynamic_size: symbolic input height and width (as mmdeploy's dynamic exports; the size then comes from an
            ``HxW`` in the file name).
    """
    try:
        import onnx
    except ImportError as exc:
        raise MissingDependencyError(f"exporting needs the onnx package; run: {INSTALL_HINT}") from exc
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    W, H = int(input_size[0]), int(input_size[1])
    axes: dict[str, dict[int, str]] = {n: {0: "batch"} for n in ["input", *output_names]} if dynamic_batch else {}
    if dynamic_size:
        axes.setdefault("input", {}).update({2: "height", 3: "width"})
    tmp = path.with_name(f".{path.name}.tmp")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation notice
        torch.onnx.export(module.eval(), (torch.zeros(1, 3, H, W),), str(tmp), input_names=["input"],
                          output_names=list(output_names), dynamic_axes=axes or None, dynamo=False, opset_version=17)
    proto = onnx.load(str(tmp))
    for key, value in (metadata or {}).items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = f"adafuse.{key}", json.dumps(value)
    onnx.save(proto, str(tmp))
    os.replace(tmp, path)  # atomic: a reader never sees a half-written model
    return path


def export_backbone(backbone, path: str | Path) -> Path:
    """Export a ``SimpleBaseline`` (shipped, trained or imported: ``load_backbone(..., joint_names=None)``) to an
    ONNX file that ``ONNXBackbone`` runs as the torch backbone does: same crops, joints and heatmap affine.

    Args:
        backbone: ``adafuse.models.simplebaseline.SimpleBaseline`` (or ``ImportedSimpleBaseline``).
        path: the ``.onnx`` file to write.
    """
    from adafuse.models.convert import ImportedSimpleBaseline
    from adafuse.models.simplebaseline import SimpleBaseline

    if not isinstance(backbone, SimpleBaseline):
        raise AdafuseError(f"only SimpleBaseline backbones are exported, got {type(backbone).__name__}")
    meta = {"joint_names": list(backbone.joint_names), "mean": [0.0, 0.0, 0.0], "std": [255.0, 255.0, 255.0],
            "channels": "rgb", "padding": float(backbone.padding),
            "heatmap": "msra" if isinstance(backbone, ImportedSimpleBaseline) else "adafuse"}
    return export_onnx(backbone.net.eval(), path, backbone.input_size, ["heatmaps"], meta)


def tag_onnx(src: str | Path, out: str | Path, settings: dict) -> Path:
    """Copy an ONNX model with adafuse settings in its metadata (``skeleton``, ``heatmap``, ``channels``, ``mean``,
    ``std``, ``padding``), so that ``--backbone OUT.onnx`` needs no options; checked by loading the copy."""
    try:
        import onnx
    except ImportError as exc:
        raise MissingDependencyError(f"tagging needs the onnx package; run: {INSTALL_HINT}") from exc
    model, _ = resolve_model(src)
    proto = onnx.load_from_string(model) if isinstance(model, bytes) else onnx.load(model)
    keep = [p for p in proto.metadata_props if not p.key.startswith("adafuse.") or p.key[8:] not in settings]
    del proto.metadata_props[:]
    proto.metadata_props.extend(keep)
    for key, value in settings.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = f"adafuse.{key}", json.dumps(value)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    onnx.save(proto, str(tmp))
    try:
        ONNXBackbone(tmp)  # a bad setting (a skeleton of another size, ...) fails here, not at the first frame
    except Exception:
        tmp.unlink()
        raise
    os.replace(tmp, out)
    return out
