import re

import pytest
import torch

from adafuse.models.base import Backbone, HeatmapOutput
from adafuse.models.codec import encode
from adafuse.geometry.conversions import apply_affine
from adafuse.models.crops import crop_boxes, input_to_heatmap
from adafuse.models.evaluate import PCKhAccumulator, evaluate, pckh_hits


class Frames(torch.utils.data.Dataset):
    """Frames with known 2D joints; the box is 200 px wide, so the PCKh@0.5 threshold is 2.5 px."""

    def __init__(self, n=6):
        g = torch.Generator().manual_seed(0)
        self.j2d = 60 + 180 * torch.rand(n, 2, 15, 2, generator=g)
        self.occ = torch.rand(n, 2, 15, generator=g) < 0.3

    def __len__(self):
        return self.j2d.shape[0]

    def __getitem__(self, i):
        return {"images": torch.zeros(2, 300, 320, 3, dtype=torch.uint8), "joints_2d": self.j2d[i],
                "in_image": torch.ones(2, 15, dtype=torch.bool), "occluded": self.occ[i],
                "box": torch.tensor([50.0, 50.0, 250.0, 250.0]).expand(2, 4), "frame": i}


class Oracle(Backbone):
    """Gaussian heatmaps at the true joints, moved by ``shift`` image pixels on occluded joints."""

    joint_names = tuple(f"j{i}" for i in range(15))

    def __init__(self, ds, shift):
        self.ds, self.shift, self.calls = ds, shift, 0

    def predict(self, images, boxes):
        B = images.shape[0]
        j = self.ds.j2d[self.calls : self.calls + B].clone()
        j[..., 0] += self.shift * self.ds.occ[self.calls : self.calls + B]
        self.calls += B
        _, A = crop_boxes(images, boxes, (256, 256))
        affine = input_to_heatmap(256, 64) @ A
        return HeatmapOutput(encode(apply_affine(affine, j), (64, 64), 2.0)[0], affine)


@pytest.mark.parametrize("shift, occluded", [(0.0, 1.0), (2.0, 1.0), (3.0, 0.0)])
def test_evaluate_with_an_oracle(shift, occluded):
    ds = Frames()
    res = evaluate(Oracle(ds, shift), ds, batch=4, progress=False)
    assert res["pckh_visible"] == 1.0 and res["pckh_occluded"] == occluded
    assert res["n_visible"] == int((~ds.occ).sum()) and res["n_occluded"] == int(ds.occ.sum())
    assert res["median_px_visible"] < 0.05
    assert res["median_px_occluded"] == pytest.approx(shift, abs=0.05)
    assert set(res["per_joint"]) == set(Oracle.joint_names) and res["frames"] == 6


def test_pckh_hits_by_hand():
    gt = torch.zeros(1, 3, 2)
    pred = torch.tensor([[[2.4, 0.0], [0.0, 2.6], [1.5, 1.5]]])
    # box 200 px wide: head 5 px, threshold 2.5 px
    assert pckh_hits(pred, gt, torch.tensor([200.0])).tolist() == [[True, False, True]]


def test_accumulator_counts_per_joint():
    acc = PCKhAccumulator(2)
    gt = torch.zeros(1, 1, 2, 2)
    pred = torch.tensor([[[[0.0, 0.0], [9.0, 0.0]]]])
    acc.add(pred, gt, torch.tensor([[[0.0, 0.0, 200.0, 300.0]]]), torch.ones(1, 1, 2, dtype=torch.bool),
            torch.tensor([[[False, True]]]))
    r = acc.result(("a", "b"))
    assert r["per_joint"]["a"]["pckh_visible"] == 1.0 and r["per_joint"]["b"]["pckh_occluded"] == 0.0
    assert r["pckh_all"] == 0.5
    # 9 px error on a 200 px box: a hit from t = 9 / 5 = 1.8 on
    assert r["pckh_at"]["1.0"]["occluded"] == 0.0 and r["pckh_at"]["2.0"]["occluded"] == 1.0


def test_markdown_report_and_cli(tmp_path, capsys):
    import json

    from adafuse.cli import main as cli_main
    from adafuse.models.evaluate import markdown_report

    ds = Frames()
    good = evaluate(Oracle(ds, 0.0), ds, progress=False)
    bad = evaluate(Oracle(ds, 3.0), ds, progress=False)
    md = markdown_report({"good": good, "bad": bad})
    assert "| PCKh@0.5 (%) | 100.0 | 100.0 | 100.0 | 0.0 |" in md
    assert len(re.findall(r"\n\| j\d+ \|", md)) == 15
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    assert cli_main(["models", "report", f"bad={tmp_path / 'bad.json'}"]) == 0
    assert "| PCKh@0.5 (%) | 100.0 | 0.0 |" in capsys.readouterr().out


@pytest.mark.parametrize("model", [dict(arch="simplebaseline", depth=18, width=8, deconv_channels=16),
                                   dict(arch="fpn", trunk="mobilenet", width=8, decoder_channels=8)])
def test_models_evaluate_cli_runs_a_checkpoint_at_its_own_sizes(tmp_path, capsys, model):
    """``adafuse models evaluate --backbone model.pt`` uses the checkpoint's crop and heatmap sizes (here 128 px ->
    32 x 32, as 256 -> 64 at a quarter of the cost) and architecture, and reports what evaluate() does."""
    import json

    from adafuse.cli import main as cli_main
    from adafuse.config.backbone import BackboneConfig, ModelConfig
    from adafuse.config.base import config_to_dict
    from adafuse.config.data import GenerateConfig
    from adafuse.data.dataset import MultiViewDataset
    from adafuse.data.generate import generator
    from adafuse.io.checkpoint import save_atomic
    from adafuse.models.simplebaseline import SimpleBaseline, build_network

    data = tmp_path / "data"
    generator.generate(GenerateConfig(seed=2, frames=4, sequence_length=2, size=96, body="capsule", val_fraction=0.5),
                       data, progress=False)
    cfg = BackboneConfig(model=ModelConfig(**model), input_size=(128, 128), heatmap_size=(32, 32))
    torch.manual_seed(0)
    save_atomic({"config": config_to_dict(cfg), "model": build_network(cfg).state_dict()}, tmp_path / "model.pt")
    bb = SimpleBaseline.from_checkpoint(tmp_path / "model.pt")
    assert bb.input_size == (128, 128) and bb.heatmap_size == (32, 32)
    want = evaluate(bb, MultiViewDataset(data, "val"), progress=False)
    assert cli_main(["models", "evaluate", "--backbone", str(tmp_path / "model.pt"), "--data", str(data),
                     "--threads", "1", "--json", "--out", str(tmp_path / "e.json")]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got == json.loads((tmp_path / "e.json").read_text())
    for key in ("median_px_visible", "pckh_visible", "pckh_occluded", "n_visible", "n_occluded", "frames"):
        assert got[key] == pytest.approx(want[key], nan_ok=True), key
    assert got["frames"] == 2 and got["n_visible"] > 0
