"""Synthetic multi-person scenes: lanes keep apart, occlusion flags follow the geometry, truth indexes candidates."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adafuse.errors import AdafuseError
from adafuse.people.synthetic import REST, detect, posed, ring_cameras, walking_people


@settings(max_examples=15, deadline=None)
@given(P=st.integers(1, 4), seed=st.integers(0, 10_000))
def test_walkers_keep_apart_stay_inside_and_move(P, seed):
    rng = np.random.default_rng(seed)
    w = walking_people(80, P, rng, spread=1.8, min_gap=0.7)
    assert w.shape == (80, P, 15, 3)
    root = w[:, :, 0, :2]
    assert (np.abs(root) <= 1.8 + 1e-9).all()
    if P > 1:
        d = np.linalg.norm(root[:, :, None] - root[:, None], axis=-1) + np.eye(P) * 1e9
        assert d.min() >= 0.7 - 1e-9
    step = np.linalg.norm(np.diff(root, axis=0), axis=-1)
    assert (step <= 0.04 + 1e-9).all() and (step.mean(0) > 0.005).all()
    # bodies keep their shape: every bone length is constant over time (limbs swing, they do not stretch)
    hip_knee = np.linalg.norm(w[:, :, 1] - w[:, :, 2], axis=-1)
    assert np.ptp(hip_knee, axis=0).max() < 1e-9


def test_still_people_do_not_move_and_crowded_floors_are_refused():
    w = walking_people(30, 3, np.random.default_rng(0), still=1)
    assert np.ptp(w[:, 2, 0], axis=0).max() == 0 and np.ptp(w[:, 0, 0], axis=0).max() > 0.1
    with pytest.raises(AdafuseError, match="lanes"):
        walking_people(10, 6, np.random.default_rng(0), spread=0.5, min_gap=1.0)


def test_posed_keeps_the_rest_shape_when_standing():
    X = posed(np.pi / 2, 1.0, np.array([1.0, 2.0]))
    assert np.allclose(X[:, 2], REST[:, 2])
    assert np.allclose(np.linalg.norm(X - X[0], axis=-1), np.linalg.norm(REST - REST[0], axis=-1))


def test_a_person_behind_another_is_flagged_occluded_only_where_hidden():
    cams = ring_cameras(4, radius=4.0, distortion=False)
    C = cams.centers().numpy()
    d = C[0, :2] / np.linalg.norm(C[0, :2])  # towards camera 0 on the floor
    near = posed(0.0, 1.0, 1.5 * d)  # between camera 0 and the far person
    far = posed(0.0, 1.0, -0.5 * d)
    det = detect(cams, np.stack([near, far]), np.random.default_rng(0), p_missing_joint=0.0, min_joints=0)
    assert det.occluded[0, 1].mean() > 0.4  # camera 0 sees the far person behind the near one
    assert not det.occluded[0, 0].any()
    # the camera opposite sees it the other way round
    assert det.occluded[2, 0].mean() > 0.2 and not det.occluded[2, 1].any()
    assert not det.occluded[[1, 3]].any()  # the side cameras see both
    for v in range(4):
        for p in range(2):
            k = det.truth[v, p]
            if k >= 0:
                c = det.candidates[v][k]
                ok = c[:, 2] > 0
                assert (c[ok & det.occluded[v, p], 2] <= 0.5).all() and (c[ok & ~det.occluded[v, p], 2] >= 0.5).all()


def test_truth_indexes_the_shuffled_candidates():
    cams = ring_cameras(5, radius=4.5, seed=3)
    rng = np.random.default_rng(3)
    people = walking_people(1, 3, rng)[0]
    det = detect(cams, people, rng, noise_px=0.0, p_missing_joint=0.0, n_false=1, occlusion=False)
    proj = cams.project(__import__("torch").from_numpy(people.reshape(1, -1, 3)).expand(5, -1, -1)).numpy()
    proj = proj.reshape(5, 3, 15, 2)
    for v in range(5):
        assert len(det.candidates[v]) == (det.truth[v] >= 0).sum() + 1
        for p in range(3):
            if det.truth[v, p] >= 0:
                assert np.allclose(det.candidates[v][det.truth[v, p], :, :2], proj[v, p])
