import json

from adafuse.eval.report import goals, markdown, write_report


def _method(mpjpe, pckh_occ):
    return {
        "frames": 10, "mpjpe_mm": mpjpe, "mpjpe_masked_as_zero_mm": mpjpe * 0.9, "valid_fraction": 0.95,
        "mpjpe_common_mm": mpjpe, "mpjpe_per_joint_mm": {"root": mpjpe, "neck": None},
        "pckh_all": 0.9, "pckh_occluded": pckh_occ, "pckh_visible": 0.95,
        "by_occluded_views": {"views": [0, 1, 2], "mpjpe_mm": [mpjpe / 2, mpjpe, None], "share": [0.5, 0.5, 0.0]},
    }


def _results(ada=10.0, sweep=(30.0, 20.0, 15.0)):
    methods = {"nofuse": _method(40.0, 0.3), "heuristicfuse": _method(20.0, 0.6), "scorefuse": _method(15.0, 0.85),
               "ransac": _method(16.0, 0.3), "adafuse": _method(ada, 0.93)}
    methods["adafuse"]["weights"] = {"mean_visible": 0.8, "mean_occluded": 0.2}
    return {
        "methods": methods,
        "error_groups": {"reference": "nofuse", "edges_mm": [1, 2, 3, 4, 5, 6, 7], "frames": [2, 2, 2, 2, 1, 1],
                         "mpjpe_mm": {m: [1, 2, 3, 4, 5, None] for m in methods}},
        "camera_sweep": {"views": [3, 4, 5], "order": [0, 4, 2, 6, 1], "mpjpe_mm": {"nofuse": [50, 45, 44], "adafuse": list(sweep)},
                         "pckh_occluded": {}},
        "ablation": {"full": {"mpjpe_mm": ada, "pckh_occluded": 0.9}, "appearance": None,
                     "geometry": {"mpjpe_mm": 12.0, "pckh_occluded": 0.8}},
        "generalisation": {"ring4": {"views": 4, "frames": 10, "nofuse_mm": 50.0, "scorefuse_mm": 30.0,
                                     "adafuse_transferred_mm": 25.0, "adafuse_trained_here_mm": None}},
        "weight_examples": [{"frame": 3, "joint": "lwrist", "weights": [0.9, 0.1, 0.8], "occluded": [False, True, False],
                             "in_image": [True, True, True]}],
        "settings": {"backbone": "gt-noisy", "frames": 10, "views": 5, "joints": 2},
    }


def test_goals_are_checked_against_the_numbers():
    g = goals(_results())
    assert g["adafuse_lowest_mpjpe"]["met"] is True
    assert g["adafuse_vs_nofuse_ratio"]["value"] == 0.25 and g["adafuse_vs_nofuse_ratio"]["met"]
    assert g["adafuse_pckh_occluded"]["met"] is True
    assert g["adafuse_no_growth_with_cameras"]["met"] is True
    g = goals(_results(ada=18.0, sweep=(15.0, 20.0, 14.0)))
    assert g["adafuse_lowest_mpjpe"]["met"] is False and g["adafuse_lowest_mpjpe"]["best"] == "scorefuse"
    assert g["adafuse_vs_nofuse_ratio"]["met"] is False
    assert g["adafuse_no_growth_with_cameras"]["met"] is False
    assert g["adafuse_no_growth_with_cameras"]["largest_increase_mm"] == 5.0


def test_markdown_labels_pseudo_backbone_and_official_variant():
    text = markdown(_results())
    assert "gt-noisy" in text and "NOT a trained network" in text
    assert "masked-as-zero" in text
    assert "| AdaFuse | 10.0 |" in text
    assert "ring4" in text and "not run" in text


def test_write_report_files(tmp_path):
    paths = write_report(_results(), tmp_path / "out", json_path=tmp_path / "r.json")
    for key in ("report", "json", "mpjpe", "occluded", "groups", "sweep", "weights"):
        assert paths[key].exists() and paths[key].stat().st_size > 0, key
    data = json.loads((tmp_path / "r.json").read_text())
    assert set(data["methods"]) == {"nofuse", "heuristicfuse", "scorefuse", "ransac", "adafuse"}
    for m in data["methods"].values():
        assert 0 <= m["pckh_all"] <= 1 and 0 <= m["pckh_occluded"] <= 1 and m["mpjpe_mm"] > 0
    assert "goals" in data
    assert "![Camera sweep](camera_sweep.png)" in paths["report"].read_text()


def test_markdown_names_the_view_weight_rule_of_its_tables():
    for rule, words in (("usable", "the paper's rule"), ("confidence", "fused heatmap maximum")):
        r = _results()
        r["settings"]["view_weights"] = rule
        line = next(x for x in markdown(r).splitlines() if x.startswith("View weights of the DLTs"))
        assert f"`{rule}`" in line and words in line
