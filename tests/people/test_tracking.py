"""Tracking across frames: stable IDs, people entering, leaving, hidden for a few frames; segments."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adafuse.errors import AdafuseError, ShapeError
from adafuse.people.tracking import Tracks, root_positions, track


def _walkers(T: int, P: int, rng: np.random.Generator) -> np.ndarray:
    """(T, P, 3) people walking straight at 0.02-0.06 m/frame from start points >= 1 m apart."""
    starts = np.stack([np.array([1.5 * p, rng.uniform(-1, 1), 0.9]) for p in range(P)])
    vel = np.concatenate([rng.uniform(-0.04, 0.04, (P, 2)), np.zeros((P, 1))], 1)
    return starts[None] + np.arange(T)[:, None, None] * vel[None]


@settings(max_examples=30, deadline=None)
@given(P=st.integers(1, 5), seed=st.integers(0, 10_000))
def test_shuffled_walkers_keep_their_ids(P, seed):
    rng = np.random.default_rng(seed)
    pos = _walkers(40, P, rng)
    perms = [rng.permutation(P) for _ in range(40)]
    tracks = track([pos[t][perms[t]] for t in range(40)])
    assert tracks.n_ids == P
    table = tracks.table()
    for t in range(40):  # ID i is always the same true person
        true_of_id = perms[t][table[t]]
        assert (true_of_id == perms[0][table[0]]).all()


def test_hidden_for_a_few_frames_keeps_the_id_and_longer_gets_a_new_one():
    rng = np.random.default_rng(0)
    pos = _walkers(30, 2, rng)
    frames = [pos[t] if not 10 <= t < 15 else pos[t][:1] for t in range(30)]  # person 1 hidden 5 frames
    tr = track(frames, max_missed=5)
    assert tr.n_ids == 2
    assert tr.segments()[1] == [(0, 9), (15, 29)]
    assert tr.segments()[0] == [(0, 29)]
    tr2 = track(frames, max_missed=3)
    assert tr2.n_ids == 3 and tr2.segments()[2] == [(15, 29)]


def test_people_enter_and_leave():
    rng = np.random.default_rng(1)
    pos = _walkers(20, 3, rng)
    frames = [pos[t][[p for p in range(3) if (p != 2 or t >= 5) and (p != 0 or t < 12)]] for t in range(20)]
    tr = track(frames, max_missed=2)
    assert tr.n_ids == 3
    seg = tr.segments()
    assert seg[0] == [(0, 11)] and seg[1] == [(0, 19)] and seg[2] == [(5, 19)]
    assert tr.frames_present().tolist() == [12, 20, 15]


def test_constant_velocity_prediction_resolves_crossing_paths():
    # two people cross at 0.1 m/frame, 0.3 m apart at closest approach; nearest-neighbour on positions alone
    # would swap them if one is missed at the crossing
    T = 21
    a = np.stack([np.linspace(-1, 1, T), np.full(T, 0.15), np.full(T, 0.9)], 1)
    b = np.stack([np.linspace(1, -1, T), np.full(T, -0.15), np.full(T, 0.9)], 1)
    frames = [np.stack([a[t], b[t]]) if t != 10 else b[t][None] for t in range(T)]
    tr = track(frames, max_distance=0.25)
    assert tr.n_ids == 2
    table = tr.table()
    assert (table[:, 0] == 0).sum() == T - 1  # ID 0 is always a (index 0 of its frame)
    assert table[10, 1] == 0 and table[11, 1] == 1


def test_nan_roots_and_empty_frames():
    tr = track([np.zeros((0, 3)), np.array([[0.0, 0, 1], [np.nan, 0, 0]]), np.array([[0.01, 0, 1]])])
    assert [i.tolist() for i in tr.ids] == [[], [0, -1], [0]]
    assert tr.segments() == {0: [(1, 2)]}


def test_root_positions_fall_back_to_the_mean_of_the_joints():
    j = np.array([[[np.nan] * 3, [1.0, 0, 0], [3.0, 0, 0]], [[5.0, 5, 5], [0, 0, 0], [0, 0, 0]]])
    assert np.allclose(root_positions(j), [[2, 0, 0], [5, 5, 5]])


def test_bad_input():
    with pytest.raises(ShapeError, match=r"roots\[0\]"):
        track([np.zeros((2, 2))])
    with pytest.raises(AdafuseError, match="max_distance"):
        track([], max_distance=0)
    assert Tracks((), 0).segments() == {}
