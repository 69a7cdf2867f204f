import json

import numpy as np
import pytest

from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import AdafuseError, ShapeError
from adafuse.io import keypoints as kp

J = {n: i for i, n in enumerate(OCCLUSION_PERSON)}


def random_people(skeleton, n=3, seed=0):
    rng = np.random.default_rng(seed)
    K = len(kp.SKELETONS[skeleton])
    arr = np.concatenate([rng.uniform(0, 1000, (n, K, 2)), rng.uniform(0.2, 1.0, (n, K, 1))], -1)
    return arr


@pytest.mark.parametrize("skeleton", sorted(set(kp.SKELETONS) - {"OCCLUSION_PERSON"}))
def test_map_exact_and_derived_joints(skeleton):
    people = random_people(skeleton)
    names = kp.SKELETONS[skeleton]
    out = kp.map_to_joints(people, skeleton)
    assert out.shape == (3, 15, 3)
    for ours, theirs in [("rhip", "RHip"), ("lknee", "LKnee"), ("rwrist", "RWrist"), ("lshoulder", "LShoulder")]:
        np.testing.assert_allclose(out[:, J[ours]], people[:, names.index(theirs)])
    hips = people[:, [names.index("LHip"), names.index("RHip")]]
    if skeleton in ("BODY_25B", "COCO_17", "BLAZEPOSE"):  # derived root: mid-hip, smallest confidence
        np.testing.assert_allclose(out[:, J["root"], :2], hips[..., :2].mean(1))
        np.testing.assert_allclose(out[:, J["root"], 2], hips[..., 2].min(1))
    else:
        src = "MidHip" if skeleton == "BODY_25" else "Hip"
        np.testing.assert_allclose(out[:, J["root"]], people[:, names.index(src)])
    belly = 0.5 * (out[:, J["root"], :2] + out[:, J["neck"], :2])
    np.testing.assert_allclose(out[:, J["belly"], :2], belly)


def test_our_own_joints_pass_through():
    people = random_people("OCCLUSION_PERSON")
    np.testing.assert_array_equal(kp.map_to_joints(people, "OCCLUSION_PERSON"), people)
    assert kp.guess_skeleton(people) == "OCCLUSION_PERSON"


def test_missing_source_makes_derived_joint_missing():
    people = random_people("BODY_25B", 1)
    people[0, kp.SKELETONS["BODY_25B"].index("LHip")] = (np.nan, np.nan, 0.0)
    out = kp.map_to_joints(people, "BODY_25B")
    assert out[0, J["root"], 2] == 0 and np.isnan(out[0, J["root"], :2]).all()
    assert out[0, J["belly"], 2] == 0
    assert out[0, J["lhip"], 2] == 0 and out[0, J["rhip"], 2] > 0


def test_map_bad_shape_and_unknown_skeleton():
    with pytest.raises(ShapeError, match="keypoints"):
        kp.map_to_joints(np.zeros((2, 17, 3)), "BODY_25B")
    with pytest.raises(AdafuseError, match="not known"):
        kp.map_to_joints(np.zeros((2, 17, 3)), "BODY_99")


def _body25_from_body25b(b):
    """Reorder a BODY_25B person into BODY_25 (mid-hip and neck as BODY_25 defines them)."""
    src = kp.SKELETONS["BODY_25B"]
    out = []
    for name in kp.SKELETONS["BODY_25"]:
        if name == "MidHip":
            out.append(0.5 * (b[..., src.index("LHip"), :] + b[..., src.index("RHip"), :]))
        elif name == "Neck":
            out.append(0.5 * (b[..., src.index("LShoulder"), :] + b[..., src.index("RShoulder"), :]))
        else:
            out.append(b[..., src.index(name), :])
    return np.stack(out, -2)


# A front view of a standing person in BODY_25B order (x right, y down, pixels).
FRONT_25B = np.array([
    [500, 140], [485, 125], [515, 125], [470, 135], [530, 135], [430, 230], [570, 230], [410, 360], [590, 360],
    [400, 480], [600, 480], [455, 470], [545, 470], [450, 660], [550, 660], [445, 850], [555, 850], [500, 225],
    [500, 90], [430, 880], [420, 870], [450, 860], [570, 880], [580, 870], [550, 860],
], float)


