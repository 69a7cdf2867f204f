import numpy as np

from adafuse.infer.association import associate_multiview
from adafuse.io.keypoints import map_to_joints


def test_multiview_picks_the_consistent_person_not_the_largest(rig):
    cams, T = rig.cams, 0
    cand = []
    for v in range(len(cams)):
        files = sorted((rig.pose_dir / f"cam{v + 1:02d}_json").glob("cam*.json"))
        from adafuse.io.keypoints import read_openpose_json

        cand.append(map_to_joints(read_openpose_json(files[T]), "BODY_25B"))
    assert cand[0].shape[0] == 2  # the distractor (index 0, larger) and the person (index 1)
    picks, err = associate_multiview(cams, cand, min_confidence=0.3, max_px=30.0)
    assert picks == [1, 0, 0, 0]
    assert np.nanmax(err) < 1.0  # exact projections


def test_a_view_that_disagrees_is_dropped(rig):
    cams = rig.cams
    cand = [map_to_joints(rig.keypoints[0, v][None], "BODY_25B") for v in range(len(cams))]
    wrong = cand[2].copy()
    wrong[..., 0] += 150  # far off in view 3 only
    cand[2] = wrong
    picks, err = associate_multiview(cams, cand, max_px=30.0)
    assert picks[2] is None and all(p == 0 for i, p in enumerate(picks) if i != 2)
    assert err[2] > 30


def test_one_view_only_keeps_its_largest_person(rig):
    cams = rig.cams
    cand = [np.zeros((0, 15, 3))] * len(cams)
    cand = list(cand)
    cand[1] = map_to_joints(rig.keypoints[0, 1][None], "BODY_25B")
    picks, _ = associate_multiview(cams, cand)
    assert picks == [None, 0, None, None]
