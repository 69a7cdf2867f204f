"""The backbone registry: names and files -> backbones, and the joint mapping of other skeletons onto ours."""

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.errors import AdafuseError, ShapeError
from adafuse.models.codec import decode, encode
from adafuse.models.onnx import SKELETONS
from adafuse.models.registry import JointMapped, joint_plan, load_backbone, map_heatmaps

from .test_convert import official_state

torch.set_num_threads(1)


def test_joint_plans():
    coco = joint_plan(SKELETONS["COCO_17"], OCCLUSION_PERSON)
    assert coco["root"] == ("lhip", "rhip") and coco["neck"] == ("lshoulder", "rshoulder")
    assert coco["belly"] == ("root", "neck") and coco["lknee"] == SKELETONS["COCO_17"].index("LKnee")
    halpe = joint_plan(SKELETONS["HALPE_26"], OCCLUSION_PERSON)
    assert isinstance(halpe["root"], int) and isinstance(halpe["neck"], int)  # its own Hip and Neck channels
    h36m = joint_plan(SKELETONS["H36M_17"], OCCLUSION_PERSON)
    assert all(isinstance(i, int) for i in h36m.values())
    plan = joint_plan(("thorax", "lhip", "rhip"), ("neck", "root"))  # parents of derived joints are planned too
    assert plan == {"neck": 0, "root": ("lhip", "rhip"), "lhip": 1, "rhip": 2}
    with pytest.raises(ShapeError, match="lwrist"):
        joint_plan(("lhip", "rhip"), ("root", "lwrist"))
    # wanted joints in Pose2Sim's naming are found in our naming and back
    assert joint_plan(("lhip", "rhip", "neck"), ("LHip", "Neck")) == {"lhip": 0, "neck": 2}
    assert joint_plan(SKELETONS["HALPE_26"], ("root",))["root"] == SKELETONS["HALPE_26"].index("Hip")


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(3, 44), st.floats(3, 60), st.floats(0.2, 1.0)), min_size=17, max_size=17))
def test_map_heatmaps_keeps_exact_channels_and_derives_midpoints(joints):
    names = SKELETONS["COCO_17"]
    pos = torch.tensor([j[:2] for j in joints], dtype=torch.float64)
    conf = torch.tensor([j[2] for j in joints], dtype=torch.float64)
    hm, _ = encode(pos[None], (48, 64), 2.0)
    hm = hm * conf[None, :, None, None]
    out = map_heatmaps(hm, names, OCCLUSION_PERSON)
    assert out.shape == (1, len(OCCLUSION_PERSON), 64, 48)
    got, peaks = decode(out, "taylor")
    idx = {n.lower(): i for i, n in enumerate(names)}  # Pose2Sim's names, ours lower-cased
    want = {n: pos[idx[n]] for n in OCCLUSION_PERSON if n in idx}
    want["root"] = (pos[idx["lhip"]] + pos[idx["rhip"]]) / 2
    want["neck"] = (pos[idx["lshoulder"]] + pos[idx["rshoulder"]]) / 2
    want["belly"] = (want["root"] + want["neck"]) / 2
    for j, name in enumerate(OCCLUSION_PERSON):
        if name in idx:
            torch.testing.assert_close(out[0, j], hm[0, idx[name]])
        assert float((got[0, j] - want[name]).abs().max()) < 0.02, name
    root_peak = min(conf[idx["lhip"]], conf[idx["rhip"]])
    neck_peak = min(conf[idx["lshoulder"]], conf[idx["rshoulder"]])
    # a derived peak is the weaker parent's (both sampled on the cell grid: within 15 % of the drawn peak)
    for name, peak in (("root", root_peak), ("neck", neck_peak), ("belly", min(root_peak, neck_peak))):
        assert 0.85 * float(peak) <= float(peaks[0, OCCLUSION_PERSON.index(name)]) <= float(peak) + 1e-6, name