def test_guess_skeleton():
    b25b = np.concatenate([FRONT_25B, np.full((25, 1), 0.8)], -1)[None]
    assert kp.guess_skeleton(b25b) == "BODY_25B"
    assert kp.guess_skeleton(_body25_from_body25b(b25b)) == "BODY_25"
    assert kp.guess_skeleton(np.zeros((1, 17, 3))) == "COCO_17"
    assert kp.guess_skeleton(np.zeros((1, 26, 3))) == "HALPE_26"
    assert kp.guess_skeleton(np.zeros((1, 33, 3))) == "BLAZEPOSE"
    with pytest.raises(AdafuseError, match="cannot guess"):
        kp.guess_skeleton(np.zeros((1, 18, 3)))


def test_read_openpose_json(tmp_path):
    p = tmp_path / "f.json"
    a = [1, 2, 0.5] * 24 + [0, 0, 0]
    b = [10, 20, 0.9] * 25
    p.write_text(json.dumps({"version": 1.3, "people": [{"pose_keypoints_2d": a}, {"pose_keypoints_2d": b}]}))
    arr = kp.read_openpose_json(p)
    assert arr.shape == (2, 25, 3)
    assert np.isnan(arr[0, 24, :2]).all() and arr[0, 24, 2] == 0
    assert arr[1, 3, 0] == 10
    p.write_text(json.dumps({"people": []}))
    assert kp.read_openpose_json(p, 25).shape == (0, 25, 3)
    p.write_text(json.dumps({"people": [{"pose_keypoints_2d": [1, 2]}]}))
    with pytest.raises(AdafuseError, match="multiple of 3"):
        kp.read_openpose_json(p)
    p.write_text("not json")
    with pytest.raises(AdafuseError, match="OpenPose"):
        kp.read_openpose_json(p)


def test_read_openpose_folder_order_and_del_files(tmp_path):
    d = tmp_path / "cam01_json"
    d.mkdir()
    for f in (10, 2, 1):
        (d / f"cam01.{f:04d}.json").write_text(json.dumps({"people": [{"pose_keypoints_2d": [f, 0, 1] * 17}]}))
    (d / "del_000000_0.json").write_text("")
    frames, numbers = kp.read_openpose_folder(d)
    assert numbers == [1, 2, 10]
    assert [int(f[0, 0, 0]) for f in frames] == [1, 2, 10]
    with pytest.raises(AdafuseError, match="not found"):
        kp.read_openpose_folder(tmp_path / "nope")


def test_select_person():
    small = np.array([[100, 100, 0.9], [110, 120, 0.9], [105, 130, 0.9]], float)
    big = np.array([[500, 500, 0.5], [700, 800, 0.5], [600, 900, 0.5]], float)
    people = np.stack([small, big])
    assert kp.select_person(people, "largest") == 1
    assert kp.select_person(people, "confident") == 0
    assert kp.select_person(people, "previous", previous=small + 3) == 0
    assert kp.select_person(people, "previous", previous=None) == 1
    assert kp.select_person(np.zeros((0, 3, 3)), "largest") is None
    with pytest.raises(AdafuseError, match="not known"):
        kp.select_person(people, "random")


def test_load_numpy_keypoints(tmp_path):
    a = np.random.default_rng(0).uniform(size=(5, 3, 17, 3))
    np.save(tmp_path / "all.npy", a)
    np.testing.assert_array_equal(kp.load_numpy_keypoints([tmp_path / "all.npy"]), a)
    for v in range(3):
        np.savez(tmp_path / f"cam{v}.npz", keypoints=a[:, v])
    np.testing.assert_array_equal(kp.load_numpy_keypoints([tmp_path / f"cam{v}.npz" for v in range(3)]), a)
    np.save(tmp_path / "bad.npy", np.zeros((5, 17, 2)))
    with pytest.raises(ShapeError):
        kp.load_numpy_keypoints([tmp_path / "bad.npy"])


