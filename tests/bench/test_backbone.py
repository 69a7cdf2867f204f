from pathlib import Path

import pytest
import torch

from adafuse.bench.backbone import CANDIDATES, HR64_CANDIDATE, candidate_network
from adafuse.cli import main as cli_main
from adafuse.config import load_config
from adafuse.config.backbone import BackboneConfig

CONFIGS = Path(__file__).parents[2] / "configs"


@pytest.mark.parametrize("stage", [1, 2])
def test_the_hr64_candidate_is_the_network_the_configs_train(stage):
    cfg = load_config(CONFIGS / f"backbone-hr64-stage{stage}.toml", BackboneConfig)
    assert cfg.input_size == (256, 256) and cfg.heatmap_size == (64, 64)
    for key, value in CANDIDATES[HR64_CANDIDATE].items():
        assert getattr(cfg.model, key) == value, key


@pytest.mark.parametrize("name", sorted(CANDIDATES))
def test_every_candidate_gives_64_x_64_heatmaps_from_256_px(name):
    with torch.no_grad():
        out = candidate_network(name)(torch.rand(1, 3, 256, 256))
    assert out.shape == (1, 15, 64, 64)


def test_bench_threads_must_not_be_negative(capsys):
    assert cli_main(["bench", "backbone", "--threads", "-1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--threads" in err
