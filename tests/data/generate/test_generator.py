"""End to end: capsule body, tiny images; labels, determinism, resume, stats."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("moderngl")

from adafuse.config.data import GenerateConfig  # noqa: E402
from adafuse.data.generate import generator  # noqa: E402
from adafuse.data.generate.mesh import PERSON_ID, Mesh  # noqa: E402
from adafuse.data.generate.render import Renderer  # noqa: E402
from adafuse.errors import AdafuseError  # noqa: E402

CFG = GenerateConfig(seed=3, frames=8, sequence_length=4, size=96, body="capsule", depth=True, val_fraction=0.5)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    generator.generate(CFG, root, progress=False)
    return root


def _anns(root: Path):
    return [json.loads(p.read_text()) for p in sorted((root / "frames").glob("*/ann.json"))]


def test_layout_and_index(dataset):
    index = json.loads((dataset / "index.json").read_text())
    assert index["complete"] and index["n_frames"] == CFG.frames
    anns = _anns(dataset)
    assert len(anns) == CFG.frames
    assert {a["split"] for a in anns} == {"train", "val"}  # 2 sequences, val_fraction 0.5
    assert not list(dataset.rglob("*.tmp"))
    for a in anns:
        assert len(a["views"]) == 8
        for v in a["views"]:
            assert (dataset / v["image"]).exists() and (dataset / v["depth"]).exists()


def test_labels_agree_with_depth_maps(dataset):
    checked = 0
    for a in _anns(dataset):
        for v in a["views"]:
            depth = cv2.imread(str(dataset / v["depth"]), cv2.IMREAD_UNCHANGED).astype(np.float64) / 1000
            uv = np.asarray(v["joints_2d"])
            z = np.asarray(v["joints_3d"])[:, 2]
            for j, (inside, occ) in enumerate(zip(v["in_image"], v["occluded"])):
                if not inside:
                    assert not occ
                    continue
                d = depth[int(np.floor(uv[j, 1] + 0.5)), int(np.floor(uv[j, 0] + 0.5))]
                d = np.inf if d == 0 else d
                gap = abs(d - z[j])
                if abs(gap - CFG.occlusion_threshold) < 0.002:  # millimetre rounding of the PNG
                    continue
                assert occ == (gap > CFG.occlusion_threshold), (a["frame"], v["camera_id"], j, gap)
                checked += 1
    assert checked > 500


def test_visible_joints_land_on_person_pixels():
    seq = generator.plan(CFG)[0]
    st = generator.setup_sequence(CFG, seq)
    r = Renderer(CFG.size, CFG.size)
    on_person = total = occluded = 0
    for k in range(seq.n_frames):
        r.upload(Mesh.concat([st.scene.mesh, st.body_frames.mesh(k)]))
        rgb, depth, ids = r.render(st.cams, st.scene.light_dir, st.scene.ambient)
        j2d, jc = generator.project(st.cams, st.body_frames.joints[k])
        inside, occ, _ = generator.occlusion_labels(j2d, jc, depth, CFG.occlusion_threshold)
        vis = inside & ~occ
        uv = np.floor(j2d + 0.5).astype(int)
        for v, j in zip(*np.nonzero(vis)):
            total += 1
            on_person += ids[v, uv[v, j, 1], uv[v, j, 0]] == PERSON_ID
        occluded += occ.sum()
        # the person is drawn where the projected body is
        assert (ids == PERSON_ID).sum() > 0
    r.release()
    assert total > 50
    assert on_person / total > 0.97, (on_person, total)


def test_same_seed_identical_other_seed_differs(dataset, tmp_path):
    generator.generate(CFG, tmp_path / "again", progress=False)
    assert _files(tmp_path / "again") == _files(dataset)
    other = dataclasses.replace(CFG, seed=4, frames=4)
    generator.generate(other, tmp_path / "other", progress=False)
    a = json.loads((dataset / "frames/000000/ann.json").read_text())
    b = json.loads((tmp_path / "other/frames/000000/ann.json").read_text())
    assert a["joints_world"] != b["joints_world"]


def test_workers_give_the_same_files(dataset, tmp_path):
    generator.generate(CFG, tmp_path / "w2", workers=2, progress=False)
    assert _files(tmp_path / "w2") == _files(dataset)


def test_resume_after_partial_run_equals_uninterrupted(dataset, tmp_path):
    root = tmp_path / "part"
    out = generator.generate(CFG, root, progress=False, max_frames=3)
    assert out == {"written": 3, "frames": 3, "complete": False}
    assert not json.loads((root / "index.json").read_text())["complete"]
    # leftovers of a kill: a temp file and a frame folder with images but no annotation
    (root / "frames/000005").mkdir(parents=True)
    (root / "frames/000005/cam0.jpg").write_bytes(b"garbage")
    (root / "frames/000005/.ann.json.123.tmp").write_bytes(b"{")
    out = generator.generate(CFG, root, progress=False)
    assert out["written"] == CFG.frames - 3 and out["complete"]
    got = {k: v for k, v in _files(root).items() if not k.endswith(".tmp")}
    assert got == _files(dataset)


def test_killed_cli_run_resumes(dataset, tmp_path):
    cfgfile = tmp_path / "gen.toml"
    cfgfile.write_text("sequence_length = 4\nval_fraction = 0.5\n")
    root = tmp_path / "killed"
    cmd = [sys.executable, "-m", "adafuse.cli", "generate", "--out", str(root), "--frames", "8", "--seed", "3",
           "--size", "96", "--body", "capsule", "--depth", "--config", str(cfgfile), "--no-progress"]
    env = dict(os.environ, LP_NUM_THREADS="1")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 60
    while time.time() < deadline and len(list(root.glob("frames/*/ann.json"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_before = len(list(root.glob("frames/*/ann.json")))
    assert 2 <= n_before
    for ann in root.glob("frames/*/ann.json"):
        json.loads(ann.read_text())  # never half-written
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    got = {k: v for k, v in _files(root).items() if not k.endswith(".tmp")}
    assert got == _files(dataset)


def test_other_config_in_same_folder_is_refused(dataset, tmp_path):
    root = tmp_path / "x"
    generator.generate(dataclasses.replace(CFG, frames=4), root, progress=False)
    with pytest.raises(AdafuseError, match="another config"):
        generator.generate(dataclasses.replace(CFG, frames=4, seed=9), root, progress=False)
    # more frames of the same config extend it
    out = generator.generate(dataclasses.replace(CFG, frames=8), root, progress=False)
    assert out["written"] == 4 and out["complete"]
    # --overwrite starts again from an empty folder
    out = generator.generate(dataclasses.replace(CFG, frames=4, seed=9), root, overwrite=True, progress=False)
    assert out["written"] == 4 and len(list(root.glob("frames/*/ann.json"))) == 4


def test_distorted_parametric_rig(tmp_path):
    from adafuse.config.data import RIGS
    from adafuse.data.dataset import MultiViewDataset

    cfg = dataclasses.replace(CFG, frames=2, sequence_length=2, rig=RIGS["random"], depth=False)
    generator.generate(cfg, tmp_path, progress=False)
    s = MultiViewDataset(tmp_path, "all")[0]
    V = RIGS["random"].n_cameras
    assert s["images"].shape == (V, 96, 96, 3)
    assert bool((s["cameras"].dist != 0).any())
    proj = s["cameras"].project(s["joints_world"].expand(V, 15, 3))
    ok = s["in_image"]
    assert ok.sum() > 30 and (proj[ok] - s["joints_2d"][ok]).abs().max() < 0.01


def test_stats(dataset):
    s = generator.dataset_stats(dataset)
    assert s["frames"] == CFG.frames and s["views"] == 8 and s["joints"] == 15
    assert sum(s["occluded_views_histogram"].values()) == CFG.frames * 15
    anns = _anns(dataset)
    occ = np.array([[v["occluded"] for v in a["views"]] for a in anns])
    inside = np.array([[v["in_image"] for v in a["views"]] for a in anns])
    assert s["occluded_fraction"] == pytest.approx(occ.sum() / inside.sum())
    assert 0.0 < s["occluded_fraction"] < 0.6
    assert set(s["per_joint_occlusion_rate"]) == set(anns[0]["joints"])


def test_split_is_by_sequence_and_exact():
    seqs = generator.plan(GenerateConfig(frames=400, sequence_length=20))
    assert sum(s.split == "val" for s in seqs) == 5 and len(seqs) == 20


def test_render_options_change_pixels_not_labels(dataset, tmp_path):
    from adafuse.config.data import LEGACY_RENDER

    root = tmp_path / "legacy"
    generator.generate(dataclasses.replace(CFG, render=LEGACY_RENDER), root, progress=False)
    a, b = _anns(dataset), _anns(root)
    assert a == b  # joints, boxes and occlusion labels do not depend on how frames look
    img = sorted(p for p in dataset.rglob("*.jpg"))[0]
    assert img.read_bytes() != (root / img.relative_to(dataset)).read_bytes()


def test_dataset_made_before_render_options_is_continued_as_rendered(tmp_path):
    from adafuse.config.data import LEGACY_RENDER

    root = tmp_path / "old"
    generator.generate(dataclasses.replace(CFG, frames=4, render=LEGACY_RENDER), root, progress=False)
    index = json.loads((root / "index.json").read_text())
    del index["config"]["render"]  # as written before RenderConfig existed
    (root / "index.json").write_text(json.dumps(index))
    out = generator.generate(dataclasses.replace(CFG, frames=8), root, progress=False)  # default render: legacy kept
    assert out["written"] == 4 and out["complete"]
    want = tmp_path / "want"
    generator.generate(dataclasses.replace(CFG, frames=8, render=LEGACY_RENDER), want, progress=False)
    assert sorted(p.name for p in root.rglob("*.jpg")) == sorted(p.name for p in want.rglob("*.jpg"))
    for p in sorted(want.rglob("*.jpg")):
        assert p.read_bytes() == (root / p.relative_to(want)).read_bytes()


def test_mirror_prob_mirrors_whole_sequences_and_changes_nothing_else():
    plain = [generator.setup_sequence(CFG, s) for s in generator.plan(CFG)]
    cfg = dataclasses.replace(CFG, frames=40, mirror_prob=0.5)
    seqs = generator.plan(cfg)
    mirrored = [generator.setup_sequence(cfg, s) for s in seqs]
    names = [m.clip for m in mirrored]
    assert 0 < sum(n.endswith("-mirrored") for n in names) < len(names)  # 10 sequences, p = 0.5
    for a, b in zip(plain, mirrored):  # the first sequences of both: same draws apart from the mirror
        assert b.clip.removesuffix("-mirrored") == a.clip and np.array_equal(a.times, b.times) and a.yaw == b.yaw
        np.testing.assert_array_equal(a.cams.K, b.cams.K)
        same = np.allclose(a.body_frames.joints, b.body_frames.joints)
        assert same != b.clip.endswith("-mirrored")


def test_dataset_made_before_mirror_prob_is_continued(tmp_path):
    root = tmp_path / "old"
    generator.generate(dataclasses.replace(CFG, frames=4), root, progress=False)
    index = json.loads((root / "index.json").read_text())
    del index["config"]["mirror_prob"]  # as written before the option existed
    (root / "index.json").write_text(json.dumps(index))
    out = generator.generate(CFG, root, progress=False)
    assert out["written"] == 4 and out["complete"]
    with pytest.raises(AdafuseError, match="mirror_prob"):
        generator.generate(dataclasses.replace(CFG, frames=12, mirror_prob=0.5), root, progress=False)


def test_mirror_prob_flag():
    import argparse

    from adafuse.data.generate.cli import config_from_args, register

    parser = argparse.ArgumentParser()
    register(parser)
    assert config_from_args(parser.parse_args(["--out", "x", "--mirror-prob", "0.5"])).mirror_prob == 0.5
    assert config_from_args(parser.parse_args(["--out", "x"])).mirror_prob == 0.0
