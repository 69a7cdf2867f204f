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


# ---- strict input rules (issue 13: each was a silent wrong number before) ------------------------------------------

def _one_line(exc_info) -> str:
    msg = str(exc_info.value)
    assert "\n" not in msg and len(msg) < 400, msg
    return msg


def _frame(d, name, x=1.0, K=25):
    d.mkdir(exist_ok=True)
    (d / name).write_text(json.dumps({"people": [{"pose_keypoints_2d": [x, 0, 1] * K}]}))


@pytest.mark.parametrize("stray", ["cam01_keypoints.json", "cam01.0003b.json", "notes.json", "cam01.0003 (copy).json"])
def test_stray_file_is_named_not_renumbered(tmp_path, stray):
    """A file whose frame number is unclear was renumbered by file order (frames shifted by one, 3D 8-35 mm off)."""
    d = tmp_path / "cam01_json"
    for f in range(1, 6):
        _frame(d, f"cam01.{f:04d}.json", f)
    _frame(d, stray, 99)
    with pytest.raises(AdafuseError) as e:
        kp.read_openpose_folder(d)
    assert stray in _one_line(e)


def test_duplicate_frame_number_is_named(tmp_path):
    d = tmp_path / "cam01_json"
    for f in range(1, 4):
        _frame(d, f"cam01_{f:06d}_keypoints.json", f)
    _frame(d, "cam01_3_keypoints.json", 3)  # same pattern, frame 3 twice (zero padding differs)
    with pytest.raises(AdafuseError, match="frame 3 is given by several files") as e:
        kp.read_openpose_folder(d)
    assert "cam01_3_keypoints.json" in _one_line(e) and "cam01_000003_keypoints.json" in _one_line(e)


def test_frame_numbers_are_the_names_not_the_order(tmp_path):
    d = tmp_path / "c"
    for f in (7, 3, 12):  # gaps kept, never 0, 1, 2
        _frame(d, f"c_{f}.json", f)
    frames, numbers = kp.read_openpose_folder(d)
    assert numbers == [3, 7, 12] and [int(f[0, 0, 0]) for f in frames] == [3, 7, 12]


def test_empty_person_entry_is_skipped_not_the_camera(tmp_path):
    """Pose2Sim's multi-person demo has ``"pose_keypoints_2d": []``: it dropped all of cam01 with a wrong message."""
    p = tmp_path / "f.json"
    b = [10, 20, 0.9] * 25
    p.write_text(json.dumps({"people": [{"pose_keypoints_2d": []}, {"pose_keypoints_2d": b}]}))
    arr = kp.read_openpose_json(p)
    assert arr.shape == (1, 25, 3) and arr[0, 0, 0] == 10
    p.write_text(json.dumps({"people": [{"pose_keypoints_2d": []}]}))
    assert kp.read_openpose_json(p, 25).shape == (0, 25, 3)


def test_person_keypoint_count_message_names_both_persons(tmp_path):
    p = tmp_path / "f.json"
    p.write_text(json.dumps({"people": [{"pose_keypoints_2d": []}, {"pose_keypoints_2d": [1, 2, 1] * 25},
                                        {"pose_keypoints_2d": [1, 2, 1] * 17}]}))
    with pytest.raises(AdafuseError) as e:
        kp.read_openpose_json(p)
    assert "person 2 has 17 keypoints, person 1 has 25" in _one_line(e)


@pytest.mark.parametrize("content, match", [
    ('{"people": [{"pose_keypoints_2d": ["1", 2, 3]}]}', "not a flat list of numbers"),
    ('{"people": [{"pose_keypoints_2d": [[1, 2, 3]]}]}', "not a flat list of numbers"),
    ('{"people": [{"pose_keypoints_2d": [true, 2, 3]}]}', "not a flat list of numbers"),
    ('{"people": [3]}', "people\\[0\\] is int"),
    ('{"people": {"a": 1}}', "no 'people' list"),
    ('[1, 2]', "no 'people' list"),
    ('{"people": [', "not an OpenPose JSON"),
    ("[" * 100000, "not an OpenPose JSON"),
])
def test_malformed_openpose_json(tmp_path, content, match):
    p = tmp_path / "f.json"
    p.write_text(content)
    with pytest.raises(AdafuseError, match=match) as e:
        kp.read_openpose_json(p)
    _one_line(e)


def test_binary_openpose_file(tmp_path):
    p = tmp_path / "f.json"
    p.write_bytes(b"\xff\xfe\x00\x81" * 10)
    with pytest.raises(AdafuseError, match="not an OpenPose JSON") as e:
        kp.read_openpose_json(p)
    _one_line(e)


def test_non_finite_keypoints_become_missing(tmp_path):
    p = tmp_path / "f.json"
    p.write_text('{"people": [{"pose_keypoints_2d": [NaN, 2, 1, 3, Infinity, 1, 5, 6, 1]}]}')
    arr = kp.read_openpose_json(p)
    assert (arr[0, :2, 2] == 0).all() and np.isnan(arr[0, :2, :2]).all() and arr[0, 2, 2] == 1


# ---- NumPy layout --------------------------------------------------------------------------------------------------

