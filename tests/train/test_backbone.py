import dataclasses
import os
import socket

import pytest
import torch
import torch.multiprocessing as mp

from adafuse.cli import main as cli_main
from adafuse.config.backbone import BackboneConfig, ModelConfig, OptimConfig
from adafuse.errors import AdafuseError
from adafuse.models.simplebaseline import SimpleBaseline
from adafuse.train.backbone import joints_mse, train
from adafuse.io.checkpoint import load

from .conftest import ToyDataset


def tiny_cfg(run_dir, **kw):
    base = BackboneConfig(
        model=ModelConfig(depth=18, width=8, deconv_channels=16), input_size=(64, 64), heatmap_size=(16, 16),
        sigma=1.5, epochs=2, batch=4, threads=1, seed=3, run_dir=str(run_dir),
        optim=OptimConfig(lr=3e-3, lr_steps=(1,), lr_factor=0.5),
    )
    return dataclasses.replace(base, **kw)


def test_joints_mse_by_hand():
    pred = torch.zeros(1, 2, 2, 2)
    target = torch.ones(1, 2, 2, 2)
    assert joints_mse(pred, target, torch.tensor([[1.0, 0.0]])).item() == pytest.approx(0.5 * 4 / 8)
    assert joints_mse(pred, target, torch.tensor([[1.0, 1.0]])).item() == pytest.approx(0.5)


@pytest.mark.parametrize("name", ["backbone-cpu", "backbone-r50-256", "backbone-r152-384", "backbone-hr64-stage1",
                                  "backbone-hr64-stage2"])
def test_shipped_configs_load(name):
    from pathlib import Path

    from adafuse.config import load_config

    cfg = load_config(Path(__file__).parents[2] / "configs" / f"{name}.toml", BackboneConfig)
    assert cfg.heatmap_size[0] * 4 == cfg.input_size[0]


def test_train_writes_files_and_learns(tmp_path, toy_data):
    cfg = tiny_cfg(tmp_path / "run", epochs=3)
    metrics = train(cfg, datasets=toy_data, progress=False)
    names = sorted(os.listdir(tmp_path / "run"))
    assert names == ["config.toml", "last.pt", "log.csv", "metrics.json", "model.pt"]
    rows = (tmp_path / "run" / "log.csv").read_text().strip().splitlines()
    assert len(rows) == 4 and rows[0].startswith("epoch,lr,train_loss")
    state = load(tmp_path / "run" / "last.pt")
    losses = [h["train_loss"] for h in state["history"]]
    assert losses[-1] < losses[0]
    assert [h["lr"] for h in state["history"]] == pytest.approx([3e-3, 1.5e-3, 1.5e-3])
    assert set(metrics["per_joint"]) and 0 <= metrics["pckh_visible"] <= 1
    assert metrics["n_visible"] + metrics["n_occluded"] == 4 * 2 * 15
    bb = SimpleBaseline.from_checkpoint(tmp_path / "run" / "model.pt")
    assert bb.heatmap_size == (16, 16)
    with pytest.raises(AdafuseError, match="--resume"):
        train(cfg, datasets=toy_data, progress=False)


def test_resume_equals_an_uninterrupted_run(tmp_path, toy_data):
    full = tiny_cfg(tmp_path / "full", epochs=2)
    train(full, datasets=toy_data, progress=False)
    part = tiny_cfg(tmp_path / "part", epochs=1)
    train(part, datasets=toy_data, progress=False)
    train(dataclasses.replace(part, epochs=2), resume=True, datasets=toy_data, progress=False)
    a, b = load(tmp_path / "full" / "last.pt"), load(tmp_path / "part" / "last.pt")
    assert b["epoch"] == 1 and len(b["history"]) == 2
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    assert (tmp_path / "full" / "log.csv").read_text().count("\n") == (tmp_path / "part" / "log.csv").read_text().count("\n")


def _ddp_worker(rank, world, port, run_dir, out):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank))
    import torch.distributed as dist

    cfg = tiny_cfg(run_dir, epochs=1, batch=2)
    metrics = train(cfg, datasets=(ToyDataset(16, seed=0), ToyDataset(4, seed=1)), progress=False)
    dist.barrier()  # rank 0 has written model.pt
    params = torch.cat([p.float().flatten() for p in load(os.path.join(run_dir, "model.pt"))["model"].values()])
    torch.save({"metrics": metrics, "params": params}, f"{out}{rank}.pt")
    dist.destroy_process_group()


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_distributed_gloo_two_processes(tmp_path):
    run_dir = str(tmp_path / "ddp")
    mp.spawn(_ddp_worker, args=(2, _free_port(), run_dir, str(tmp_path / "out")), nprocs=2, join=True)
    r0, r1 = torch.load(tmp_path / "out0.pt"), torch.load(tmp_path / "out1.pt")
    assert r0["metrics"]["n_visible"] + r0["metrics"]["n_occluded"] == 4 * 2 * 15  # validation reduced over ranks
    scalars = ["pckh_visible", "pckh_occluded", "median_px_visible", "n_visible", "n_occluded"]
    assert [r0["metrics"][k] for k in scalars] == [r1["metrics"][k] for k in scalars]
    assert torch.equal(r0["params"], r1["params"])
    state = load(os.path.join(run_dir, "last.pt"))
    assert state["history"][0]["steps"] == 4  # 16 frames / 2 ranks / batch 2


