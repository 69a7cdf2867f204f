"""``adafuse bench backbone [--json] [--quick] [--threads N]``: per-view inference time of the two backbones.

Each figure is the median over repeats of one ``Backbone.predict`` call on V views of 640 x 480 images (crop,
network, heatmap mapping: everything a pipeline pays), divided by V. SimpleBaseline at its shipped CPU setting
(ResNet-18 width 32, 128 px -> 32 x 32) and at the paper's (ResNet-50, 256 px -> 64 x 64), random weights (speed
does not depend on them), without the test-time flip, and the shipped setting with it (an option: the crops and
their mirror images in one batch, ``simplebaseline_flip_ms_per_view``); BlazePose full (and lite/heavy when cached)
through ai-edge-litert. The goal is the pretrained model at <= 30 ms per view on this 2-core CPU.

Candidates for a 64 x 64 heatmap backbone from 256 px crops (issue 16; not with ``--quick``), random weights:
``candidate_<name>_ms_per_view`` for each of ``CANDIDATES`` (the goal there: <= 25 ms per view for the shipped one),
``candidate_<name>_cpu_ms_per_view`` the same in CPU time (robust to other load on a shared CPU), and
``candidate_<name>_train_cpu_ms_per_crop``: the CPU time of one training step (forward, MSE on 64 x 64 targets, backward, Adam) on a
batch of ``TRAIN_BATCH`` crops, divided by the batch: what a CPU-hour of training buys. ``hr64_candidate`` names the
one ``configs/backbone-hr64-stage1.toml`` trains, with its ``hr64_ms_per_view``, ``hr64_cpu_ms_per_view`` and
``hr64_meets_goal`` (CPU time <= ``GOAL_HR64_MS``: the wall time on a shared CPU includes other processes' share).
Single-threaded figures: ``adafuse bench backbone --json --threads 1`` (``threads`` in the output says which).

ONNX backbones through onnxruntime (``adafuse.models.onnx``; skipped with a note without ``adafuse[onnx]``), random
weights, exported here: the shipped SimpleBaseline setting (``onnx_simplebaseline_ms_per_view``, and its ratio to
the torch figure of the same network), Microsoft's COCO SimpleBaseline ResNet-50 at 256 x 192 (the released
``pose_resnet_50_256x192``), and RTMPose-t / -m at 256 x 192 with a HALPE-26 head (rtmlib's body7-halpe26
models; ``adafuse.bench.standins.RTMPoseStandIn``, the published architecture and parameter count), whose SimCC
outputs become 64 x 48 heatmaps; HRNet-W32 and ViTPose-S / -B at 256 x 192 with a COCO-17 heatmap head
(``HRNetStandIn``, ``ViTPoseStandIn``).
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

GOAL_MS = 30.0
GOAL_HR64_MS = 25.0

# name -> ModelConfig fields, all at 256 px crops -> 64 x 64 heatmaps
CANDIDATES: dict[str, dict] = {
    "simplebaseline_r18": dict(arch="simplebaseline", depth=18, width=64, deconv_channels=256),
    "simplebaseline_r18_w32": dict(arch="simplebaseline", depth=18, width=32, deconv_channels=128),
    "fpn_r18": dict(arch="fpn", trunk="resnet", depth=18, width=64, decoder_channels=64),
    "fpn_r18_w32": dict(arch="fpn", trunk="resnet", depth=18, width=32, decoder_channels=64),
    "fpn_r18_w32_c32": dict(arch="fpn", trunk="resnet", depth=18, width=32, decoder_channels=32),
    "fpn_mobilenet": dict(arch="fpn", trunk="mobilenet", width=32, decoder_channels=64),
    "fpn_mobilenet_c32": dict(arch="fpn", trunk="mobilenet", width=32, decoder_channels=32),
}

# the candidate configs/backbone-hr64-stage{1,2}.toml train (tests/bench check that they agree)
HR64_CANDIDATE = "simplebaseline_r18_w32"

TRAIN_BATCH = 8


def train_step_ms(net, repeats: int) -> float:
    """Median CPU ms of one training step of ``net`` on ``TRAIN_BATCH`` random 256 x 256 crops (train mode)."""
    net.train()
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    x = torch.rand(TRAIN_BATCH, 3, 256, 256)
    target = torch.rand(TRAIN_BATCH, net.head.out_channels, 64, 64)

    def step():
        opt.zero_grad()
        loss = ((net(x) - target) ** 2).mean()
        loss.backward()
        opt.step()

    ms = _time(step, repeats, time.process_time)
    net.eval()
    return ms


def candidate_network(name: str):
    """The random-weight network of candidate ``name`` (``CANDIDATES``), in eval mode."""
    from adafuse.config.backbone import BackboneConfig, ModelConfig
    from adafuse.models.simplebaseline import build_network

    cfg = BackboneConfig(model=ModelConfig(num_joints=15, **CANDIDATES[name]))
    return build_network(cfg).eval()


def _time(fn, repeats: int, clock=time.perf_counter) -> float:
    """Median ms of ``fn()`` after one warm-up call; ``clock=time.process_time`` measures this process's CPU time
    (all its threads), which other processes on a shared CPU do not inflate."""
    fn()  # warm-up (allocations, XNNPACK delegate)
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return statistics.median(times) * 1000


def run(args: argparse.Namespace) -> dict:
    from adafuse.models import store
    from adafuse.models.simplebaseline import PoseResNet, SimpleBaseline

    quick = bool(getattr(args, "quick", False))
    torch.manual_seed(getattr(args, "seed", 0))
    V = 4
    repeats = 3 if quick else 10
    images = torch.randint(0, 256, (1, V, 480, 640, 3), dtype=torch.uint8)
    boxes = torch.tensor([250.0, 80.0, 390.0, 420.0]).expand(1, V, 4)
    out: dict = {"views_per_call": V, "repeats": repeats, "threads": torch.get_num_threads(), "goal_pretrained_ms_per_view": GOAL_MS}

    settings = {"simplebaseline": (18, 32, 128, 128), "simplebaseline_r50_256": (50, 64, 256, 256)}
    for key, (depth, width, dc, size) in settings.items():
        if quick and key != "simplebaseline":
            continue
        net = PoseResNet(depth, 15, width, dc).eval()
        bb = SimpleBaseline(net, (size, size), flip_test=False)
        out[f"{key}_ms_per_view"] = _time(lambda: bb.predict(images, boxes), repeats) / V
        if key == "simplebaseline":
            flip = SimpleBaseline(net, (size, size), flip_test=True)
            out["simplebaseline_flip_ms_per_view"] = _time(lambda: flip.predict(images, boxes), repeats) / V
            out["ratio_flip_to_plain"] = out["simplebaseline_flip_ms_per_view"] / out[f"{key}_ms_per_view"]
    if not quick:
        out["goal_hr64_ms_per_view"] = GOAL_HR64_MS
        for name in CANDIDATES:
            bb = SimpleBaseline(candidate_network(name), (256, 256), flip_test=False)
            out[f"candidate_{name}_ms_per_view"] = _time(lambda: bb.predict(images, boxes), repeats) / V
            out[f"candidate_{name}_cpu_ms_per_view"] = _time(lambda: bb.predict(images, boxes), repeats,
                                                              time.process_time) / V
            out[f"candidate_{name}_params_m"] = sum(p.numel() for p in bb.net.parameters()) / 1e6
            out[f"candidate_{name}_train_cpu_ms_per_crop"] = train_step_ms(bb.net, max(2, repeats // 3)) / TRAIN_BATCH
        out["hr64_candidate"] = HR64_CANDIDATE
        out["hr64_ms_per_view"] = out[f"candidate_{HR64_CANDIDATE}_ms_per_view"]
        out["hr64_cpu_ms_per_view"] = out[f"candidate_{HR64_CANDIDATE}_cpu_ms_per_view"]
        # judged on CPU time: on a shared CPU the wall time also counts the other processes' share of the cores
        out["hr64_meets_goal"] = out["hr64_cpu_ms_per_view"] <= GOAL_HR64_MS
    for variant in ("full", "lite", "heavy"):
        name = f"blazepose-{variant}"
        if store.status(name) != "ok":
            out[f"pretrained_{variant}_ms_per_view"] = None
            continue
        from adafuse.models.pretrained import BlazePose

        bb = BlazePose(variant, num_threads=max(torch.get_num_threads(), 1))
        out[f"pretrained_{variant}_ms_per_view"] = _time(lambda: bb.predict(images, boxes), repeats) / V
        if variant == "full":
            crop = torch.rand(1, 3, 256, 256)
            out["pretrained_invoke_ms"] = _time(lambda: bb.raw_heatmaps(crop), repeats)
    out.update(_onnx(images, boxes, repeats, quick, out.get("simplebaseline_ms_per_view")))
    out["pretrained_ms_per_view"] = out.get("pretrained_full_ms_per_view")
    for key in [k for k in out if k.startswith("onnx_") and k.endswith("_ms_per_view")]:
        if out["pretrained_ms_per_view"]:
            out[f"ratio_{key[:-len('_ms_per_view')]}_to_pretrained"] = out[key] / out["pretrained_ms_per_view"]
    if out["pretrained_ms_per_view"] is None:
        out["pretrained_note"] = f"blazepose-full not cached: run {store.fetch_command('blazepose-full')}"
    else:
        out["pretrained_meets_goal"] = out["pretrained_ms_per_view"] <= GOAL_MS
        out["ratio_pretrained_to_simplebaseline"] = out["pretrained_ms_per_view"] / out["simplebaseline_ms_per_view"]
    return out


def _onnx(images, boxes, repeats: int, quick: bool, torch_ms: float | None) -> dict:
    import importlib.util
    import tempfile
    from pathlib import Path

    if importlib.util.find_spec("onnxruntime") is None or importlib.util.find_spec("onnx") is None:
        from adafuse.models.onnx import INSTALL_HINT

        return {"onnx_note": f"onnxruntime / onnx not installed: {INSTALL_HINT}"}
    from adafuse.bench.standins import HRNetStandIn, RTMPoseStandIn, ViTPoseStandIn
    from adafuse.models.onnx import ONNXBackbone, export_onnx
    from adafuse.models.simplebaseline import PoseResNet

    V = images.shape[1]
    threads = max(torch.get_num_threads(), 1)
    out: dict = {}
    models = {  # key -> (network maker, input size, output names, metadata); built only when timed
        "onnx_simplebaseline": (lambda: PoseResNet(18, 15, 32, 128), (128, 128), ["heatmaps"],
                                {"heatmap": "adafuse", "mean": [0.0] * 3, "std": [255.0] * 3,
                                 "joint_names": [f"j{i}" for i in range(15)]}),
        "onnx_simplebaseline_r50_256x192": (lambda: PoseResNet(50, 17, 64, 256), (192, 256), ["heatmaps"], {}),
        "onnx_rtmpose_t_256x192": (lambda: RTMPoseStandIn("t", 26), (192, 256), ["simcc_x", "simcc_y"], {}),
        "onnx_rtmpose_m_256x192": (lambda: RTMPoseStandIn("m", 26), (192, 256), ["simcc_x", "simcc_y"], {}),
        "onnx_hrnet_w32_256x192": (lambda: HRNetStandIn(32, 17), (192, 256), ["heatmaps"], {}),
        "onnx_vitpose_s_256x192": (lambda: ViTPoseStandIn("s", 17), (192, 256), ["heatmaps"], {"heatmap": "udp"}),
        "onnx_vitpose_b_256x192": (lambda: ViTPoseStandIn("b", 17), (192, 256), ["heatmaps"], {"heatmap": "udp"}),
    }
    with tempfile.TemporaryDirectory() as tmp:
        for key, (make, size, names, meta) in models.items():
            if quick and key not in ("onnx_simplebaseline", "onnx_rtmpose_t_256x192"):
                continue
            path = export_onnx(make().eval(), Path(tmp) / f"{key}.onnx", size, names, meta)
            bb = ONNXBackbone(path, num_threads=threads)
            out[f"{key}_ms_per_view"] = _time(lambda: bb.predict(images, boxes), repeats) / V
            path.unlink()  # ViTPose-B is 360 MB
    if torch_ms:
        out["ratio_onnx_to_torch_simplebaseline"] = out["onnx_simplebaseline_ms_per_view"] / torch_ms
    return out
