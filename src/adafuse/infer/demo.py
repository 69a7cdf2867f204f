"""``adafuse demo``: the whole pipeline on an embedded default, in a few minutes on a CPU.

1. Render a short 8-camera clip of a person among furniture occluders (``adafuse generate``, the
   ``occlusion-person`` rig), with ground truth.
2. Run the shipped SimpleBaseline backbone on every view, fuse with NoFuse / HeuristicFuse / ScoreFuse /
   AdaFuse (the shipped weight network) and RANSAC, triangulate (``adafuse evaluate``).
3. Print the 3D error of each method against the ground truth, and where the report, plots and the rig's
   calibration file (Pose2Sim TOML, ready for ``adafuse infer``) are.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
from importlib import resources
from pathlib import Path

from adafuse.errors import AdafuseError

METHODS = ("nofuse", "heuristicfuse", "scorefuse", "ransac", "adafuse")


def shipped(name: str) -> Path:
    """The path of a file shipped under ``adafuse/assets`` (e.g. ``backbone-cpu/model.pt``)."""
    path = Path(str(resources.files("adafuse") / "assets" / name))
    if not path.is_file():
        raise AdafuseError(f"shipped file {name} is missing from this installation ({path}); reinstall adafuse")
    return path


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    parser.add_argument("--frames", type=int, default=24, help="frames to render (default 24)")
    parser.add_argument("--seed", type=int, default=1234, help="scene and motion seed (default 1234)")
    parser.add_argument("--body", choices=("mesh", "capsule"), default="mesh", help="body model (default mesh)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _split_with_frames(data: Path) -> str:
    """The split holding most of the rendered frames (a short clip may fall in one split only)."""
    index = json.loads((data / "index.json").read_text())
    counts: dict[str, int] = {}
    for seq in index.get("sequences", []):
        counts[seq["split"]] = counts.get(seq["split"], 0) + int(seq["n_frames"])
    if not counts:
        raise AdafuseError(f"{data / 'index.json'} lists no sequences; was the clip rendered?")
    return max(sorted(counts), key=counts.get)


def main(args: argparse.Namespace) -> int:
    from adafuse.cli import main as cli

    out = Path(args.out)
    data, report = out / "data", out / "eval"
    backbone, weight_net = shipped("backbone-cpu/model.pt"), shipped("fusion-cpu/weight_net.pt")
    quiet = ["--no-progress"] if args.quiet else []
    print(f"adafuse demo: 1/3 rendering {args.frames} frames x 8 views with occluders into {data}")
    rc = cli(["generate", "--out", str(data), "--frames", str(args.frames), "--seed", str(args.seed),
              "--body", args.body, *quiet])
    if rc:
        return rc
    split = _split_with_frames(data)
    print(f"adafuse demo: 2/3 backbone + five fusion methods + triangulation (a scene of seed {args.seed}, "
          "not one of the training scenes)")
    with contextlib.redirect_stdout(io.StringIO()):  # its JSON summary; the table below says the same
        rc = cli(["evaluate", "--data", str(data), "--backbone", str(backbone), "--fusion", str(weight_net),
                  "--out", str(report), "--split", split, "--no-sweep", *(["--quiet"] if args.quiet else [])])
    if rc:
        return rc
    _write_calibration(data, out / "calibration.toml")
    results = json.loads((report / "results.json").read_text())
    print("adafuse demo: 3/3 results against the ground truth "
          f"({results['settings']['frames']} frames, {results['settings']['views']} views)")
    print(f"  {'method':<14} {'MPJPE mm':>9} {'PCKh@0.5 all':>13} {'PCKh@0.5 occluded':>18}")
    for name in METHODS:
        m = results["methods"].get(name)
        if m:
            print(f"  {name:<14} {_fmt(m.get('mpjpe_mm'), 1):>9} {_fmt(m.get('pckh_all'), 3):>13} "
                  f"{_fmt(m.get('pckh_occluded'), 3):>18}")
    print("  (MPJPE: protocol 1, mean over triangulated joints; PCKh@0.5 with the paper's head length of 2.5 % of the\n"
          "   box width, about 1 px on these 256 px images, so the report also gives PCKh at 1, 2 and 4 head lengths)")
    print(f"  report: {report / 'report.md'}  (JSON {report / 'results.json'}, plots {report}/*.png)")
    print(f"  the rig's calibration: {out / 'calibration.toml'}  (for `adafuse infer --calib ...`)")
    return 0


def _fmt(x, digits: int) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _write_calibration(data: Path, path: Path) -> None:
    from adafuse.data.dataset import MultiViewDataset
    from adafuse.io.calibration import save_calibration

    split = _split_with_frames(data)
    cams = MultiViewDataset(data, split)[0]["cameras"]
    save_calibration(cams, path)
