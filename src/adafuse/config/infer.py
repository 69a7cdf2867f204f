"""Defaults of ``adafuse infer`` (3D poses from your own calibrated cameras)."""

from __future__ import annotations

from dataclasses import dataclass, field

from adafuse.config.base import Checked, limit
from adafuse.errors import ConfigError

METHODS = ("auto", "adafuse", "scorefuse", "heuristicfuse", "nofuse", "ransac", "nofuse_weighted", "dlt", "pose2sim",
           "scorefuse+ransac", "adafuse+ransac", "adafuse+exclusion")  # "auto" + adafuse.engine.METHODS
PERSON_SELECTIONS = ("multiview", "largest", "confident", "previous")
JOINT_SETS = ("input", "occlusion_person")
PERSON_RULES = ("auto", "views", "largest", "moving")


@dataclass(frozen=True)
class FilterConfig(Checked):
    """Temporal post-processing of the 3D joints (after triangulation, per joint coordinate).

    type: ``"none"``, ``"butterworth"`` (zero-lag low-pass, as Pose2Sim: offline, steady motion below the
        cut-off), ``"one_euro"`` (causal and adaptive: little lag on fast moves, strong smoothing when still; for
        live use or jittery detections) or ``"kalman"`` (constant-velocity Kalman + RTS smoother: offline, bridges
        missing frames, no ringing). See ``adafuse.infer.filter``.
    order: even order of the zero-lag filter (Pose2Sim: 4).
    cutoff_hz: cut-off frequency (Pose2Sim: 6 Hz).
    interp_max_gap: missing runs up to this many frames are interpolated first (0: none; Pose2Sim: 10); a longer
        gap breaks the sequence: nothing is filtered across it.
    interp_kind: ``"cubic"`` (Pose2Sim's default) or ``"linear"``.
    max_speed_m_s: a frame whose median joint moved faster than this from the previous one is a discontinuity (a
        cut, another person, independent poses): nothing is filtered across it, and the run says where.
    one_euro_min_cutoff_hz, one_euro_beta: One-Euro cut-off when still, and its rise per m/s of speed.
    kalman_accel_m_s2, kalman_noise_m: the Kalman model's acceleration and measurement noise (standard deviations).
    """

    type: str = limit("none", choices=("none", "butterworth", "one_euro", "kalman"))
    order: int = limit(4, ge=2)  # even: checked by check_filter with the frame rate
    cutoff_hz: float = limit(6.0, gt=0)
    interp_max_gap: int = limit(10, ge=0)
    interp_kind: str = limit("cubic", choices=("cubic", "linear"))
    max_speed_m_s: float = limit(10.0, gt=0)
    one_euro_min_cutoff_hz: float = limit(1.0, gt=0)
    one_euro_beta: float = limit(10.0, ge=0)
    kalman_accel_m_s2: float = limit(20.0, gt=0)
    kalman_noise_m: float = limit(0.01, gt=0)


@dataclass(frozen=True)
class PeopleConfig(Checked):
    """Several people (``adafuse.people``): association across views, tracking across frames, who is kept.

    count: ``"1"`` (one subject, the default), a number N (the N best people by ``select``) or ``"auto"`` (every
        person seen consistently: present in at least ``min_frames`` frames and ``min_fraction`` of the trial).
    select: who is kept when fewer people are asked for than are seen: ``auto`` (the rule of
        ``adafuse.people.select``: the person seen in the most camera-frames, never a static bystander over a
        moving subject that is reasonably well seen), ``views`` (most camera-frames), ``largest`` (mean 2D size),
        ``moving`` (most root motion), or a track ID (``"0"``, ``"1"``, ... as a previous run's summary lists them).
    max_px: largest mean symmetric epipolar distance (pixels) of two views of one person; None: 3 % of the mean
        image width.
    reject_px: largest median reprojection error (pixels) of a view of a person; None: twice ``max_px``.
    outlier_ratio: a view of a person seen by >= 4 cameras is also dropped when its held-out error exceeds
        ``max_px`` and this many times the other views' among themselves (a false detection that agrees with the
        person by chance); None: ``reject_px`` only.
    min_views: a person must be seen by this many cameras in a frame to be placed in 3D there.
    track_max_distance: metres between a person and a track's constant-velocity prediction one frame on.
    track_max_missed: a person hidden for up to this many frames keeps the ID.
    min_frames, min_fraction: with ``count = "auto"``, an ID present in fewer frames is not reconstructed.
    """

    count: str = "1"
    select: str = "auto"
    max_px: float | None = limit(None, gt=0)
    reject_px: float | None = limit(None, gt=0)
    outlier_ratio: float | None = limit(6.0, gt=1)
    min_views: int = limit(2, ge=2)
    track_max_distance: float = limit(0.5, gt=0)
    track_max_missed: int = limit(10, ge=0)
    min_frames: int = limit(10, ge=1)
    min_fraction: float = limit(0.1, ge=0, le=1)


