import csv
import json

import pytest
import torch

from adafuse.cli import main as cli_main
from adafuse.config.fusion import FusionConfig
from adafuse.config.train import CacheConfig, FusionTrainConfig, PseudoBackboneConfig
from adafuse.errors import AdafuseError, ConfigError
from adafuse.models.cache import build_cache, load_cache, pseudo_predictor
from adafuse.eval.synthetic import make_samples, write_annotations
from adafuse.train import fusion as TF
from adafuse.fusion.weightnet import load_weight_net, new_weight_net

PSEUDO = PseudoBackboneConfig(heatmap_size=(32, 32), sigma=1.5, occluded_shift=(3.0, 7.0))


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    folder = build_cache(make_samples(12, V=4, occluded_rate=0.25, seed=1), pseudo_predictor(PSEUDO),
                         tmp_path_factory.mktemp("cache"), {"backbone": "gt-noisy"}, CacheConfig(shard_size=8),
                         need_images=False, progress=False)
    return load_cache(folder)


def test_view_subsets(cache):
    b = cache.batch([0, 1, 2])
    gen = torch.Generator().manual_seed(0)
    state = gen.get_state()
    assert TF.view_subset(b, 0, gen) is b and TF.view_subset(b, 4, gen) is b
    assert torch.equal(gen.get_state(), state)  # runs without subsets draw nothing: unchanged by the option
    sizes = set()
    for _ in range(40):
        sub = TF.view_subset(b, 2, gen)
        k = sub.heatmaps.shape[1]
        sizes.add(k)
        # the subset's views are original views, in their order, with their cameras and labels
        match = [next(v for v in range(4) if torch.equal(sub.heatmaps[:, i], b.heatmaps[:, v])) for i in range(k)]
        assert match == sorted(set(match))
        assert torch.equal(sub.cameras.K, b.cameras.K[:, match]) and torch.equal(sub.occluded, b.occluded[:, match])
    assert sizes == {2, 3, 4}
    g1, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    assert torch.equal(TF.view_subset(b, 2, g1).heatmaps, TF.view_subset(b, 2, g2).heatmaps)
    with pytest.raises(ConfigError, match="min_views"):
        TF.train_from_caches(FusionTrainConfig(min_views=1), cache, None, progress=False)


def test_robust_loss_hand_value_and_mask():
    pred = torch.zeros(1, 1, 2, 2)
    tgt = torch.tensor([[[[3.0, -4.0], [100.0, 0.0]]]])
    x = 7.0
    want = 0.8 * (1 - (1 + x**2 / 768) ** -5) * 1000
    assert TF.robust_loss(pred, tgt, torch.tensor([[[True, False]]])).item() == pytest.approx(want, rel=1e-5)
    both = TF.robust_loss(pred, tgt, torch.tensor([[[True, True]]])).item()
    far = 0.8 * (1 - (1 + 100.0**2 / 768) ** -5) * 1000
    assert both == pytest.approx((want + far) / 2, rel=1e-5)
    assert far < 800  # bounded: an outlier cannot dominate


def test_mse_loss_ignores_scale_and_sees_shape():
    from adafuse.models.codec import encode

    p = torch.tensor([[[[10.0, 12.0]]]])
    t = encode(p, (32, 32), 2.0)[0]
    m = torch.ones(1, 1, 1, dtype=torch.bool)
    assert TF.heatmap_mse_loss(3.0 * t, p, m, 2.0).item() == pytest.approx(0.0, abs=1e-10)
    shifted = encode(p + 4, (32, 32), 2.0)[0]
    assert TF.heatmap_mse_loss(shifted, p, m, 2.0).item() > 1e-3


def test_loss_mask_counts_joints_seen_in_three_views(cache):
    b = cache.batch([0, 1])
    m = TF.loss_mask(b, 3)
    seen = (b.in_image & ~b.occluded).sum(1) >= 3  # (B, J)
    assert torch.equal(m.any(1), seen & m.any(1))  # never a joint seen in < 3 views
    assert not (m & ~b.in_image).any()
    assert m[b.occluded & seen.unsqueeze(1) & b.in_image].any()  # occluded views of such joints do count
    assert TF.loss_mask(b, 5).sum() == 0  # V = 4 views can never show a joint 5 times


def test_bad_config_values():
    with pytest.raises(ConfigError, match="loss"):
        TF._validate(FusionTrainConfig(loss="l1"))
    with pytest.raises(ConfigError, match="mode"):
        TF._validate(FusionTrainConfig(mode="both"))


