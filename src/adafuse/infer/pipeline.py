"""3D poses from your own calibrated cameras: keypoints, videos or images in; joints, exports and plots out.

``run_inference(inputs, config)`` is the whole job (``adafuse infer`` is a thin CLI over it), in stages with one job
each:

1. sources (``adafuse.infer.sources``): cameras from the calibration file, matched to the inputs by name or camera
   number; 2D keypoint files (OpenPose JSON, NumPy) or synchronised videos / image folders;
2. persons (``adafuse.infer.persons``): with several detections in a view, every person of every frame is found
   by multi-view association, tracked across frames and ranked (``adafuse.people``), and the kept ones
   (``InferConfig.people``: one subject by default, N, or every person seen consistently) go on together; with
   one detection per view, that detection checked against the other views; in video / image mode, boxes from the
   person detector / the previous 3D pose for the image backbone;
3. heatmaps: every input is a backbone (``Backbone.from_frames``): ``KeypointHeatmaps`` renders 2D detections
   as Gaussians (peak = confidence), an image backbone (``InferConfig.backbone``: BlazePose by default, the
   shipped SimpleBaseline, an imported checkpoint or an ONNX model, ``adafuse.models.registry``) runs on the
   images; one frame loop for all of them;
4. the reconstruction engine (``adafuse.engine.reconstruct``): fusion, 2D joints back to the image, view
   weights, triangulation: the same code ``adafuse evaluate`` measures; several people go through it in one
   batch (frames x people), each with its own detections only;
5. optional gap interpolation and temporal filter (``adafuse.infer.filter``); summary and outputs
   (``adafuse.infer.outputs``): ``joints3d.json``, ``joints3d.npz``, ``joints3d.trc`` (OpenSim, Y-up),
   ``joints3d.c3d``, ``summary.json``, ``overlays/``, ``plot3d.png``; with ``people`` other than ``"1"``, a person
   axis in the JSON / NPZ and one ``joints3d_person<ID>.trc`` / ``.c3d`` per person.

Every keypoint of the input's skeleton (the keypoint files' or the image backbone's) is reconstructed
(``InferConfig.joints = "input"``) and named as the skeleton names it; ``joints = "occlusion_person"`` maps them to the paper's 15 joints first. A camera or frame
that cannot be used (no person, no file, a reading error) is reported once in a message and the run goes on.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from tqdm import tqdm

from adafuse.config.base import config_to_dict, load_config
from adafuse.config.engine import EngineConfig
from adafuse.config.fusion import FusionConfig
from adafuse.config.infer import (
    JOINT_SETS,
    METHODS,
    PERSON_RULES,
    PERSON_SELECTIONS,
    FilterConfig,
    InferConfig,
    check_device,
    check_filter,
)
from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.engine import Reconstruction, get_method, reconstruct
from adafuse.errors import AdafuseError
from adafuse.fusion.weightnet import load_weight_net as _load_net
from adafuse.fusion.softargmax import soft_argmax, to_image
from adafuse.fusion.weightnet import shipped_weight_net
from adafuse.geometry.camera import Cameras
from adafuse.infer import persons
from adafuse.infer.filter import SMOOTHERS, interpolate_gaps, min_frames, segments, smooth
from adafuse.infer.outputs import InferenceResult, opensim_note, summarize, write_outputs
from adafuse.infer.sources import (
    FrameReader,
    InferenceInputs,
    KeypointSequence,
    load_keypoint_sequence,
    match_cameras,
    project_inputs,
)
from adafuse.io import keypoints as kpio
from adafuse.io.calibration import load_calibration
from adafuse.io.export import write_json
from adafuse.io.matching import parse_camera_mapping
from adafuse.io.outputs import prepare_output_dir
from adafuse.models.base import Backbone, Frames
from adafuse.models.detector import box_iou
from adafuse.models.keypoints import KeypointHeatmaps

__all__ = ["InferenceInputs", "InferenceResult", "run_inference", "config_from_args", "load_weight_net"]


# ---- settings -----------------------------------------------------------------------------------------------------

def check_config(cfg: InferConfig) -> None:
    """Refuse settings that cannot work, naming the field, before anything is read."""
    if cfg.method not in METHODS:
        raise AdafuseError(f"method {cfg.method!r} is not known; use one of {list(METHODS)}")
    if cfg.person not in PERSON_SELECTIONS:
        raise AdafuseError(f"person selection {cfg.person!r} is not known; use one of {list(PERSON_SELECTIONS)}")
    if cfg.joints not in JOINT_SETS:
        raise AdafuseError(f"joints must be one of {list(JOINT_SETS)}, got {cfg.joints!r}")
    if cfg.triangulation_weights not in ("confidence", "usable"):
        raise AdafuseError(f"triangulation_weights must be confidence or usable, got {cfg.triangulation_weights!r}")
    if cfg.world_up not in ("z", "y"):
        raise AdafuseError(f"world_up must be 'z' or 'y', got {cfg.world_up!r}")
    if cfg.filter.type not in ("none", *SMOOTHERS):
        raise AdafuseError(f"filter {cfg.filter.type!r} is not known; use one of {['none', *SMOOTHERS]}")
    if cfg.batch_size < 1:
        raise AdafuseError(f"batch_size must be >= 1, got {cfg.batch_size}")
    pc = cfg.people
    if not (pc.count == "auto" or (str(pc.count).isdigit() and int(pc.count) >= 1)):
        raise AdafuseError(f"people must be a number >= 1 or 'auto', got {pc.count!r}")
    if pc.select not in PERSON_RULES and not str(pc.select).isdigit():
        raise AdafuseError(f"person selection rule must be one of {list(PERSON_RULES)} or a person ID, got "
                           f"{pc.select!r}")
    if pc.count != "1" and cfg.person != "multiview":
        raise AdafuseError(f"people {pc.count!r} needs person selection 'multiview' (got {cfg.person!r}): the "
                           "per-view rules follow one person")
    check_device(cfg.device)  # --device cuda without CUDA: one line now, not a traceback after the reading
    if cfg.weights is not None and not Path(cfg.weights).is_file():
        raise AdafuseError(f"{cfg.weights}: weight-net checkpoint not found")


def load_weight_net(path: str | Path | None, device: str = "cpu") -> tuple[Any, FusionConfig] | None:
    """The AdaFuse weight network and its fusion config, from ``path`` or the shipped checkpoint; None if neither."""
    path = Path(path) if path else shipped_weight_net()
    if path is None:
        return None
    net, fusion_config, _ = _load_net(path)
    return net.to(device).eval(), fusion_config


def _resolve_method(cfg: InferConfig, say: Callable[[str], None]) -> tuple[str, Any]:
    if cfg.method == "auto" or get_method(cfg.method).fusion == "adafuse":
        loaded = load_weight_net(cfg.weights, cfg.device)
        if loaded is not None:
            return ("adafuse" if cfg.method == "auto" else cfg.method), loaded
        if cfg.method != "auto":
            raise AdafuseError(f"method {cfg.method} needs the fusion weight network, which is not available here "
                               "(give --weights CKPT, or use --method scorefuse)")
        say("no AdaFuse weight network available: using ScoreFuse (no training needed)")
        return "scorefuse", None
    return cfg.method, None


def _fusion_config(cfg: InferConfig, weight_net: Any) -> FusionConfig:
    if weight_net is not None:
        return weight_net[1]
    return FusionConfig(sigma=cfg.sigma)  # the soft-argmax window follows the rendered sigma


# ---- stage 1: sources ------------------------------------------------------------------------------------------------

@dataclass
class Run:
    """What the sources stage settled: cameras, frames and the input of every camera."""

    cams: Cameras
    names: list[str]
    frames: list[int]
    indices: list[int]
    fps: float
    joint_names: tuple[str, ...]
    seq: KeypointSequence | None
    reader: FrameReader | None
    backbone: Backbone | None = None
    detector: Any = None


def _in_range(frames: Sequence[int], rng: tuple[int, int] | None) -> list[int]:
    if rng is None:
        return list(range(len(frames)))
    lo, hi = rng
    return [i for i, f in enumerate(frames) if lo <= f <= hi]


def _pairs(inputs: Sequence[str], idx: Sequence[int], calib_names: Sequence[str]) -> str:
    return ", ".join(f"{n} -> {calib_names[i]}" for n, i in zip(inputs, idx))


def open_sources(inputs: InferenceInputs, cfg: InferConfig, say: Callable[[str], None]) -> Run:
    """Calibration, inputs and camera matching, frame range and rate (everything before the first frame).

    Every input rule is checked here, before any heavy work: the calibration's sanity, strict frame numbers,
    the NumPy layout, camera matching (``adafuse.io.matching``: never by sorted order), the frame range and the
    filter against the frame rate.
    """
    if not inputs.keypoints and not inputs.videos and inputs.images is None:
        raise AdafuseError("give --keypoints, --videos or --images")
    cams_all = load_calibration(inputs.calib)
    calib_names = list(cams_all.names) or [f"cam{v + 1:02d}" for v in range(len(cams_all))]
    reader = FrameReader(inputs.videos, inputs.images) if (inputs.videos or inputs.images is not None) else None
    seq = None
    backbone: Backbone | None = None
    explicit = inputs.cameras or None
    if inputs.keypoints:
        notes: list[str] = []
        seq = load_keypoint_sequence(inputs.keypoints, cfg.skeleton, notes, n_cameras=len(calib_names))
        for m in notes:
            say(m)
        if seq.names is None:  # one (T, V, K, 3) array: the calibration's cameras in order (NUMPY_LAYOUT)
            idx, how = list(range(len(calib_names))), "in the calibration's order (one NumPy array)"
            shown = [f"axis 1 index {v}" for v in idx]
        else:
            idx, how = match_cameras(calib_names, seq.names, explicit)
            shown = seq.names
        say(f"keypoints ({seq.skeleton}, {len(seq.frames)} frames) matched to cameras {how}: "
            + _pairs(shown, idx, calib_names))
        frames = seq.frames
        for key in ("backbone", "detector"):
            if getattr(cfg, key) != getattr(InferConfig, key):
                say(f"{key} {getattr(cfg, key)} is not used: the 2D keypoints given are the input")
        if cfg.joints == "occlusion_person":
            joint_names = OCCLUSION_PERSON
        else:
            joint_names = seq.joint_names or kpio.skeleton_names(seq.skeleton)
    else:
        assert reader is not None
        idx, how = match_cameras(calib_names, reader.names, explicit)
        say(f"{reader.kind} matched to cameras {how}: " + _pairs(reader.names, idx, calib_names))
        if reader.length is None:
            raise AdafuseError("cannot tell the number of frames of the videos")
        frames = list(range(reader.length))
    if reader is not None and seq is not None:
        ridx, _ = match_cameras(calib_names, reader.names, None)
        if ridx != idx:
            raise AdafuseError(f"videos {reader.names} and keypoints {seq.names} are not of the same cameras in order")
    if len(idx) < 2:
        raise AdafuseError(f"need at least 2 cameras, got {len(idx)}")
    names = [calib_names[i] for i in idx]
    unused = [n for n in calib_names if n not in names]
    if unused:
        say(f"calibrated camera(s) {unused} have no input and are not used")
    fps = float(cfg.fps or (reader.fps if reader is not None and reader.fps else 0) or 30.0)
    if not cfg.fps and not (reader is not None and reader.fps):
        say(f"frame rate not given: assuming {fps:g} fps (--fps)")
    check_filter(cfg.filter, fps)  # a Butterworth cut-off at or above Nyquist: refused now
    sel = _in_range(frames, cfg.frames)
    if not sel:
        raise AdafuseError(f"no frames to process: frame range {cfg.frames} holds none of the input's frames "
                           f"{frames[0]}..{frames[-1]}" if frames else "no frames to process")
    detector = None
    if seq is None:
        backbone = _load_backbone(cfg)  # before any frame: a bad model is a one-line error now
        joint_names = backbone.joint_names
        say(f"backbone {cfg.backbone}: {len(joint_names)} joints ({', '.join(joint_names)})")
        detector = _load_detector(cfg)
    return Run(cams_all[torch.tensor(idx)], names, [frames[i] for i in sel], sel, fps, tuple(joint_names), seq,
               reader, backbone, detector)


# ---- stages 2-4: persons, heatmaps, engine, for batches of frames ------------------------------------------------------

class Results:
    """Per-frame engine outputs gathered into (T, ...) arrays."""

    def __init__(self, T: int, V: int, J: int, keypoints: bool) -> None:
        self.points = np.full((T, J, 3), np.nan)
        self.valid = np.zeros((T, J), bool)
        self.n_views = np.zeros((T, J), int)
        self.used = np.zeros((T, V, J), bool)
        self.joints_2d = np.full((T, V, J, 2), np.nan)
        self.confidence = np.zeros((T, V, J))
        self.reprojection_error = np.full((T, V, J), np.nan)
        self.error_input = np.full((T, V, J), np.nan) if keypoints else None
        self.detections = np.full((T, V, J, 3), np.nan) if keypoints else None
        if self.detections is not None:
            self.detections[..., 2] = 0

    def store(self, s: int, e: int, r: Reconstruction, rows: slice = slice(None)) -> None:
        """Frames s..e-1 from the engine's batch rows ``rows`` (all of them, or one person's of frames x people)."""
        def np_(x: torch.Tensor) -> np.ndarray:
            return x[rows].cpu().numpy()

        self.points[s:e] = np_(r.points)
        self.valid[s:e] = np_(r.valid)
        self.n_views[s:e] = np_(r.n_views)
        self.used[s:e] = np_(r.used)
        self.joints_2d[s:e] = np_(r.joints_2d)
        self.confidence[s:e] = np_(r.confidence.double())
        self.reprojection_error[s:e] = np_(r.reprojection_error)
        if r.reprojection_error_input is not None and self.error_input is not None:
            self.error_input[s:e] = np_(r.reprojection_error_input)


class Engine:
    """The engine call of a run: method, weight net, fusion and engine settings, device."""

    def __init__(self, method: str, weight_net: Any, cfg: InferConfig) -> None:
        self.method = method
        self.net = weight_net[0] if weight_net is not None else None
        self.fusion = _fusion_config(cfg, weight_net)
        self.config = EngineConfig(cfg.triangulation_weights, cfg.ransac_threshold_px, cfg.seed, refine=cfg.refine,
                                   swaps=cfg.swaps)
        self.device = torch.device(cfg.device)
        self.joint_names: tuple[str, ...] | None = None
        self.swapped = 0  # joints whose left/right labels were exchanged (EngineConfig.swaps)
        self.swap_tested = 0  # detected joints of views the swap test saw

    def __call__(self, cams: Cameras, heatmaps: torch.Tensor, affine: torch.Tensor, view_mask: torch.Tensor,
                 detections: torch.Tensor | None = None) -> Reconstruction:
        d = self.device
        rec = reconstruct(self.method, heatmaps.to(d), affine.to(d), cams.to(device=d), self.fusion, self.net,
                          self.config, view_mask.to(d), None if detections is None else detections.to(d),
                          joint_names=self.joint_names)
        if rec.swapped is not None:
            self.swapped += int(rec.swapped.sum())
            self.swap_tested += int(rec.usable.sum())
        return rec


def keypoint_people(run: Run, cfg: InferConfig, engine: Engine, warn: Callable, say: Callable, bar: Any
                    ) -> tuple[list[Results], persons.PeoplePlan]:
    """Keypoints mode, several people: every person found and tracked over the trial first (``track_people``),
    then the kept people's detections -> ``KeypointHeatmaps`` -> engine, in batches of frames x people."""
    seq = run.seq
    assert seq is not None
    V, T, J = len(run.names), len(run.indices), len(run.joint_names)
    cand = [[seq.per_view[v][i] for v in range(V)] for i in run.indices]
    plan = persons.track_people(run.cams, cand, cfg)
    c = plan.choice
    say(f"{plan.tracks.n_ids} people seen (association {plan.summary()['association_ms_per_frame']:.1f} ms per "
        f"frame); " + (f"kept {len(plan.ids)}: IDs {plan.ids}" if cfg.people.count != "1" else f"kept {c.reason}")
        + (f" (rule {c.rule})" if cfg.people.count != "1" and plan.ids else ""))
    for t, v, what in plan.notes:
        warn(v, "no person detected" if what == "none" else "the kept person is not among its detections", t)
    P = len(plan.ids)
    out = [Results(T, V, J, True) for _ in range(P)]
    if P == 0:
        bar.update(T)
        return out, plan
    backbone = KeypointHeatmaps(run.joint_names, cfg.heatmap_size, cfg.sigma, cfg.box_padding)
    sizes = run.cams.size.float()
    step = max(1, cfg.batch_size // P) if P <= cfg.batch_size else 1
    for s in range(0, T, step):
        e = min(T, s + step)
        raw = plan.detections[s:e]  # (b, P, V, K, 3)
        b = e - s
        flat = raw.reshape(b * P, *raw.shape[2:])
        box, have = persons.detection_boxes(flat, sizes)
        mapped = cfg.joints == "occlusion_person" and seq.skeleton != "backbone"  # a backbone's are mapped already
        dets = kpio.map_to_joints(flat, seq.skeleton) if mapped else flat
        kp = torch.from_numpy(dets).float()
        hout = backbone.from_frames(Frames(box, keypoints=kp))
        r = engine(run.cams, hout.heatmaps, hout.affine, have, kp[..., :2].double())
        d = dets.reshape(b, P, *dets.shape[1:])
        for k in range(P):
            assert out[k].detections is not None
            out[k].detections[s:e] = d[:, k]
            out[k].store(s, e, r, slice(k, None, P))
        bar.update(b)
    return out, plan


def keypoint_frames(run: Run, cfg: InferConfig, engine: Engine, res: Results, warn: Callable, bar: Any) -> None:
    """Keypoints mode, one person: detections -> one person per view -> ``KeypointHeatmaps`` -> engine, in
    batches of frames."""
    seq = run.seq
    assert seq is not None and res.detections is not None
    V = len(run.names)
    backbone = KeypointHeatmaps(run.joint_names, cfg.heatmap_size, cfg.sigma, cfg.box_padding)
    sizes = run.cams.size.float()
    previous = None
    for s in range(0, len(run.indices), cfg.batch_size):
        chunk = run.indices[s:s + cfg.batch_size]
        cand = [[seq.per_view[v][i] for v in range(V)] for i in chunk]
        raw, notes = persons.select_detections(run.cams, cand, cfg, previous)
        previous = raw[-1]
        for t, v, what in notes:
            warn(v, "no person detected" if what == "none" else "its detections do not agree with the other cameras",
                 s + t)
        box, have = persons.detection_boxes(raw, sizes)
        dets = kpio.map_to_joints(raw, seq.skeleton) if cfg.joints == "occlusion_person" else raw
        res.detections[s:s + len(chunk)] = dets
        kp = torch.from_numpy(dets).float()
        hout = backbone.from_frames(Frames(box, keypoints=kp))
        res.store(s, s + len(chunk), engine(run.cams, hout.heatmaps, hout.affine, have, kp[..., :2].double()))
        bar.update(len(chunk))


def image_frames(run: Run, cfg: InferConfig, engine: Engine, res: Results, warn: Callable, say: Callable,
                 bar: Any) -> None:
    """Video / image mode, frame by frame: person boxes (detector, then the 3D pose) -> backbone -> engine.

    Three stages overlap on two threads: the next frame is decoded while this one's backbone runs, and frame t's
    engine call runs while frame t + 1's backbone runs, so frame t + 1's boxes come from the pose of frame t - 1
    (or, when that frame has none, of frame t: the output never depends on the threads' timing).
    """
    reader = run.reader
    assert reader is not None
    V, J = len(run.names), len(run.joint_names)
    backbone = run.backbone
    assert backbone is not None
    detector = run.detector
    prev_pose: torch.Tensor | None = None
    sizes = run.cams.size.round().long().tolist()
    full = torch.cat([torch.zeros_like(run.cams.size), run.cams.size], -1).float()
    pending: tuple[int, Future] | None = None

    def collect() -> torch.Tensor | None:
        """Store the pending engine call's result; the pose for later boxes (None if too few joints)."""
        nonlocal pending
        if pending is None:
            return prev_pose
        t_done, fut = pending
        pending = None
        res.store(t_done, t_done + 1, fut.result())
        ok = int(np.isfinite(res.points[t_done]).all(-1).sum()) >= J // 2
        return torch.from_numpy(res.points[t_done]) if ok else None

    with ThreadPoolExecutor(1) as reading, ThreadPoolExecutor(1) as engines:
        ahead = reading.submit(_read_stacked, reader, run.indices[0]) if run.indices else None
        for t in range(len(run.indices)):
            imgs, batch = ahead.result()
            if t + 1 < len(run.indices):
                ahead = reading.submit(_read_stacked, reader, run.indices[t + 1])
            ok_views = [im is not None for im in imgs]
            for v, im in enumerate(imgs):
                if im is None:
                    warn(v, "no readable image", t)
                elif [im.shape[1], im.shape[0]] != sizes[v]:
                    warn(v, f"images are {im.shape[1]}x{im.shape[0]} but the calibration says "
                            f"{sizes[v][0]}x{sizes[v][1]}; the calibration is used as it is", t, left_out=False)
            bar.update(1)
            if sum(ok_views) < 2:
                say(f"frame {run.frames[t]}: fewer than 2 readable images; skipped")
                prev_pose = collect()
                continue
            if prev_pose is None:  # no pose two frames back: wait for the last frame's rather than detect
                prev_pose = collect()
            box = None
            redetect = prev_pose is None or bool(cfg.detector_every and t % cfg.detector_every == 0)
            if not redetect:
                box = persons.boxes_from_projection(run.cams, prev_pose)
                redetect = int(torch.isfinite(box).all(-1).sum()) < 2
            if redetect:
                assert detector is not None
                box = persons.detect_boxes(detector, run.cams, batch[0], ok_views, cfg.association_max_px)
            have = torch.isfinite(box).all(-1) & torch.tensor(ok_views)
            for v in range(V):
                if not bool(have[v]):
                    warn(v, "no person found", t)
            if int(have.sum()) < 2:
                say(f"frame {run.frames[t]}: a person is found in fewer than 2 cameras; skipped")
                collect()
                prev_pose = None
                continue
            box = torch.where(have.unsqueeze(-1), box.float(), full).unsqueeze(0)
            hout = backbone.from_frames(Frames(box, images=torch.from_numpy(batch)))
            hm = hout.heatmaps * have.view(1, V, 1, 1, 1).to(hout.heatmaps.dtype)
            prev_pose = collect()  # frame t - 1's engine call ran beside this backbone call
            pending = (t, engines.submit(engine, run.cams, hm, hout.affine.float(), have.unsqueeze(0)))
        collect()


def video_candidates(run: Run, cfg: InferConfig, engine: Engine, warn: Callable, progress: bool) -> KeypointSequence:
    """Video / image mode, several people: every person the detector finds in each view -> the backbone on its
    box -> 2D joints (the fused decoding's soft-argmax) with their heatmap maxima as confidences. These are the
    candidates of keypoints mode, so association, tracking, selection and per-person fusion run as they do there
    (each person's fusion on heatmaps rendered from its own 2D joints: other people's never reach it).

    Returns:
        ``KeypointSequence`` over the reader's frames up to the last of ``run.indices`` (the others hold no
        candidate), skeleton ``"backbone"`` (the joints are already ``run.joint_names``).
    """
    reader, backbone, detector = run.reader, run.backbone, run.detector
    assert reader is not None and backbone is not None and detector is not None
    V, J = len(run.names), len(run.joint_names)
    fz = engine.fusion
    none = np.zeros((0, J, 3))
    n = max(run.indices) + 1 if run.indices else 0  # candidates are looked up by reader index, as keypoints' are
    per_view: list[list[np.ndarray]] = [[none] * n for _ in range(V)]
    last, ages = [none] * V, [np.zeros(0, int)] * V  # each view's candidates of the frame before, frames undetected
    bar = tqdm(total=len(run.indices), desc="adafuse infer (people: detector + backbone)", unit="frame",
               disable=not progress, file=sys.stderr)
    with ThreadPoolExecutor(1) as reading:
        ahead = reading.submit(reader.read, run.indices[0]) if run.indices else None
        for t, i in enumerate(run.indices):
            imgs = ahead.result()
            if t + 1 < len(run.indices):
                ahead = reading.submit(reader.read, run.indices[t + 1])
            for v, img in enumerate(imgs):
                if img is None:
                    warn(v, "no readable image", t)
                    continue
                boxes, age = _carried_boxes(detector.detect_image(img).boxes, last[v], ages[v])
                if not len(boxes):
                    last[v], ages[v] = none, np.zeros(0, int)
                    continue
                P = len(boxes)
                hout = backbone.from_frames(Frames(torch.from_numpy(np.asarray(boxes, np.float32))[None],
                                                   images=torch.from_numpy(np.repeat(img[None, None], P, 1))))
                hm = hout.heatmaps.float()
                xy, peak, usable = soft_argmax(hm, fz.temperature, fz.window_sigmas * fz.sigma, fz.threshold)
                xy = to_image(xy, hout.affine.to(xy.dtype))[0].double().numpy()  # (P, J, 2)
                conf = np.where(usable[0].numpy(), peak[0].clamp(0, 1).double().numpy(), 0.0)
                xy[conf == 0] = np.nan
                per_view[v][i] = last[v] = np.concatenate([xy, conf[..., None]], -1)
                ages[v] = age
            bar.update(1)
    bar.close()
    return KeypointSequence(list(range(n)), per_view, list(run.names), "backbone", tuple(run.joint_names))


# a person the detector misses in a frame keeps the box of its 2D joints of the frame before, for this many frames
CARRY_FRAMES = 10


def _carried_boxes(found: np.ndarray, previous: np.ndarray, age: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The detector's boxes (age 0) and, for each previous candidate that no detector box overlaps (IoU < 0.3),
    the box of its confident 2D joints grown by 30 % for the motion (age + 1, up to ``CARRY_FRAMES``).

    Returns:
        (N, 4) boxes and (N,) ages (frames since the detector last found that person).
    """
    found = np.asarray(found, np.float64).reshape(-1, 4)
    if len(previous):
        box = kpio.person_boxes(previous, 0.3)
        keep = np.isfinite(box).all(-1) & ((previous[..., 2] > 0.3).sum(-1) >= 4) & (age < CARRY_FRAMES)
        if len(found) and keep.any():
            keep &= (box_iou(np.nan_to_num(box), found) < 0.3).all(1)
        grow = 0.3 * np.maximum(box[:, 2] - box[:, 0], box[:, 3] - box[:, 1])[:, None]
        carried = (box + np.concatenate([-grow, -grow, grow, grow], -1))[keep]
        return np.concatenate([found, carried]), np.concatenate([np.zeros(len(found), int), age[keep] + 1])
    return found, np.zeros(len(found), int)


def _read_stacked(reader: Any, index: int) -> tuple[list[np.ndarray | None], np.ndarray | None]:
    """One frame of every camera and their (1, V, H, W, 3) stack (None when no image could be read)."""
    imgs = reader.read(index)
    return imgs, (_stack_images(imgs) if any(im is not None for im in imgs) else None)


def _stack_images(imgs: Sequence[np.ndarray | None]) -> np.ndarray:
    """(1, V, H, W, 3) uint8 of images of different sizes (zero-padded at the bottom right)."""
    H = max(im.shape[0] for im in imgs if im is not None)
    W = max(im.shape[1] for im in imgs if im is not None)
    batch = np.zeros((1, len(imgs), H, W, 3), np.uint8)
    for v, im in enumerate(imgs):
        if im is not None:
            batch[0, v, : im.shape[0], : im.shape[1]] = im
    return batch


def _load_backbone(cfg: InferConfig) -> Backbone:
    """``cfg.backbone`` with the model's own skeleton (``joints = "input"``) or mapped to ours."""
    from adafuse.models.registry import load_backbone  # runtimes (TFLite, onnxruntime) are optional dependencies

    joints = None if cfg.joints == "input" else OCCLUSION_PERSON
    return load_backbone(cfg.backbone, joints, num_threads=max(torch.get_num_threads(), 1))


def _load_detector(cfg: InferConfig):
    """``cfg.detector``: BlazePose's person detector or a YOLOX / RTMDet ONNX (``adafuse.models.detector``)."""
    from adafuse.models.detector import load_detector  # TFLite / onnxruntime are optional dependencies

    return load_detector(cfg.detector, num_threads=max(torch.get_num_threads(), 1))


# ---- the run -----------------------------------------------------------------------------------------------------

def run_inference(
    inputs: InferenceInputs,
    config: InferConfig | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> InferenceResult:
    """Reconstruct the 3D pose in every frame and write the outputs (see the module docstring).

    Args:
        inputs: calibration, output folder and the keypoints / videos / images.
        config: ``InferConfig`` (defaults when None).
        progress: show a tqdm progress bar.
        log: where messages go (default: stderr, through tqdm).

    Returns:
        ``InferenceResult`` (arrays, summary, output paths, messages).
    """
    cfg = config or InferConfig()
    check_config(cfg)
    messages: list[str] = []

    def say(msg: str) -> None:
        messages.append(msg)
        (log or (lambda m: tqdm.write(f"adafuse infer: {m}", file=sys.stderr)))(msg)

    t_start, c_start = time.perf_counter(), time.process_time()
    run = open_sources(inputs, cfg, say)
    method, weight_net = _resolve_method(cfg, say)
    engine = Engine(method, weight_net, cfg)
    engine.joint_names = tuple(run.joint_names)
    # --out: not inside an input, writable, no stale outputs of an earlier run (adafuse.io.outputs), before the work
    sources = [*inputs.keypoints, *inputs.videos, *([inputs.images] if inputs.images is not None else []),
               inputs.calib]
    out_dir = prepare_output_dir(inputs.out, sources)
    t_frames, c_frames = time.perf_counter(), time.process_time()
    T, V, J = len(run.frames), len(run.names), len(run.joint_names)
    res = Results(T, V, J, run.seq is not None)
    warned: set[tuple[int, str]] = set()

    def warn(v: int, what: str, t: int, left_out: bool = True) -> None:
        if (v, what) not in warned:
            warned.add((v, what))
            tail = "; it is left out there, the run goes on" if left_out else ""
            say(f"camera {run.names[v]}: {what} (first at frame {run.frames[t]}){tail}")

    if run.seq is None and cfg.people.count != "1":  # several people on images: their 2D joints first
        run.seq = video_candidates(run, cfg, engine, warn, progress)
    bar = tqdm(total=T, desc=f"adafuse infer ({method})", unit="frame", disable=not progress, file=sys.stderr)
    plan = None
    if run.seq is not None and use_people_path(run, cfg):
        many, plan = keypoint_people(run, cfg, engine, warn, say, bar)
    elif run.seq is not None:
        keypoint_frames(run, cfg, engine, res, warn, bar)
    else:
        image_frames(run, cfg, engine, res, warn, say, bar)
    bar.close()
    t_finish, c_finish = time.perf_counter(), time.process_time()
    if plan is not None:
        result = finish_people(run, many, plan, cfg, method, messages, say)
    else:
        result = finish(run, res, cfg, method, messages, say)
    if cfg.swaps:
        result.summary["left_right_swaps"] = {"joints_swapped": engine.swapped, "joints_tested": engine.swap_tested,
                                              "fraction": engine.swapped / max(1, engine.swap_tested)}
        say(f"left/right swaps undone on {engine.swapped} of {engine.swap_tested} detected joints")
    result.summary["seconds"] = round(time.perf_counter() - t_start, 3)
    result.summary["config"] = config_to_dict(cfg)
    result.outputs = write_outputs(result, out_dir, run.cams, cfg, run.reader)
    # where the time went: reading the inputs, the frame loop (persons, heatmaps, engine), filter + outputs
    result.summary["timing_s"] = {"sources": round(t_frames - t_start, 3), "frames": round(t_finish - t_frames, 3),
                                  "finish": round(time.perf_counter() - t_finish, 3)}
    # the same in CPU seconds of this process (all its threads): the figure that means something on a shared machine
    result.summary["timing_cpu_s"] = {"sources": round(c_frames - c_start, 3), "frames": round(c_finish - c_frames, 3),
                                      "finish": round(time.process_time() - c_finish, 3)}
    result.summary["frames_per_s"] = round(T / max(t_finish - t_frames, 1e-9), 1)
    result.summary["frames_per_cpu_s"] = round(T / max(c_finish - c_frames, 1e-9), 1)
    result.summary["outputs"] = result.outputs
    write_json(out_dir / "summary.json", result.summary)
    if run.reader is not None:
        run.reader.close()
    return result


def temporal_filter(points: np.ndarray, fps: float, fcfg: FilterConfig, frame_numbers: np.ndarray,
                    say: Callable[[str], None]) -> tuple[np.ndarray, dict]:
    """Gap filling and the configured smoother on each unbroken piece of (T, J, 3) ``points``; says where it broke.

    Returns the filtered (T, J, 3) points and the summary's ``filter`` entry (pieces, breaks, unfiltered frames)."""
    pieces, breaks = segments(points, fps, fcfg.interp_max_gap, fcfg.max_speed_m_s, frame_numbers)
    need = min_frames(fcfg.type, fcfg.order)
    short = [(s, e) for s, e in pieces if e - s < need]
    left = (f"{len(short)} of {len(pieces)} piece(s) ({sum(e - s for s, e in short)} frames) are shorter than "
            f"{need} frames and stay unfiltered" if short else "")
    if breaks:
        where = "; ".join(f"frame {int(frame_numbers[b.index])}: {b.detail}" for b in breaks[:3])
        more = f" (and {len(breaks) - 3} more)" if len(breaks) > 3 else ""
        left = f"; {left}" if left else ""
        say(f"filter {fcfg.type}: not applied across {len(breaks)} break(s) in the sequence: {where}{more}{left}")
    elif short:
        say(f"filter {fcfg.type}: {left}")
    out = points.astype(np.float64).copy()
    for s, e in pieces:
        out[s:e] = interpolate_gaps(points[s:e], fcfg.interp_max_gap, fcfg.interp_kind)
    params = {"butterworth": {"cutoff": fcfg.cutoff_hz, "order": fcfg.order},
              "one_euro": {"min_cutoff": fcfg.one_euro_min_cutoff_hz, "beta": fcfg.one_euro_beta},
              "kalman": {"accel": fcfg.kalman_accel_m_s2, "noise": fcfg.kalman_noise_m}}[fcfg.type]
    info = {"type": fcfg.type, "pieces": len(pieces), "unfiltered_frames": sum(e - s for s, e in short),
            "breaks": [{"frame": int(frame_numbers[b.index]), "reason": b.reason, "detail": b.detail} for b in breaks]}
    return smooth(out, fps, fcfg.type, pieces, **params), info


def use_people_path(run: Run, cfg: InferConfig) -> bool:
    """Keypoints mode goes through ``adafuse.people`` (association, tracking, selection) when several people may be
    reconstructed or some view holds several detections with ``person = multiview``; with one detection per view
    throughout and one person asked for, the single-person path runs (its figures as before)."""
    if cfg.person != "multiview":
        return False
    if cfg.people.count != "1":
        return True
    seq = run.seq
    assert seq is not None
    return persons.several_people([[seq.per_view[v][i] for v in range(len(run.names))] for i in run.indices])


def finish_people(run: Run, many: list[Results], plan: persons.PeoplePlan, cfg: InferConfig, method: str,
                  messages: list[str], say: Callable[[str], None]) -> InferenceResult:
    """``finish`` for each kept person (its own filter, never across people); the first person's result carries
    the others in ``people`` and the multi-person summary."""
    single = cfg.people.count == "1"
    results = []
    for i, res in zip(plan.ids, many):
        results.append(finish(run, res, cfg, method, messages,
                              say if single else (lambda m, i=i: say(f"person {i}: {m}"))))
    if not results:  # nobody seen by two cameras: an empty first person
        V, J = len(run.names), len(run.joint_names)
        results.append(finish(run, Results(len(run.frames), V, J, True), cfg, method, messages, say))
    head = results[0]
    head.person_ids = list(plan.ids)
    head.people = results if not single else []
    head.summary["people"] = plan.summary()
    if not single:
        head.summary["persons"] = {str(i): {k: v for k, v in r.summary.items() if k not in ("messages", "people")}
                                   for i, r in zip(plan.ids, results)}
    return head


def finish(run: Run, res: Results, cfg: InferConfig, method: str, messages: list[str],
           say: Callable[[str], None]) -> InferenceResult:
    """Temporal filter and summary of the gathered results."""
    T = len(run.frames)
    skipped = int((~res.valid.any(-1)).sum())
    if skipped:
        say(f"{skipped} of {T} frames have no triangulated joint (fewer than 2 usable cameras)")
    final, filter_info = res.points, None
    if cfg.filter.type != "none":
        final, filter_info = temporal_filter(res.points, run.fps, cfg.filter, np.asarray(run.frames), say)
    result = InferenceResult(
        joints=final, joints_raw=res.points.copy(), valid=res.valid, n_views=res.n_views, used=res.used,
        joints_2d=res.joints_2d, confidence=res.confidence, reprojection_error=res.reprojection_error,
        detections=res.detections, reprojection_error_input=res.error_input, frames=run.frames,
        indices=run.indices, camera_names=run.names, joint_names=list(run.joint_names), fps=run.fps, method=method,
        messages=messages, skeleton=run.seq.skeleton if run.seq is not None else None,
        candidates=[[run.seq.per_view[v][i] for v in range(len(run.names))] for i in run.indices]
        if run.seq is not None else None,
    )
    note = opensim_note(result)
    if note:
        say(note)
    result.summary = summarize(result, cfg.min_confidence)
    if filter_info is not None:
        result.summary["filter"] = filter_info
    return result


def config_from_args(args: Any) -> tuple[list[tuple[str, InferenceInputs]], InferConfig]:
    """Build the runs (one per trial of a Pose2Sim session, else one) and the config from ``adafuse infer``
    arguments (a config file first, then flags; every value range-checked by ``InferConfig``)."""
    cfg = load_config(args.config, InferConfig) if getattr(args, "config", None) else InferConfig()
    changes: dict[str, Any] = {}
    for flag in ("refine", "swaps"):
        if getattr(args, flag, False):
            changes[flag] = True
    for key in ("method", "skeleton", "person", "min_confidence", "batch_size", "fps", "triangulation_weights",
                "ransac_threshold_px", "world_up", "overlays", "weights", "device", "seed", "detector_every",
                "joints", "backbone", "detector"):
        val = getattr(args, key, None)
        if val is not None:
            changes[key] = val
    if getattr(args, "overlay_video", False):
        changes["overlay_video"] = True
    if getattr(args, "no_plot", False):
        changes["plot"] = False
    if getattr(args, "frames", None):
        changes["frames"] = tuple(args.frames)
    if getattr(args, "heatmap_size", None) is not None:
        changes["heatmap_size"] = (args.heatmap_size, args.heatmap_size)
    fchanges: dict[str, Any] = {}
    if getattr(args, "filter", None):
        fchanges["type"] = args.filter
    if getattr(args, "cutoff", None) is not None:
        fchanges["cutoff_hz"] = args.cutoff
    if getattr(args, "interp_gap", None) is not None:
        fchanges["interp_max_gap"] = args.interp_gap
    if getattr(args, "max_speed", None) is not None:
        fchanges["max_speed_m_s"] = args.max_speed
    if fchanges:
        changes["filter"] = dataclasses.replace(cfg.filter, **fchanges)
    pchanges: dict[str, Any] = {}
    if getattr(args, "people", None) is not None:
        pchanges["count"] = str(args.people)
    if getattr(args, "person_select", None) is not None:
        pchanges["select"] = str(args.person_select)
    if pchanges:
        changes["people"] = dataclasses.replace(cfg.people, **pchanges)
    cfg = dataclasses.replace(cfg, **changes)
    mapping = parse_camera_mapping(args.cameras) if getattr(args, "cameras", None) else None
    project = getattr(args, "project", None)
    keypoints = list(args.keypoints or ())
    if project is None and len(keypoints) == 1 and Path(keypoints[0]).is_dir() and not args.calib:
        project = keypoints[0]  # a Pose2Sim trial or session as --keypoints: its calibration found as with --project
    if project is not None:
        if args.keypoints and project != keypoints[0] or args.videos or args.images:
            raise AdafuseError("--project brings its own keypoints and videos: give no --keypoints/--videos/--images")
        try:
            runs = project_inputs(project, args.out, args.calib)
        except AdafuseError as exc:
            if getattr(args, "project", None) is None:  # a plain keypoint folder without --calib
                raise AdafuseError(f"--calib is needed ({exc})") from None
            raise
        for _, inp in runs:
            inp.cameras = mapping
        return runs, cfg
    if not args.calib:
        raise AdafuseError("--calib is needed (or --project DIR for a Pose2Sim trial or session)")
    inputs = InferenceInputs(calib=args.calib, out=args.out, keypoints=keypoints, videos=args.videos or (),
                             images=args.images, cameras=mapping)
    return [("", inputs)], cfg