def test_map_heatmaps_checks_the_channel_count():
    with pytest.raises(ShapeError, match="17"):
        map_heatmaps(torch.zeros(1, 16, 8, 8), SKELETONS["COCO_17"])


def test_unknown_names_and_files_are_one_line_errors(tmp_path):
    for name in ("hrnet", "blazepose-ultra", str(tmp_path / "none.pt")):
        with pytest.raises(AdafuseError) as err:
            load_backbone(name)
        assert "\n" not in str(err.value)
    foreign = tmp_path / "pose_resnet_50_256x192.pth.tar"
    torch.save({"state_dict": official_state(joints=17)}, foreign)
    with pytest.raises(AdafuseError, match="adafuse models import"):
        load_backbone(foreign)


def test_imported_checkpoint_is_mapped_onto_our_joints(tmp_path):
    from adafuse.models.convert import ImportedSimpleBaseline, import_checkpoint

    src = tmp_path / "pose_resnet_18_96x64.pth.tar"
    torch.save({"state_dict": official_state(joints=17)}, src)
    import_checkpoint(src, tmp_path / "coco.pt", "simplebaseline")
    bb = load_backbone(tmp_path / "coco.pt")
    assert isinstance(bb, JointMapped) and isinstance(bb.inner, ImportedSimpleBaseline)
    assert bb.joint_names == OCCLUSION_PERSON
    images = torch.randint(0, 256, (1, 2, 120, 160, 3), dtype=torch.uint8)
    boxes = torch.tensor([[[40.0, 10.0, 100.0, 110.0], [50.0, 20.0, 110.0, 115.0]]])
    out, raw = bb(images, boxes), bb.inner(images, boxes)
    assert out.heatmaps.shape == (1, 2, len(OCCLUSION_PERSON), *raw.heatmaps.shape[-2:])
    torch.testing.assert_close(out.affine, raw.affine)
    k = SKELETONS["COCO_17"].index("LWrist")
    torch.testing.assert_close(out.heatmaps[:, :, OCCLUSION_PERSON.index("lwrist")], raw.heatmaps[:, :, k])
    native = load_backbone(tmp_path / "coco.pt", joint_names=None)  # the model's own skeleton
    assert isinstance(native, ImportedSimpleBaseline) and native.joint_names == SKELETONS["COCO_17"]


def test_shipped_simplebaseline_by_name():
    bb = load_backbone("simplebaseline")
    assert bb.joint_names == OCCLUSION_PERSON and type(bb).__name__ == "SimpleBaseline"


def test_onnx_file_by_path(tmp_path):
    import onnx  # noqa: F401  (adafuse[onnx] is in the test extra: never skipped)
    import onnxruntime  # noqa: F401
    from adafuse.models.onnx import ONNXBackbone, export_onnx

    from .test_onnx import POINTS, RedHeatmaps, _blob_views, _image_positions

    path = export_onnx(RedHeatmaps(26, "msra"), tmp_path / "halpe.onnx", (192, 256), ["heatmaps"])
    bb = load_backbone(path, num_threads=1)
    assert isinstance(bb, JointMapped) and isinstance(bb.inner, ONNXBackbone) and bb.inner.skeleton == "HALPE_26"
    out = bb(*_blob_views(POINTS))
    pos, _ = _image_positions(out)
    assert float((pos - torch.tensor(POINTS, dtype=torch.float64)[None, :, None]).norm(dim=-1).max()) < 0.3
    assert load_backbone(str(path), joint_names=None).joint_names == SKELETONS["HALPE_26"]


def test_blazepose_own_skeleton_is_its_33_landmarks():
    # the README's test command fetches the models first (as tests/infer/test_image_mode.py: missing = failure)
    from adafuse.io.keypoints import skeleton_names

    own = load_backbone("blazepose", joint_names=None, num_threads=1)
    assert own.joint_names == skeleton_names("BLAZEPOSE") and len(own.joint_names) == 33
    assert load_backbone("blazepose-full", num_threads=1).joint_names == OCCLUSION_PERSON
