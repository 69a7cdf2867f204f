import json

from adafuse.cli import main
from adafuse.infer.demo import METHODS


def test_demo_runs_the_whole_pipeline_and_reports_every_method(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--frames", "6", "--body", "capsule", "--quiet"]) == 0
    printed = capsys.readouterr().out
    results = json.loads((out / "eval" / "results.json").read_text())
    assert results["settings"]["frames"] == 6 and results["settings"]["views"] == 8
    for name in METHODS:
        mpjpe = results["methods"][name]["mpjpe_mm"]
        assert mpjpe is not None and 0 < mpjpe < 2000
        assert f"{mpjpe:.1f}" in printed  # the table shows the figures of the report
    assert (out / "calibration.toml").read_text().count("[cam_") == 8