def test_cli_errors_are_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("epochs = 2\nlearning_rate = 1.0\n")
    assert cli_main(["train", "backbone", "--config", str(bad)]) == 2
    assert "learning_rate" in capsys.readouterr().err
    good = tmp_path / "good.toml"
    good.write_text(f'run_dir = "{tmp_path / "r"}"\n[data]\nroot = "{tmp_path / "missing"}"\n')
    assert cli_main(["train", "backbone", "--config", str(good)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not exist" in err or "not available" in err


def test_resume_takes_the_schedule_from_the_config(tmp_path, toy_data):
    cfg = tiny_cfg(tmp_path / "run", epochs=1, optim=OptimConfig(lr=3e-3, lr_steps=(5,), lr_factor=0.5))
    train(cfg, datasets=toy_data, progress=False)
    shorter = dataclasses.replace(cfg, epochs=3, optim=OptimConfig(lr=3e-3, lr_steps=(1, 2), lr_factor=0.1))
    train(shorter, resume=True, datasets=toy_data, progress=False)
    lrs = [h["lr"] for h in load(tmp_path / "run" / "last.pt")["history"]]
    assert lrs == pytest.approx([3e-3, 3e-4, 3e-5])


def test_init_matching_starts_an_fpn_from_a_simplebaseline_trunk(tmp_path, toy_data):
    from adafuse.models.simplebaseline import PoseResNet
    from adafuse.train.backbone import init_matching

    src = PoseResNet(18, 15, width=8, deconv_channels=16)
    cfg = tiny_cfg(tmp_path / "r", model=ModelConfig(arch="fpn", depth=18, width=8, decoder_channels=8))
    from adafuse.models.simplebaseline import build_network

    fpn = build_network(cfg)
    n = init_matching(fpn, src.state_dict())
    trunk = {k: v for k, v in src.state_dict().items() if k.startswith("backbone.")}
    assert n == len(trunk) + 1  # and head.bias: the same name and shape (15,) in both networks
    for k, v in trunk.items():
        assert torch.equal(fpn.state_dict()["trunk." + k[len("backbone."):]], v), k
    with pytest.raises(AdafuseError, match="init"):
        init_matching(fpn, {"nothing": torch.zeros(3)})


def test_augmented_fpn_run_trains_and_resumes(tmp_path, toy_data):
    from adafuse.config.backbone import AugmentConfig
    from adafuse.train.backbone import batch_targets

    aug = AugmentConfig(half_body_prob=0.5, color=0.3, occluder_prob=0.5)
    model = ModelConfig(arch="fpn", depth=18, width=8, decoder_channels=8)
    cfg = tiny_cfg(tmp_path / "run", epochs=2, model=model, augment=aug)
    batch = {k: torch.stack([torch.as_tensor(toy_data[0][i][k]) for i in range(2)])
             for k in ("images", "joints_2d", "in_image", "occluded", "box")}
    a = batch_targets(cfg, batch, torch.Generator().manual_seed(0), augment=True)
    b = batch_targets(cfg, batch, torch.Generator().manual_seed(0), augment=True)
    plain = batch_targets(cfg, batch, torch.Generator().manual_seed(0), augment=False)
    assert all(torch.equal(x, y) for x, y in zip(a, b)) and not torch.equal(a[0], plain[0])
    train(cfg, datasets=toy_data, progress=False)
    part = tiny_cfg(tmp_path / "part", epochs=1, model=model, augment=aug)
    train(part, datasets=toy_data, progress=False)
    train(dataclasses.replace(part, epochs=2), resume=True, datasets=toy_data, progress=False)
    x, y = load(tmp_path / "run" / "last.pt"), load(tmp_path / "part" / "last.pt")
    for k in x["model"]:
        assert torch.equal(x["model"][k], y["model"][k]), k
    assert SimpleBaseline.from_checkpoint(tmp_path / "run" / "model.pt").heatmap_size == (16, 16)
