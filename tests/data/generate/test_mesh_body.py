"""Realistic bodies: retargeting keeps bone lengths, follows the DeepMimic limb directions, keeps the feet on the
floor, and the joints lie inside the rendered body."""

import numpy as np
import pytest

from adafuse.data.generate import mesh_body, motion
from adafuse.data.generate.body import side_color
from adafuse.data.joints import OCCLUSION_PERSON, OCCLUSION_PERSON_BONES

if mesh_body.asset_path() is None:
    pytest.skip("no body assets (python -m adafuse.data.generate.mesh_body needs anny)", allow_module_level=True)

LIMBS = [(1, 2), (2, 3), (4, 5), (5, 6), (9, 10), (10, 11), (12, 13), (13, 14)]


@pytest.fixture(scope="module")
def assets():
    return mesh_body.load_assets()


@pytest.mark.parametrize("clip, mirror", [("walk", False), ("cartwheel", False), ("getup_faceup", False),
                                         ("walk", True), ("cartwheel", True)])
def test_retargeting(assets, clip, mirror):
    c = motion.load_clip(clip)
    frames = motion.mirror_frames(c.frames[::10]) if mirror else c.frames[::10]
    pose = motion.forward_kinematics(frames)
    body = mesh_body.MeshBody(np.random.default_rng(7), assets=assets)
    bf = body.frames(pose)
    j = bf.joints
    assert j.shape == (len(pose.positions), 15, 3)
    for a, b in OCCLUSION_PERSON_BONES:
        length = np.linalg.norm(j[:, a] - j[:, b], axis=-1)
        assert length.max() - length.min() < 1e-9, (OCCLUSION_PERSON[a], OCCLUSION_PERSON[b])
    dm = pose.joints15()
    for a, b in LIMBS:  # the limbs point where DeepMimic's point
        u, v = j[:, b] - j[:, a], dm[:, b] - dm[:, a]
        cos = (u * v).sum(-1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)
        assert cos.min() > 0.9999, (OCCLUSION_PERSON[a], OCCLUSION_PERSON[b])
    low = np.array([bf.mesh(i).vertices[:, 2].min() for i in range(len(j))])
    assert np.percentile(low, 5) > -0.02 and np.percentile(low, 5) < 0.02  # touches the floor, not below
    # each joint is inside the body: within 25 cm of the surface, with vertices on all sides
    for i in range(0, len(j), 5):
        v = bf.mesh(i).vertices
        d = np.linalg.norm(v[None] - j[i][:, None], axis=-1)
        assert d.min(1).max() < 0.25
        for k in range(15):
            near = v[d[k] < 0.3] - j[i, k]
            assert (near.max(0) > 0).all() and (near.min(0) < 0).all(), OCCLUSION_PERSON[k]


def test_bodies_vary(assets):
    heights = assets.vertices[:, :, 2].max(1) - assets.vertices[:, :, 2].min(1)
    assert heights.max() - heights.min() > 0.15
    colors = {tuple(mesh_body.MeshBody(np.random.default_rng(s), assets=assets).color[0]) for s in range(6)}
    assert len(colors) == 6


def test_mesh_body_frames_label_the_person():
    pytest.importorskip("moderngl")
    from adafuse.config.data import GenerateConfig
    from adafuse.data.generate import generator
    from adafuse.data.generate.mesh import PERSON_ID, Mesh
    from adafuse.data.generate.render import Renderer

    cfg = GenerateConfig(seed=11, frames=2, sequence_length=2, size=96, body="mesh")
    seq = generator.plan(cfg)[0]
    st = generator.setup_sequence(cfg, seq)
    r = Renderer(96, 96)
    hits = total = 0
    for k in range(seq.n_frames):
        r.upload(Mesh.concat([st.scene.mesh, st.body_frames.mesh(k)]))
        _, depth, ids = r.render(st.cams, st.scene.light_dir, st.scene.ambient)
        j2d, jc = generator.project(st.cams, st.body_frames.joints[k])
        inside, occ, d = generator.occlusion_labels(j2d, jc, depth, cfg.occlusion_threshold)
        vis = inside & ~occ
        uv = np.floor(j2d + 0.5).astype(int)
        v_idx, j_idx = np.nonzero(vis)
        hits += int((ids[v_idx, uv[v_idx, j_idx, 1], uv[v_idx, j_idx, 0]] == PERSON_ID).sum())
        total += len(v_idx)
        # the surface at a visible joint's pixel is in front of the joint (the joint is inside the body)
        assert (d[vis] <= jc[..., 2][vis] + 1e-3).mean() > 0.97
    r.release()
    assert total > 100 and hits / total > 0.97


def test_left_right_marks_keep_the_body_and_colour_the_left_side(assets):
    plain = mesh_body.MeshBody(np.random.default_rng(11), assets=assets)
    marked = mesh_body.MeshBody(np.random.default_rng(11), assets=assets, marks=True)
    assert plain.shape == marked.shape
    left_shoe = (assets.region == 3) & (assets.side > 0)
    right_shoe = (assets.region == 3) & (assets.side < 0)
    assert left_shoe.any() and right_shoe.any() and assets.front_mark.any() and assets.eyes.any()
    np.testing.assert_array_equal(plain.color[right_shoe], marked.color[right_shoe])  # the right side as before
    diff = np.abs(marked.color[left_shoe].mean(0) - marked.color[right_shoe].mean(0)).sum()
    assert diff > 0.15  # the left shoe stands out
    assert (marked.color[assets.eyes] < 0.1).all()


def test_side_color_is_unlike_the_colour():
    rng = np.random.default_rng(0)
    for c in np.random.default_rng(1).uniform(0, 1, (20, 3)):
        s = side_color(c, rng)
        assert s.shape == (3,) and (s >= 0).all() and (s <= 1).all()
        assert np.abs(s - c).sum() > 0.15
