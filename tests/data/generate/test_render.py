"""The renderer against analytic projections: pixel convention, depth, distortion."""

import numpy as np
import pytest

pytest.importorskip("moderngl")

from adafuse.config.data import RigConfig  # noqa: E402
from adafuse.data.generate.mesh import Mesh, box  # noqa: E402
from adafuse.data.generate.render import Renderer  # noqa: E402
from adafuse.data.generate.rigs import RigCameras, look_at, make_rig, project  # noqa: E402


def _cam(W=64, H=48, dist=None):
    K = np.array([[50.0, 0, 30.5], [0, 52.0, 22.0], [0, 0, 1]])
    R, t = look_at(np.array([0.0, -3.0, 1.0]), np.array([0.0, 0.0, 1.0]))
    return RigCameras(K[None], R[None], t[None], np.zeros((1, 5)) if dist is None else np.asarray(dist)[None],
                      np.array([[W, H]], float), ("c",))


@pytest.fixture(scope="module")
def renderer():
    r = Renderer(64, 48)
    yield r
    r.release()


def test_depth_and_silhouette_match_projection(renderer):
    cams = _cam()
    m = box((0.0, 0.0, 1.0), (1.0, 0.4, 0.8), obj_id=5)  # front face at y = -0.2: camera z = 2.8
    renderer.upload(m)
    rgb, depth, ids = renderer.render(cams)
    inside = ids[0] == 5
    np.testing.assert_allclose(depth[0][inside], 2.8, atol=1e-3)
    assert (depth[0][~inside] == 0).all()
    # the silhouette is the projection of the front face's corners
    corners = np.array([[-0.5, -0.2, 0.6], [0.5, -0.2, 1.4]])
    (u0, v1), (u1, v0) = project(cams, corners)[0][0]
    vv, uu = np.nonzero(inside)
    assert abs(uu.min() - np.ceil(u0 - 0.5)) <= 1 and abs(uu.max() - np.floor(u1 - 0.5)) <= 1
    assert abs(vv.min() - np.ceil(v0 - 0.5)) <= 1 and abs(vv.max() - np.floor(v1 - 0.5)) <= 1
    assert rgb[0][inside].mean() > 20 and rgb[0][~inside].max() == 0


def test_distorted_render_follows_distorted_projection(renderer):
    cams = _cam(dist=[-0.5, 0.1, 0.002, -0.002, 0.0])
    # a small marker cube off-centre: its rendered centroid must be at its distorted projection
    c = np.array([1.2, 0.0, 1.7])
    m = Mesh.concat([box(c, (0.3, 0.02, 0.3), obj_id=3)])
    renderer.upload(m)
    _, depth, ids = renderer.render(cams)
    vv, uu = np.nonzero(ids[0] == 3)
    assert len(uu) > 4
    want = project(cams, c[None])[0][0, 0]
    und = project(RigCameras(cams.K, cams.R, cams.t, np.zeros((1, 5)), cams.size, cams.names), c[None])[0][0, 0]
    got = np.array([uu.mean(), vv.mean()])
    assert np.linalg.norm(got - want) < 1.0
    assert np.linalg.norm(want - und) > 2.0  # the distortion is visible at all


def test_rig_render_shapes(renderer):
    cams = make_rig(RigConfig(n_cameras=3), 64, np.random.default_rng(0))
    renderer.upload(box((0, 0, 0.9), (0.5, 0.5, 1.8), obj_id=1))
    rgb, depth, ids = renderer.render(cams)
    assert rgb.shape == (3, 64, 64, 3) and depth.shape == (3, 64, 64) and ids.shape == (3, 64, 64)
    assert ((ids == 1).sum((1, 2)) > 50).all()


def test_msaa_smooths_edges_but_keeps_depth_and_ids():
    from adafuse.data.generate.render import Lighting, random_lighting

    cams = _cam()
    m = box((0.1, 0.0, 1.0), (0.9, 0.4, 0.7), obj_id=5)
    plain, aa = Renderer(64, 48), Renderer(64, 48, msaa=4)
    try:
        for r in (plain, aa):
            r.upload(m)
        rgb0, d0, i0 = plain.render(cams)
        rgb1, d1, i1 = aa.render(cams)
        assert np.array_equal(d0, d1) and np.array_equal(i0, i1)  # labels never depend on anti-aliasing
        levels = lambda img: len(np.unique(img[0].reshape(-1, 3), axis=0))  # noqa: E731
        assert levels(rgb1) > levels(rgb0)  # edge pixels get in-between values
        # the default Lighting is the fixed light of the plain render call
        _, d2, _ = plain.render(cams, lighting=Lighting())
        assert np.array_equal(plain.render(cams, lighting=Lighting())[0], rgb0) and np.array_equal(d2, d0)
        light = random_lighting(np.random.default_rng(1), (0.3, 0.2, 1.0), 0.35)
        rgb3, d3, i3 = plain.render(cams, lighting=light)
        assert not np.array_equal(rgb3, rgb0) and np.array_equal(d3, d0) and np.array_equal(i3, i0)
        assert rgb3[0][i0[0] == 5].mean() > 20  # lit, not black
    finally:
        plain.release()
        aa.release()
