"""adafuse infer with several people (keypoints mode): IDs, who is kept, per-person files, no mixing of people."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from adafuse.config.infer import InferConfig, PeopleConfig
from adafuse.errors import AdafuseError
from adafuse.infer.outputs import opensim_markers
from adafuse.infer.pipeline import InferenceInputs, run_inference
from adafuse.io.export import read_trc

from infer_rig import BODY_25B_REST, make_cameras, write_openpose, write_pose2sim_toml


def _trial(tmp_path, T=12, bystander_everywhere=True):
    """Two people walking on separate lanes and a still bystander, seen by 4 cameras as OpenPose JSON (the order of
    the detections in each file shuffled); returns calib, pose folder and the (T, 3, 25, 3) world keypoints
    (0, 1: walkers, 2: bystander)."""
    cams = make_cameras(radius=5.0)
    t = np.arange(T)[:, None]
    walk_a = np.concatenate([-1.0 + 0.04 * t, np.full((T, 1), 0.8), np.zeros((T, 1))], 1)
    walk_b = np.concatenate([0.9 - 0.03 * t, np.full((T, 1), -0.9), np.zeros((T, 1))], 1)
    still = np.tile([[1.2, 1.3, 0.0]], (T, 1))
    world = np.stack([BODY_25B_REST[None] + w[:, None] for w in (walk_a, walk_b, still)], 1)  # (T, 3, 25, 3)
    V = len(cams)
    rng = np.random.default_rng(1)
    pose = tmp_path / "pose"
    for v in range(V):
        d = pose / f"cam{v + 1:02d}_json"
        d.mkdir(parents=True)
        for f in range(T):
            people = []
            for p in range(3):
                if (p == 0 and v == 3) or (p == 1 and v == 2 and f < 4):
                    continue  # walker 0 is not seen by camera 4, walker 1 not by camera 3 at first
                uv = cams[v].project(torch.from_numpy(world[f, p])).numpy() + rng.normal(0, 0.5, (25, 2))
                conf = np.full((25, 1), 1.0 if p == 2 else 0.8)
                people.append(np.concatenate([uv, conf], -1))
            write_openpose(d / f"cam{v + 1:02d}.{f:04d}.json", [people[i] for i in rng.permutation(len(people))])
    return write_pose2sim_toml(tmp_path / "Calib.toml", cams), pose, world


def _cfg(count="1", select="auto", **kw):
    base = dict(method="scorefuse", fps=30.0, overlays=1, plot=False, batch_size=4,
                people=PeopleConfig(count=count, select=select))
    base.update(kw)
    return InferConfig(**base)


def _match(res_joints, world):
    """Index of the true person (axis 1 of world) each reconstructed person is, by mean distance."""
    d = np.nanmean(np.linalg.norm(res_joints[:, None] - world, axis=-1), axis=(0, 2))
    return int(np.argmin(d)), float(d.min())


def test_every_person_is_reconstructed_with_its_own_detections(tmp_path):
    calib, pose, world = _trial(tmp_path)
    res = run_inference(InferenceInputs(calib, tmp_path / "out", [pose]), _cfg("auto"), progress=False,
                        log=lambda m: None)
    assert len(res.people) == 3 and sorted(res.person_ids) == [0, 1, 2]
    who = [_match(r.joints, world) for r in res.people]
    assert sorted(w for w, _ in who) == [0, 1, 2]
    assert max(e for _, e in who) < 0.02  # metres: each person's own detections only
    assert who[0][0] == 1  # the first is the subject: the walker seen by most cameras, not the still bystander
    for r, (w, _) in zip(res.people, who):
        assert r.valid.all()
        # the views used for a person are the ones that see it (walker 0 is not seen by camera 4)
        assert r.used[:, 3].any() == (w != 0)
    # files: a person axis in the NPZ and JSON, one TRC / C3D per person
    z = np.load(tmp_path / "out" / "joints3d.npz")
    assert z["joints"].shape == (12, 3, 25, 3) and z["person_ids"].tolist() == res.person_ids
    for i, r in zip(res.person_ids, res.people):
        pts, names, fps = read_trc(tmp_path / "out" / f"joints3d_person{i}.trc")
        assert pts.shape == (12, 25, 3) and fps == 30.0
        assert names == opensim_markers(r)[1] and "Nose" in names  # the markers of the one-person TRC
        assert (tmp_path / "out" / f"joints3d_person{i}.c3d").stat().st_size > 0
    ppl = res.summary["people"]
    assert ppl["seen"] == 3 and all(v["segments"] == [[0, 11]] for v in ppl["ids"].values())
    assert set(res.summary["persons"]) == {str(i) for i in res.person_ids}


def test_one_person_is_the_moving_subject_and_the_choice_is_said(tmp_path):
    calib, pose, world = _trial(tmp_path)
    said = []
    res = run_inference(InferenceInputs(calib, tmp_path / "out", [pose]), _cfg("1"), progress=False,
                        log=said.append)
    assert res.people == [] and len(res.person_ids) == 1
    w, err = _match(res.joints, world)
    assert w in (0, 1) and err < 0.02
    assert any("3 people seen" in m and "static bystander" in m for m in said)
    assert res.joints.shape == (12, 25, 3) and (tmp_path / "out" / "joints3d.trc").exists()
    # asking for the bystander by rule or by ID
    res2 = run_inference(InferenceInputs(calib, tmp_path / "o2", [pose]), _cfg("1", "views"), progress=False,
                         log=lambda m: None)
    assert _match(res2.joints, world)[0] == 2
    bid = res.summary["people"]["ids"]
    still = [int(k) for k, v in bid.items() if v["static"]]
    res3 = run_inference(InferenceInputs(calib, tmp_path / "o3", [pose]), _cfg("1", str(still[0])), progress=False,
                         log=lambda m: None)
    assert _match(res3.joints, world)[0] == 2


def test_two_people_best_first(tmp_path):
    calib, pose, world = _trial(tmp_path)
    res = run_inference(InferenceInputs(calib, tmp_path / "out", [pose]), _cfg("2", "moving"), progress=False,
                        log=lambda m: None)
    assert len(res.people) == 2
    assert sorted(_match(r.joints, world)[0] for r in res.people) == [0, 1]


@pytest.mark.parametrize("change,match", [
    (dict(people=PeopleConfig(count="0")), "people must be"),
    (dict(people=PeopleConfig(count="two")), "people must be"),
    (dict(people=PeopleConfig(select="tallest")), "selection rule"),
    (dict(people=PeopleConfig(count="2"), person="largest"), "multiview"),
])
def test_bad_people_settings_fail_before_any_work(tmp_path, change, match):
    cfg = dataclasses.replace(_cfg(), **change)
    with pytest.raises(AdafuseError, match=match):
        run_inference(InferenceInputs(tmp_path / "missing.toml", tmp_path / "o", [tmp_path / "nothing"]), cfg,
                      progress=False, log=lambda m: None)


def test_an_unknown_person_id_is_refused(tmp_path):
    calib, pose, _ = _trial(tmp_path, T=4)
    with pytest.raises(AdafuseError, match="person 7 was not seen"):
        run_inference(InferenceInputs(calib, tmp_path / "o", [pose]), _cfg("1", "7"), progress=False,
                      log=lambda m: None)


def test_the_cli_flags_reach_the_run(tmp_path, capsys):
    from adafuse.cli import main

    calib, pose, world = _trial(tmp_path)
    out = tmp_path / "cli"
    rc = main(["infer", "--calib", str(calib), "--keypoints", str(pose), "--out", str(out), "--fps", "30",
               "--method", "scorefuse", "--people", "2", "--person-select", "moving", "--overlays", "0", "--no-plot",
               "--quiet"])
    assert rc == 0
    z = np.load(out / "joints3d.npz")
    assert z["joints"].shape[:2] == (12, 2)
    who = sorted(_match(z["joints"][:, k], world)[0] for k in range(2))
    assert who == [0, 1]  # the two walkers, not the still bystander
    assert sorted(p.name for p in out.glob("joints3d_person*.trc")) == sorted(
        f"joints3d_person{i}.trc" for i in z["person_ids"])
    with pytest.raises(SystemExit):
        main(["infer", "--help"])
    assert "--people" in capsys.readouterr().out