@dataclass(frozen=True)
class InferConfig(Checked):
    """Settings of one inference run.

    method: ``auto`` (AdaFuse when its weight net is available, else ScoreFuse) or a method of
        ``adafuse.engine.METHODS``: the paper's ``adafuse``, ``scorefuse``, ``heuristicfuse``, ``nofuse``, ``ransac``
        (NoFuse heatmaps, RANSAC triangulation); the robust stage after fusion ``adafuse+ransac``,
        ``scorefuse+ransac``, ``adafuse+exclusion``; ``dlt`` (confidence-weighted DLT of the detections),
        ``pose2sim`` (Pose2Sim's camera exclusion), ``nofuse_weighted``.
    joints: which joints are reconstructed from 2D keypoints: ``input`` (every keypoint of the input's skeleton,
        named as it names them) or ``occlusion_person`` (mapped to the paper's 15 joints first).
    skeleton: skeleton of given 2D keypoints (``auto`` guesses from the number of keypoints; BODY_25, BODY_25B,
        HALPE_26, COCO_17, BLAZEPOSE, OCCLUSION_PERSON).
    person: how one person is chosen per view when several are detected (keypoints mode): ``multiview`` (every
        person is found by multi-view association and tracked, then ``people`` says who is kept: see
        ``PeopleConfig``), ``largest``, ``confident`` or ``previous`` (per view, closest to the projection of the
        previous frame's 3D pose; one person only). Video mode chooses per frame by multi-view association.
    association_max_px: in ``multiview``, a view whose chosen person reprojects worse than this (median over
        joints) is left out of that frame.
    min_confidence: detections below it are treated as missing (Pose2Sim: 0.3).
    heatmap_size: (width, height) of the heatmaps rendered from keypoints (the fusion weight net was trained
        at 64 x 64, sigma 2).
    sigma: Gaussian width of rendered heatmaps, heatmap pixels.
    box_padding: person boxes are enlarged by this factor before the heatmap crop.
    batch_size: frames per fusion call.
    fps: frame rate; None: from the videos, else 30 (say it with ``--fps`` for keypoints).
    triangulation_weights: ``confidence`` (the fused heatmap peak, zero where not usable; weighted DLT as
        Pose2Sim) or ``usable`` (0/1, the official AdaFuse rule).
    ransac_threshold_px: inlier threshold of the RANSAC method, image pixels.
    refine: refine the 3D joints in pixels after triangulation (``EngineConfig.refine``: Huber loss through the
        lens distortion, over the views the triangulator used).
    swaps: before fusion, undo left/right swaps per camera (``EngineConfig.swaps``: a camera's left/right pair is
        exchanged when the exchanged labels fit the other cameras much better); the summary says how often.
    world_up: up axis of the calibration's world (``z`` for Qualisys/Pose2Sim labs, ``y``); TRC files are written
        Y-up for OpenSim.
    overlays: number of frames drawn per camera (reprojected skeleton over the image or a blank canvas).
    overlay_video: also write one overlay video per camera (every frame).
    plot: write the 3D plot.
    frames: (first, last) frame numbers to process, inclusive; None: all.
    weights: path of the AdaFuse weight-net checkpoint; None: the shipped one.
    backbone: the 2D backbone of video/image mode (``adafuse.models.registry.load_backbone``): ``blazepose``
        (the offline default), ``blazepose-lite|full|heavy``, ``simplebaseline`` (the shipped one, trained on
        synthetic renders), a checkpoint of ``adafuse models import`` / ``adafuse train backbone``, or an ONNX model
        (``.onnx`` file, mmdeploy folder / zip, or a model name in rtmlib's cache). Its skeleton is the model's
        (COCO-17, HALPE-26, H36M-17, COCO-WholeBody's body part, ...); ``joints = "occlusion_person"`` maps it.
    detector: the person detector of video/image mode (``adafuse.models.detector.load_detector``): ``blazepose``
        (BlazePose's, in the ``blazepose-full`` files; the default) or a YOLOX / RTMDet ONNX with its NMS (a file,
        mmdeploy folder / zip, or a name in rtmlib's cache, e.g. ``yolox_m_8xb8-300e_humanart-c2c7a14a``).
    detector_every: in video/image mode, run the person detector on every N-th frame and whenever tracking from
        the previous 3D pose is lost (0: only when lost).
    device: torch device for the backbone and fusion.
    seed: RANSAC sampling seed.
    """

    method: str = limit("auto", choices=METHODS)
    joints: str = limit("input", choices=JOINT_SETS)
    skeleton: str = "auto"
    person: str = limit("multiview", choices=PERSON_SELECTIONS)
    association_max_px: float = limit(60.0, gt=0)
    min_confidence: float = limit(0.3, ge=0, le=1)
    heatmap_size: tuple[int, int] = limit((64, 64), ge=8)
    sigma: float = limit(2.0, gt=0)
    box_padding: float = limit(1.25, gt=0)
    batch_size: int = limit(8, ge=1)
    fps: float | None = limit(None, gt=0)
    triangulation_weights: str = limit("confidence", choices=('confidence', 'usable'))
    ransac_threshold_px: float = limit(20.0, gt=0)
    refine: bool = False
    swaps: bool = False
    world_up: str = limit("z", choices=('z', 'y'))
    overlays: int = limit(4, ge=0)
    overlay_video: bool = False
    plot: bool = True
    frames: tuple[int, int] | None = None
    weights: str | None = None
    backbone: str = "blazepose"
    detector: str = "blazepose"
    detector_every: int = limit(0, ge=0)
    device: str = "cpu"
    seed: int = limit(0, ge=0)
    filter: FilterConfig = field(default_factory=FilterConfig)
    people: PeopleConfig = field(default_factory=PeopleConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.frames is not None and self.frames[0] > self.frames[1]:
            raise ConfigError(f"InferConfig.frames must be (first, last) with first <= last, got {self.frames!r}")


def check_filter(filter: FilterConfig, fps: float) -> None:
    """Rules of the temporal filter that need the frame rate (call once fps is known, before any work).

    A Butterworth filter needs an even order >= 2 and 0 < cutoff_hz < fps / 2 (the Nyquist frequency: above it
    the filter design fails or smooths nothing); interp_max_gap >= 0.
    """
    if not fps > 0:
        raise ConfigError(f"fps must be > 0, got {fps!r}")
    if filter.interp_max_gap < 0:
        raise ConfigError(f"filter.interp_max_gap must be >= 0, got {filter.interp_max_gap!r}")
    if filter.type != "butterworth":
        return
    if filter.order < 2 or filter.order % 2:
        raise ConfigError(f"filter.order must be even and >= 2 (zero-lag Butterworth), got {filter.order!r}")
    if not 0 < filter.cutoff_hz < fps / 2:
        raise ConfigError(f"filter.cutoff_hz must be > 0 and below half the frame rate ({fps / 2:g} Hz at {fps:g} "
                          f"fps), got {filter.cutoff_hz!r}")


def check_device(device: str) -> None:
    """A torch device name that exists here (``cuda`` without CUDA, ``mps`` without MPS, ``gpu`` are errors)."""
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        raise ConfigError(f"device {device!r} is not a torch device (cpu, cuda, cuda:1, mps)") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device {device!r}: CUDA is not available here; use --device cpu")
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise ConfigError(f"device {device!r}: only {torch.cuda.device_count()} CUDA device(s) here")
    if dev.type == "mps" and not torch.backends.mps.is_available():
        raise ConfigError(f"device {device!r}: MPS is not available here; use --device cpu")
    if dev.type not in ("cpu", "cuda", "mps"):
        raise ConfigError(f"device {device!r}: only cpu, cuda and mps are supported")
