"""Association across views: synthetic rigs with random people, missing views, false detections, one person."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from adafuse.errors import AdafuseError, ShapeError
from adafuse.people.association import Associator, affinity_matrix, associate, cluster

from adafuse.people.synthetic import detections, place_people, ring_cameras


def _truth_people(truth: np.ndarray, min_views: int = 2) -> list[tuple[int, ...]]:
    return sorted(tuple(truth[:, p]) for p in range(truth.shape[1]) if (truth[:, p] >= 0).sum() >= min_views)


def _found(people) -> list[tuple[int, ...]]:
    return sorted(tuple(p.indices.tolist()) for p in people)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(P=st.integers(1, 6), V=st.integers(2, 16), seed=st.integers(0, 10_000))
def test_random_people_and_rigs_are_grouped_exactly(P, V, seed):
    rng = np.random.default_rng(seed)
    cams = ring_cameras(V, radius=4.5, seed=seed)
    people = place_people(P, rng, spread=1.8, min_gap=0.9)
    cands, truth = detections(cams, people, rng, noise_px=2.0)
    found = associate(cands, cams)
    if V == 2:
        # two views cannot tell apart people lying on the same epipolar lines; every group must still be a true
        # person, and most people must be found
        true = set(_truth_people(truth))
        assert set(_found(found)) <= true
        assert len(found) >= len(true) - P // 2
    else:
        assert _found(found) == _truth_people(truth)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_missing_views(seed):
    rng = np.random.default_rng(seed)
    cams = ring_cameras(6, seed=seed)
    people = place_people(4, rng)
    cands, truth = detections(cams, people, rng, p_missing_view=0.3)
    assert _found(associate(cands, cams)) == _truth_people(truth)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), blob=st.booleans())
def test_false_detections_never_take_a_true_persons_place(seed, blob):
    # A false detection (a ghost person seen by one camera, or scattered keypoints) can agree by chance with
    # another one along the epipolar lines of two views: two views alone cannot reject such a pair. It must never
    # break up or replace a true person, and only pairs of false detections may form extra people.
    rng = np.random.default_rng(seed)
    cams = ring_cameras(6, seed=seed)
    cands, truth = detections(cams, place_people(4, rng), rng, p_missing_view=0.1, n_false=2, blob=blob)
    found = set(_found(associate(cands, cams)))
    true = set(_truth_people(truth))
    assert true <= found  # so no true candidate is in an extra group (a candidate is in one group at most)
    for extra in found - true:
        assert (np.asarray(extra) >= 0).sum() <= 3


def test_a_ghost_on_a_persons_rays_that_fits_far_worse_than_the_persons_views_is_not_kept():
    # found by the property above (seed 1024, blob False): view 5 misses the person seen as candidate 0 in view 0,
    # and one of view 5's false detections (a passer-by close to that camera) agrees with that person's five other
    # views along their epipolar lines. Its held-out error, about 56 px, is under reject_px (60 px) but about 17
    # times that of the person's other views among themselves (about 3 px).
    seed = 1024
    rng = np.random.default_rng(seed)
    cams = ring_cameras(6, seed=seed)
    cands, truth = detections(cams, place_people(4, rng), rng, p_missing_view=0.1, n_false=2, blob=False)
    (p,) = np.flatnonzero(truth[5] < 0)
    assert truth[0, p] == 0 and len(cands[5]) == 5  # the scene the property found: 3 people and 2 ghosts in view 5
    assert _found(associate(cands, cams)) == _truth_people(truth)
    # with the fixed threshold only, a false detection takes view 5 of that person
    loose = associate(cands, cams, outlier_ratio=None)
    ghost = next(q for q in loose if q.indices[0] == truth[0, p])
    assert ghost.indices[5] >= 0 and ghost.indices[5] not in truth[5]
    assert ghost.reprojection_error[5] > 4 * np.nanmedian(ghost.reprojection_error[:5])


@pytest.mark.parametrize("seed, blob", [(454, False), (490, False), (271, True), (1736, False)])
def test_a_true_view_paired_with_a_false_detection_goes_back_to_its_person(seed, blob):
    # found by the property: a true candidate and a false detection of another view agree best (two views always
    # agree along their epipolar lines), so the pair forms first and keeps the true view from its person, who is
    # seen by >= 4 other views (one candidate per view per person)
    rng = np.random.default_rng(seed)
    cams = ring_cameras(6, seed=seed)
    cands, truth = detections(cams, place_people(4, rng), rng, p_missing_view=0.1, n_false=2, blob=blob)
    found = set(_found(associate(cands, cams)))
    assert set(_truth_people(truth)) <= found
    for extra in map(np.asarray, found - set(_truth_people(truth))):  # made of false detections only
        assert not any(((extra >= 0) & (extra == truth[:, p])).any() for p in range(truth.shape[1]))


def test_a_camera_somewhat_worse_than_the_others_for_everyone_keeps_its_views():
    # Pose2Sim's cam03: its true views reach 35-44 px held-out, up to 2.9 times the other views' among themselves.
    # Here every camera has 8 px noise and one 22 px: the outlier check must not drop that camera's views (the
    # groups are those of reject_px alone), while a much stricter ratio would.
    same, stricter = [], []
    for seed in range(12):
        rng = np.random.default_rng(seed)
        cams = ring_cameras(4 + seed % 3, seed=seed)
        cands, truth = detections(cams, place_people(2, rng, min_gap=1.2), rng, noise_px=8.0)
        v = seed % len(cands)
        cands[v] = cands[v] + np.concatenate([rng.normal(0, 22.0, cands[v][..., :2].shape),
                                              np.zeros(cands[v][..., 2:].shape)], -1)
        loose = _found(associate(cands, cams, outlier_ratio=None))
        same.append(_found(associate(cands, cams)) == loose)
        stricter.append(_found(associate(cands, cams, outlier_ratio=2.0)) == loose)
    assert all(same)
    assert not all(stricter)


def test_triangulated_joints_are_near_the_truth():
    rng = np.random.default_rng(3)
    cams = ring_cameras(6)
    people = place_people(3, rng)
    cands, truth = detections(cams, people, rng, noise_px=1.0, p_missing_joint=0.0)
    for person in associate(cands, cams):
        p = int(np.flatnonzero((truth == person.indices[:, None]).all(0))[0])
        assert np.nanmax(np.linalg.norm(person.joints - people[p], axis=-1)) < 0.05
        assert person.n_views == (truth[:, p] >= 0).sum()
        assert np.isnan(person.reprojection_error[person.indices < 0]).all()


def test_one_person_and_nobody():
    rng = np.random.default_rng(1)
    cams = ring_cameras(4)
    cands, truth = detections(cams, place_people(1, rng), rng)
    found = associate(cands, cams)
    assert len(found) == 1 and found[0].indices.tolist() == truth[:, 0].tolist()
    assert found[0].score > 4  # four views, a fit better than the rejection threshold
    empty = [np.zeros((0, 15, 3))] * 4
    assert associate(empty, cams) == []
    # seen by one camera only: no 3D, no person
    one = [cands[0]] + [np.zeros((0, 15, 3))] * 3
    assert associate(one, cams) == []


def test_a_wrong_view_is_rejected_by_the_triangulation_check():
    rng = np.random.default_rng(5)
    cams = ring_cameras(5)
    people = place_people(2, rng, min_gap=1.5)
    cands, truth = detections(cams, people, rng, p_missing_joint=0.0)
    # view 0 shows only person 0 but with person 1's keypoints shifted onto a wrong place: it matches nobody
    bad = cands[0][truth[0, 0]].copy()
    bad[:, :2] += 150.0
    cands[0] = bad[None]
    found = associate(cands, cams)
    assert all(p.indices[0] == -1 for p in found)
    assert len(found) == 2


def test_affinity_is_small_for_the_same_person_and_large_for_others():
    rng = np.random.default_rng(2)
    cams = ring_cameras(4)
    cands, truth = detections(cams, place_people(2, rng, min_gap=1.5), rng, noise_px=0.0, p_missing_joint=0.0)
    cost, view = affinity_matrix(cands, cams)
    n0 = np.concatenate([[0], np.cumsum([len(c) for c in cands])])
    same = cost[n0[0] + truth[0, 0], n0[1] + truth[1, 0]]
    other = cost[n0[0] + truth[0, 0], n0[1] + truth[1, 1]]
    assert same < 1e-6 * 1000 and other > 10
    assert np.allclose(cost, cost.T)
    assert np.isinf(np.diag(cost)).all() and np.isinf(cost[view[:, None] == view[None, :]]).all()


def test_cluster_keeps_one_candidate_per_view():
    # nodes 0, 1 in view 0 and node 2 in view 1: both view-0 nodes agree with node 2, only the better one joins
    cost = np.array([[np.inf, np.inf, 1.0], [np.inf, np.inf, 2.0], [1.0, 2.0, np.inf]])
    groups = sorted(sorted(g) for g in cluster(cost, np.array([0, 0, 1]), max_px=10))
    assert groups == [[0, 2], [1]]


def test_cluster_needs_every_pair_to_agree():
    # 0-1 and 1-2 agree but 0-2 are far apart: 2 must not join the group {0, 1}
    cost = np.array([[np.inf, 1.0, 30.0], [1.0, np.inf, 2.0], [30.0, 2.0, np.inf]])
    groups = sorted(sorted(g) for g in cluster(cost, np.array([0, 1, 2]), max_px=10))
    assert groups == [[0, 1], [2]]


def test_bad_input_is_rejected():
    cams = ring_cameras(3)
    with pytest.raises(ShapeError, match="views"):
        associate([np.zeros((0, 15, 3))] * 2, cams)
    with pytest.raises(ShapeError, match=r"candidates\[1\]"):
        associate([np.zeros((1, 15, 3)), np.zeros((1, 15)), np.zeros((0, 15, 3))], cams)
    with pytest.raises(ShapeError, match="joint counts"):
        associate([np.zeros((1, 15, 3)), np.zeros((1, 12, 3)), np.zeros((0, 15, 3))], cams)
    with pytest.raises(AdafuseError, match="2 cameras"):
        Associator(cams[:1])
    with pytest.raises(AdafuseError, match="max_px"):
        Associator(cams, max_px=-1)
    with pytest.raises(AdafuseError, match="outlier_ratio"):
        Associator(cams, outlier_ratio=0.5)



def test_ghosts_that_agree_by_chance_but_have_no_persons_size_are_dropped():
    # one ghost right in front of every camera on its optical axis: cameras looking at one point see them on rays
    # through it, so they triangulate near it, as one person about three times too large
    cams = ring_cameras(6, radius=4.5, seed=0, distortion=False)
    C, ahead = cams.centers().numpy(), cams.R[:, 2].numpy()
    cands = []
    for v in range(6):
        X = place_people(1, np.random.default_rng(v), spread=0.01)[0]
        X = X - X[0] + C[v] + 1.5 * ahead[v]
        xy = cams[v].project(torch.from_numpy(X)).numpy()
        cands.append(np.concatenate([xy, np.ones((15, 1))], -1)[None])
    loose = Associator(cams, reject_px=500, max_extent_m=None)(cands)
    assert loose and max(p.n_views for p in loose) >= 3  # without the size check they form a person
    assert Associator(cams, reject_px=500)(cands) == []
