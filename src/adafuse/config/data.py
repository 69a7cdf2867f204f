"""Defaults for the synthetic dataset generator (``adafuse generate``) and the dataset loader.

Every random choice of the generator is drawn from ``numpy.random.default_rng((seed, sequence, ...))``, so the
same config gives identical annotations whatever the number of workers or interruptions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from adafuse.config.base import Checked, check_order, limit
from adafuse.errors import ConfigError


@dataclass(frozen=True)
class RigConfig(Checked):
    """A camera rig around the person.

    The named rig ``occlusion-person`` is the paper's: 8 cameras every 45 degrees on a 2 m circle, alternating
    0.9 m and 2.3 m high, all looking at the person. The other fields make parametric rigs.

    Attributes:
        name: label stored in the annotations.
        n_cameras: number of views.
        radius: circle radius in metres; ``radius_jitter`` adds uniform +- metres per camera.
        heights: camera heights in metres, cycled over the cameras (0.9, 2.3, 0.9, ...).
        height_jitter: uniform +- metres per camera.
        azimuth_offset_deg: azimuth of camera 0 (degrees, around the vertical axis).
        random_azimuth: draw the azimuth of camera 0 per sequence.
        azimuth_jitter_deg: uniform +- degrees per camera (0: evenly spaced).
        target_height: height of the point the cameras look at (metres above the floor).
        look_jitter: uniform +- metres of the look-at point per camera.
        roll_jitter_deg: uniform +- degrees of roll per camera.
        fov_deg: horizontal field of view of the undistorted image (degrees), ``fov_jitter_deg`` +- per camera.
        principal_jitter: uniform +- fraction of the image size of the principal point offset.
        aspect: image height / width.
        distortion: OpenCV k1, k2, p1, p2, k3 for every camera; ``distortion_jitter`` scales a uniform +- draw
            of (k1, k2, p1, p2, k3) = jitter * (0.2, 0.05, 0.002, 0.002, 0.0).
    """

    name: str = "occlusion-person"
    n_cameras: int = limit(8, ge=2)
    radius: float = limit(2.0, gt=0)
    radius_jitter: float = limit(0.0, ge=0)
    heights: tuple[float, ...] = (0.9, 2.3)
    height_jitter: float = limit(0.0, ge=0)
    azimuth_offset_deg: float = 0.0
    random_azimuth: bool = False
    azimuth_jitter_deg: float = limit(0.0, ge=0)
    target_height: float = 0.9
    look_jitter: float = limit(0.0, ge=0)
    roll_jitter_deg: float = limit(0.0, ge=0)
    fov_deg: float = limit(75.0, gt=0, lt=180)
    fov_jitter_deg: float = limit(0.0, ge=0)
    principal_jitter: float = limit(0.0, ge=0, lt=0.5)
    aspect: float = limit(1.0, gt=0)
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    distortion_jitter: float = limit(0.0, ge=0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.radius_jitter >= self.radius:
            raise ConfigError(f"RigConfig.radius_jitter must be < radius ({self.radius:g}), got {self.radius_jitter!r}")
        if self.fov_jitter_deg >= min(self.fov_deg, 180 - self.fov_deg):
            raise ConfigError(f"RigConfig.fov_jitter_deg must keep fov_deg +- jitter inside (0, 180), got "
                              f"{self.fov_jitter_deg!r}")
        if not self.heights:
            raise ConfigError("RigConfig.heights must hold at least one height")


@dataclass(frozen=True)
class SceneConfig(Checked):
    """Room and furniture occluders.

    Attributes:
        room_half_size: (min, max) half width of the square-ish room in metres (cameras are inside it).
        wall_height: metres.
        n_between: (min, max) occluders placed between the person and a randomly chosen camera.
        n_elsewhere: (min, max) occluders placed at random in the room (clutter, background).
        between_gap: (min, max) metres between an in-between occluder and the farthest reach of the person's
            sequence towards that camera (plus ``clearance``).
        clearance: minimum horizontal distance in metres between an occluder and any body point of the
            sequence (and any camera), so nothing intersects.
        kinds: furniture kinds to draw from.
        between_kinds: kinds for the in-between occluders; ``between_max_height`` metres caps their height (tall
            ones hide the whole person, which the paper's scenes rarely do).
    """

    room_half_size: tuple[float, float] = limit((3.0, 4.5), gt=0)
    wall_height: float = limit(3.0, gt=0)
    n_between: tuple[int, int] = limit((2, 3), ge=0)
    n_elsewhere: tuple[int, int] = limit((1, 3), ge=0)
    between_gap: tuple[float, float] = limit((0.0, 0.5), ge=0)
    clearance: float = limit(0.12, ge=0)
    kinds: tuple[str, ...] = ("sofa", "desk", "chair", "cabinet", "box", "table")
    between_kinds: tuple[str, ...] = ("sofa", "desk", "cabinet", "box")
    between_max_height: float = limit(1.5, gt=0)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_order(self, "room_half_size", "n_between", "n_elsewhere", "between_gap")


@dataclass(frozen=True)
class RenderConfig(Checked):
    """How the frames look (never what is annotated: joints, boxes, depth and occlusion labels do not depend on it).

    Attributes:
        msaa: multisample anti-aliasing samples for the RGB image (0: off). Depth and object ids are always
            rendered without it, so occlusion labels are the same either way.
        left_right_marks: different colours on the person's left and right side (shoes, sleeves, trouser legs)
            and a front marker (a chest patch, dark eyes), so a network can tell left from right and front from
            back.
        lighting: ``varied`` (a tinted key light of random strength, a fill light and camera-side light drawn per
            sequence) or ``fixed`` (one white key light, as datasets made before these options).
    """

    msaa: int = limit(4, ge=0, le=16)
    left_right_marks: bool = True
    lighting: str = limit("varied", choices=("varied", "fixed"))


# Datasets made before RenderConfig existed (their index.json has no "render" key) were rendered like this.
LEGACY_RENDER = RenderConfig(msaa=0, left_right_marks=False, lighting="fixed")


@dataclass(frozen=True)
class GenerateConfig(Checked):
    """``adafuse generate`` settings.

    Attributes:
        seed: the only source of randomness.
        frames: number of multi-view frames.
        sequence_length: frames per sequence (one subject, scene, rig and motion segment each).
        fps: (min, max) sampling rate of a sequence's frames from the 30-60 Hz mocap, frames per second.
        size: image width in pixels (height = size * rig.aspect).
        body: ``mesh`` (realistic skinned bodies) or ``capsule`` (fast primitives, for tests).
        occlusion_threshold: metres; a joint is occluded in a view when the rendered depth at its pixel differs
            from its own depth by more than this (the paper's 0.30 m).
        val_fraction: fraction of the sequences put in the validation split (by sequence).
        person_offset: metres; uniform +- horizontal offset of the person's mean position from the rig centre.
        mirror_prob: per sequence, the probability of playing its clip mirrored (``motion.mirror_frames``: the
            left limbs do what the right ones did), doubling the motions; 0 draws nothing, so datasets made
            before this option are continued unchanged.
        jpeg_quality: 0-100.
        depth: also write depth maps (16-bit PNG, millimetres).
        rig: the camera rig.
        scene: the room and occluders.
        render: how the frames look (anti-aliasing, left/right marks, lighting).
    """

    seed: int = limit(0, ge=0)
    frames: int = limit(2000, ge=1)
    sequence_length: int = limit(20, ge=1)
    fps: tuple[float, float] = limit((10.0, 25.0), gt=0)
    size: int = limit(256, ge=16)
    body: str = limit("mesh", choices=('mesh', 'capsule'))
    occlusion_threshold: float = limit(0.30, gt=0)
    val_fraction: float = limit(0.25, ge=0, le=1)
    person_offset: float = limit(0.25, ge=0)
    mirror_prob: float = limit(0.0, ge=0, le=1)
    jpeg_quality: int = limit(90, ge=0, le=100)
    depth: bool = False
    rig: RigConfig = field(default_factory=RigConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    render: RenderConfig = field(default_factory=RenderConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_order(self, "fps")


# Named rigs for ``--rig NAME`` (anything else is read as a TOML/YAML file of RigConfig fields).
RIGS: dict[str, RigConfig] = {
    "occlusion-person": RigConfig(),
    "ring4": RigConfig(name="ring4", n_cameras=4, heights=(1.6,), radius=2.5, random_azimuth=True),
    "ring6": RigConfig(name="ring6", n_cameras=6, heights=(1.2, 2.0), radius=2.5, random_azimuth=True),
    "random": RigConfig(
        name="random", n_cameras=6, radius=2.6, radius_jitter=0.6, heights=(1.5,), height_jitter=1.0,
        random_azimuth=True, azimuth_jitter_deg=20.0, look_jitter=0.2, roll_jitter_deg=3.0, fov_deg=70.0,
        fov_jitter_deg=10.0, principal_jitter=0.03, distortion_jitter=1.0,
    ),
}