def test_robust_loss_training_step_changes_weights(cache, tmp_path):
    cfg = FusionTrainConfig(out=str(tmp_path / "run"), epochs=1, batch_size=4, loss="robust", val_frames=0,
                            max_steps_per_epoch=1, lr=1e-2)
    res = TF.train_from_caches(cfg, cache, None, progress=False)
    torch.manual_seed(cfg.seed)
    fresh = new_weight_net(TF.fusion_config_for(cfg)).state_dict()
    trained = torch.load(res["weight_net"], weights_only=True)["weight_net"]
    assert any(not torch.equal(fresh[k], trained[k]) for k in fresh)
    assert res["metrics"]["loss"] > 0


def test_train_resume_and_load(cache, tmp_path):
    cfg = FusionTrainConfig(out=str(tmp_path / "run"), epochs=2, batch_size=4, val_frames=2,
                            max_steps_per_epoch=2, lr=1e-3)
    full = TF.train_from_caches(cfg, cache, cache, progress=False)
    rows = list(csv.DictReader(open(tmp_path / "run" / "log.csv")))
    assert [int(r["epoch"]) for r in rows] == [0, 1]
    assert all(float(r["loss"]) >= 0 for r in rows)
    assert float(rows[-1]["val_adafuse_mpjpe_mm"]) > 0
    for f in ("last.pt", "epoch_000.pt", "epoch_001.pt", "weight_net.pt", "metrics.json", "config.json"):
        assert (tmp_path / "run" / f).exists(), f
    net, fcfg, info = load_weight_net(full["weight_net"])
    assert info["mode"] == "full" and info["seed"] == 0 and info["epoch"] == 1
    assert not net.training
    # an existing run is not overwritten without resume
    with pytest.raises(AdafuseError, match="resume"):
        TF.train_from_caches(cfg, cache, None, progress=False)
    # interrupted after epoch 1, then resumed: the same weights as the uninterrupted run
    part = FusionTrainConfig(**{**cfg.__dict__, "out": str(tmp_path / "run2"), "epochs": 1})
    TF.train_from_caches(part, cache, cache, progress=False)
    resumed = FusionTrainConfig(**{**cfg.__dict__, "out": str(tmp_path / "run2")})
    TF.train_from_caches(resumed, cache, cache, resume=True, progress=False)
    a = torch.load(tmp_path / "run" / "weight_net.pt", weights_only=True)["weight_net"]
    b = torch.load(tmp_path / "run2" / "weight_net.pt", weights_only=True)["weight_net"]
    for k in a:
        assert torch.allclose(a[k].float(), b[k].float(), atol=1e-6), k
    assert len(list(csv.DictReader(open(tmp_path / "run2" / "log.csv")))) == 2
    # a run of another loss/backbone/data is never resumed silently
    other = FusionTrainConfig(**{**resumed.__dict__, "loss": "robust", "epochs": 3})
    with pytest.raises(AdafuseError, match="loss"):
        TF.train_from_caches(other, cache, None, resume=True, progress=False)
    flipped = FusionTrainConfig(**{**resumed.__dict__, "cache": CacheConfig(flip_test=True), "epochs": 3})
    with pytest.raises(AdafuseError, match="flip_test"):
        TF.train_from_caches(flipped, cache, None, resume=True, progress=False)
    subsets = FusionTrainConfig(**{**resumed.__dict__, "min_views": 2, "epochs": 3})
    with pytest.raises(AdafuseError, match="min_views"):
        TF.train_from_caches(subsets, cache, None, resume=True, progress=False)


def test_cli_trains_from_an_annotation_folder(tmp_path):
    samples = make_samples(8, V=4, seed=2)
    write_annotations(samples[:6], tmp_path / "ds", "train")
    write_annotations(samples[6:], tmp_path / "ds", "val")
    conf = tmp_path / "f.toml"
    conf.write_text(
        f'data = "{tmp_path / "ds"}"\nbackbone = "gt-noisy"\nout = "{tmp_path / "run"}"\nepochs = 1\n'
        'batch_size = 3\nval_frames = 2\n[pseudo]\nheatmap_size = [32, 32]\n'
    )
    assert cli_main(["train", "fusion", "--config", str(conf), "--quiet"]) == 0
    assert (tmp_path / "run" / "weight_net.pt").exists()
    assert (tmp_path / "run" / "cache" / "ds").is_dir()
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["epoch"] == 0
    conf.write_text(conf.read_text() + "bogus = 1\n")
    assert cli_main(["train", "fusion", "--config", str(conf)]) == 2


