"""Multi-person metrics (adafuse.eval.multiperson): PCP, matching, AP, identity switches, and a tiny end-to-end run."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from adafuse.eval import multiperson as mp
from adafuse.people.synthetic import REST


def _person(x: float, y: float) -> np.ndarray:
    return REST + np.array([x, y, 0.0])


def test_pcp_is_the_shelf_rule():
    gt = _person(0, 0)
    assert mp.pcp_correct(gt, gt).all()
    # move the left wrist: the lower left arm (elbow-wrist) is wrong once the mean end error passes half its length
    a, b = mp._J["lelbow"], mp._J["lwrist"]
    half = 0.5 * np.linalg.norm(gt[a] - gt[b])
    part = [k for k, (p, q) in enumerate(mp.PARTS) if (p, q) == ("lelbow", "lwrist")][0]
    for shift, ok in ((1.9 * half, True), (2.1 * half, False)):  # mean of (0, shift) vs half
        pred = gt.copy()
        pred[b, 0] += shift
        got = mp.pcp_correct(pred, gt)
        assert got[part] == ok and got.sum() == len(mp.PARTS) - (not ok)
    pred = gt.copy()
    pred[b] = np.nan
    assert not mp.pcp_correct(pred, gt)[part]


def test_matching_is_one_to_one_and_gated():
    gt = np.stack([_person(0, 0), _person(2, 0)])
    pred = np.stack([_person(2.05, 0), _person(0.02, 0), _person(5, 5)])  # shuffled, plus a far false one
    m = sorted(mp.match_frame(pred, gt, 0.5))
    assert m == [(0, 1), (1, 0)]
    assert mp.match_frame(pred[:0], gt, 0.5) == []


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0.001, 0.3), min_size=1, max_size=12), st.floats(0.01, 0.3))
def test_ap_of_one_prediction_per_truth_is_the_share_within_the_threshold_when_ranked_best_first(errs, th):
    # one frame per prediction, one truth per frame; scores rank the accurate ones first -> AP = recall at th
    errs = np.asarray(errs)
    scores = -errs
    got = mp.average_precision(scores, [np.array([e]) for e in errs], np.arange(len(errs)), len(errs), th)
    assert got == pytest.approx((errs <= th).mean())


def test_ap_counts_duplicates_as_false_and_misses_as_lost_recall():
    d = [np.array([0.01]), np.array([0.01])]  # two predictions of the one true person of frame 0
    assert mp.average_precision(np.array([1.0, 0.5]), d, np.array([0, 0]), 1, 0.05) == pytest.approx(1.0)
    # the duplicate ranked first does not hurt AP at full recall; a second true person never found halves it
    assert mp.average_precision(np.array([1.0, 0.5]), d, np.array([0, 0]), 2, 0.05) == pytest.approx(0.5)
    assert mp.average_precision(np.array([]), [], np.array([], int), 0, 0.05) == 0.0


def test_identity_switches_skip_unmatched_frames():
    assert mp.identity_switches(np.array([3, 3, -1, 3, 4, 4, -1, 3])) == 2
    assert mp.identity_switches(np.array([-1, -1])) == 0


def test_score_sequence_counts_missed_false_and_switches():
    T = 4
    gt = np.stack([np.stack([_person(0, 0), _person(2, 0)])] * T)  # (T, 2, J, 3)
    seen = np.ones((T, 2), bool)
    pred = np.full((T, 3) + REST.shape, np.nan)
    pred[:, 0] = gt[:, 0]  # track 10 follows person 0 throughout
    pred[:2, 1] = gt[:2, 1]  # track 11 follows person 1 for two frames, then track 12 does
    pred[3, 2] = gt[3, 1]
    pred[2, 2] = _person(5, 5)  # frame 2: a false person far away, person 1 missed
    out = mp.score_sequence(gt, seen, pred, [10, 11, 12], np.ones((T, 3)))
    assert out["missed"] == 1 and out["false"] == 1 and out["switches"] == 1
    assert out["gt_n"] == 8 and out["pred_n"] == 8
    assert out["pcp_people"] == [1.0, 0.75]
    pooled = mp.pool([out])
    assert pooled["mpjpe_mm"] == pytest.approx(0.0) and pooled["id_switches_per_1000_frames"] == 250.0
    # equal scores keep frame order: 5 hits, the false one, 2 hits -> 5/8 at precision 1, 2/8 more at 7/8
    assert pooled["ap"]["25"] == pytest.approx(5 / 8 + 2 / 8 * 7 / 8)


def test_a_tiny_run_finds_every_person(tmp_path):
    # 12 frames: --people auto keeps IDs present in >= 10 frames (PeopleConfig.min_frames)
    res = mp.evaluate((4,), n_seq=1, frames=12, seed=3, methods=("scorefuse",), log=lambda m: None)
    m = res["rigs"]["4"]["scorefuse"]["several"]
    assert m["true_person_frames"] == 24 and m["missed"] <= 1 and m["pcp"] > 0.9 and m["mpjpe_mm"] < 60
    md = mp.markdown(res | {"seconds": 1.0}, "adafuse evaluate-people")
    report = tmp_path / "r.md"
    report.write_text("# x\n\nbefore\n")
    mp.write_section(report, md)
    mp.write_section(report, md)  # replaced in place, not appended twice
    text = report.read_text()
    assert text.count(mp.MARK) == 2 and text.startswith("# x\n\nbefore") and "| 4 | scorefuse |" in text


@pytest.mark.parametrize("argv", [["--views", "1"], ["--frames", "5"], ["--sequences", "0"]])
def test_bad_settings_are_one_line(tmp_path, capsys, argv):
    from adafuse.cli import main

    rc = main(["evaluate-people", *argv, "--json", str(tmp_path / "r.json"), "--report", str(tmp_path / "r.md")])
    err = capsys.readouterr().err
    assert rc != 0 and "need --views >= 2" in err and "Traceback" not in err
    assert not (tmp_path / "r.json").exists()


def test_the_command_writes_the_json_and_the_section(tmp_path):
    import json

    from adafuse.cli import main

    rc = main(["evaluate-people", "--quick", "--views", "3", "--methods", "nofuse", "--quiet",
               "--json", str(tmp_path / "r.json"), "--report", str(tmp_path / "r.md")])
    assert rc == 0
    res = json.loads((tmp_path / "r.json").read_text())
    assert set(res["rigs"]) == {"3"} and res["rigs"]["3"]["nofuse"]["several"]["pcp"] > 0.8
    assert "| 3 | nofuse |" in (tmp_path / "r.md").read_text()
