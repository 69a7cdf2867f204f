import json
import math
from dataclasses import replace

import pytest
import torch

from adafuse.cli import main as cli_main
from adafuse.config.train import CacheConfig, EvalConfig, FusionTrainConfig, PseudoBackboneConfig
from adafuse.errors import AdafuseError
from adafuse.eval import evaluate as E
from adafuse.models.cache import build_cache, load_cache, pseudo_predictor
from adafuse.config.fusion import FusionConfig
from adafuse.engine import METHODS, reconstruct
from adafuse.eval.synthetic import look_at_rig, make_samples, write_annotations
from adafuse.fusion.weightnet import new_weight_net
from adafuse.train.fusion import train_from_caches

default_fusion_config = FusionConfig


def run_method(name, b, fc, net=None):
    return reconstruct(name, b.heatmaps, b.affine, b.cameras, fc, net)

PSEUDO = PseudoBackboneConfig(heatmap_size=(32, 32), sigma=1.5)


def _cache(tmp, n=8, V=5, pseudo=PSEUDO, seed=0, rate=0.2):
    folder = build_cache(make_samples(n, V=V, occluded_rate=rate, seed=seed), pseudo_predictor(pseudo), tmp,
                         {"backbone": "gt-noisy", "seed": seed}, CacheConfig(shard_size=8), need_images=False,
                         progress=False)
    return load_cache(folder)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return _cache(tmp_path_factory.mktemp("c"))


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    n = new_weight_net(default_fusion_config())
    n.eval()
    return n


def test_every_method_same_contract(cache, net):
    b = cache.batch([0, 1, 2])
    fc = default_fusion_config()
    for m in METHODS:
        out = run_method(m, b, fc, net)
        assert out.joints_2d.shape == (3, 5, 15, 2), m
        assert out.points.shape == (3, 15, 3) and out.valid.shape == (3, 15), m
        assert out.usable.shape == (3, 5, 15), m
    with pytest.raises(AdafuseError, match="weight network"):
        run_method("adafuse", b, fc, None)
    with pytest.raises(AdafuseError, match="unknown method"):
        run_method("magic", b, fc, net)


def test_weighted_dlt_uses_nofuse_joints_and_heatmap_maxima(cache, net):
    from adafuse.geometry.triangulation import triangulate

    b = cache.batch(list(range(8)))
    fc = default_fusion_config()
    plain, weighted = run_method("nofuse", b, fc), run_method("nofuse_weighted", b, fc)
    assert torch.equal(weighted.joints_2d, plain.joints_2d) and torch.equal(weighted.usable, plain.usable)
    w = plain.usable.float() * b.heatmaps.flatten(-2).amax(-1).float()
    assert torch.allclose(weighted.points, triangulate(b.cameras.to(dtype=torch.float64), plain.joints_2d, w.double()).points, atol=1e-9)
    # the pseudo-backbone weakens occluded joints' heatmaps, so weighting views by their maxima helps
    accs = E.evaluate_methods(cache, fc, net, EvalConfig(batch_size=4), ["nofuse", "nofuse_weighted"], progress=False)
    assert accs["nofuse_weighted"].summary()["mpjpe_mm"] < 0.9 * accs["nofuse"].summary()["mpjpe_mm"]


def test_exact_heatmaps_give_near_zero_error(tmp_path, net):
    clean = PseudoBackboneConfig(heatmap_size=(48, 48), sigma=1.5, jitter=0.0, visible_amp=(1.0, 1.0))
    c = _cache(tmp_path, n=4, V=4, pseudo=clean, rate=0.0)
    accs = E.evaluate_methods(c, default_fusion_config(), net, EvalConfig(batch_size=4), progress=False)
    s = E.summarise(accs)
    for m in ("nofuse", "ransac"):
        assert s[m]["mpjpe_mm"] < 15.0, (m, s[m]["mpjpe_mm"])
        assert s[m]["valid_fraction"] > 0.9


def test_occlusion_hurts_nofuse(cache, net):
    accs = E.evaluate_methods(cache, default_fusion_config(), net, EvalConfig(batch_size=4), ["nofuse"], progress=False)
    s = accs["nofuse"].summary()
    # PCKh@0.5 asks for sub-cell accuracy at this heatmap size, so compare the error distribution and a loose PCKh
    med = s["median_2d_error_head_lengths"]
    assert med["all"] < med["occluded"]
    assert s["pckh_curve"]["occluded"][-1] < s["pckh_curve"]["all"][-1]
    by = s["by_occluded_views"]["mpjpe_mm"]
    assert by[0] is not None and by[2] is not None and by[0] < by[2]


