"""The single ``adafuse`` command line entry point.

Each subcommand lives in its own module, imported only when used so that ``adafuse --help`` stays fast and a
missing optional dependency only affects the subcommand that needs it. A subcommand module defines
``register(parser)`` (adds its arguments) and ``main(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from adafuse.errors import AdafuseError

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("adafuse.infer.demo", "run the whole pipeline on an embedded default and print the result"),
    "generate": ("adafuse.data.generate.cli", "render an Occlusion-Person-style synthetic multi-view dataset"),
    "train": ("adafuse.train.cli", "train the 2D backbone or the fusion weight network"),
    "evaluate": ("adafuse.eval.cli", "run NoFuse/HeuristicFuse/ScoreFuse/RANSAC/AdaFuse and write a report"),
    "evaluate-people": ("adafuse.eval.multiperson", "several people on synthetic keypoint scenes: PCP, MPJPE, AP, "
                        "missed/false people, ID switches, per method and rig; writes docs/multiperson.*"),
    "infer": ("adafuse.infer.cli", "3D poses from your own calibrated cameras (videos, images or 2D keypoints)"),
    "bench": ("adafuse.bench.cli", "benchmarks; prints one JSON object with --json"),
    "models": ("adafuse.models.cli", "fetch and list pretrained model files"),
    "calib": ("adafuse.io.cli", "convert and inspect calibration files"),
}


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    parser = argparse.ArgumentParser(prog="adafuse", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers = {}
    for name, (_, help_text) in COMMANDS.items():
        subparsers[name] = sub.add_parser(name, help=help_text, description=help_text)
    return parser, subparsers


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser, subparsers = build_parser()
    # Only the chosen subcommand's module is imported (and registers its arguments).
    chosen = next((a for a in argv if not a.startswith("-")), None)
    module = None
    if chosen in COMMANDS:
        try:
            module = importlib.import_module(COMMANDS[chosen][0])
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.startswith("adafuse"):
                print(f"adafuse {chosen}: not available in this version ({exc.name} missing)", file=sys.stderr)
                return 2
            raise
        module.register(subparsers[chosen])
    args = parser.parse_args(argv)
    if args.version:
        from adafuse import __version__

        print(__version__)
        return 0
    if module is None:
        parser.print_help()
        return 0
    try:
        return int(module.main(args) or 0)
    except (AdafuseError, FileNotFoundError) as exc:
        print(f"adafuse {chosen}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