def test_numpy_v_t_k_3_refused_with_a_hint(tmp_path):
    """A (V, T, K, 3) array was read as V frames of T cameras (a misleading skeleton message or a 3.7 KB line)."""
    a = np.random.default_rng(0).uniform(size=(4, 300, 25, 3))  # 4 cameras, 300 frames
    np.save(tmp_path / "vt.npy", a)
    with pytest.raises(ShapeError, match="swapaxes") as e:
        kp.load_numpy_input([tmp_path / "vt.npy"], n_cameras=4)
    _one_line(e)
    with pytest.raises(ShapeError, match="swapaxes"):  # even without the calibration: no rig has 300 cameras
        kp.load_numpy_input([tmp_path / "vt.npy"])
    np.save(tmp_path / "few.npy", a[:, :2])  # (4, 2, K, 3) with 4 cameras: 2 of the 4 cameras
    with pytest.raises(ShapeError, match="2 of the 4 cameras"):
        kp.load_numpy_input([tmp_path / "few.npy"], n_cameras=4)
    good = kp.load_numpy_input([tmp_path / "few.npy"], n_cameras=2)  # 4 frames of 2 cameras is fine
    assert good.keypoints.shape == (4, 2, 25, 3)


def test_numpy_joint_names_read_from_npz(tmp_path):
    a = np.random.default_rng(0).uniform(size=(5, 3, 4, 3))
    names = np.array(["Nose", "LEye", "REye", "Neck"])
    np.savez(tmp_path / "k.npz", keypoints=a, joint_names=names)
    got = kp.load_numpy_input([tmp_path / "k.npz"])
    assert got.joint_names == tuple(names) and got.keypoints.shape == (5, 3, 4, 3)
    np.savez(tmp_path / "bad.npz", keypoints=a, joint_names=names[:3])
    with pytest.raises(ShapeError, match="joint_names has 3 names"):
        kp.load_numpy_input([tmp_path / "bad.npz"])
    np.savez(tmp_path / "num.npz", keypoints=a, joint_names=np.arange(4))
    with pytest.raises(AdafuseError, match="joint_names must be a 1-D array of strings"):
        kp.load_numpy_input([tmp_path / "num.npz"])


@pytest.mark.parametrize("shape", [(5, 3, 17, 2), (5, 17), (0, 3, 17, 3), (5, 3, 0, 3)])
def test_numpy_bad_shapes_one_line(tmp_path, shape):
    np.save(tmp_path / "a.npy", np.zeros(shape))
    with pytest.raises(ShapeError) as e:
        kp.load_numpy_input([tmp_path / "a.npy"])
    _one_line(e)


def test_numpy_per_camera_shapes_disagree_one_line(tmp_path):
    for v in range(40):
        np.save(tmp_path / f"c{v}.npy", np.zeros((5 + v, 17, 3)))
    with pytest.raises(ShapeError, match="disagree") as e:
        kp.load_numpy_input(sorted(tmp_path.glob("*.npy")))
    _one_line(e)


@pytest.mark.parametrize("write", [
    lambda p: p.write_bytes(b"garbage" * 10),
    lambda p: np.save(p, np.array(["a", "b"])),
    lambda p: np.save(p, np.array([{"a": 1}], dtype=object), allow_pickle=True),
])
def test_numpy_unreadable_files(tmp_path, write):
    p = tmp_path / "a.npy"
    write(p)
    with pytest.raises(AdafuseError) as e:
        kp.load_numpy_input([p])
    _one_line(e)


# ---- fuzzing: the OpenPose JSON and NumPy readers parse or raise AdafuseError in one line ---------------------------

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True) | st.text(max_size=4),
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(
        st.sampled_from(["people", "pose_keypoints_2d", "person_id", "version", "x"]), inner, max_size=4),
    max_leaves=30,
)
_FLAT = st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 2000)), max_size=80)


def _parses_or_error(fn, *args):
    try:
        return fn(*args)
    except AdafuseError as exc:
        assert "\n" not in str(exc) and len(str(exc)) < 600, str(exc)
        return None


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(doc=st.one_of(_JSON, st.fixed_dictionaries({"people": st.lists(
    st.one_of(st.fixed_dictionaries({"pose_keypoints_2d": _FLAT}), _JSON), max_size=4)})))
def test_fuzz_openpose_json(tmp_path, doc):
    p = tmp_path / "f.json"
    p.write_text(json.dumps(doc))
    arr = _parses_or_error(kp.read_openpose_json, p)
    if arr is not None:
        assert arr.ndim == 3 and arr.shape[-1] == 3
        assert (arr[..., 2] >= 0).all() and np.isfinite(arr[..., 2]).all()
        bad = ~np.isfinite(arr[..., :2]).all(-1)
        assert (arr[..., 2][bad] == 0).all()  # a missing keypoint never keeps a confidence


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(blob=st.binary(max_size=200))
def test_fuzz_openpose_bytes(tmp_path, blob):
    p = tmp_path / "f.json"
    p.write_bytes(blob)
    _parses_or_error(kp.read_openpose_json, p)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(shape=st.lists(st.integers(0, 5), min_size=0, max_size=5), dtype=st.sampled_from(["f8", "f4", "i4", "b1", "U3"]),
       npz=st.booleans(), names=st.one_of(st.none(), st.lists(st.text(max_size=3), max_size=6)), n_cameras=st.one_of(
           st.none(), st.integers(1, 6)))
def test_fuzz_numpy_input(tmp_path, shape, dtype, npz, names, n_cameras):
    a = np.zeros(shape, dtype=dtype)
    p = tmp_path / ("k.npz" if npz else "k.npy")
    if npz:
        extra = {} if names is None else {"joint_names": np.array(names, dtype="U3") if names else np.array([])}
        np.savez(p, keypoints=a, **extra)
    else:
        np.save(p, a)
    got = _parses_or_error(kp.load_numpy_input, [p], n_cameras)
    if got is not None:
        T, V, K, three = got.keypoints.shape
        assert three == 3 and min(T, V, K) > 0
        assert n_cameras is None or V <= n_cameras
        assert got.joint_names is None or len(got.joint_names) == K
