"""Camera rigs."""

import numpy as np
import pytest
import torch

from adafuse.config.data import RIGS, RigConfig
from adafuse.data.generate.rigs import make_rig, project, resolve_rig
from adafuse.errors import ConfigError


def test_occlusion_person_rig():
    cams = make_rig(RIGS["occlusion-person"], 256, np.random.default_rng(0))
    c = cams.centers
    assert c.shape == (8, 3)
    np.testing.assert_allclose(np.linalg.norm(c[:, :2], axis=1), 2.0, atol=1e-9)
    np.testing.assert_allclose(c[:, 2], [0.9, 2.3] * 4, atol=1e-9)
    az = np.degrees(np.arctan2(c[:, 1], c[:, 0])) % 360
    np.testing.assert_allclose(np.diff(az), 45.0, atol=1e-6)
    # every camera looks at the person: the look-at point projects to the image centre
    px, xc = project(cams, np.array([[0.0, 0.0, 0.9]]))
    np.testing.assert_allclose(px[:, 0], np.full((8, 2), 127.5), atol=1e-6)
    assert (xc[:, 0, 2] > 0).all()
    # upright: world up points to image up (negative y) for every camera
    up = project(cams, np.array([[0.0, 0.0, 1.2]]))[0][:, 0, 1]
    assert (up < 127.5).all()


def test_parametric_rig_matches_cameras_project():
    cfg = RIGS["random"]
    cams = make_rig(cfg, 200, np.random.default_rng(5))
    assert len(cams.K) == cfg.n_cameras and np.any(cams.dist != 0)
    X = np.random.default_rng(1).normal([0, 0, 1], 0.4, (20, 3))
    ours, _ = project(cams, X)
    theirs = cams.to_cameras().project(torch.as_tensor(X, dtype=torch.float32).expand(cfg.n_cameras, 20, 3))
    np.testing.assert_allclose(ours, theirs.numpy(), atol=2e-3)
    for R in cams.R:
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)


def test_rig_from_file_and_errors(tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text('name = "tri"\nn_cameras = 3\nradius = 3.0\nheights = [1.0]\n')
    cfg = resolve_rig(str(p))
    assert cfg == RigConfig(name="tri", n_cameras=3, radius=3.0, heights=(1.0,))
    with pytest.raises(ConfigError, match="unknown rig"):
        resolve_rig("nope")
    with pytest.raises(ConfigError, match="n_cameras"):
        make_rig(RigConfig(n_cameras=0), 64, np.random.default_rng(0))
