"""``adafuse train {backbone,fusion} --config FILE [--resume]``."""

from __future__ import annotations

import argparse
import importlib

STAGES = {
    "backbone": ("adafuse.train.backbone", "train the 2D backbone (SimpleBaseline) on a dataset"),
    "fusion": ("adafuse.train.fusion", "train the AdaFuse weight network end to end through the fusion"),
}


def register(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="stage", metavar="STAGE", required=True)
    for name, (module, help_text) in STAGES.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--config", required=True, help="TOML or YAML config file (unknown keys are an error)")
        p.add_argument("--resume", action="store_true", help="continue from the last checkpoint in the run folder")
        p.set_defaults(_stage_module=module)
        mod = importlib.import_module(module)
        if hasattr(mod, "register"):
            mod.register(p)


def main(args: argparse.Namespace) -> int:
    return int(importlib.import_module(args._stage_module).main(args) or 0)
