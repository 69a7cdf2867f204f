from types import SimpleNamespace

import pytest
import torch

from adafuse.config.train import CacheConfig, PseudoBackboneConfig
from adafuse.eval.accumulate import MethodAccumulator
from adafuse.models.cache import build_cache, load_cache, pseudo_predictor
from adafuse.eval.synthetic import make_samples


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    folder = build_cache(make_samples(6, V=4, occluded_rate=0.3), pseudo_predictor(PseudoBackboneConfig(heatmap_size=(16, 16))),
                         tmp_path_factory.mktemp("c"), {"backbone": "gt-noisy"}, CacheConfig(shard_size=4),
                         need_images=False, progress=False)
    return load_cache(folder)


def test_summary_matches_hand_computation(cache):
    acc = MethodAccumulator()
    offsets = []
    for batch in cache.iter_batches(4):
        B, V, J = batch.occluded.shape
        off = 0.01 * torch.arange(1, J + 1, dtype=torch.float32)  # joint j off by (j+1) cm along x
        X = batch.joints_world.clone()
        X[..., 0] += off
        valid = torch.ones(B, J, dtype=torch.bool)
        valid[:, 0] = False  # the root never triangulated
        j2d = batch.joints_2d.clone()
        j2d[batch.occluded] += 100.0  # every occluded 2D joint wrong, every other exact
        acc.add(batch, SimpleNamespace(joints_2d=j2d, points=X, valid=valid, weights=None))
        offsets.append(off)
    s = acc.summary()
    assert s["frames"] == 6
    gt_ok = cache.data["in_image"].sum(1) >= 2
    assert gt_ok.all()  # the synthetic rig sees every joint
    expected = torch.arange(2, 16).double().mean() * 10  # mm, joints 1..14 valid
    assert s["mpjpe_mm"] == pytest.approx(float(expected))
    assert s["mpjpe_masked_as_zero_mm"] == pytest.approx(float(torch.arange(2, 16).double().sum() * 10 / 15))
    assert s["valid_fraction"] == pytest.approx(14 / 15)
    assert s["mpjpe_per_joint_mm"]["root"] is None
    assert s["mpjpe_per_joint_mm"]["rhip"] == pytest.approx(20.0)
    assert s["pckh_occluded"] == 0.0 and s["pckh_visible"] == 1.0
    inim, occ = cache.data["in_image"], cache.data["occluded"]
    assert s["pckh_all"] == pytest.approx(float((inim & ~occ).sum() / inim.sum()))
    b = s["by_occluded_views"]
    assert b["views"] == [0, 1, 2, 3, 4]
    assert sum(b["share"]) == pytest.approx(1.0)
    n_occ = (occ & inim).sum(1)[:, 1:]
    assert b["share"][0] == pytest.approx(float((n_occ == 0).double().mean()))
    assert acc.frame_mpjpe().shape == (6,)
    c = s["pckh_curve"]
    assert c["t"][0] == 0.5 and c["all"][0] == pytest.approx(s["pckh_all"])
    assert c["all"] == sorted(c["all"]) and c["occluded"] == sorted(c["occluded"])
    assert s["median_2d_error_head_lengths"]["all"] == 0.0  # most joints exact
    assert s["median_2d_error_head_lengths"]["occluded"] > 4  # occluded ones 100 px off
