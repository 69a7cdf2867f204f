import json
from dataclasses import replace

import pytest
import torch

from adafuse.config.train import CacheConfig, PseudoBackboneConfig
from adafuse.errors import AdafuseError
from adafuse.models.cache import build_cache, load_cache, pseudo_predictor
from adafuse.models.pseudo import gt_noisy_heatmaps
from adafuse.eval.synthetic import make_samples

META = {"backbone": "gt-noisy", "data": "synthetic", "split": "val"}


def test_build_load_roundtrip(tmp_path):
    samples = make_samples(7, V=4)
    pcfg = PseudoBackboneConfig(heatmap_size=(32, 32))
    folder = build_cache(samples, pseudo_predictor(pcfg), tmp_path / "c", META, CacheConfig(shard_size=3, batch_size=2),
                         need_images=False, progress=False)
    meta = json.loads((folder / "meta.json").read_text())
    assert meta["frames"] == 7 and len(meta["shards"]) == 3 and meta["shards"][0] == "shard_000000_000003.pt"
    cache = load_cache(folder)
    assert len(cache) == 7 and cache.num_views == 4 and cache.num_joints == 15
    b = cache.batch([5, 6])
    st = lambda k: torch.stack([samples[i][k] for i in (5, 6)])  # noqa: E731
    assert torch.equal(b.joints_2d, st("joints_2d").float())
    assert torch.equal(b.occluded, st("occluded"))
    hm, A = gt_noisy_heatmaps(st("joints_2d"), st("box"), st("in_image"), st("occluded"), pcfg, torch.tensor([5, 6]))
    assert torch.allclose(b.heatmaps, hm, atol=1e-3)  # float16 storage
    assert torch.allclose(b.affine, A)
    assert torch.allclose(b.cameras.K, samples[5]["cameras"].K.unsqueeze(0).expand(2, 4, 3, 3))
    hc = b.heatmap_cameras
    assert torch.allclose(hc.K, A @ b.cameras.K, atol=1e-5)
    sub = b.views([0, 2])
    assert sub.heatmaps.shape[1] == 2 and torch.equal(sub.joints_2d, b.joints_2d[:, [0, 2]])
    assert [x.index.tolist() for x in cache.iter_batches(3, limit=5)] == [[0, 1, 2], [3, 4]]


def test_resume_rebuilds_only_missing_and_rebuilds_on_other_source(tmp_path):
    samples = make_samples(6, V=3)
    pred = pseudo_predictor(PseudoBackboneConfig(heatmap_size=(16, 16)))
    calls = []

    def counting(batch):
        calls.append(batch["keys"].tolist())
        return pred(batch)

    cfg = CacheConfig(shard_size=2, batch_size=2)
    folder = build_cache(samples, counting, tmp_path / "c", META, cfg, need_images=False, progress=False)
    before = load_cache(folder).data["heatmaps"].clone()
    # simulate an interrupted run: last shard and meta missing
    (folder / "shard_000004_000006.pt").unlink()
    (folder / "meta.json").unlink()
    calls.clear()
    build_cache(samples, counting, folder, META, cfg, need_images=False, progress=False)
    assert calls == [[4, 5]]
    assert torch.equal(load_cache(folder).data["heatmaps"], before)
    # finished cache: nothing recomputed
    calls.clear()
    build_cache(samples, counting, folder, META, cfg, need_images=False, progress=False)
    assert calls == []
    # fewer frames asked: the cache is reused and loaded in part
    build_cache(samples, counting, folder, META, replace(cfg, max_frames=3), need_images=False, progress=False)
    assert calls == []
    part = load_cache(folder, 3)
    assert len(part) == 3 and torch.equal(part.data["heatmaps"], before[:3])
    # another backbone: everything recomputed
    build_cache(samples, counting, folder, dict(META, backbone="other"), cfg, need_images=False, progress=False)
    assert len(calls) == 3


def test_growing_a_cache_keeps_full_shards(tmp_path):
    samples = make_samples(7, V=3)
    pred = pseudo_predictor(PseudoBackboneConfig(heatmap_size=(16, 16)))
    calls = []

    def counting(batch):
        calls.append(batch["keys"].tolist())
        return pred(batch)

    cfg = CacheConfig(shard_size=3, batch_size=3)
    folder = build_cache(samples, counting, tmp_path / "c", META, replace(cfg, max_frames=4), need_images=False,
                         progress=False)
    assert len(load_cache(folder)) == 4
    calls.clear()
    build_cache(samples, counting, folder, META, cfg, need_images=False, progress=False)
    assert calls == [[3, 4, 5], [6]]  # frames 0-2 kept, the partial shard [3, 4) replaced
    full = load_cache(folder)
    assert len(full) == 7 and full.data["frame"].tolist() == list(range(7))
    assert sorted(p.name for p in folder.glob("shard_*.pt")) == ["shard_000000_000003.pt", "shard_000003_000006.pt",
                                                                  "shard_000006_000007.pt"]


