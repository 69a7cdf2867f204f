import pytest

from adafuse.data.joints import (
    OCCLUSION_PERSON,
    OCCLUSION_PERSON_FLIP,
    flip_permutation,
)


def test_flip_permutation_of_occlusion_person_is_the_hand_written_table():
    assert flip_permutation(OCCLUSION_PERSON) == OCCLUSION_PERSON_FLIP


@pytest.mark.parametrize("names", [
    OCCLUSION_PERSON,
    ("nose", "left_eye", "right_eye", "left_hip", "right_hip", "neck"),
    ("RHip", "LHip", "Hip"),  # Pose2Sim / OpenPose names: upper-case prefixes pair too
    ("lknee", "rknee", "left", "right"),
    ("LeftKnee", "RightKnee", "LEFT_ARM", "RIGHT_ARM", "lEFT_leg", "right_leg"),  # mixed case: no rule
])
def test_flip_permutation_is_an_involution_pairing_sides(names):
    perm = flip_permutation(names)
    assert len(perm) == len(names)
    assert all(perm[perm[i]] == i for i in range(len(names)))
    for i, j in enumerate(perm):
        if i != j:
            a, b = sorted((names[i].lower(), names[j].lower()))
            assert (a.startswith("l") and b.startswith("r")) and a[1:].replace("eft", "", 1) == b[1:].replace("ight", "", 1)


def test_flip_permutation_examples():
    assert flip_permutation(("nose", "left_eye", "right_eye")) == (0, 2, 1)
    assert flip_permutation(("RHip", "LHip")) == (1, 0)
    assert flip_permutation(("LeftKnee", "RightKnee", "lEFT_leg", "right_leg")) == (1, 0, 2, 3)
    assert flip_permutation(("left", "right", "lknee")) == (1, 0, 2)