def test_camera_order_spreads_cameras():
    order = E.camera_order(look_at_rig(8))
    assert order[0] == 0 and order[1] == 4 and sorted(order) == list(range(8))
    assert set(order[2:4]) == {2, 6}


def test_full_evaluation_structure(cache, net, tmp_path):
    other = _cache(tmp_path / "r", n=4, V=3, seed=5)
    cfg = EvalConfig(batch_size=4, camera_counts=(3, 4, 5, 9), weights_figure_frames=2)
    fc = default_fusion_config()
    res = E.run_evaluation(cache, fc, {"full": net, "geometry": net}, cfg, rigs=[("ring3", other, fc, net)],
                           progress=False)
    # every method but dlt, which without input detections is NoFuse's joints with the confidence rule
    # (= nofuse_weighted)
    assert set(res["methods"]) == set(METHODS) - {"dlt"}
    for m, v in res["methods"].items():
        assert v["frames"] == 8
        assert 0 <= v["pckh_all"] <= 1 and 0 <= v["pckh_occluded"] <= 1
        assert v["mpjpe_mm"] > 0 and math.isfinite(v["mpjpe_mm"])
    assert res["methods"]["ransac"]["pckh_all"] == res["methods"]["nofuse"]["pckh_all"]
    assert res["camera_sweep"]["views"] == [3, 4, 5]
    assert len(res["camera_sweep"]["mpjpe_mm"]["adafuse"]) == 3
    assert sum(res["error_groups"]["frames"]) == 8
    assert res["ablation"]["appearance"] is None and res["ablation"]["geometry"]["mpjpe_mm"] > 0
    g = res["generalisation"]["ring3"]
    assert g["views"] == 3 and g["adafuse_transferred_mm"] == g["adafuse_trained_here_mm"]
    assert len(res["weight_examples"]) == 2 and len(res["weight_examples"][0]["weights"]) == 5
    sel = res["settings"]["ransac_selection"]
    assert sel["threshold_px"] in cfg.ransac_grid_px and len(sel["mpjpe_mm"]) == len(cfg.ransac_grid_px)
    best = min(x for x in sel["mpjpe_mm"] if x is not None)
    assert sel["mpjpe_mm"][cfg.ransac_grid_px.index(sel["threshold_px"])] == best
    json.dumps(res)  # JSON-ready


def test_cli_end_to_end_with_pseudo_backbone(tmp_path, cache):
    samples = make_samples(6, V=4, seed=3)
    write_annotations(samples, tmp_path / "ds", "val")
    write_annotations(make_samples(4, V=3, seed=4), tmp_path / "ring3", "val")
    run = train_from_caches(FusionTrainConfig(out=str(tmp_path / "fu"), epochs=1, batch_size=4, val_frames=0),
                            _cache(tmp_path / "tc", n=6, V=4), None, progress=False)
    conf = tmp_path / "e.toml"
    conf.write_text("batch_size = 3\ncamera_counts = [3, 4]\nransac_threshold_px = 8.0\n[pseudo]\nheatmap_size = [32, 32]\n")
    rc = cli_main(["evaluate", "--data", str(tmp_path / "ds"), "--backbone", "gt-noisy", "--fusion", run["weight_net"],
                   "--rig", f"ring3={tmp_path / 'ring3'}", "--out", str(tmp_path / "out"), "--json",
                   str(tmp_path / "r.json"), "--config", str(conf), "--quick", "--quiet"])
    assert rc == 0
    data = json.loads((tmp_path / "r.json").read_text())
    assert set(data["methods"]) == set(METHODS) - {"dlt"}
    assert data["settings"]["backbone"] == "gt-noisy"
    assert data["generalisation"]["ring3"]["adafuse_trained_here_mm"] is None
    text = (tmp_path / "out" / "report.md").read_text()
    assert "pseudo-backbone" in text
    assert (tmp_path / "out" / "camera_sweep.png").exists()


def test_threshold_selection_and_methods_run_with_swaps_and_refine(cache, net):
    # the RANSAC threshold sweep used the engine without the joint names: --swaps stopped evaluate with an error
    cfg = EvalConfig(batch_size=4, swaps=True, refine=True, ransac_select_frames=4, ransac_grid_px=(8.0, 20.0))
    sel = E.select_ransac_threshold(cache, default_fusion_config(), cfg, progress=False)
    assert sel["threshold_px"] in (8.0, 20.0) and len(sel["mpjpe_mm"]) == 2
    accs = E.evaluate_methods(cache, default_fusion_config(), net, replace(cfg, ransac_threshold_px=sel["threshold_px"]),
                              ["ransac", "adafuse+ransac"], progress=False)
    assert all(a.summary()["mpjpe_mm"] < 200 for a in accs.values())
