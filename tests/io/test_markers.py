"""Pose2Sim's marker names and OpenSim marker sets (the export had 15 markers; the models need head, heels, toes)."""

import numpy as np
import pytest

from adafuse.errors import AdafuseError, ShapeError
from adafuse.io import markers
from adafuse.io.keypoints import SKELETONS


@pytest.mark.parametrize("skeleton", sorted(markers.TRC_MARKERS))
def test_each_marker_is_the_keypoint_of_its_name(skeleton):
    """Pose2Sim's (name, id) pairs agree with adafuse's own keypoint lists (two independent sources)."""
    names = SKELETONS[skeleton]
    renamed = {"CHip": "MidHip"}  # Pose2Sim's BODY_25 name of OpenPose's MidHip
    for marker, sources in markers.TRC_MARKERS[skeleton]:
        if len(sources) == 1:
            assert names[sources[0]] == renamed.get(marker, marker), (marker, names[sources[0]])


@pytest.mark.parametrize("skeleton", sorted(markers.TRC_MARKERS))
def test_the_opensim_model_markers_are_all_written(skeleton):
    assert markers.missing_for_opensim(markers.marker_names(skeleton), skeleton) == []
    for needed in ("Nose", "LAnkle", "RAnkle", "LWrist"):
        assert needed in markers.marker_names(skeleton)


def test_body_25b_has_head_heels_and_toes():
    names = markers.marker_names("BODY_25B")
    assert len(names) == 21 and {"Head", "LHeel", "RHeel", "LBigToe", "RSmallToe"} <= set(names)
    assert markers.missing_for_opensim(names[:15], "BODY_25B")  # the old 15-joint export lacked them


def test_marker_points_and_derived_neck():
    rng = np.random.default_rng(0)
    pts = rng.uniform(size=(4, 17, 3))
    out, names = markers.marker_points(pts, "COCO_17")
    np.testing.assert_allclose(out[:, names.index("Neck")], pts[:, [5, 6]].mean(1))
    np.testing.assert_array_equal(out[:, names.index("Nose")], pts[:, 0])
    pts[1, 5] = np.nan
    out, _ = markers.marker_points(pts, "COCO_17")
    assert np.isnan(out[1, names.index("Neck")]).all()


def test_bad_inputs():
    with pytest.raises(ShapeError, match="K >= 25"):
        markers.marker_points(np.zeros((3, 15, 3)), "BODY_25B")
    with pytest.raises(AdafuseError, match="no Pose2Sim/OpenSim marker set"):
        markers.marker_names("BLAZEPOSE")