def test_joint_finetuning_trains_backbone_with_frozen_bn(tmp_path):
    from adafuse.config import config_to_dict
    from adafuse.config.backbone import BackboneConfig, ModelConfig
    from adafuse.models.simplebaseline import SimpleBaseline, build_network
    from adafuse.io.checkpoint import save_atomic

    # width 16, not 8: with 8 channels, torch 2.13's oneDNN convolution backward (weights) corrupts the heap on
    # AVX-512/AMX CPUs with 2 threads (gdb: free() in mkldnn_convolution_backward_weights); 16 is clear of it
    bcfg = BackboneConfig(model=ModelConfig(depth=18, width=16, deconv_channels=16, num_deconv=3),
                          input_size=(64, 64), heatmap_size=(16, 16))
    torch.manual_seed(0)
    bnet = build_network(bcfg)
    with torch.no_grad():  # heatmaps above the low-confidence threshold, so that the loss reaches the backbone
        torch.nn.init.normal_(bnet.head.weight, std=0.5)
        bnet.head.bias.fill_(0.2)
    save_atomic({"config": config_to_dict(bcfg), "model": bnet.state_dict()}, tmp_path / "bb.pt")
    samples = make_samples(4, V=3, seed=7)
    write_annotations(samples[:3], tmp_path / "ds", "train", images=True)
    write_annotations(samples[3:], tmp_path / "ds", "val", images=True)
    cfg = FusionTrainConfig(data=str(tmp_path / "ds"), backbone=str(tmp_path / "bb.pt"), out=str(tmp_path / "run"),
                            epochs=1, batch_size=2, finetune_backbone=True, backbone_lr=1e-2, val_frames=1,
                            fusion=FusionConfig(sigma=1.0))
    res = TF.train(cfg, progress=False)
    assert res["metrics"]["epoch"] == 0 and "val_adafuse_mpjpe_mm" in res["metrics"]  # None: an untrained net
    tuned = SimpleBaseline.from_checkpoint(res["backbone"]).net.state_dict()
    before = bnet.state_dict()
    changed = [k for k in before if k.endswith("weight") and not torch.equal(before[k], tuned[k])]
    assert changed  # the backbone learned
    stats = [k for k in before if k.endswith("running_mean") or k.endswith("running_var")]
    assert stats and all(torch.equal(before[k], tuned[k]) for k in stats)  # BN statistics frozen
    with pytest.raises(ConfigError, match="SimpleBaseline"):
        TF.train(FusionTrainConfig(finetune_backbone=True, backbone="gt-noisy", out=str(tmp_path / "x")), progress=False)


@pytest.mark.parametrize("changes, match", [({"min_visible_views": 99}, "min_visible_views = 99 but the dataset has 4"),
                                            ({"min_views": 5}, "min_views must be 0 .* or 2..4")])
def test_settings_the_dataset_cannot_meet_are_refused_before_training(cache, tmp_path, changes, match):
    """min_visible_views = 99 trained on loss 0.0 and wrote a weight net (exit 0)."""
    cfg = FusionTrainConfig(out=str(tmp_path / "run"), epochs=1, batch_size=4, val_frames=0, **changes)
    with pytest.raises(ConfigError, match=match):
        TF.train_from_caches(cfg, cache, None, progress=False)
    assert not (tmp_path / "run").exists()


def test_train_joints_restrict_the_loss_to_those_joints(cache):
    import dataclasses

    from adafuse.data.joints import OCCLUSION_PERSON

    b = cache.batch([0, 1, 2, 3])
    base = FusionTrainConfig(loss="robust")
    wrists = dataclasses.replace(base, train_joints=("lwrist", "rwrist"))
    fc = TF.fusion_config_for(base)
    torch.manual_seed(0)
    net = new_weight_net(fc)
    keep = torch.tensor([n in wrists.train_joints for n in OCCLUSION_PERSON])
    # move every other joint's heatmaps (their fused joints change): the wrists' loss must not, the full one must
    moved = dataclasses.replace(b, heatmaps=torch.where(keep[None, None, :, None, None], b.heatmaps,
                                                         b.heatmaps.roll(5, -1)))
    with torch.no_grad():
        assert TF.fusion_loss(wrists, moved, fc, net) == TF.fusion_loss(wrists, b, fc, net)
        assert TF.fusion_loss(base, moved, fc, net) != TF.fusion_loss(base, b, fc, net)
        every = dataclasses.replace(base, train_joints=OCCLUSION_PERSON)
        assert TF.fusion_loss(every, b, fc, net) == TF.fusion_loss(base, b, fc, net)
    with pytest.raises(ConfigError, match="train_joints"):
        FusionTrainConfig(train_joints=("left_wrist",))
