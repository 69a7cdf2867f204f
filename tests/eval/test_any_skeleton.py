from adafuse.data.joints import OCCLUSION_PERSON
from adafuse.eval.any_skeleton import compare, markdown


def _results(scale):
    per = {j: (i + 1) * scale for i, j in enumerate(OCCLUSION_PERSON)}
    per["rwrist"] = None  # a joint never triangulated is left out of the means, not counted as 0
    methods = {m: {"mpjpe_per_joint_mm": dict(per), "frames": 7} for m in ("nofuse", "scorefuse", "adafuse")}
    return {"methods": methods, "settings": {"data": "d", "split": "val", "views": 4, "backbone": "b"}}


def test_groups_average_the_trained_and_held_out_joints_of_each_net():
    legs = ("root", "rhip", "rknee")
    res = compare(_results(1.0), _results(2.0), legs)
    assert res["held_out_joints"] == [j for j in OCCLUSION_PERSON if j not in legs]
    assert res["groups_mm"]["trained"]["adafuse_all"] == 2.0  # joints 1, 2, 3
    assert res["groups_mm"]["trained"]["adafuse_subset"] == 4.0
    held = [i + 1 for i, j in enumerate(OCCLUSION_PERSON) if j not in legs and j != "rwrist"]
    assert res["groups_mm"]["held_out"]["nofuse"] == sum(held) / len(held)
    text = markdown(res)
    assert "+100.0 %" in text and "rwrist (held out) | - |" in text
