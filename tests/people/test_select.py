"""Choosing the subject: a static bystander is not picked over the moving subject; ties by motion."""

from __future__ import annotations

import numpy as np

from adafuse.people.select import select_subject
from adafuse.people.tracking import track


def _trial(T, subject_views, bystander_views, subject_speed=0.03):
    roots, views = [], []
    for t in range(T):
        roots.append(np.array([[t * subject_speed, 0.0, 0.9], [0.0, 3.0, 0.9]]))
        views.append(np.array([subject_views, bystander_views]))
    return track(roots), views, roots


def test_static_bystander_seen_by_more_cameras_is_not_picked():
    tr, views, roots = _trial(50, subject_views=3, bystander_views=4)
    choice = select_subject(tr, views, roots)
    assert choice.id == 0 and choice.n_seen == 2
    assert choice.static.tolist() == [False, True]
    assert choice.camera_frames.tolist() == [150, 200]
    assert "static bystander" in choice.reason


def test_a_barely_seen_mover_does_not_beat_a_well_seen_still_subject():
    # the moving one is seen in 2 camera-frames per frame for 10 frames only (< half the still one's)
    roots = [np.array([[0.0, 0.0, 0.9]] + ([[t * 0.05, 2.0, 0.9]] if t < 10 else [])) for t in range(50)]
    views = [np.array([4] + ([2] if t < 10 else [])) for t in range(50)]
    choice = select_subject(track(roots), views, roots)
    assert choice.id == 0


def test_ties_go_to_the_one_that_moves_most_then_the_largest():
    roots = [np.array([[t * 0.01, 0.0, 0.9], [t * 0.03, 2.0, 0.9]]) for t in range(40)]
    views = [np.array([4, 4]) for _ in range(40)]
    tr = track(roots)
    assert select_subject(tr, views, roots).id == 1
    still = [np.array([[0.0, 0.0, 0.9], [0.0, 2.0, 0.9]]) for _ in range(40)]
    sizes = [np.array([100.0, 300.0]) for _ in range(40)]
    tr2 = track(still)
    assert select_subject(tr2, views, still, sizes).id == 1
    assert np.allclose(select_subject(tr2, views, still, sizes).size, [100, 300])


def test_nobody():
    tr = track([np.zeros((0, 3))] * 3)
    choice = select_subject(tr, [np.zeros(0)] * 3, [np.zeros((0, 3))] * 3)
    assert choice.id is None and choice.n_seen == 0
