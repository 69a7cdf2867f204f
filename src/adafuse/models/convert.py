"""Import released PoseResNet checkpoints (the official AdaFuse ones, Microsoft's SimpleBaseline COCO/MPII ones, and
mmpose's ``TopDown`` ResNet ones) into our ``PoseResNet`` (``adafuse.models.simplebaseline``).

Layouts (learnt from the official model definitions, ``pose_resnet.py`` of microsoft/human-pose-estimation.pytorch
and of zhezh/adafuse-3d-human-pose; no code taken from them):

==================================================  ==========================================  ==================
official key                                        ours                                        shape
==================================================  ==========================================  ==================
``conv1.weight``                                    ``backbone.stem.0.weight``                  (64, 3, 7, 7)
``bn1.{weight,bias,running_mean,running_var}``      ``backbone.stem.1.*``                       (64,)
``layer{s}.{b}.conv{k}.weight``                     ``backbone.stages.{s-1}.{b}.conv{k}.weight``
``layer{s}.{b}.bn{k}.*``                            ``backbone.stages.{s-1}.{b}.bn{k}.*``
``layer{s}.{b}.downsample.{0,1}.*``                 ``backbone.stages.{s-1}.{b}.down.{0,1}.*``
``deconv_layers.{3i}.weight`` (ConvTranspose 4x4)   ``deconv.{3i}.weight``                      (C_in, 256, 4, 4)
``deconv_layers.{3i+1}.*`` (BatchNorm)              ``deconv.{3i+1}.*``                         (256,)
``final_layer.{weight,bias}`` (1x1)                 ``head.{weight,bias}``                      (J, 256, 1, 1)
==================================================  ==========================================  ==================

Prefixes stripped: ``module.`` (DataParallel, any number), then one of ``resnet.`` (the official ``MultiViewPose``
wrapper), ``backbone.`` / ``keypoint_head.`` / ``head.`` (mmpose). A checkpoint dict's ``state_dict`` or ``model``
entry is used when present. The official AdaFuse head has 20 "union" channels (``UNION_JOINTS``); the rows of the
dataset's joints are kept (``OFFICIAL_DATASETS``, the official ``get_joint_mapping``).

Inputs as the released models were trained: the official data loaders read images with ``cv2.imread`` (BGR) and
normalise them with ImageNet's RGB-ordered mean/std; mmpose feeds RGB. A BGR model becomes an RGB one here by
reordering ``conv1``'s input channels and the normalisation constants (exact). Heatmap cell ``i`` of these models
sits at input pixel ``i * stride`` (their targets are drawn at ``int(x / stride + 0.5)``), not at our
``input_to_heatmap`` centre; ``ImportedSimpleBaseline`` uses their convention.

The official weight network (``view_weight_net.*``, ``ViewWeightNet``) is NOT converted: see
``WEIGHT_NET_NOT_CONVERTIBLE`` for the layers that have no counterpart in our ``WeightNet``.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Sequence

import torch
from torch import Tensor

from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import AdafuseError, ConfigError
from adafuse.io.keypoints import COCO_17_NAMES
from adafuse.models.base import HeatmapOutput
from adafuse.models.resnet import MEAN, RESNETS, STD, Bottleneck
from adafuse.models.simplebaseline import SimpleBaseline, build_network
from adafuse.models.crops import input_to_heatmap

CHECKPOINT_KIND = "adafuse-imported-backbone"
KINDS = ("adafuse-official", "simplebaseline")

# The official code's 20 union joints (joints_dataset.py), in our naming.
UNION_JOINTS: tuple[str, ...] = (
    "root", "rhip", "rknee", "rankle", "lhip", "lknee", "lankle", "belly", "thorax", "neck", "upperneck", "nose",
    "head", "headtop", "lshoulder", "lelbow", "lwrist", "rshoulder", "relbow", "rwrist",
)
# dataset -> (union index of each dataset joint, in the dataset's order; the dataset's joint names), from the
# official get_joint_mapping. Panoptic reuses union slots 7, 8, 12, 13 for its eyes and ears.
OFFICIAL_DATASETS: dict[str, tuple[tuple[int, ...], tuple[str, ...]]] = {
    "occlusion-person": ((0, 1, 2, 3, 4, 5, 6, 7, 9, 14, 15, 16, 17, 18, 19), OCCLUSION_PERSON),
    "h36m": ((0, 1, 2, 3, 4, 5, 6, 7, 9, 11, 12, 14, 15, 16, 17, 18, 19),
             ("root", "rhip", "rknee", "rankle", "lhip", "lknee", "lankle", "belly", "neck", "nose", "head",
              "lshoulder", "lelbow", "lwrist", "rshoulder", "relbow", "rwrist")),
    "totalcapture": ((0, 1, 2, 3, 4, 5, 6, 7, 9, 11, 14, 15, 16, 17, 18, 19),
                     ("root", "rhip", "rknee", "rankle", "lhip", "lknee", "lankle", "belly", "neck", "nose",
                      "lshoulder", "lelbow", "lwrist", "rshoulder", "relbow", "rwrist")),
    "panoptic": ((9, 11, 0, 14, 15, 16, 4, 5, 6, 17, 18, 19, 1, 2, 3, 7, 8, 12, 13),
                 ("neck", "nose", "root", "lshoulder", "lelbow", "lwrist", "lhip", "lknee", "lankle", "rshoulder",
                  "relbow", "rwrist", "rhip", "rknee", "rankle", "leye", "lear", "reye", "rear")),
}
# input size (width, height) of the official configs (reference notes: H36M 384, Occlusion-Person 256).
OFFICIAL_INPUT_SIZE = {"h36m": (384, 384), "occlusion-person": (256, 256)}
# Microsoft SimpleBaseline heads: COCO-17 (named as Pose2Sim names it, adafuse.io.keypoints) and MPII-16 (our naming).
COCO_JOINTS: tuple[str, ...] = COCO_17_NAMES
MPII_JOINTS: tuple[str, ...] = (
    "rankle", "rknee", "rhip", "lhip", "lknee", "lankle", "root", "thorax", "upperneck", "headtop", "rwrist",
    "relbow", "rshoulder", "lshoulder", "lelbow", "lwrist",
)
SIMPLEBASELINE_DATASETS = {"coco": COCO_JOINTS, "mpii": MPII_JOINTS}
SIMPLEBASELINE_INPUT_SIZE = {"coco": (192, 256), "mpii": (256, 256)}

# Why the official ViewWeightNet cannot be loaded into our WeightNet (adafuse.fusion.weightnet), layer by layer.
WEIGHT_NET_NOT_CONVERTIBLE: dict[str, str] = {
    "heatmap_feature_net.0/1/4/5": "3x3 stride-1 convolutions (1->256->256) each followed by BatchNorm and a 2x2 "
        "max-pool; ours are two stride-2 convolutions without BatchNorm (appearance_channels), so no weights give "
        "the same function",
    "joint_feature_net.0/1": "1x1 conv 256->128 + BatchNorm: would fold into our appearance Linear, but its input "
        "(the features above) has no counterpart",
    "dist_feature_net.0/1/3/4": "Conv1d on 2 features [exp(-d), s_i] with d the Sampson distance in full-image "
        "pixels, BatchNorm1d; ours takes 3 features [exp(-d / geometry_scale_px), s_i, s_j] with d in heatmap "
        "pixels, whose scale differs per view and frame (the crop scale), so no fixed geometry_scale_px matches",
    "conf_out.0/2/4": "Linear 384->512->256->1 matches our head in shape (hidden = (512, 256)), but it reads the "
        "two embeddings above, so it is meaningless without them",
}
# state-dict prefixes of the official MultiViewPose that are not the backbone
_OFFICIAL_OTHER = ("view_weight_net.", "cam_fusion_net.", "smax.", "smooth2dloss.")
_BN_FIELDS = ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")


def read_state_dict(path: str | Path) -> dict[str, Tensor]:
    """The tensors of a checkpoint file (``.pth``, ``.pth.tar``, ``.pt``), unwrapped from ``state_dict`` / ``model``,
    with every leading ``module.`` removed. Loaded with ``weights_only`` (a file cannot run code)."""
    path = Path(path)
    if not path.is_file():
        raise AdafuseError(f"checkpoint not found: {path}")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for a foreign or damaged file
        raise AdafuseError(f"{path}: not a PyTorch checkpoint that can be read safely ({type(exc).__name__})") from exc
    for key in ("state_dict", "model"):
        if isinstance(obj, dict) and isinstance(obj.get(key), dict):
            obj = obj[key]
            break
    if not isinstance(obj, dict) or not obj or not all(isinstance(v, Tensor) for v in obj.values()):
        raise AdafuseError(f"{path}: no state dict of tensors found (keys: {list(obj)[:5] if isinstance(obj, dict) else type(obj).__name__})")
    out = {}
    for k, v in obj.items():
        while k.startswith("module."):
            k = k[len("module."):]
        out[k] = v
    return out


def split_official(state: dict[str, Tensor]) -> tuple[dict[str, Tensor], list[str]]:
    """Split a state dict into the PoseResNet tensors (prefix-free official names) and the keys left out.

    ``module.`` (any number), then ``resnet.`` (official), ``backbone.`` / ``keypoint_head.`` / ``head.`` (mmpose) prefixes are removed; the official
    weight net, fusion and loss modules are left out. Any other key is an error naming it.
    """
    net, skipped, unknown = {}, [], []
    for k, v in state.items():
        if k.removeprefix("module.").startswith(_OFFICIAL_OTHER):
            skipped.append(k)
            continue
        name = k
        while name.startswith("module."):
            name = name[len("module."):]
        for prefix in ("resnet.", "backbone.", "keypoint_head.", "head."):
            if name.startswith(prefix):
                name = name[len(prefix):]
                break
        if re.match(r"(conv1|bn1|layer[1-4])\.|deconv_layers\.|final_layer\.", name):
            net[name] = v
        else:
            unknown.append(k)
    if unknown:
        raise AdafuseError(f"unexpected keys for a PoseResNet checkpoint: {unknown[:5]}{' ...' if len(unknown) > 5 else ''}")
    if "conv1.weight" not in net or "final_layer.weight" not in net:
        raise AdafuseError("not a PoseResNet checkpoint: conv1.weight or final_layer.weight is missing")
    return net, skipped


def infer_architecture(net: dict[str, Tensor]) -> dict[str, int]:
    """Depth, width, deconvolution channels and count, and head channels of official-name PoseResNet tensors.

    Raises ``AdafuseError`` for what our ``PoseResNet`` cannot hold (deconvolution bias, kernels other than 4,
    unequal deconvolution widths, a head kernel other than 1).
    """
    blocks = [1 + max((int(m.group(1)) for k in net if (m := re.match(rf"layer{s}\.(\d+)\.", k))), default=-1)
              for s in range(1, 5)]
    bottleneck = "layer1.0.conv3.weight" in net
    depth = next((d for d, (blk, layers) in RESNETS.items()
                  if tuple(layers) == tuple(blocks) and (blk is Bottleneck) == bottleneck), None)
    if depth is None:
        raise AdafuseError(f"ResNet with blocks {blocks} ({'bottleneck' if bottleneck else 'basic'}) is not one of "
                           f"depths {sorted(RESNETS)}")
    deconv = sorted((int(m.group(1)), v) for k, v in net.items()
                    if (m := re.fullmatch(r"deconv_layers\.(\d+)\.weight", k)) and v.dim() == 4)
    if any(re.fullmatch(r"deconv_layers\.\d+\.bias", k) and net[k.replace("bias", "weight")].dim() == 4 for k in net):
        raise AdafuseError("deconvolutions with bias (DECONV_WITH_BIAS) are not supported by our PoseResNet")
    kernels = {tuple(v.shape[-2:]) for _, v in deconv}
    channels = {int(v.shape[1]) for _, v in deconv}
    if kernels - {(4, 4)} or len(channels) > 1:
        raise AdafuseError(f"deconvolutions must all be 4x4 with equal channels; got kernels {sorted(kernels)}, "
                           f"channels {sorted(channels)}")
    head = net["final_layer.weight"]
    if tuple(head.shape[-2:]) != (1, 1):
        raise AdafuseError(f"final_layer must be a 1x1 convolution, got kernel {tuple(head.shape[-2:])}")
    return {"depth": depth, "width": int(net["conv1.weight"].shape[0]), "num_deconv": len(deconv),
            "deconv_channels": channels.pop() if channels else int(head.shape[1]), "num_joints": int(head.shape[0])}


def rename(net: dict[str, Tensor]) -> dict[str, Tensor]:
    """Official PoseResNet names -> ours (see the module table). Every tensor moves; none is changed."""
    out = {}
    for k, v in net.items():
        if k.startswith("conv1."):
            name = "backbone.stem.0." + k[len("conv1."):]
        elif k.startswith("bn1."):
            name = "backbone.stem.1." + k[len("bn1."):]
        elif m := re.match(r"layer([1-4])\.(\d+)\.(.*)", k):
            rest = m.group(3).replace("downsample.", "down.", 1)
            name = f"backbone.stages.{int(m.group(1)) - 1}.{m.group(2)}.{rest}"
        elif k.startswith("deconv_layers."):
            name = "deconv." + k[len("deconv_layers."):]
        else:
            name = "head." + k[len("final_layer."):]
        out[name] = v
    return out


def resolve_joints(kind: str, num_channels: int, joints: str | None) -> tuple[tuple[int, ...], tuple[str, ...], str]:
    """Which head rows to keep and their names.

    Args:
        kind: ``adafuse-official`` or ``simplebaseline``.
        num_channels: the checkpoint's head channels.
        joints: a dataset name (official: occlusion-person, h36m, totalcapture, panoptic; simplebaseline: coco,
            mpii) or comma-separated joint names of the head; None: occlusion-person / the head's own set.

    Returns:
        (row indices, joint names, dataset name or "custom").
    """
    if kind == "adafuse-official":
        sets = {k: names for k, (_, names) in OFFICIAL_DATASETS.items()}
        base_names = UNION_JOINTS if num_channels == len(UNION_JOINTS) else None
        default = "occlusion-person"
    elif kind == "simplebaseline":
        sets = dict(SIMPLEBASELINE_DATASETS)
        base_names = {17: COCO_JOINTS, 16: MPII_JOINTS}.get(num_channels)
        default = {17: "coco", 16: "mpii"}.get(num_channels)
    else:
        raise ConfigError(f"kind must be one of {KINDS}, got {kind!r}")
    name = joints or default
    if name in sets:
        names = sets[name]
        if kind == "adafuse-official" and num_channels == len(UNION_JOINTS):
            return OFFICIAL_DATASETS[name][0], names, name
        if num_channels == len(names):  # a head already reduced to the dataset's joints
            return tuple(range(len(names))), names, name
        raise AdafuseError(f"the head has {num_channels} channels; {name} needs {len(names)}"
                           + (" (or 20 union channels)" if kind == "adafuse-official" else ""))
    if base_names is None:
        raise AdafuseError(f"a {kind} head with {num_channels} channels needs --joints naming one of {sorted(sets)}")
    if name is None:
        raise AdafuseError(f"--joints is needed: one of {sorted(sets)} or names of {base_names}")
    wanted = [n.strip() for n in name.split(",") if n.strip()]
    bad = [n for n in wanted if n not in base_names]
    if bad or not wanted:
        raise AdafuseError(f"--joints {name!r}: unknown {bad or 'empty list'}; datasets {sorted(sets)} or names of "
                           f"{base_names}")
    return tuple(base_names.index(n) for n in wanted), tuple(wanted), "custom"


def input_size_from_name(path: str | Path) -> tuple[int, int] | None:
    """(width, height) from a released file name such as ``pose_resnet_50_256x192.pth.tar`` (height x width)."""
    m = re.search(r"(?<!\d)(\d{2,4})x(\d{2,4})(?!\d)", Path(path).name)
    return (int(m.group(2)), int(m.group(1))) if m else None


def convert_state(state: dict[str, Tensor], kind: str, joints: str | None = None, bgr: bool = True,
                  input_size: Sequence[int] | None = None) -> dict[str, Any]:
    """A released PoseResNet state dict -> our checkpoint (``CHECKPOINT_KIND``), in memory.

    Args:
        state: ``read_state_dict`` output.
        kind: ``adafuse-official`` or ``simplebaseline``.
        joints: see ``resolve_joints``.
        bgr: the model was trained on BGR images (the official and Microsoft loaders); ``conv1`` is reordered so
            that ours can feed RGB.
        input_size: (width, height) of the crops; default the dataset's.

    Returns:
        dict with ``config`` (a ``BackboneConfig`` table), ``model`` (our state dict), ``joint_names``, ``input``
        (mean, std, heatmap convention), ``source`` (kind, dataset, skipped keys) and ``kind``.
    """
    net, skipped = split_official(state)
    arch = infer_architecture(net)
    rows, names, dataset = resolve_joints(kind, arch["num_joints"], joints)
    net = dict(net)
    net["final_layer.weight"] = net["final_layer.weight"][list(rows)]
    if "final_layer.bias" in net:
        net["final_layer.bias"] = net["final_layer.bias"][list(rows)]
    mean, std = list(MEAN), list(STD)
    if bgr:
        # official: conv1(W, normalise_rgb_stats(BGR image)); ours: conv1(W', normalise(mean', std', RGB image)).
        net["conv1.weight"] = net["conv1.weight"].flip(1)
        mean, std = mean[::-1], std[::-1]
    if input_size is None:
        defaults = OFFICIAL_INPUT_SIZE if kind == "adafuse-official" else SIMPLEBASELINE_INPUT_SIZE
        input_size = defaults.get(dataset, (256, 256))
    w, h = int(input_size[0]), int(input_size[1])
    stride = 2 ** (5 - arch["num_deconv"])
    model = {k: arch[k] for k in ("depth", "width", "deconv_channels", "num_deconv")}
    model["num_joints"] = len(names)
    config = {"model": model, "input_size": [w, h], "heatmap_size": [w // stride, h // stride]}
    from adafuse.config.backbone import BackboneConfig
    from adafuse.config.base import merge_config

    merge_config(BackboneConfig(), config, where="imported config")  # validates sizes before anything is written
    ours = rename(net)
    return {
        "kind": CHECKPOINT_KIND, "config": config, "model": ours, "joint_names": list(names),
        "input": {"mean": mean, "std": std, "heatmap": "scale"},
        "source": {"kind": kind, "dataset": dataset, "bgr": bool(bgr), "skipped_keys": skipped},
    }


def import_checkpoint(path: str | Path, out: str | Path, kind: str, joints: str | None = None, bgr: bool = True,
                      input_size: Sequence[int] | None = None) -> dict[str, Any]:
    """``read_state_dict`` + ``convert_state`` + a strict load into our network (every tensor must land), then
    an atomic write of ``out``. Returns the checkpoint written (without the weights)."""
    from adafuse.io.checkpoint import save_atomic

    state = read_state_dict(path)
    ckpt = convert_state(state, kind, joints, bgr, input_size or input_size_from_name(path))
    load_network(ckpt)  # strict: a key that does not land, or a wrong shape, is an error now
    ckpt["source"]["file"] = Path(path).name
    save_atomic(ckpt, out)
    return {k: v for k, v in ckpt.items() if k != "model"}


def load_network(ckpt: dict[str, Any]):
    """Our ``PoseResNet`` of an imported checkpoint (strict load, eval mode, its input mean/std set)."""
    from adafuse.config.backbone import BackboneConfig
    from adafuse.config.base import merge_config

    cfg = merge_config(BackboneConfig(), ckpt["config"], where="imported config")
    net = build_network(cfg)
    try:
        net.load_state_dict(ckpt["model"], strict=True)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()
        raise AdafuseError(f"the converted weights do not fit our PoseResNet: {' '.join(first[:2])[:300]}") from exc
    net.mean.copy_(torch.tensor(ckpt["input"]["mean"]).view(1, 3, 1, 1))
    net.std.copy_(torch.tensor(ckpt["input"]["std"]).view(1, 3, 1, 1))
    return net.eval(), cfg


def scale_heatmap(in_size: Sequence[int], hm_size: Sequence[int], dtype=None) -> Tensor:
    """(3, 3) input pixels -> heatmap cells of the released models: ``x_hm = x_in * w_hm / w_in`` (cell ``i`` at
    input pixel ``i * stride``)."""
    A = torch.eye(3, dtype=dtype or torch.get_default_dtype())
    A[0, 0] = hm_size[0] / in_size[0]
    A[1, 1] = hm_size[1] / in_size[1]
    return A


class ImportedSimpleBaseline(SimpleBaseline):
    """``SimpleBaseline`` around an imported network: its joint names, input statistics and heatmap convention.

    Load with ``ImportedSimpleBaseline.from_file(path)``. ``SimpleBaseline.from_checkpoint`` would load the weights
    but not the input mean/std or the heatmap convention.
    """

    @classmethod
    def from_file(cls, path: str | Path, **kwargs) -> "ImportedSimpleBaseline":
        from adafuse.io.checkpoint import load

        ckpt = load(path)
        if not isinstance(ckpt, dict) or ckpt.get("kind") != CHECKPOINT_KIND:
            raise AdafuseError(f"{path}: not a checkpoint written by `adafuse models import`")
        net, cfg = load_network(ckpt)
        kwargs.setdefault("joint_names", tuple(ckpt["joint_names"]))
        return cls(net, cfg.input_size, cfg.box_padding, **kwargs)

    def predict(self, images: Tensor, boxes: Tensor) -> HeatmapOutput:
        out = super().predict(images, boxes)
        dt = out.affine.dtype
        fix = scale_heatmap(self.input_size, self.heatmap_size, dt) @ torch.linalg.inv(
            input_to_heatmap(self.input_size, self.heatmap_size, dt))
        return HeatmapOutput(out.heatmaps, fix @ out.affine)
