"""DeepMimic clips and our forward kinematics."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adafuse.data.generate import motion
from adafuse.data.joints import OCCLUSION_PERSON_BONES


def test_fk_matches_pybullet():
    pybullet = pytest.importorskip("pybullet")
    clip = motion.load_clip("cartwheel")
    frames = clip.frames[::16]
    pose = motion.forward_kinematics(frames)
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        h = pybullet.loadURDF(str(motion.data_path() / "humanoid" / "humanoid.urdf"), [0, 0, 0], globalScaling=0.25,
                              physicsClientId=cid)
        names = {pybullet.getJointInfo(h, j, physicsClientId=cid)[1].decode(): j
                 for j in range(pybullet.getNumJoints(h, physicsClientId=cid))}
        xyzw = lambda q: [q[1], q[2], q[3], q[0]]  # noqa: E731
        for k, f in enumerate(frames):
            pybullet.resetBasePositionAndOrientation(h, f[1:4], xyzw(f[4:8]), physicsClientId=cid)
            col = 8
            for name in motion.FRAME_ORDER:
                if motion.LINKS[motion.LINK_INDEX[name]][3] == "sphere":
                    pybullet.resetJointStateMultiDof(h, names[name], xyzw(f[col:col + 4]), physicsClientId=cid)
                    col += 4
                else:
                    pybullet.resetJointState(h, names[name], f[col], physicsClientId=cid)
                    col += 1
            for i, (link, *_r) in enumerate(motion.LINKS[1:], start=1):
                theirs = np.array(pybullet.getLinkState(h, names[link], computeForwardKinematics=True,
                                                        physicsClientId=cid)[4])
                ours = motion.Y_UP_TO_Z_UP.T @ pose.positions[k, i]
                np.testing.assert_allclose(ours, theirs, atol=1e-5, err_msg=f"frame {k} link {link}")
    finally:
        pybullet.disconnect(cid)


@pytest.mark.parametrize("name", motion.CLIP_NAMES)
def test_bone_lengths_constant_and_feet_on_floor(name):
    clip = motion.load_clip(name)
    times = np.linspace(0, clip.duration, 57)  # interpolated frames too
    pose = motion.forward_kinematics(motion.sample_frames(clip, times))
    j = pose.joints15()
    for a, b in OCCLUSION_PERSON_BONES:
        length = np.linalg.norm(j[:, a] - j[:, b], axis=-1)
        assert length.max() - length.min() < 1e-6, (name, a, b)
    floor = motion.clip_floor_offset(name)
    lowest = (motion.foot_points(pose)[..., 2] - floor).min(1)
    assert np.percentile(lowest, 2) > -0.04, lowest  # soles do not sink into the floor
    if name not in ("crawl", "roll", "getup_facedown", "getup_faceup"):
        # on their feet: a sole touches the floor on a typical frame
        assert np.median(lowest) < 0.07, lowest


def test_sample_frames_hits_keyframes():
    clip = motion.load_clip("walk")
    got = motion.sample_frames(clip, clip.times[[0, 5, 17]])
    want = clip.frames[[0, 5, 17]]
    # quaternions may flip sign; compare rotations through FK instead
    np.testing.assert_allclose(motion.forward_kinematics(got).positions, motion.forward_kinematics(want).positions,
                               atol=1e-9)


def test_bad_frames_shape():
    with pytest.raises(ValueError, match="frames"):
        motion.forward_kinematics(np.zeros((3, 43)))


def _random_frames(seed: int, n: int = 5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    f = np.zeros((n, 44))
    f[:, 0] = 1 / 30
    f[:, 1:4] = rng.normal(0, 1, (n, 3))
    col = 4
    for kind in ["sphere"] + [motion.LINKS[motion.LINK_INDEX[m]][3] for m in motion.FRAME_ORDER]:
        w = 4 if kind == "sphere" else 1
        f[:, col:col + w] = rng.normal(0, 1, (n, w)) if w == 4 else rng.uniform(-2, 2, (n, 1))
        col += w
    assert col == 44
    return f


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_mirrored_frames_give_the_mirror_image_pose(seed):
    from adafuse.data.joints import OCCLUSION_PERSON, flip_permutation

    f = _random_frames(seed)
    a, b = motion.forward_kinematics(f), motion.forward_kinematics(motion.mirror_frames(f))
    M = np.diag([1.0, -1.0, 1.0])  # the DeepMimic z -> -z mirror in our z-up world (y -> -y)
    swap = [motion.LINK_INDEX[n.replace("right_", "#").replace("left_", "right_").replace("#", "left_")]
            for n, *_ in motion.LINKS]
    np.testing.assert_allclose(b.positions, a.positions[:, swap] @ M, atol=1e-9)
    # link axes: mirrored in the world, and each link's own frame (DeepMimic's, lateral z) mirrored too
    np.testing.assert_allclose(b.rotations, M @ a.rotations[:, swap] @ np.diag([1.0, 1.0, -1.0]), atol=1e-9)
    perm = flip_permutation(OCCLUSION_PERSON)
    np.testing.assert_allclose(b.joints15(), a.joints15()[:, perm] @ M, atol=1e-9)
    np.testing.assert_allclose(motion.mirror_frames(motion.mirror_frames(f)), f, atol=0)


def test_a_mirrored_walk_is_not_the_walk():
    f = motion.load_clip("walk").frames[:20]
    a, b = motion.forward_kinematics(f).joints15(), motion.forward_kinematics(motion.mirror_frames(f)).joints15()
    assert np.abs(a - b).max() > 0.1
