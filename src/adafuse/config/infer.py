"""Defaults of ``adafuse infer`` (3D poses from your own calibrated cameras)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class FilterConfig:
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

    type: str = "none"
    order: int = 4
    cutoff_hz: float = 6.0
    interp_max_gap: int = 10
    interp_kind: str = "cubic"
    max_speed_m_s: float = 10.0
    one_euro_min_cutoff_hz: float = 1.0
    one_euro_beta: float = 10.0
    kalman_accel_m_s2: float = 20.0
    kalman_noise_m: float = 0.01


@dataclass(frozen=True)
class InferConfig:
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
    person: how one person is chosen per view when several are detected: ``multiview`` (the combination across
        views that triangulates with the lowest reprojection error, as Pose2Sim associates), ``largest``,
        ``confident`` or ``previous`` (closest to the projection of the previous frame's 3D pose).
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
    detector_every: in video/image mode, run the person detector on every N-th frame and whenever tracking from
        the previous 3D pose is lost (0: only when lost).
    device: torch device for the backbone and fusion.
    seed: RANSAC sampling seed.
    """

    method: str = "auto"
    joints: str = "input"
    skeleton: str = "auto"
    person: str = "multiview"
    association_max_px: float = 60.0
    min_confidence: float = 0.3
    heatmap_size: tuple[int, int] = (64, 64)
    sigma: float = 2.0
    box_padding: float = 1.25
    batch_size: int = 8
    fps: float | None = None
    triangulation_weights: str = "confidence"
    ransac_threshold_px: float = 20.0
    refine: bool = False
    swaps: bool = False
    world_up: str = "z"
    overlays: int = 4
    overlay_video: bool = False
    plot: bool = True
    frames: tuple[int, int] | None = None
    weights: str | None = None
    detector_every: int = 0
    device: str = "cpu"
    seed: int = 0
    filter: FilterConfig = field(default_factory=FilterConfig)


METHODS = ("auto", "adafuse", "scorefuse", "heuristicfuse", "nofuse", "ransac", "nofuse_weighted", "dlt", "pose2sim",
           "scorefuse+ransac", "adafuse+ransac", "adafuse+exclusion")  # "auto" + adafuse.engine.METHODS
PERSON_SELECTIONS = ("multiview", "largest", "confident", "previous")
JOINT_SETS = ("input", "occlusion_person")
