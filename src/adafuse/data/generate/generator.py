"""The dataset generator: sequences of multi-view frames, occlusion labels, files, index, stats.

Layout of a dataset folder::

    index.json                   config, joints, cameras' names, sequences (name, split, frames), complete flag
    frames/000123/cam0.jpg ...   one JPEG per view (depth_cam0.png: 16-bit millimetres, with --depth)
    frames/000123/ann.json       the frame's annotation, written last: its presence marks the frame complete
    stats.json                   with --stats

Determinism: sequence ``s`` draws everything from ``default_rng((seed, s))``; a frame depends only on its
sequence and its index in it, so workers, order and interruptions do not change any file.
Split: by sequence, interleaved: sequence ``s`` is validation when ``floor((s+1) f) > floor(s f)`` for
``f = val_fraction`` (exactly 1 in 4 for 0.25).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adafuse.config.base import config_to_dict
from adafuse.config.data import LEGACY_RENDER, GenerateConfig, RenderConfig
from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import AdafuseError
from adafuse.io.atomic import write_bytes_atomic

from . import motion
from .body import Body, CapsuleBody
from .mesh import PERSON_ID, Mesh
from .mesh_body import MeshBody
from .rigs import RigCameras, make_rig, project
from .render import random_lighting
from .scene import make_scene

FORMAT = "adafuse-synthetic/1"


# ---- files ---------------------------------------------------------------------------------------------------------
def make_body(kind: str, rng: np.random.Generator, index: int = 0, marks: bool = False) -> Body:
    """A random body of ``kind`` (``capsule`` or ``mesh``); ``marks``: left/right colours and a front marker."""
    if kind == "capsule":
        return CapsuleBody(rng, index, marks)
    if kind == "mesh":
        return MeshBody(rng, index, marks=marks)
    raise ValueError(f"body must be 'capsule' or 'mesh', got {kind!r}")


def write_json_atomic(path: Path, obj) -> None:
    write_bytes_atomic(path, (json.dumps(obj, separators=(",", ":")) + "\n").encode())


def frame_dir(root: Path, frame: int) -> Path:
    return Path(root) / "frames" / f"{frame:06d}"


# ---- the plan ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SequencePlan:
    index: int
    name: str
    split: str
    first_frame: int
    n_frames: int


def is_val(s: int, fraction: float) -> bool:
    return math.floor((s + 1) * fraction + 1e-9) > math.floor(s * fraction + 1e-9)


def plan(cfg: GenerateConfig) -> list[SequencePlan]:
    """The sequences of a dataset of ``cfg.frames`` frames (the last one may be shorter)."""
    L = cfg.sequence_length
    out = []
    for s in range(math.ceil(cfg.frames / L)):
        n = min(L, cfg.frames - s * L)
        out.append(SequencePlan(s, f"seq{s:05d}", "val" if is_val(s, cfg.val_fraction) else "train", s * L, n))
    return out


def _clip_weights() -> np.ndarray:
    # Uniform over the 15 clips: weighting by duration would make the long floor clips (crawl, roll, getup x2)
    # 40% of the data; uniform gives them 4/15.
    return np.full(len(motion.CLIP_NAMES), 1.0 / len(motion.CLIP_NAMES))


@dataclass
class SequenceSetup:
    clip: str
    times: np.ndarray
    yaw: float
    offset: np.ndarray
    cams: RigCameras
    body_frames: object
    scene: object
    center: np.ndarray


def setup_sequence(cfg: GenerateConfig, seq: SequencePlan) -> SequenceSetup:
    """Everything random about one sequence, drawn from ``default_rng((seed, index))``. Frames: the first
    ``seq.n_frames`` of the full-length sequence (so a shorter last sequence is a prefix)."""
    rng = np.random.default_rng((cfg.seed, seq.index))
    clip_name = str(rng.choice(motion.CLIP_NAMES, p=_clip_weights()))
    clip = motion.load_clip(clip_name)
    L = cfg.sequence_length
    fps = rng.uniform(*cfg.fps)
    span = (L - 1) / fps
    if span > clip.duration:
        span = clip.duration
    start = rng.uniform(0, clip.duration - span)
    times = start + np.linspace(0, span, L)
    yaw = rng.uniform(0, 2 * np.pi)
    offset = rng.uniform(-cfg.person_offset, cfg.person_offset, 2)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    frames = motion.sample_frames(clip, times)
    # its own stream, drawn only when enabled: the other draws, and datasets without mirroring, stay as they were
    mirrored = cfg.mirror_prob > 0 and np.random.default_rng((cfg.seed, seq.index, 4)).uniform() < cfg.mirror_prob
    if mirrored:
        frames = motion.mirror_frames(frames)
    full = motion.forward_kinematics(frames)
    mean_xy = (full.positions[:, 0] @ R.T)[:, :2].mean(0)
    t = np.array([offset[0] - mean_xy[0], offset[1] - mean_xy[1], -motion.clip_floor_offset(clip_name)])
    # the full-length sequence always, so a shorter last sequence is a prefix of it (same scene and body)
    pose = full.transformed(R, t)
    body = make_body(cfg.body, np.random.default_rng((cfg.seed, seq.index, 1)), seq.index, cfg.render.left_right_marks)
    body_frames = body.frames(pose)
    center = np.zeros(3)
    cams = make_rig(cfg.rig, cfg.size, np.random.default_rng((cfg.seed, seq.index, 2)), center)
    pts = body_frames.points(step=3)
    scene = make_scene(cfg.scene, np.random.default_rng((cfg.seed, seq.index, 3)), pts[..., :2].reshape(-1, 2),
                       cams.centers, np.array([offset[0], offset[1], 0.0]))
    action = f"{clip_name}-mirrored" if mirrored else clip_name  # the annotations' "action"
    return SequenceSetup(action, times, yaw, offset, cams, body_frames, scene, center)


# ---- labels --------------------------------------------------------------------------------------------------------
def occlusion_labels(joints_2d: np.ndarray, joints_cam: np.ndarray, depth: np.ndarray, threshold: float):
    """The paper's occlusion rule on rendered depth maps.

    Args:
        joints_2d: (V, J, 2) pixels (distorted projections).
        joints_cam: (V, J, 3) camera-frame joints (z = depth).
        depth: (V, H, W) rendered camera z in metres (0 = nothing drawn).
        threshold: metres.

    Returns:
        in_image (V, J) bool, occluded (V, J) bool (only where in image: |depth at the joint's nearest pixel -
        joint z| > threshold, nothing drawn counting as infinitely far), sampled depth (V, J) (NaN outside).
    """
    V, H, W = depth.shape
    u, v = joints_2d[..., 0], joints_2d[..., 1]
    z = joints_cam[..., 2]
    finite = np.isfinite(u) & np.isfinite(v)
    ui = np.where(finite, np.floor(u + 0.5), -1).astype(np.int64)
    vi = np.where(finite, np.floor(v + 0.5), -1).astype(np.int64)
    in_image = finite & (z > 0) & (ui >= 0) & (ui < W) & (vi >= 0) & (vi < H)
    d = np.full(u.shape, np.nan)
    vv = np.broadcast_to(np.arange(V)[:, None], u.shape)
    d[in_image] = depth[vv[in_image], vi[in_image], ui[in_image]]
    d_eff = np.where(d > 0, d, np.inf)
    occluded = in_image & (np.abs(d_eff - z) > threshold)
    return in_image, occluded, d


def person_boxes(cams: RigCameras, body_points: np.ndarray) -> np.ndarray:
    """(V, 4) boxes x0, y0, x1, y1 of the projected body surface (the whole person, occluded parts too), clipped
    to the image; from (P, 3) body points."""
    px, xc = project(cams, body_points)
    ok = np.isfinite(px).all(-1)
    out = np.zeros((len(cams.K), 4))
    for v in range(len(cams.K)):
        p = px[v][ok[v]]
        if len(p) == 0:
            continue
        W, H = cams.size[v]
        x0, y0 = np.clip(p.min(0), 0, [W - 1, H - 1])
        x1, y1 = np.clip(p.max(0), 0, [W - 1, H - 1])
        out[v] = (x0, y0, x1, y1)
    return out


def _r(a, nd: int = 5):
    return np.round(np.asarray(a, dtype=np.float64), nd).tolist()


def camera_record(cams: RigCameras, v: int) -> dict:
    """Our camera fields (K, dist, R, t, size) plus the official Occlusion-Person ones (R, T = centre, fx, fy, cx,
    cy, k = (k1, k2, k3), p = (p1, p2)), all metres; official: x_cam = R (X - T)."""
    K, d = cams.K[v], cams.dist[v]
    return {
        "K": _r(K, 6), "dist": _r(d, 8), "R": _r(cams.R[v], 8), "t": _r(cams.t[v], 6), "size": _r(cams.size[v], 1),
        "T": _r(cams.centers[v], 6), "fx": float(round(K[0, 0], 6)), "fy": float(round(K[1, 1], 6)),
        "cx": float(round(K[0, 2], 6)), "cy": float(round(K[1, 2], 6)),
        "k": _r([d[0], d[1], d[4]], 8), "p": _r([d[2], d[3]], 8), "name": cams.names[v],
    }


# ---- one sequence --------------------------------------------------------------------------------------------------
def render_sequence(cfg: GenerateConfig, seq: SequencePlan, root: Path, renderer, only_missing: bool = True) -> int:
    """Render and write the frames of ``seq`` that are not complete yet; returns the number written."""
    import cv2

    todo = [k for k in range(seq.n_frames)
            if not (only_missing and (frame_dir(root, seq.first_frame + k) / "ann.json").exists())]
    if not todo:
        return 0
    st = setup_sequence(cfg, seq)
    cams = st.cams
    names = cams.names
    light = None if cfg.render.lighting == "fixed" else random_lighting(
        np.random.default_rng((cfg.seed, seq.index, 101)), st.scene.light_dir, st.scene.ambient)
    for k in todo:
        f = seq.first_frame + k
        body_mesh = st.body_frames.mesh(k)
        renderer.upload(Mesh.concat([st.scene.mesh, body_mesh]))
        rgb, depth, ids = renderer.render(cams, st.scene.light_dir, st.scene.ambient, light)
        joints = st.body_frames.joints[k]
        j2d, jc = project(cams, joints)
        in_image, occluded, dsample = occlusion_labels(j2d, jc, depth, cfg.occlusion_threshold)
        V, J = in_image.shape
        uv = np.floor(np.nan_to_num(j2d, nan=-1) + 0.5).astype(int)
        hit = np.full((V, J), -1)
        for v in range(V):
            m = in_image[v]
            hit[v, m] = ids[v, uv[v, m, 1], uv[v, m, 0]]
        boxes = person_boxes(cams, body_mesh.vertices[::2].astype(np.float64))
        d = frame_dir(root, f)
        d.mkdir(parents=True, exist_ok=True)
        views = []
        for v in range(V):
            ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb[v], cv2.COLOR_RGB2BGR),
                                   [cv2.IMWRITE_JPEG_QUALITY, int(cfg.jpeg_quality)])
            if not ok:
                raise AdafuseError(f"JPEG encoding failed for frame {f} view {v}")
            write_bytes_atomic(d / f"{names[v]}.jpg", buf.tobytes())
            depth_name = None
            if cfg.depth:
                mm = np.clip(np.rint(depth[v] * 1000), 0, 65535).astype(np.uint16)
                ok, pbuf = cv2.imencode(".png", mm)
                depth_name = f"depth_{names[v]}.png"
                write_bytes_atomic(d / depth_name, pbuf.tobytes())
            x0, y0, x1, y1 = boxes[v]
            vis = in_image[v] & ~occluded[v]
            views.append({
                "camera_id": v,
                "image": f"frames/{f:06d}/{names[v]}.jpg",
                "depth": None if depth_name is None else f"frames/{f:06d}/{depth_name}",
                "joints_2d": _r(np.nan_to_num(j2d[v], nan=-1.0), 3),
                "joints_3d": _r(jc[v], 5),
                "in_image": in_image[v].tolist(),
                "occluded": occluded[v].tolist(),
                "joints_vis": vis.tolist(),
                "joints_vis_2d": vis.tolist(),
                "depth_at_joint": _r(np.nan_to_num(dsample[v], nan=-1.0), 4),
                "occluded_by": [int(x) for x in hit[v]],  # object id at the pixel: -1 none, 0 room, 1 person, >=2 furniture
                "box": _r([x0, y0, x1, y1], 2),
                "center": _r([(x0 + x1) / 2, (y0 + y1) / 2], 2),
                "scale": _r([(x1 - x0) / 200.0, (y1 - y0) / 200.0], 4),
                "camera": camera_record(cams, v),
            })
        ann = {
            "format": FORMAT,
            "frame": f, "image_id": f, "sequence": seq.name, "sequence_index": seq.index, "video_id": seq.index,
            "frame_in_sequence": k, "split": seq.split,
            "subject": st.body_frames.name, "action": st.clip, "subaction": 0, "body": cfg.body,
            "clip_time": float(round(st.times[k], 6)),
            "joints": list(OCCLUSION_PERSON),
            "joints_world": _r(joints, 5), "joints_gt": _r(joints, 5),
            "views": views,
            "source": "adafuse-generate",
        }
        write_json_atomic(d / "ann.json", ann)
    return len(todo)


# ---- the whole dataset ---------------------------------------------------------------------------------------------
def _config_key(cfg: GenerateConfig) -> dict:
    d = config_to_dict(cfg)
    d.pop("frames")
    return d


def write_index(root: Path, cfg: GenerateConfig, seqs: list[SequencePlan], complete: bool) -> None:
    index = {
        "format": FORMAT,
        "config": config_to_dict(cfg),
        "joints": list(OCCLUSION_PERSON),
        "n_frames": cfg.frames,
        "n_views": cfg.rig.n_cameras,
        "camera_names": [f"cam{v}" for v in range(cfg.rig.n_cameras)],
        "split_rule": f"by sequence, every sequence s with floor((s+1)*{cfg.val_fraction}) > floor(s*{cfg.val_fraction}) is val",
        "sequences": [{"name": s.name, "split": s.split, "first_frame": s.first_frame, "n_frames": s.n_frames}
                      for s in seqs],
        "complete": complete,
    }
    write_json_atomic(Path(root) / "index.json", index)


def _init_worker(width: int, height: int, msaa: int = 0) -> None:
    os.environ.setdefault("LP_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from .render import Renderer

    global _WORKER_RENDERER
    _WORKER_RENDERER = Renderer(width, height, msaa=msaa)


_WORKER_RENDERER = None


def _work(task) -> int:
    cfg, seq, root = task
    return render_sequence(cfg, seq, Path(root), _WORKER_RENDERER)


def generate(cfg: GenerateConfig, root: str | Path, workers: int = 1, overwrite: bool = False,
             progress: bool = True, max_frames: int | None = None) -> dict:
    """Generate (or continue) the dataset ``cfg`` in ``root``.

    A folder holding a dataset of another config (other than its frame count) is an error unless ``overwrite``.
    ``max_frames`` stops after writing that many frames (used to test interruption).

    Returns:
        {"written": frames written now, "frames": frames complete, "complete": bool}
    """
    from tqdm import tqdm

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    idx_path = root / "index.json"
    if idx_path.exists() and not overwrite:
        old = json.loads(idx_path.read_text())
        old_cfg = dict(old.get("config", {}))
        old_cfg.pop("frames", None)
        old_cfg.setdefault("mirror_prob", 0.0)  # made before the option: not mirrored
        if "render" not in old_cfg and cfg.render == RenderConfig():  # made before render options: continue it as rendered
            cfg = dataclasses.replace(cfg, render=LEGACY_RENDER)
            old_cfg["render"] = config_to_dict(LEGACY_RENDER)
        new_cfg = _config_key(cfg)
        if old_cfg != new_cfg:
            diff = sorted(k for k in set(old_cfg) | set(new_cfg) if old_cfg.get(k) != new_cfg.get(k))
            raise AdafuseError(f"{root} holds a dataset made with another config (differs in {diff}); "
                               "use another --out or --overwrite")
    elif idx_path.exists() and overwrite:
        import shutil

        old = json.loads(idx_path.read_text())
        if old.get("format") != FORMAT:
            raise AdafuseError(f"{root}/index.json is not an adafuse dataset; not overwriting")
        # frames of another config must not be mixed in: start from an empty folder
        shutil.rmtree(root / "frames", ignore_errors=True)
        (root / "stats.json").unlink(missing_ok=True)
    seqs = plan(cfg)
    write_index(root, cfg, seqs, complete=False)
    W, H = cfg.size, int(round(cfg.size * cfg.rig.aspect))
    done = sum((frame_dir(root, s.first_frame + k) / "ann.json").exists() for s in seqs for k in range(s.n_frames))
    bar = tqdm(total=cfg.frames, initial=done, desc="generate", unit="frame", disable=not progress)
    todo = [s for s in seqs if any(not (frame_dir(root, s.first_frame + k) / "ann.json").exists()
                                   for k in range(s.n_frames))]
    written = 0
    if max_frames is not None:
        # Interruption test: stop part-way through a sequence.
        from .render import Renderer

        renderer = Renderer(W, H, msaa=cfg.render.msaa)
        for s in todo:
            if written >= max_frames:
                break
            cut = dataclasses.replace(s, n_frames=min(s.n_frames, max_frames - written))
            n = render_sequence(cfg, cut, root, renderer)
            written += n
            bar.update(n)
        renderer.release()
    elif workers <= 1:
        _init_worker(W, H, cfg.render.msaa)
        for s in todo:
            n = render_sequence(cfg, s, root, _WORKER_RENDERER)
            written += n
            bar.update(n)
    else:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        with ctx.Pool(workers, initializer=_init_worker, initargs=(W, H, cfg.render.msaa)) as pool:
            for n in pool.imap_unordered(_work, [(cfg, s, str(root)) for s in todo]):
                written += n
                bar.update(n)
    bar.close()
    n_done = sum((frame_dir(root, s.first_frame + k) / "ann.json").exists() for s in seqs for k in range(s.n_frames))
    complete = n_done == cfg.frames
    write_index(root, cfg, seqs, complete=complete)
    return {"written": written, "frames": n_done, "complete": complete}


# ---- statistics ----------------------------------------------------------------------------------------------------
def dataset_stats(root: str | Path) -> dict:
    """Frames, views, % joints occluded, histogram of occluded views per joint, per-joint occlusion rates, per split.

    Occlusion counts only joints inside the image (the paper's denominator); ``occluded_by_person`` is the share
    of occluded labels whose pixel shows the person itself (self-occlusion).
    """
    root = Path(root)
    index = json.loads((root / "index.json").read_text())
    occ, inimg, by_self = [], [], []
    splits: dict[str, list[int]] = {}
    for s in index["sequences"]:
        for k in range(s["n_frames"]):
            p = frame_dir(root, s["first_frame"] + k) / "ann.json"
            if not p.exists():
                continue
            a = json.loads(p.read_text())
            occ.append([v["occluded"] for v in a["views"]])
            inimg.append([v["in_image"] for v in a["views"]])
            by_self.append([[b == PERSON_ID for b in v["occluded_by"]] for v in a["views"]])
            splits.setdefault(s["split"], []).append(len(occ) - 1)
    if not occ:
        return {"frames": 0}
    occ_a, in_a, self_a = np.array(occ, bool), np.array(inimg, bool), np.array(by_self, bool)
    N, V, J = occ_a.shape
    n_occ_views = occ_a.sum(1)  # (N, J)
    hist = np.bincount(n_occ_views.ravel(), minlength=V + 1)
    return {
        "frames": int(N), "views": int(V), "joints": int(J),
        "splits": {k: len(v) for k, v in sorted(splits.items())},
        "occluded_fraction": float(occ_a.sum() / max(in_a.sum(), 1)),
        "occluded_percent": round(100 * float(occ_a.sum() / max(in_a.sum(), 1)), 2),
        "in_image_fraction": float(in_a.mean()),
        "occluded_by_person": float((occ_a & self_a).sum() / max(occ_a.sum(), 1)),
        "occluded_views_histogram": {str(i): int(c) for i, c in enumerate(hist)},
        "occluded_views_histogram_percent": {str(i): round(100 * float(c) / (N * J), 2) for i, c in enumerate(hist)},
        "per_joint_occlusion_rate": {name: round(float(occ_a[:, :, j].sum() / max(in_a[:, :, j].sum(), 1)), 4)
                                     for j, name in enumerate(index["joints"])},
        "complete": bool(index.get("complete", False)),
    }