def test_unfinished_cache_is_an_error(tmp_path):
    with pytest.raises(AdafuseError, match="meta.json"):
        load_cache(tmp_path)


def test_the_flip_test_setting_identifies_a_checkpoint_cache(tmp_path):
    from adafuse.config.backbone import BackboneConfig, ModelConfig
    from adafuse.config.base import config_to_dict
    from adafuse.models.cache import cache_folder, make_predictor
    from adafuse.models.simplebaseline import build_network
    from adafuse.io.checkpoint import save_atomic

    cfg = BackboneConfig(model=ModelConfig(depth=18, width=8, deconv_channels=16), input_size=(64, 64),
                         heatmap_size=(16, 16))
    save_atomic({"config": config_to_dict(cfg), "model": build_network(cfg).state_dict()}, tmp_path / "model.pt")
    images = torch.randint(0, 255, (1, 2, 80, 100, 3), dtype=torch.uint8)
    batch = {"images": images, "box": torch.tensor([10.0, 10.0, 60.0, 70.0]).expand(1, 2, 4)}
    out = {}
    for flip in (True, False):
        predict, meta = make_predictor(str(tmp_path / "model.pt"), PseudoBackboneConfig(), flip_test=flip)
        assert meta.get("flip_test", False) is flip
        out[flip] = predict(batch)[0]
    assert out[True].shape == out[False].shape == (1, 2, 15, 16, 16)
    assert (out[True] - out[False]).abs().max() > 0.01 * out[False].abs().max()
    assert make_predictor("gt-noisy", PseudoBackboneConfig(), flip_test=True)[1].get("flip_test") is None
    folders = {cache_folder("c", "o", "d", "val", str(tmp_path / "model.pt"), flip) for flip in (True, False)}
    assert len(folders) == 2 and any(f.name.endswith("-flip") for f in folders)


def test_imported_and_onnx_backbones_make_caches_of_our_joints(tmp_path):
    # the weight net is trained on caches of our 15 joints: a released checkpoint (models import) or an ONNX model
    # of another skeleton is mapped onto them (adafuse.models.registry), so `adafuse train fusion` can use it
    import onnx  # noqa: F401  (adafuse[onnx] is in the test extra: never skipped)

    from adafuse.data.joints import OCCLUSION_PERSON
    from adafuse.models.cache import make_predictor
    from adafuse.models.convert import import_checkpoint
    from adafuse.models.onnx import export_onnx
    from adafuse.models.registry import JointMapped

    from .test_convert import official_state
    from .test_onnx import POINTS, RedHeatmaps, _blob_views, _image_positions

    torch.save({"state_dict": official_state(joints=17)}, tmp_path / "pose_resnet_18_96x64.pth.tar")
    import_checkpoint(tmp_path / "pose_resnet_18_96x64.pth.tar", tmp_path / "coco.pt", "simplebaseline")
    halpe = export_onnx(RedHeatmaps(26, "msra"), tmp_path / "halpe.onnx", (192, 256), ["heatmaps"])
    imgs, boxes = _blob_views(POINTS)
    for path in (tmp_path / "coco.pt", halpe):
        predict, meta = make_predictor(str(path), PseudoBackboneConfig())
        assert meta["backbone"] == str(path.resolve())
        heatmaps, affine = predict({"images": imgs, "box": boxes})
        assert heatmaps.shape[:3] == (1, 3, len(OCCLUSION_PERSON)) and affine.shape == (1, 3, 3, 3)
    # the ONNX model's blob comes back at every exact joint (hips, knees, ...) through the mapping
    from adafuse.models.cache import load_backbone

    bb = load_backbone(str(halpe))
    assert isinstance(bb, JointMapped) and bb.joint_names == OCCLUSION_PERSON
    pos, _ = _image_positions(bb(imgs, boxes))
    assert float((pos - torch.tensor(POINTS, dtype=torch.float64)[None, :, None]).norm(dim=-1).max()) < 0.3
    with pytest.raises(AdafuseError, match="test-time flip"):
        make_predictor(str(halpe), PseudoBackboneConfig(), flip_test=True)
